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

/// What fails in this room, with the message the command line prints.
#[derive(Debug)]
pub enum TaskError {
    /// An instruction's words, flags or sentence cannot be used; the message names the word
    /// or flag and the choices.
    Instruction(String),
    /// No scene can be built for an instruction, or none kept for a data set's scene.
    Scene(String),
    /// A data set request, its records or its shards do not fit together.
    Data(String),
    /// A file or directory could not be read, written, created or removed: `context: source`.
    Io {
        context: String,
        source: std::io::Error,
    },
    /// The model file or the runtime cannot plan the scene (`plan`).
    Model(String),
    /// The vocabulary JSON is not one.
    Vocab(String),
    /// A user's PLY scene cannot be read (`plan`).
    UserScene(ply_scene::SceneError),
}

impl TaskError {
    /// An I/O failure on what `context` names (`cannot write PATH`, `PATH`).
    pub fn io(context: String, source: std::io::Error) -> Self {
        TaskError::Io { context, source }
    }
}

impl std::fmt::Display for TaskError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TaskError::Instruction(m)
            | TaskError::Scene(m)
            | TaskError::Data(m)
            | TaskError::Model(m)
            | TaskError::Vocab(m) => f.write_str(m),
            TaskError::Io { context, source } => write!(f, "{context}: {source}"),
            TaskError::UserScene(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for TaskError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            TaskError::Io { source, .. } => Some(source),
            TaskError::UserScene(e) => Some(e),
            _ => None,
        }
    }
}

impl From<ply_scene::SceneError> for TaskError {
    fn from(e: ply_scene::SceneError) -> Self {
        TaskError::UserScene(e)
    }
}
