//! The reference features and structure tokens of the project vocabulary
//! (`models/type_vocabs.json`), as static token strings: the parser names its results with
//! them and allocates nothing. A test in firmware-sim checks every string against the file.

/// Declares a feature type: a `u8` index into its value list, the value names and the
/// `"type:value"` token strings (in vocabulary order).
macro_rules! feature {
    ($(#[$m:meta])* $ty:ident, $prefix:literal, [$($v:literal),* $(,)?]) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
        pub struct $ty(u8);

        impl $ty {
            /// Value names in vocabulary order.
            pub const NAMES: &'static [&'static str] = &[$($v),*];
            const TOKENS: &'static [&'static str] = &[$(concat!($prefix, ":", $v)),*];

            /// The value with this name (exact spelling of the vocabulary).
            pub fn from_name(name: &str) -> Option<Self> {
                Self::NAMES.iter().position(|n| *n == name).and_then(|i| u8::try_from(i).ok()).map($ty)
            }
            /// The value at `i` of [`Self::NAMES`] (the lexicon's indices are built from it).
            pub(crate) fn from_index(i: u8) -> Self {
                $ty(i)
            }
            /// Index in [`Self::NAMES`].
            pub fn index(self) -> usize {
                usize::from(self.0)
            }
            /// The vocabulary's value name, e.g. `Mug`.
            pub fn name(self) -> &'static str {
                Self::NAMES.get(self.index()).copied().unwrap_or("")
            }
            /// The token string, e.g. `class:Mug`.
            pub fn token(self) -> &'static str {
                Self::TOKENS.get(self.index()).copied().unwrap_or("")
            }
        }
    };
}

feature!(
    /// An object class.
    Class,
    "class",
    [
        "Bag", "Basket", "BeerBottle", "Book", "Bottle", "Bowl", "Box", "Calculator", "Can", "Candle", "Cap", "CellPhone",
        "Controller", "Cup", "Donut", "Flashlight", "Fork", "Glasses", "Hammer", "Jar", "Keyboard", "Knife", "Lamp",
        "Laptop", "Marker", "Mouse", "Mug", "Pan", "Pen", "Plate", "Pot", "Remote", "Scissors", "Spoon", "Teapot",
    ]
);
feature!(
    /// An object colour.
    Color,
    "color",
    ["blue", "cyan", "green", "magenta", "red", "yellow"]
);
feature!(
    /// An object material.
    Material,
    "material",
    ["glass", "metal", "plastic"]
);

/// The structure to build.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Shape {
    Circle,
    Line,
    Tower,
    /// The table setting.
    Dinner,
}

impl Shape {
    pub const ALL: [Shape; 4] = [Shape::Circle, Shape::Line, Shape::Tower, Shape::Dinner];
    /// The vocabulary's value name, e.g. `circle`.
    pub fn name(self) -> &'static str {
        match self {
            Shape::Circle => "circle",
            Shape::Line => "line",
            Shape::Tower => "tower",
            Shape::Dinner => "dinner",
        }
    }
    /// In words: "circle", "line", "tower", "table setting".
    pub fn describe(self) -> &'static str {
        match self {
            Shape::Dinner => "table setting",
            s => s.name(),
        }
    }
    pub fn token(self) -> &'static str {
        match self {
            Shape::Circle => "shape:circle",
            Shape::Line => "shape:line",
            Shape::Tower => "shape:tower",
            Shape::Dinner => "shape:dinner",
        }
    }
    /// Whether the structure has a `radius` token (circle radius, half a line's length);
    /// towers and table settings have none (PAD).
    pub fn has_radius(self) -> bool {
        matches!(self, Shape::Circle | Shape::Line)
    }
}

/// A discrete feature named by the reference. (Serde: lowercase names, the simulator's
/// `Query` serializes it.)
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Attr {
    Class,
    Color,
    Material,
}

impl Attr {
    pub fn name(self) -> &'static str {
        match self {
            Attr::Class => "class",
            Attr::Color => "color",
            Attr::Material => "material",
        }
    }
    /// `type:MASK`: "the same `type` as the anchor".
    pub fn mask_token(self) -> &'static str {
        match self {
            Attr::Class => "class:MASK",
            Attr::Color => "color:MASK",
            Attr::Material => "material:MASK",
        }
    }
}

