//! What the robot is asked to do: objects, scenes, instructions, success criteria, and the
//! training data made from them.
//!
//! - [`objects`]: the procedural library of the 35 classes.
//! - [`scene`]: scenes, instructions (structured tokens + natural language) and physically
//!   validated goal structures with time-reversed initial scenes.
//! - [`instructed_scene`]: the scene built for a typed instruction (`demo --instruction`),
//!   with the defaults it applied; [`instruction_json`]: the JSON form of a parsed English
//!   instruction (`firmware-sim parse`).
//! - [`observation`]: the world of a scenario and what a planner observes of it.
//! - [`vocab`]: the token vocabulary shared with the model.
//! - [`criteria`]: the placement criteria deciding an episode's success.
//! - [`datagen`]: `gen-data`, training data in safetensors shards (`DATA.md`).
//! - [`ply_scene`], [`user_plan`]: `plan` on a user's own segmented scene (one PLY file per
//!   object) and a structured instruction, answered in JSON (`docs/plan.md`).

pub mod criteria;
pub mod datagen;
pub mod instructed_scene;
pub mod instruction_json;
pub mod objects;
pub mod observation;
pub mod ply_scene;
pub mod scene;
pub mod user_plan;
pub mod vocab;
