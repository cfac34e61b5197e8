//! English instruction -> structured instruction fields, deterministically, without a model
//! and without allocating.
//!
//! The sentence is split into words (runs of letters and digits; case does not matter), and
//! at each word the longest phrase of the [lexicon](super::lexicon) is taken. Word order and
//! politeness do not matter, with one exception: a relation ("taller than", "the same colour
//! as") is followed by its anchor, the noun phrase of colour / material / class words right
//! after it. Colour, material and class words outside that phrase name the objects to move.
//!
//! Positions: "top" / "bottom" give `position_x`, "left" / "right" give `position_y`;
//! "middle" or "center" gives the centre bin of whichever axis the sentence leaves open
//! ("the middle left", "the top center", "the middle of the table"). "corner" needs both.

pub use super::lexicon::Limit;
use super::lexicon::{Entry, Sense, LEXICON};
use super::suggest::{suggest, Suggestions};
use super::vocab::{compare_token, Attr, Class, Color, Comparator, Field, Material, Prop, Shape};
use core::fmt;

/// Most words in a sentence.
pub const MAX_WORDS: usize = 64;

/// How the objects to move are referred to (the selection sentence's query token).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Query {
    Class(Class),
    Color(Color),
    Material(Material),
    /// "the same `attr` as the anchor": `attr:MASK`.
    SameAs(Attr),
    /// "taller than the anchor" etc.: `height:greater`.
    Compare(Prop, Comparator),
}

impl Query {
    /// The vocabulary token, e.g. `color:blue`, `material:MASK`, `height:greater`.
    pub fn token(self) -> &'static str {
        match self {
            Query::Class(c) => c.token(),
            Query::Color(c) => c.token(),
            Query::Material(m) => m.token(),
            Query::SameAs(a) => a.mask_token(),
            Query::Compare(p, c) => compare_token(p, c),
        }
    }
    /// Whether the query is relative to an anchor object.
    pub fn needs_anchor(self) -> bool {
        matches!(self, Query::SameAs(_) | Query::Compare(..))
    }
}

/// The anchor object of a relation, described by any subset of its features.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Anchor {
    pub class: Option<Class>,
    pub color: Option<Color>,
    pub material: Option<Material>,
}

impl Anchor {
    pub fn is_empty(&self) -> bool {
        self.class.is_none() && self.color.is_none() && self.material.is_none()
    }
}

/// What a sentence says; `None` where it does not say (defaults are the caller's business).
/// Bins are those of the project vocabulary ([`Field`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct ParsedInstruction {
    pub shape: Option<Shape>,
    /// Radius bin: 0 small, 1 medium, 2 large (only for circles and lines).
    pub radius: Option<u8>,
    /// 0 bottom (near the robot), 1 middle, 2 top.
    pub position_x: Option<u8>,
    /// 0 right, 1 center, 2 left (the robot's).
    pub position_y: Option<u8>,
    /// 0 south, 1 east, 2 north, 3 west.
    pub rotation: Option<u8>,
    pub query: Option<Query>,
    /// Empty unless the query is a relation.
    pub anchor: Anchor,
}

impl ParsedInstruction {
    pub fn shape_token(&self) -> Option<&'static str> {
        self.shape.map(Shape::token)
    }
    pub fn radius_token(&self) -> Option<&'static str> {
        self.radius.and_then(|b| Field::Radius.token(b))
    }
    pub fn position_x_token(&self) -> Option<&'static str> {
        self.position_x.and_then(|b| Field::PositionX.token(b))
    }
    pub fn position_y_token(&self) -> Option<&'static str> {
        self.position_y.and_then(|b| Field::PositionY.token(b))
    }
    pub fn rotation_token(&self) -> Option<&'static str> {
        self.rotation.and_then(|b| Field::Rotation.token(b))
    }
    pub fn query_token(&self) -> Option<&'static str> {
        self.query.map(Query::token)
    }
}

