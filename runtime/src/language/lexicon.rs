//! The words and phrases the parser knows, each with its sense. Phrases are lower-case
//! words separated by single spaces; the parser takes the longest phrase that matches at
//! each position, so "beer bottles" beats "bottles", "lower than" beats "lower" and
//! "can you" beats "can".

use super::vocab::{Attr, Class, Color, Comparator, Material, Prop, Shape};

/// What a phrase means.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Sense {
    /// Verbs, articles, prepositions, politeness: carries nothing.
    Filler,
    /// "object", "things", "ones": a noun that names no feature.
    Generic,
    /// Article inside a noun phrase ("the", "a").
    Article,
    Shape(Shape),
    /// Radius bin (structure size).
    Size(u8),
    /// position_x bin (top / bottom).
    Vertical(u8),
    /// position_y bin (left / right).
    Horizontal(u8),
    /// "middle", "center": the centre bin of whichever axis no other word gives.
    Centre,
    /// "corner": needs both a vertical and a horizontal side.
    Corner,
    /// Rotation bin.
    Facing(u8),
    Color(u8),
    Material(u8),
    Class(u8),
    /// "the same colour as": the query is the anchor's feature; an anchor follows.
    SameAs(Attr),
    /// "taller than", "as big as": the query compares with the anchor; an anchor follows.
    Compare(Prop, Comparator),
    /// A word that only makes sense inside a relation ("than", "as", "tall", "colour").
    RelationPart,
    /// Something a person asks for that the model's instruction has no token for: refused,
    /// saying what the model can do instead.
    Beyond(Limit),
}

/// What the model cannot express, for the refusal's message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Limit {
    /// A structure other than a circle, a line, a tower or a table setting.
    Structure,
    /// An order among the objects (by size, by colour).
    Order,
    /// A place relative to another object rather than on the table.
    Relative,
    /// Objects named by exclusion ("all but the red ones").
    Exclusion,
}

pub(crate) struct Entry {
    pub phrase: &'static str,
    pub sense: Sense,
}

const fn e(phrase: &'static str, sense: Sense) -> Entry {
    Entry { phrase, sense }
}

const fn class(name: &str) -> Sense {
    // the list is short and this runs at compile time
    let names = Class::NAMES;
    let mut i = 0;
    while i < names.len() {
        if const_eq(names[i], name) {
            return Class(i as u8);
        }
        i += 1;
    }
    panic!("class not in the vocabulary")
}

const fn color(name: &str) -> Sense {
    let names = Color::NAMES;
    let mut i = 0;
    while i < names.len() {
        if const_eq(names[i], name) {
            return Color(i as u8);
        }
        i += 1;
    }
    panic!("colour not in the vocabulary")
}

const fn material(name: &str) -> Sense {
    let names = Material::NAMES;
    let mut i = 0;
    while i < names.len() {
        if const_eq(names[i], name) {
            return Material(i as u8);
        }
        i += 1;
    }
    panic!("material not in the vocabulary")
}

