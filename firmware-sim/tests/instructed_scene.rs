//! Scenes built for typed instructions (`demo --instruction`): the scene carries exactly the
//! tokens the sentence gives, its reference selects the members and nothing else, the
//! anchor is there and is the only object its description fits, the open fields are reported
//! as defaults, and the oracle carries one out.

use firmware_sim::eval::{run_scenario, Config};
use firmware_sim::firmware::planner::{Oracle, Planner};
use firmware_sim::task::instructed_scene::build;
use firmware_sim::task::objects::DimBand;
use firmware_sim::task::scene::{matches_query, Scenario};
use firmware_sim::task::vocab::Vocab;
use structformer_runtime::language::parse;

fn staged(text: &str, seed: u64) -> (Scenario, Vec<String>) {
    let v = Vocab::project();
    let p = parse(text).unwrap_or_else(|e| panic!("{text}: {e}"));
    let b =
        build(&p, text, seed, &v, false, DimBand::Any).unwrap_or_else(|e| panic!("{text}: {e}"));
    (
        b.scenario,
        b.defaults.iter().map(|d| d.field.to_string()).collect(),
    )
}

#[test]
fn scenes_carry_out_exactly_the_typed_instruction() {
    let v = Vocab::project();
    let cases: [(&str, &[&str]); 6] = [
        ("put all the blue things in a line on the left", &["rotation", "position_x", "radius"]),
        ("put the mugs in a small circle in the middle of the table, facing east", &[]),
        ("stack the objects with the same material as the red one, facing west", &["position_x", "position_y", "anchor class", "anchor material"]),
        ("put the things shorter than the plastic bowl in a medium line on the right facing north", &["position_x", "anchor color"]),
        ("set the table with the metal objects in the center right", &["rotation"]),
        ("the objects bigger than the green cup", &["shape", "rotation", "position_x", "position_y", "radius", "anchor material"]),
    ];
    for (text, open) in cases {
        let p = parse(text).unwrap();
        let (s, defaults) = staged(text, 7);
        assert_eq!(defaults, open, "{text}");
        assert_eq!(s.text, text);
        // every token the sentence gives is the scene's
        let sel = &s.structured.selection;
        let given = [
            p.shape_token(),
            p.rotation_token(),
            p.position_x_token(),
            p.position_y_token(),
            p.radius_token(),
            p.query_token(),
            p.anchor.class.map(|c| c.token()),
            p.anchor.color.map(|c| c.token()),
            p.anchor.material.map(|m| m.token()),
        ];
        for (i, g) in given.iter().enumerate() {
            if let Some(g) = g {
                assert_eq!(&sel[i], g, "{text}: token {i}");
            }
        }
        assert!(sel.iter().all(|t| v.id(t).is_some()), "{sel:?}");
        // the reference selects the members only; the anchor is unique under its description
        let anchor = s.anchor.map(|a| &s.objects[a]);
        assert_eq!(
            anchor.is_some(),
            p.query.is_some_and(|q| q.needs_anchor()),
            "{text}"
        );
        assert!(!s.query.is_empty() && s.query.windows(2).all(|w| w[0] < w[1]));
        for (i, o) in s.objects.iter().enumerate() {
            if Some(i) == s.anchor {
                continue;
            }
            assert_eq!(
                matches_query(&s.instruction.query, o, anchor),
                s.query.contains(&i),
                "{text}: object {i}"
            );
            if let Some(a) = anchor {
                let fits = p.anchor.class.is_none_or(|c| c.name() == o.class)
                    && p.anchor.color.is_none_or(|c| c.name() == o.color)
                    && p.anchor.material.is_none_or(|m| m.name() == o.material);
                assert!(
                    !fits,
                    "{text}: object {i} fits the anchor's description too ({a:?})"
                );
            }
        }
        assert!(!s.distractors().is_empty(), "{text}");
        // deterministic in the seed
        let (s2, _) = staged(text, 7);
        assert_eq!(
            (s2.objects, s2.structured),
            (s.objects.clone(), s.structured.clone())
        );
    }
}

#[test]
fn instructions_that_cannot_be_staged_say_why() {
    let v = Vocab::project();
    for (text, why) in [
        ("stack the mugs", "cannot be stacked"),
        (
            "stack the objects of the same class as the red mug",
            "cannot be stacked",
        ),
        ("set the table with the forks", "table setting"),
        (
            "put the red objects in a large circle in the top left corner",
            "could not stage",
        ),
    ] {
        let p = parse(text).unwrap();
        let e = build(&p, text, 3, &v, false, DimBand::Any).expect_err(text);
        assert!(e.to_string().contains(why), "{text}: {e}");
    }
}

#[test]
fn the_oracle_carries_out_a_typed_instruction() {
    let v = Vocab::project();
    let (s, _) = staged(
        "stack the yellow objects in the middle left, facing south",
        2,
    );
    let cfg = Config::default();
    let r = run_scenario(
        &s,
        std::time::Instant::now(),
        &cfg,
        &v,
        &mut |s: &Scenario| Box::new(Oracle::new(s)) as Box<dyn Planner>,
        None,
    );
    assert!(r.success, "{:?}", r.failures);
    assert_eq!(
        r.instruction,
        "stack the yellow objects in the middle left, facing south"
    );
    assert_eq!(
        r.structure_tokens[..4],
        ["shape:tower", "rotation:0", "position_x:1", "position_y:2"]
    );
}
