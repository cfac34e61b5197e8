//! The simulated world: physics, the camera that observes it, and the pictures drawn from it.
//!
//! - [`world`]: the rapier world (table, materials, the URDF arm as a multibody under
//!   joint-motor position control, coupled fingers closing by force, objects).
//! - [`body`]: [`body::ObjectSpec`], an object as the world builds it (primitives, color,
//!   material) and what its material and color are in the world.
//! - [`contacts`]: the contact workarounds the world installs, one module each.
//! - [`tag`]: [`tag::ColliderTag`], what each collider belongs to.
//! - [`camera`]: RGB-D ray-cast camera, segmentation, per-object point clouds.
//! - [`pictures`]: the annotated demo pictures and animation.

pub mod body;
pub mod camera;
pub mod contacts;
pub mod pictures;
pub mod tag;
pub mod world;

use std::path::PathBuf;

/// What fails in this room: writing the demo's pictures ([`pictures::write_all`]).
#[derive(Debug)]
pub enum SimError {
    /// A directory could not be created.
    CreateDir {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A file could not be created.
    CreateFile {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A picture could not be encoded or written to its file.
    SaveImage {
        path: PathBuf,
        source: image::ImageError,
    },
    /// The animation's encoder failed on its file.
    EncodeGif {
        path: PathBuf,
        source: image::ImageError,
    },
}

impl std::fmt::Display for SimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SimError::CreateDir { path, source } => {
                write!(f, "cannot create {}: {source}", path.display())
            }
            SimError::CreateFile { path, source } => {
                write!(f, "cannot write {}: {source}", path.display())
            }
            SimError::SaveImage { path, source } => {
                write!(f, "cannot write {}: {source}", path.display())
            }
            SimError::EncodeGif { path, source } => write!(f, "{}: {source}", path.display()),
        }
    }
}

impl std::error::Error for SimError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            SimError::CreateDir { source, .. } | SimError::CreateFile { source, .. } => {
                Some(source)
            }
            SimError::SaveImage { source, .. } | SimError::EncodeGif { source, .. } => Some(source),
        }
    }
}
