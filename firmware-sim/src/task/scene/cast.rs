//! The cast of a scene: query objects, distractors and the anchor, and which objects a
//! query refers to.

#[allow(unused_imports)]
use super::*;

/// Objects for the query, distractors and the anchor.
pub(super) struct Cast {
    pub(super) objects: Vec<ObjectSpec>,
    pub(super) query: Vec<usize>,
    pub(super) anchor: Option<usize>,
    pub(super) query_spec: Query,
}

pub(crate) fn random_with(
    r: &mut Rng,
    band: DimBand,
    class: Option<&str>,
    color: Option<&str>,
    material: Option<&str>,
) -> ObjectSpec {
    let class = class
        .map(String::from)
        .unwrap_or_else(|| r.pick(&CLASSES).to_string());
    let color = color
        .map(String::from)
        .unwrap_or_else(|| r.pick(&COLORS).to_string());
    let material = material
        .map(String::from)
        .unwrap_or_else(|| r.pick(&MATERIALS).to_string());
    objects::make_in(&class, &color, &material, r, band)
}

pub(crate) fn member_classes(kind: StructureKind, n: usize, r: &mut Rng) -> Vec<Option<String>> {
    match kind {
        StructureKind::Tower => (0..n)
            .map(|_| loop {
                let c = r.pick(&CLASSES);
                if objects::stackable(c) {
                    break Some(c.to_string());
                }
            })
            .collect(),
        StructureKind::Dinner => {
            let mut v = vec![Some("Plate".to_string())];
            let mut rest = vec!["Fork", "Knife", "Spoon", "Cup"];
            r.shuffle(&mut rest);
            v.extend(rest.into_iter().take(n - 1).map(|s| Some(s.to_string())));
            v
        }
        _ => vec![None; n],
    }
}

/// Whether a `kind` scene may refer to its objects by class (direct or "the same class as"):
/// towers and table settings have fixed member classes, so they refer by colour, material or a
/// comparison only.
pub fn refers_by_class(kind: StructureKind) -> bool {
    matches!(kind, StructureKind::Circle | StructureKind::Line)
}

pub(super) fn cast(kind: StructureKind, r: &mut Rng, band: DimBand) -> Result<Cast, Reject> {
    let n = match kind {
        StructureKind::Circle | StructureKind::Line => 3 + r.below(3),
        StructureKind::Tower => 2 + r.below(2),
        StructureKind::Dinner => 3 + r.below(3),
    };
    let n_distract = 1 + r.below(3);
    let classes = member_classes(kind, n, r);
    let fixed_class = !refers_by_class(kind);
    let mode = r.below(10);
    let mut objs = Vec::new();
    let query_spec;
    let mut anchor = None;
    if mode < 5 {
        // direct reference
        let attr = if fixed_class {
            *r.pick(&[Attr::Color, Attr::Material])
        } else {
            *r.pick(&[Attr::Class, Attr::Color, Attr::Material])
        };
        let value = match attr {
            Attr::Class => r.pick(&CLASSES).to_string(),
            Attr::Color => r.pick(&COLORS).to_string(),
            Attr::Material => r.pick(&MATERIALS).to_string(),
        };
        for c in &classes {
            let o = match attr {
                Attr::Class => random_with(r, band, Some(&value), None, None),
                Attr::Color => random_with(r, band, c.as_deref(), Some(&value), None),
                Attr::Material => random_with(r, band, c.as_deref(), None, Some(&value)),
            };
            objs.push(o);
        }
        for _ in 0..n_distract {
            let o = loop {
                let o = objects::random_object_in(r, band);
                if attr.of(&o) != value {
                    break o;
                }
            };
            objs.push(o);
        }
        query_spec = Query::Direct { attr, value };
    } else if mode < 8 {
        let attr = if fixed_class {
            *r.pick(&[Attr::Color, Attr::Material])
        } else {
            *r.pick(&[Attr::Class, Attr::Color, Attr::Material])
        };
        let a = objects::random_object_in(r, band);
        let value = attr.of(&a).to_string();
        for c in &classes {
            objs.push(match attr {
                Attr::Class => random_with(r, band, Some(&value), None, None),
                Attr::Color => random_with(r, band, c.as_deref(), Some(&value), None),
                Attr::Material => random_with(r, band, c.as_deref(), None, Some(&value)),
            });
        }
        for _ in 0..n_distract {
            objs.push(loop {
                let o = objects::random_object_in(r, band);
                if attr.of(&o) != value {
                    break o;
                }
            });
        }
        anchor = Some(objs.len());
        objs.push(a);
        query_spec = Query::SameAs { attr };
    } else {
        let prop = *r.pick(&[Prop::Height, Prop::Volume]);
        let cmp = *r.pick(&[Cmp::Less, Cmp::Greater, Cmp::Equal]);
        let a = objects::random_object_in(r, band);
        let av = prop.of(&a);
        let m = prop.margin();
        for c in &classes {
            let mut found = None;
            for _ in 0..400 {
                let o = if cmp == Cmp::Equal && c.is_none() && r.chance(0.5) {
                    random_with(r, band, Some(&a.class), None, None)
                } else {
                    random_with(r, band, c.as_deref(), None, None)
                };
                if cmp.holds(prop.of(&o), av, m) {
                    found = Some(o);
                    break;
                }
            }
            objs.push(found.ok_or(Reject("no query object satisfies the relation"))?);
        }
        for _ in 0..n_distract {
            let mut found = None;
            for _ in 0..400 {
                let o = objects::random_object_in(r, band);
                if cmp.clearly_not(prop.of(&o), av, m) {
                    found = Some(o);
                    break;
                }
            }
            objs.push(found.ok_or(Reject("no distractor violates the relation"))?);
        }
        anchor = Some(objs.len());
        objs.push(a);
        query_spec = Query::Compare { prop, cmp };
    }
    // the anchor must be identifiable by (class, color, material)
    if let Some(ai) = anchor {
        let a = &objs[ai];
        if objs.iter().enumerate().any(|(i, o)| {
            i != ai && o.class == a.class && o.color == a.color && o.material == a.material
        }) {
            return Err(Reject("anchor not unique"));
        }
    }
    Ok(Cast {
        objects: objs,
        query: (0..n).collect(),
        anchor,
        query_spec,
    })
}

/// Whether object `o` is referred to by the query (ground truth of the selection).
pub fn matches_query(q: &Query, o: &ObjectSpec, anchor: Option<&ObjectSpec>) -> bool {
    match q {
        Query::Direct { attr, value } => attr.of(o) == value,
        Query::SameAs { attr } => anchor.is_some_and(|a| attr.of(a) == attr.of(o)),
        Query::Compare { prop, cmp } => {
            anchor.is_some_and(|a| cmp.holds(prop.of(o), prop.of(a), prop.margin()))
        }
    }
}