/// A continuous property compared with the anchor's. (Serde: as `Attr`, `height`/`volume`.)
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Prop {
    Height,
    /// Size (the vocabulary spells the type `volumn`).
    Volume,
}

impl Prop {
    /// The vocabulary's type name.
    pub fn token_type(self) -> &'static str {
        match self {
            Prop::Height => "height",
            Prop::Volume => "volumn",
        }
    }
}

/// How a property relates to the anchor's.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Comparator {
    Less,
    Greater,
    Equal,
}

impl Comparator {
    pub fn name(self) -> &'static str {
        match self {
            Comparator::Less => "less",
            Comparator::Greater => "greater",
            Comparator::Equal => "equal",
        }
    }
}

/// The token of a comparison, with the explicit comparator (`height:greater`).
pub fn compare_token(p: Prop, c: Comparator) -> &'static str {
    match (p, c) {
        (Prop::Height, Comparator::Less) => "height:less",
        (Prop::Height, Comparator::Greater) => "height:greater",
        (Prop::Height, Comparator::Equal) => "height:equal",
        (Prop::Volume, Comparator::Less) => "volumn:less",
        (Prop::Volume, Comparator::Greater) => "volumn:greater",
        (Prop::Volume, Comparator::Equal) => "volumn:equal",
    }
}

/// Continuous structure fields and their bins in the project vocabulary.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Field {
    /// Circle radius / half a line's length: `[0, 0.3]` m in 3 bins (small, medium, large).
    Radius,
    /// Distance from the robot: `[0, 1]` m in 3 bins (bottom, middle, top).
    PositionX,
    /// Sideways, `y < 0` the robot's right: `[-0.5, 0.5]` m in 3 bins (right, center, left).
    PositionY,
    /// Yaw: `[-pi, pi]` in 4 bins (south, east, north, west).
    Rotation,
}

impl Field {
    pub fn name(self) -> &'static str {
        match self {
            Field::Radius => "radius",
            Field::PositionX => "position_x",
            Field::PositionY => "position_y",
            Field::Rotation => "rotation",
        }
    }
    /// Number of bins.
    pub fn bins(self) -> u8 {
        match self {
            Field::Rotation => 4,
            _ => 3,
        }
    }
    /// `[min, max]` of the field in the project vocabulary.
    #[allow(clippy::approx_constant)] // the vocabulary file's own limits, as written there
    pub fn range(self) -> (f64, f64) {
        match self {
            Field::Radius => (0.0, 0.3),
            Field::PositionX => (0.0, 1.0),
            Field::PositionY => (-0.5, 0.5),
            Field::Rotation => (-3.141593, 3.141593),
        }
    }
    /// `[lo, hi)` of bin `b` (the last bin includes `max`).
    pub fn bin_range(self, b: u8) -> (f64, f64) {
        let (lo, hi) = self.range();
        let w = (hi - lo) / f64::from(self.bins());
        (lo + w * f64::from(b), lo + w * f64::from(b + 1))
    }
    /// The token string of bin `b`, e.g. `radius:2`; `None` past the last bin.
    pub fn token(self, b: u8) -> Option<&'static str> {
        const R: [&str; 3] = ["radius:0", "radius:1", "radius:2"];
        const X: [&str; 3] = ["position_x:0", "position_x:1", "position_x:2"];
        const Y: [&str; 3] = ["position_y:0", "position_y:1", "position_y:2"];
        const T: [&str; 4] = ["rotation:0", "rotation:1", "rotation:2", "rotation:3"];
        let list: &[&'static str] = match self {
            Field::Radius => &R,
            Field::PositionX => &X,
            Field::PositionY => &Y,
            Field::Rotation => &T,
        };
        list.get(usize::from(b)).copied()
    }
}

/// Size words of the radius bins, position words of the x and y bins, and facing words of
/// the rotation bins (centres -3pi/4, -pi/4, pi/4, 3pi/4 from +x): the simulator's renderings
/// use exactly these.
pub const SIZE_WORDS: [&str; 3] = ["small", "medium", "large"];
pub const X_WORDS: [&str; 3] = ["bottom", "middle", "top"];
pub const Y_WORDS: [&str; 3] = ["right", "center", "left"];
pub const ROTATION_WORDS: [&str; 4] = ["south", "east", "north", "west"];
