//! English instructions: a deterministic parser from a sentence to the fields of the
//! structured instruction (no model, no allocation), and the vocabulary's feature and
//! structure tokens it names them with.
//!
//! ```
//! use structformer_runtime::language::{parse, Query};
//! let p = parse("Could you put the blue things in a line on the left, facing north?").unwrap();
//! assert_eq!(p.shape_token(), Some("shape:line"));
//! assert_eq!(p.query_token(), Some("color:blue"));
//! assert_eq!(p.position_y_token(), Some("position_y:2"));
//! assert_eq!(p.position_x, None); // unspecified: the caller applies its default
//! assert_eq!(p.rotation_token(), Some("rotation:2"));
//! ```

mod lexicon;
mod parse;
mod suggest;
pub mod vocab;

pub use parse::{parse, Anchor, Limit, ParseError, ParsedInstruction, Query, MAX_WORDS};
pub use suggest::Suggestions;
pub use vocab::{Attr, Class, Color, Comparator, Field, Material, Prop, Shape};