/// Why a sentence could not be parsed. Spans are slices of the input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParseError<'a> {
    /// No words.
    Empty,
    /// More than [`MAX_WORDS`] words.
    TooManyWords { max: usize },
    /// A word the lexicon does not have, with the nearest words it has.
    UnknownWord {
        word: &'a str,
        suggestions: Suggestions,
    },
    /// Two different values for one field ("a circle ... in a line").
    Conflict {
        field: &'static str,
        first: &'a str,
        second: &'a str,
    },
    /// A relation ("taller than") with no colour, material or class after it.
    MissingAnchor { relation: &'a str },
    /// A word that only works inside a relation ("than", "tall", "colour", "same").
    IncompleteRelation { word: &'a str },
    /// A size for a structure that has none (towers and table settings).
    NoSize { size: &'a str, shape: Shape },
    /// "corner" without both a top/bottom and a left/right word.
    CornerNeedsTwoSides { corner: &'a str },
    /// A request the model has no token for (a square, an order by size, a place next to an
    /// object, an exclusion): the words, and which kind of request it is.
    Beyond { words: &'a str, limit: Limit },
}

impl fmt::Display for ParseError<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParseError::Empty => f.write_str("the instruction has no words"),
            ParseError::TooManyWords { max } => write!(f, "the instruction has more than {max} words"),
            ParseError::UnknownWord { word, suggestions } => {
                write!(f, "unknown word \"{word}\"")?;
                let s = suggestions.as_slice();
                if s.is_empty() {
                    f.write_str(" (no similar word in the vocabulary)")
                } else {
                    f.write_str("; did you mean ")?;
                    for (i, w) in s.iter().enumerate() {
                        let sep = if i == 0 { "" } else if i + 1 == s.len() { " or " } else { ", " };
                        write!(f, "{sep}\"{w}\"")?;
                    }
                    f.write_str("?")
                }
            }
            ParseError::Conflict { field: "reference", first, second } => write!(
                f,
                "the objects are named two ways, \"{first}\" and \"{second}\": an instruction names them by one colour, material or class, or by one relation to an anchor"
            ),
            ParseError::Conflict { field, first, second } => {
                write!(f, "the instruction gives the {field} twice: \"{first}\" and \"{second}\"")
            }
            ParseError::MissingAnchor { relation } => write!(
                f,
                "\"{relation}\" needs an anchor object after it, described by colour, material or class (e.g. \"{relation} the red mug\")"
            ),
            ParseError::IncompleteRelation { word } => write!(
                f,
                "\"{word}\" only works inside a relation: \"taller than\", \"as tall as\", \"bigger than\", \"the same size as\", \"the same colour / material / class as\" followed by an object"
            ),
            ParseError::NoSize { size, shape } => {
                write!(f, "\"{size}\": a {} has no size (sizes are for circles and lines)", shape.describe())
            }
            ParseError::CornerNeedsTwoSides { corner } => {
                write!(f, "\"{corner}\" needs a top/bottom and a left/right side (e.g. \"the top left corner\")")
            }
            ParseError::Beyond { words, limit } => match limit {
                Limit::Structure => write!(f, "\"{words}\": the model builds only circles, lines, towers and table settings"),
                Limit::Order => write!(f, "\"{words}\": the model cannot order the objects; it places the ones it selects in one structure, in their own order"),
                Limit::Relative => write!(f, "\"{words}\": the model cannot place things relative to another object; it puts the structure at the top, middle or bottom and the left, center or right of the table"),
                Limit::Exclusion => write!(f, "\"{words}\": the model cannot name objects by exclusion; it selects them by one colour, material or class, or by one relation to another object (\"taller than the red mug\")"),
            },
        }
    }
}

/// Words of `text` as byte ranges.
fn words(text: &str) -> Result<heapless::Vec<(usize, usize), MAX_WORDS>, ParseError<'_>> {
    let mut out = heapless::Vec::new();
    let mut start = None;
    for (i, ch) in text
        .char_indices()
        .chain(core::iter::once((text.len(), ' ')))
    {
        match (ch.is_alphanumeric(), start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                out.push((s, i))
                    .map_err(|_| ParseError::TooManyWords { max: MAX_WORDS })?;
                start = None;
            }
            _ => {}
        }
    }
    Ok(out)
}

/// The longest lexicon phrase starting at word `at`, and how many words it takes.
fn longest_match(text: &str, ws: &[(usize, usize)], at: usize) -> Option<(&'static Entry, usize)> {
    let mut best: Option<(&'static Entry, usize)> = None;
    for entry in LEXICON {
        let mut n = 0;
        let mut ok = true;
        for part in entry.phrase.split(' ') {
            match ws.get(at + n).and_then(|&(s, e)| text.get(s..e)) {
                Some(w) if w.eq_ignore_ascii_case(part) => n += 1,
                _ => {
                    ok = false;
                    break;
                }
            }
        }
        if ok && best.is_none_or(|(_, bn)| n > bn) {
            best = Some((entry, n));
        }
    }
    best
}

/// A field's value with the phrase that gave it (for conflict messages).
struct Slot<'a, T> {
    value: Option<(T, &'a str)>,
}

impl<'a, T: PartialEq + Copy> Slot<'a, T> {
    fn new() -> Self {
        Slot { value: None }
    }
    fn set(&mut self, field: &'static str, v: T, span: &'a str) -> Result<(), ParseError<'a>> {
        match self.value {
            Some((old, first)) if old != v => Err(ParseError::Conflict {
                field,
                first,
                second: span,
            }),
            Some(_) => Ok(()),
            None => {
                self.value = Some((v, span));
                Ok(())
            }
        }
    }
    fn get(&self) -> Option<T> {
        self.value.map(|(v, _)| v)
    }
    fn span(&self) -> Option<&'a str> {
        self.value.map(|(_, s)| s)
    }
}

