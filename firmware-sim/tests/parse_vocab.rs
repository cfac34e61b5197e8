//! The parser (structformer_runtime::language) against the project vocabulary and the
//! simulator's own renderings: every token it can name exists in models/type_vocabs.json,
//! its bins are the vocabulary's, and every sentence `scene::render` writes parses back to
//! the tokens `scene::structured` gives.

use firmware_sim::rng::Rng;
use firmware_sim::task::objects;
use firmware_sim::task::scene::{
    self, Attr, Cmp, Instruction, Prop, Query, StructureKind, StructureParams,
};
use firmware_sim::task::vocab::Vocab;
use structformer_runtime::language::{self, vocab as lv};

#[test]
fn every_parser_token_is_in_the_vocabulary() {
    let v = Vocab::project();
    let mut toks: Vec<&str> = Vec::new();
    toks.extend(
        lv::Class::NAMES
            .iter()
            .map(|n| lv::Class::from_name(n).unwrap().token()),
    );
    toks.extend(
        lv::Color::NAMES
            .iter()
            .map(|n| lv::Color::from_name(n).unwrap().token()),
    );
    toks.extend(
        lv::Material::NAMES
            .iter()
            .map(|n| lv::Material::from_name(n).unwrap().token()),
    );
    toks.extend(lv::Shape::ALL.iter().map(|s| s.token()));
    for a in [Attr::Class, Attr::Color, Attr::Material] {
        toks.push(a.mask_token());
    }
    for p in [Prop::Height, Prop::Volume] {
        for c in [
            lv::Comparator::Less,
            lv::Comparator::Greater,
            lv::Comparator::Equal,
        ] {
            toks.push(lv::compare_token(p, c));
        }
    }
    for f in [
        lv::Field::Radius,
        lv::Field::PositionX,
        lv::Field::PositionY,
        lv::Field::Rotation,
    ] {
        let c = v.continuous(f.name()).expect("continuous field");
        assert_eq!(c.bins, usize::from(f.bins()), "{}", f.name());
        assert_eq!((c.min, c.max), f.range(), "{}", f.name());
        for b in 0..f.bins() {
            toks.push(f.token(b).unwrap());
            // the bin's range maps to the bin under the vocabulary's binning
            let (lo, hi) = f.bin_range(b);
            assert_eq!(c.bin(lo + 1e-9), Some(usize::from(b)));
            assert_eq!(c.bin(hi - 1e-9), Some(usize::from(b)));
        }
        assert_eq!(f.token(f.bins()), None);
    }
    // same value lists, same order
    assert_eq!(lv::Class::NAMES, v.discrete("class"));
    assert_eq!(lv::Color::NAMES, v.discrete("color"));
    assert_eq!(lv::Material::NAMES, v.discrete("material"));
    assert_eq!(
        lv::Shape::ALL.map(|s| s.name()).as_slice(),
        v.discrete("shape")
    );
    for t in toks {
        assert!(v.id(t).is_some(), "{t} not in the vocabulary");
    }
    assert_eq!(lv::SIZE_WORDS, scene::SIZE_WORDS);
    assert_eq!(lv::X_WORDS, scene::X_WORDS);
    assert_eq!(lv::Y_WORDS, scene::Y_WORDS);
    assert_eq!(lv::ROTATION_WORDS, scene::ROT_WORDS);
}

/// Tokens of a parse, in the structured instruction's layout (PAD where absent).
fn parsed_selection(p: &language::ParsedInstruction) -> [String; 9] {
    let s = |t: Option<&str>| t.unwrap_or("PAD").to_string();
    [
        s(p.shape_token()),
        s(p.rotation_token()),
        s(p.position_x_token()),
        s(p.position_y_token()),
        s(p.radius_token()),
        s(p.query_token()),
        s(p.anchor.class.map(|c| c.token())),
        s(p.anchor.color.map(|c| c.token())),
        s(p.anchor.material.map(|m| m.token())),
    ]
}

#[test]
fn every_rendering_of_the_generator_parses_back_to_its_tokens() {
    let v = Vocab::project();
    let mut queries = Vec::new();
    for c in objects::CLASSES {
        queries.push(Query::Direct {
            attr: Attr::Class,
            value: c.into(),
        });
    }
    for c in objects::COLORS {
        queries.push(Query::Direct {
            attr: Attr::Color,
            value: c.into(),
        });
    }
    for m in objects::MATERIALS {
        queries.push(Query::Direct {
            attr: Attr::Material,
            value: m.into(),
        });
    }
    for attr in [Attr::Class, Attr::Color, Attr::Material] {
        queries.push(Query::SameAs { attr });
    }
    for prop in [Prop::Height, Prop::Volume] {
        for cmp in [Cmp::Less, Cmp::Greater, Cmp::Equal] {
            queries.push(Query::Compare { prop, cmp });
        }
    }
    let mut r = Rng::new(5);
    let mut n = 0;
    for (qi, q) in queries.iter().enumerate() {
        for kind in StructureKind::ALL {
            // every bin of every field over the queries, and every anchor class
            let k = qi + kind as usize;
            let rotation = -2.9 + 1.5 * (k % 4) as f32;
            let (x, y) = (
                0.15 + 0.33 * (k % 3) as f32,
                -0.4 + 0.33 * ((k / 3) % 3) as f32,
            );
            let radius = matches!(kind, StructureKind::Circle | StructureKind::Line)
                .then_some(0.05 + 0.1 * (k % 3) as f32);
            let anchor = objects::make(
                objects::CLASSES[k % 35],
                objects::COLORS[k % 6],
                objects::MATERIALS[k % 3],
                &mut r,
            );
            let ins = Instruction {
                structure: StructureParams {
                    kind,
                    rotation,
                    x,
                    y,
                    radius,
                },
                query: q.clone(),
            };
            let text = scene::render(&ins, Some(&anchor), &v);
            let want = scene::structured(&ins, Some(&anchor), &v, false).selection;
            let p = language::parse(&text).unwrap_or_else(|e| panic!("{text}: {e}"));
            assert_eq!(parsed_selection(&p), want, "{text}");
            n += 1;
        }
    }
    assert_eq!(n, 4 * (35 + 6 + 3 + 3 + 6));
}
