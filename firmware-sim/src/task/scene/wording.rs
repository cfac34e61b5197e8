//! The instruction in English, as the simulator words it.

#[allow(unused_imports)]
use super::*;

/// Size words for the radius bins, position words for the x / y bins, directions for the
/// rotation bins (bin centres -3pi/4, -pi/4, pi/4, 3pi/4 measured from +x, counter-clockwise).
pub const SIZE_WORDS: [&str; 3] = ["small", "medium", "large"];
pub const X_WORDS: [&str; 3] = ["bottom", "middle", "top"];
/// y < 0 is the robot's right.
pub const Y_WORDS: [&str; 3] = ["right", "center", "left"];
pub const ROT_WORDS: [&str; 4] = ["south", "east", "north", "west"];

pub(super) fn plural(class: &str) -> String {
    let mut s = String::new();
    for (i, ch) in class.chars().enumerate() {
        if ch.is_uppercase() && i > 0 {
            s.push(' ');
        }
        s.push(ch.to_ascii_lowercase());
    }
    if s.ends_with('s') || s.ends_with("sh") || s.ends_with("ch") || s.ends_with('x') {
        s.push_str("es");
    } else if s == "glasses" || s == "scissors" {
    } else {
        s.push('s');
    }
    s.replace("glasseses", "glasses")
        .replace("scissorses", "scissors")
}

pub(super) fn lower_class(class: &str) -> String {
    let mut s = String::new();
    for (i, ch) in class.chars().enumerate() {
        if ch.is_uppercase() && i > 0 {
            s.push(' ');
        }
        s.push(ch.to_ascii_lowercase());
    }
    s
}

/// Natural-language rendering of an instruction.
pub fn render(ins: &Instruction, anchor: Option<&ObjectSpec>, v: &Vocab) -> String {
    let s = &ins.structure;
    let bin = |ty: &str, x: f32| v.continuous(ty).and_then(|c| c.bin(x as f64)).unwrap_or(0);
    let anchor_np = anchor
        .map(|a| format!("the {} {} {}", a.color, a.material, lower_class(&a.class)))
        .unwrap_or_default();
    let objs = match &ins.query {
        Query::Direct {
            attr: Attr::Class,
            value,
        } => format!("the {}", plural(value)),
        Query::Direct { value, .. } => format!("the {value} objects"),
        Query::SameAs { attr } => {
            format!("the objects with the same {} as {anchor_np}", attr.name())
        }
        Query::Compare { prop, cmp } => {
            let rel = match (prop, cmp) {
                (Prop::Height, Cmp::Less) => "shorter than",
                (Prop::Height, Cmp::Greater) => "taller than",
                (Prop::Height, Cmp::Equal) => "as tall as",
                (Prop::Volume, Cmp::Less) => "smaller than",
                (Prop::Volume, Cmp::Greater) => "bigger than",
                (Prop::Volume, Cmp::Equal) => "the same size as",
            };
            format!("the objects {rel} {anchor_np}")
        }
    };
    let place = format!(
        "in the {} {} of the table",
        X_WORDS[bin("position_x", s.x)],
        Y_WORDS[bin("position_y", s.y)]
    );
    let facing = ROT_WORDS[bin("rotation", s.rotation)];
    match s.kind {
        StructureKind::Circle => {
            format!(
                "Put {objs} in a {} circle {place}, facing {facing}.",
                SIZE_WORDS[bin("radius", s.radius.unwrap_or(0.0))]
            )
        }
        StructureKind::Line => {
            format!(
                "Put {objs} in a {} line {place}, facing {facing}.",
                SIZE_WORDS[bin("radius", s.radius.unwrap_or(0.0))]
            )
        }
        StructureKind::Tower => format!("Stack {objs} into a tower {place}, facing {facing}."),
        StructureKind::Dinner => format!("Set the table with {objs} {place}, facing {facing}."),
    }
}