/// Parses an English instruction.
pub fn parse(text: &str) -> Result<ParsedInstruction, ParseError<'_>> {
    let ws = words(text)?;
    if ws.is_empty() {
        return Err(ParseError::Empty);
    }
    let mut shape = Slot::new();
    let mut radius = Slot::new();
    let mut vertical = Slot::new();
    let mut horizontal = Slot::new();
    let mut rotation = Slot::new();
    let mut query = Slot::new();
    let (mut a_class, mut a_color, mut a_material) = (Slot::new(), Slot::new(), Slot::new());
    let mut centre = false;
    let mut corner: Option<&str> = None;
    // the relation whose anchor phrase is being read, and whether it has a feature yet
    let mut anchor_of: Option<(&str, bool)> = None;
    let mut at = 0;
    while let Some(&(start, end)) = ws.get(at) {
        let Some((entry, n)) = longest_match(text, &ws, at) else {
            let word = text.get(start..end).unwrap_or("");
            return Err(ParseError::UnknownWord {
                word,
                suggestions: suggest(word),
            });
        };
        let last_end = ws.get(at + n - 1).map(|&(_, e)| e).unwrap_or(end);
        let span = text.get(start..last_end).unwrap_or("");
        at += n;
        if let Some((relation, has_feature)) = anchor_of {
            let feature = matches!(
                entry.sense,
                Sense::Color(_) | Sense::Material(_) | Sense::Class(_)
            );
            let in_phrase = feature || matches!(entry.sense, Sense::Article | Sense::Generic);
            if in_phrase {
                match entry.sense {
                    Sense::Color(c) => a_color.set("anchor colour", c, span)?,
                    Sense::Material(m) => a_material.set("anchor material", m, span)?,
                    Sense::Class(c) => a_class.set("anchor class", c, span)?,
                    _ => {}
                }
                anchor_of = Some((relation, has_feature || feature));
                continue;
            }
            if !has_feature {
                return Err(ParseError::MissingAnchor { relation });
            }
            anchor_of = None;
        }
        match entry.sense {
            Sense::Filler | Sense::Generic | Sense::Article => {}
            Sense::Shape(s) => shape.set("structure", s, span)?,
            Sense::Size(b) => radius.set("size", b, span)?,
            Sense::Vertical(b) => vertical.set("top / bottom position", b, span)?,
            Sense::Horizontal(b) => horizontal.set("left / right position", b, span)?,
            Sense::Centre => centre = true,
            Sense::Corner => corner = Some(span),
            Sense::Facing(b) => rotation.set("facing direction", b, span)?,
            Sense::Color(c) => query.set("reference", Query::Color(Color::from_index(c)), span)?,
            Sense::Material(m) => {
                query.set("reference", Query::Material(Material::from_index(m)), span)?
            }
            Sense::Class(c) => query.set("reference", Query::Class(Class::from_index(c)), span)?,
            Sense::SameAs(a) => {
                query.set("reference", Query::SameAs(a), span)?;
                anchor_of = Some((span, false));
            }
            Sense::Compare(p, c) => {
                query.set("reference", Query::Compare(p, c), span)?;
                anchor_of = Some((span, false));
            }
            Sense::RelationPart => return Err(ParseError::IncompleteRelation { word: span }),
            Sense::Beyond(limit) => return Err(ParseError::Beyond { words: span, limit }),
        }
    }
    if let Some((relation, false)) = anchor_of {
        return Err(ParseError::MissingAnchor { relation });
    }
    let (mut px, mut py) = (vertical.get(), horizontal.get());
    if let Some(c) = corner {
        if px.is_none() || py.is_none() {
            return Err(ParseError::CornerNeedsTwoSides { corner: c });
        }
    }
    if centre {
        px = px.or(Some(1));
        py = py.or(Some(1));
    }
    let shape_v = shape.get();
    if let (Some(s), Some(size)) = (shape_v, radius.span()) {
        if !s.has_radius() {
            return Err(ParseError::NoSize { size, shape: s });
        }
    }
    Ok(ParsedInstruction {
        shape: shape_v,
        radius: radius.get(),
        position_x: px,
        position_y: py,
        rotation: rotation.get(),
        query: query.get(),
        anchor: Anchor {
            class: a_class.get().map(Class::from_index),
            color: a_color.get().map(Color::from_index),
            material: a_material.get().map(Material::from_index),
        },
    })
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::string::ToString;

    fn ok(t: &str) -> ParsedInstruction {
        parse(t).unwrap_or_else(|e| panic!("{t}: {e}"))
    }

    #[test]
    fn politeness_case_and_word_order_do_not_matter() {
        let a = ok("Put the red objects in a small circle on the left, facing north.");
        for t in [
            "please put the red objects in a small circle on the left facing north",
            "Could you please, facing north, put the RED objects on the left in a small circle? Thanks!",
            "On the left, in a small circle facing north: the red things, please.",
            "I'd like you to arrange the red items into a small ring on the left, pointing north",
        ] {
            assert_eq!(ok(t), a, "{t}");
        }
        assert_eq!(a.position_x, None);
    }

    #[test]
    fn positions_resolve_per_axis() {
        let p = ok("a circle in the middle of the table");
        assert_eq!((p.position_x, p.position_y), (Some(1), Some(1)));
        let p = ok("a circle in the middle left");
        assert_eq!((p.position_x, p.position_y), (Some(1), Some(2)));
        let p = ok("a circle at the top center");
        assert_eq!((p.position_x, p.position_y), (Some(2), Some(1)));
        let p = ok("a circle in the bottom right corner");
        assert_eq!((p.position_x, p.position_y), (Some(0), Some(0)));
        let p = ok("a circle on the right");
        assert_eq!((p.position_x, p.position_y), (None, Some(0)));
    }

    #[test]
    fn anchors_take_any_subset_of_features() {
        let p = ok("the objects shorter than the metal one in a line");
        assert_eq!(
            p.query,
            Some(Query::Compare(Prop::Height, Comparator::Less))
        );
        assert_eq!(
            p.anchor,
            Anchor {
                class: None,
                color: None,
                material: Material::from_name("metal")
            }
        );
        let p = ok("stack the things as tall as the green plastic cup");
        assert_eq!(p.query_token(), Some("height:equal"));
        assert_eq!(
            (p.anchor.class, p.anchor.color, p.anchor.material),
            (
                Class::from_name("Cup"),
                Color::from_name("green"),
                Material::from_name("plastic")
            )
        );
        // the anchor phrase ends at the first word that is not part of it
        let p = ok("the objects with the same material as the mug in a circle on the left");
        assert_eq!(p.query_token(), Some("material:MASK"));
        assert_eq!(p.anchor.class, Class::from_name("Mug"));
        assert_eq!(p.position_y, Some(2));
        // a direct reference has no anchor
        assert!(ok("the mugs in a circle").anchor.is_empty());
    }

    #[test]
    fn tricky_words() {
        assert_eq!(
            ok("the glasses in a line").query_token(),
            Some("class:Glasses")
        );
        assert_eq!(
            ok("the glass things in a line").query_token(),
            Some("material:glass")
        );
        assert_eq!(
            ok("the scissors in a line").query_token(),
            Some("class:Scissors")
        );
        assert_eq!(
            ok("the knives in a line").query_token(),
            Some("class:Knife")
        );
        assert_eq!(
            ok("can you put the cans in a row").query_token(),
            Some("class:Can")
        );
        assert_eq!(
            ok("line up the beer bottles").query_token(),
            Some("class:BeerBottle")
        );
        assert_eq!(
            ok("line up the bottles").query_token(),
            Some("class:Bottle")
        );
        assert_eq!(
            ok("stack the mugs on top of each other").shape,
            Some(Shape::Tower)
        );
        let p = ok("set the table with the yellow objects");
        assert_eq!(
            (p.shape, p.query_token()),
            (Some(Shape::Dinner), Some("color:yellow"))
        );
        // "lower" is a position, "lower than" a comparison
        assert_eq!(ok("a line in the lower left").position_x, Some(0));
        assert_eq!(
            ok("the objects lower than the can").query_token(),
            Some("height:less")
        );
        // "large" is a size, "as large as" a comparison
        let p = ok("a large line of the things as large as the box");
        assert_eq!((p.radius, p.query_token()), (Some(2), Some("volumn:equal")));
    }

    #[test]
    fn every_error_is_typed_and_explained() {
        assert_eq!(parse(" ,.! "), Err(ParseError::Empty));
        let long = "the ".repeat(MAX_WORDS + 1);
        assert_eq!(
            parse(&long),
            Err(ParseError::TooManyWords { max: MAX_WORDS })
        );
        match parse("put the blu mugs in a circle") {
            Err(ParseError::UnknownWord {
                word: "blu",
                suggestions,
            }) => assert_eq!(suggestions.as_slice().first(), Some(&"blue")),
            r => panic!("{r:?}"),
        }
        assert!(matches!(
            parse("a circle and a line"),
            Err(ParseError::Conflict {
                field: "structure",
                first: "circle",
                second: "line"
            })
        ));
        assert!(matches!(
            parse("the red mugs"),
            Err(ParseError::Conflict {
                field: "reference",
                ..
            })
        ));
        assert!(matches!(
            parse("the objects taller than the red blue mug"),
            Err(ParseError::Conflict {
                field: "anchor colour",
                ..
            })
        ));
        assert_eq!(
            parse("the things taller than the object"),
            Err(ParseError::MissingAnchor {
                relation: "taller than"
            })
        );
        assert_eq!(
            parse("the objects bigger than"),
            Err(ParseError::MissingAnchor {
                relation: "bigger than"
            })
        );
        assert_eq!(
            parse("the tall objects"),
            Err(ParseError::IncompleteRelation { word: "tall" })
        );
        assert_eq!(
            parse("a small tower"),
            Err(ParseError::NoSize {
                size: "small",
                shape: Shape::Tower
            })
        );
        assert_eq!(
            parse("a line in the left corner"),
            Err(ParseError::CornerNeedsTwoSides { corner: "corner" })
        );
        for t in [
            "",
            "blu",
            "circle line",
            "red mugs",
            "taller than",
            "tall",
            "small tower",
            "left corner",
        ] {
            let msg = parse(t).err().map(|e| e.to_string()).unwrap_or_default();
            assert!(!msg.is_empty(), "{t}");
        }
        assert!(parse("zzzz qqqq")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
            .contains("no similar word"));
    }

    #[test]
    fn everyday_verbs_are_read_as_the_instruction_they_ask_for() {
        let want = ok("put the blue objects in a circle");
        for t in [
            "use the blue objects to make a circle",
            "using the blue things, form a circle",
            "take the blue objects and put them in a circle",
            "get the blue objects into a circle",
            "grab the blue objects and place them in a circle",
            "pick up the blue things and set them in a circle",
            "place the blue objects in a circle",
            "set the blue objects in a circle",
            "arrange the blue objects in a circle",
            "organise the blue objects into a circle",
            "organize the blue objects into a circle",
            "group the blue objects together in a circle",
            "sort the blue objects into a circle",
            "collect the blue things in a circle",
        ] {
            assert_eq!(parse(t), Ok(want), "{t}");
        }
        // the relation phrase still wins over the verb
        assert_eq!(
            ok("sort the objects of the same sort as the red mug in a line").query,
            Some(Query::SameAs(Attr::Class))
        );
    }

    #[test]
    fn refusals_name_what_the_model_cannot_express() {
        for (t, words, limit, says) in [
            (
                "put the blue objects in a square",
                "square",
                Limit::Structure,
                "circles, lines, towers and table settings",
            ),
            (
                "build a pyramid of the red mugs",
                "pyramid",
                Limit::Structure,
                "only circles",
            ),
            (
                "line up the blue things by size",
                "by size",
                Limit::Order,
                "cannot order",
            ),
            (
                "put the red things next to the blue bowl",
                "next to",
                Limit::Relative,
                "relative to another object",
            ),
            (
                "put everything except the red mugs in a line",
                "except",
                Limit::Exclusion,
                "by exclusion",
            ),
            (
                "put the objects that are not red in a circle",
                "not",
                Limit::Exclusion,
                "by exclusion",
            ),
        ] {
            let e = parse(t).expect_err(t);
            assert_eq!(e, ParseError::Beyond { words, limit }, "{t}");
            assert!(e.to_string().contains(says), "{e}");
        }
    }

    #[test]
    fn non_ascii_and_digits_are_words_too() {
        assert!(matches!(
            parse("put the mugs in a circlé"),
            Err(ParseError::UnknownWord {
                word: "circlé", ..
            })
        ));
        assert!(matches!(
            parse("put 3 mugs in a circle"),
            Err(ParseError::UnknownWord { word: "3", .. })
        ));
    }
}