const fn const_eq(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

use Sense::*;

const HEIGHT_GT: Sense = Compare(Prop::Height, Comparator::Greater);
const HEIGHT_LT: Sense = Compare(Prop::Height, Comparator::Less);
const HEIGHT_EQ: Sense = Compare(Prop::Height, Comparator::Equal);
const SIZE_GT: Sense = Compare(Prop::Volume, Comparator::Greater);
const SIZE_LT: Sense = Compare(Prop::Volume, Comparator::Less);
const SIZE_EQ: Sense = Compare(Prop::Volume, Comparator::Equal);

/// Every phrase, in a fixed order (suggestions for unknown words follow it on ties).
pub(crate) static LEXICON: &[Entry] = &[
    // structures
    e("circle", Shape(Shape::Circle)),
    e("circles", Shape(Shape::Circle)),
    e("circular", Shape(Shape::Circle)),
    e("ring", Shape(Shape::Circle)),
    e("line", Shape(Shape::Line)),
    e("lines", Shape(Shape::Line)),
    e("row", Shape(Shape::Line)),
    e("line up", Shape(Shape::Line)),
    e("lined up", Shape(Shape::Line)),
    e("lining up", Shape(Shape::Line)),
    e("tower", Shape(Shape::Tower)),
    e("stack", Shape(Shape::Tower)),
    e("stacked", Shape(Shape::Tower)),
    e("stacking", Shape(Shape::Tower)),
    e("pile", Shape(Shape::Tower)),
    e("on top of each other", Shape(Shape::Tower)),
    e("on top of one another", Shape(Shape::Tower)),
    e("set the table", Shape(Shape::Dinner)),
    e("set a table", Shape(Shape::Dinner)),
    e("set up the table", Shape(Shape::Dinner)),
    e("lay the table", Shape(Shape::Dinner)),
    e("table setting", Shape(Shape::Dinner)),
    e("place setting", Shape(Shape::Dinner)),
    e("dinner", Shape(Shape::Dinner)),
    e("dinner setting", Shape(Shape::Dinner)),
    // sizes
    e("small", Size(0)),
    e("short", Size(0)),
    e("little", Size(0)),
    e("tiny", Size(0)),
    e("medium", Size(1)),
    e("mid sized", Size(1)),
    e("medium sized", Size(1)),
    e("large", Size(2)),
    e("big", Size(2)),
    e("long", Size(2)),
    e("wide", Size(2)),
    // positions (x grows away from the robot, y to its left)
    e("top", Vertical(2)),
    e("upper", Vertical(2)),
    e("far", Vertical(2)),
    e("bottom", Vertical(0)),
    e("lower", Vertical(0)),
    e("left", Horizontal(2)),
    e("lefthand", Horizontal(2)),
    e("right", Horizontal(0)),
    e("righthand", Horizontal(0)),
    e("middle", Centre),
    e("center", Centre),
    e("centre", Centre),
    e("central", Centre),
    e("corner", Corner),
    // facing
    e("south", Facing(0)),
    e("southward", Facing(0)),
    e("southwards", Facing(0)),
    e("east", Facing(1)),
    e("eastward", Facing(1)),
    e("eastwards", Facing(1)),
    e("north", Facing(2)),
    e("northward", Facing(2)),
    e("northwards", Facing(2)),
    e("west", Facing(3)),
    e("westward", Facing(3)),
    e("westwards", Facing(3)),
    // colours
    e("blue", color("blue")),
    e("cyan", color("cyan")),
    e("turquoise", color("cyan")),
    e("green", color("green")),
    e("magenta", color("magenta")),
    e("pink", color("magenta")),
    e("purple", color("magenta")),
    e("red", color("red")),
    e("yellow", color("yellow")),
    // materials ("glass" is the material; "glasses" the class)
    e("glass", material("glass")),
    e("metal", material("metal")),
    e("metallic", material("metal")),
    e("plastic", material("plastic")),
    // classes, singular and plural
    e("bag", class("Bag")),
    e("bags", class("Bag")),
    e("basket", class("Basket")),
    e("baskets", class("Basket")),
    e("beer bottle", class("BeerBottle")),
    e("beer bottles", class("BeerBottle")),
    e("beerbottle", class("BeerBottle")),
    e("beerbottles", class("BeerBottle")),
    e("book", class("Book")),
    e("books", class("Book")),
    e("bottle", class("Bottle")),
    e("bottles", class("Bottle")),
    e("bowl", class("Bowl")),
    e("bowls", class("Bowl")),
    e("box", class("Box")),
    e("boxes", class("Box")),
    e("calculator", class("Calculator")),
    e("calculators", class("Calculator")),
    e("can", class("Can")),
    e("cans", class("Can")),
    e("tin can", class("Can")),
    e("tin cans", class("Can")),
    e("candle", class("Candle")),
    e("candles", class("Candle")),
    e("cap", class("Cap")),
    e("caps", class("Cap")),
    e("cell phone", class("CellPhone")),
    e("cell phones", class("CellPhone")),
    e("cellphone", class("CellPhone")),
    e("cellphones", class("CellPhone")),
    e("mobile phone", class("CellPhone")),
    e("mobile phones", class("CellPhone")),
    e("phone", class("CellPhone")),
    e("phones", class("CellPhone")),
    e("smartphone", class("CellPhone")),
    e("smartphones", class("CellPhone")),
    e("controller", class("Controller")),
    e("controllers", class("Controller")),
    e("game controller", class("Controller")),
    e("game controllers", class("Controller")),
    e("cup", class("Cup")),
    e("cups", class("Cup")),
    e("donut", class("Donut")),
    e("donuts", class("Donut")),
    e("doughnut", class("Donut")),
    e("doughnuts", class("Donut")),
    e("flashlight", class("Flashlight")),
    e("flashlights", class("Flashlight")),
    e("torch", class("Flashlight")),
    e("torches", class("Flashlight")),
    e("fork", class("Fork")),
    e("forks", class("Fork")),
    e("glasses", class("Glasses")),
    e("eyeglasses", class("Glasses")),
    e("eye glasses", class("Glasses")),
    e("spectacles", class("Glasses")),
    e("hammer", class("Hammer")),
    e("hammers", class("Hammer")),
    e("jar", class("Jar")),
    e("jars", class("Jar")),
    e("keyboard", class("Keyboard")),
    e("keyboards", class("Keyboard")),
    e("knife", class("Knife")),
    e("knives", class("Knife")),
    e("knifes", class("Knife")), // the simulator's renderings say "knifes"
    e("lamp", class("Lamp")),
    e("lamps", class("Lamp")),
    e("laptop", class("Laptop")),
    e("laptops", class("Laptop")),
    e("marker", class("Marker")),
    e("markers", class("Marker")),
    e("mouse", class("Mouse")),
    e("mice", class("Mouse")),
    e("mouses", class("Mouse")),
    e("computer mouse", class("Mouse")),
    e("mug", class("Mug")),
    e("mugs", class("Mug")),
    e("pan", class("Pan")),
    e("pans", class("Pan")),
    e("frying pan", class("Pan")),
    e("frying pans", class("Pan")),
    e("pen", class("Pen")),
    e("pens", class("Pen")),
    e("plate", class("Plate")),
    e("plates", class("Plate")),
    e("pot", class("Pot")),
    e("pots", class("Pot")),
    e("remote", class("Remote")),
    e("remotes", class("Remote")),
    e("remote control", class("Remote")),
    e("remote controls", class("Remote")),
    e("scissors", class("Scissors")),
    e("scissor", class("Scissors")),
    e("spoon", class("Spoon")),
    e("spoons", class("Spoon")),
    e("teapot", class("Teapot")),
    e("teapots", class("Teapot")),
    e("tea pot", class("Teapot")),
    e("tea pots", class("Teapot")),
    // "the same X as"
    e("same color as", SameAs(Attr::Color)),
    e("same colour as", SameAs(Attr::Color)),
    e("color of", SameAs(Attr::Color)),
    e("colour of", SameAs(Attr::Color)),
    e("same material as", SameAs(Attr::Material)),
    e("material of", SameAs(Attr::Material)),
    e("same class as", SameAs(Attr::Class)),
    e("same kind as", SameAs(Attr::Class)),
    e("same type as", SameAs(Attr::Class)),
    e("same sort as", SameAs(Attr::Class)),
    e("same category as", SameAs(Attr::Class)),
    e("same kind of object as", SameAs(Attr::Class)),
    e("same kind of objects as", SameAs(Attr::Class)),
    e("same type of object as", SameAs(Attr::Class)),
    e("same kind of thing as", SameAs(Attr::Class)),
    e("class of", SameAs(Attr::Class)),
    // comparisons
    e("taller than", HEIGHT_GT),
    e("higher than", HEIGHT_GT),
    e("shorter than", HEIGHT_LT),
    e("lower than", HEIGHT_LT),
    e("as tall as", HEIGHT_EQ),
    e("as high as", HEIGHT_EQ),
    e("same height as", HEIGHT_EQ),
    e("equal in height to", HEIGHT_EQ),
    e("bigger than", SIZE_GT),
    e("larger than", SIZE_GT),
    e("smaller than", SIZE_LT),
    e("as big as", SIZE_EQ),
    e("as large as", SIZE_EQ),
    e("as small as", SIZE_EQ),
    e("same size as", SIZE_EQ),
    e("same volume as", SIZE_EQ),
    e("equal in size to", SIZE_EQ),
    // parts of a relation that mean nothing alone
    e("than", RelationPart),
    e("as", RelationPart),
    e("same", RelationPart),
    e("tall", RelationPart),
    e("taller", RelationPart),
    e("shorter", RelationPart),
    e("bigger", RelationPart),
    e("larger", RelationPart),
    e("smaller", RelationPart),
    e("height", RelationPart),
    e("size", RelationPart),
    e("volume", RelationPart),
    e("color", RelationPart),
    e("colour", RelationPart),
    e("material", RelationPart),
    // nouns that name no feature
    e("object", Generic),
    e("objects", Generic),
    e("thing", Generic),
    e("things", Generic),
    e("item", Generic),
    e("items", Generic),
    e("one", Generic),
    e("ones", Generic),
    e("stuff", Generic),
    e("everything", Generic),
    // articles
    e("the", Article),
    e("a", Article),
    e("an", Article),
    // politeness, verbs, prepositions
    e("please", Filler),
    e("kindly", Filler),
    e("can you", Filler),
    e("could you", Filler),
    e("would you", Filler),
    e("will you", Filler),
    e("would you mind", Filler),
    e("i would like you to", Filler),
    e("i d like you to", Filler),
    e("i want you to", Filler),
    e("i need you to", Filler),
    e("thanks", Filler),
    e("thank you", Filler),
    e("put", Filler),
    e("use", Filler),
    e("using", Filler),
    e("grab", Filler),
    e("grabbing", Filler),
    e("pick", Filler),
    e("pick up", Filler),
    e("picking up", Filler),
    e("taking", Filler),
    e("getting", Filler),
    e("setting", Filler),
    e("organising", Filler),
    e("organizing", Filler),
    e("sort", Filler),
    e("group", Filler),
    e("collect", Filler),
    e("together", Filler),
    e("putting", Filler),
    e("place", Filler),
    e("placing", Filler),
    e("arrange", Filler),
    e("arranging", Filler),
    e("move", Filler),
    e("moving", Filler),
    e("make", Filler),
    e("making", Filler),
    e("form", Filler),
    e("forming", Filler),
    e("build", Filler),
    e("building", Filler),
    e("create", Filler),
    e("organize", Filler),
    e("organise", Filler),
    e("set", Filler),
    e("lay", Filler),
    e("get", Filler),
    e("bring", Filler),
    e("take", Filler),
    e("gather", Filler),
    e("all", Filler),
    e("every", Filler),
    e("each", Filler),
    e("of", Filler),
    e("in", Filler),
    e("into", Filler),
    e("on", Filler),
    e("onto", Filler),
    e("at", Filler),
    e("to", Filler),
    e("toward", Filler),
    e("towards", Filler),
    e("with", Filler),
    e("and", Filler),
    e("that", Filler),
    e("which", Filler),
    e("are", Filler),
    e("is", Filler),
    e("them", Filler),
    e("it", Filler),
    e("those", Filler),
    e("these", Filler),
    e("up", Filler),
    e("out", Filler),
    e("so", Filler),
    e("they", Filler),
    e("face", Filler),
    e("facing", Filler),
    e("pointing", Filler),
    e("point", Filler),
    e("oriented", Filler),
    e("orientated", Filler),
    e("turned", Filler),
    e("side", Filler),
    e("hand", Filler),
    e("half", Filler),
    e("part", Filler),
    e("area", Filler),
    e("table", Filler),
    e("straight", Filler),
    e("shape", Filler),
    e("pattern", Filler),
    e("formation", Filler),
    e("arrangement", Filler),
    e("sized", Filler),
    e("made", Filler),
    e("coloured", Filler),
    e("colored", Filler),
    e("pair", Filler),
    e("pairs", Filler),
    e("for", Filler),
    e("me", Filler),
    e("there", Filler),
    e("now", Filler),
    e("matching", Filler),
    e("match", Filler),
    e("sharing", Filler),
    e("share", Filler),
    e("having", Filler),
    e("has", Filler),
    e("have", Filler),
    e("you", Filler),
    e("could", Filler),
    e("would", Filler),
    e("will", Filler),
    e("i", Filler),
    e("d", Filler),
    e("like", Filler),
    e("want", Filler),
    e("need", Filler),
    e("let", Filler),
    e("lets", Filler),
    e("s", Filler),
    e("us", Filler),
    e("we", Filler),
    e("mind", Filler),
    // what the instruction cannot say: refused with what the model can do instead
    e("square", Beyond(Limit::Structure)),
    e("squares", Beyond(Limit::Structure)),
    e("rectangle", Beyond(Limit::Structure)),
    e("triangle", Beyond(Limit::Structure)),
    e("triangles", Beyond(Limit::Structure)),
    e("pyramid", Beyond(Limit::Structure)),
    e("grid", Beyond(Limit::Structure)),
    e("spiral", Beyond(Limit::Structure)),
    e("zigzag", Beyond(Limit::Structure)),
    e("cross", Beyond(Limit::Structure)),
    e("star", Beyond(Limit::Structure)),
    e("heart", Beyond(Limit::Structure)),
    e("arc", Beyond(Limit::Structure)),
    e("by size", Beyond(Limit::Order)),
    e("by height", Beyond(Limit::Order)),
    e("by colour", Beyond(Limit::Order)),
    e("by color", Beyond(Limit::Order)),
    e("in order", Beyond(Limit::Order)),
    e("sorted", Beyond(Limit::Order)),
    e("from smallest to largest", Beyond(Limit::Order)),
    e("from largest to smallest", Beyond(Limit::Order)),
    e("next to", Beyond(Limit::Relative)),
    e("beside", Beyond(Limit::Relative)),
    e("between", Beyond(Limit::Relative)),
    e("behind", Beyond(Limit::Relative)),
    e("in front of", Beyond(Limit::Relative)),
    e("except", Beyond(Limit::Exclusion)),
    e("excluding", Beyond(Limit::Exclusion)),
    e("apart from", Beyond(Limit::Exclusion)),
    e("all but", Beyond(Limit::Exclusion)),
    e("not", Beyond(Limit::Exclusion)),
];
