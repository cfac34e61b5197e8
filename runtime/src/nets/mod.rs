//! The two networks, each one block: its loaded weights, forward pass and arena size
//! together. They use `layers` (PCT, transformer, MLP, embeddings) and never `model`.

use crate::error::{LoadError, RunError};
use crate::format::{NetworkConfig, NetworkKind};
use crate::weights::{TensorRole, TensorSource, Wt};

pub mod pose;
pub mod selection;

/// `n` objects where at most `max` may be given, or `TooManyObjects`.
pub(crate) fn check_count(n: usize, max: u32) -> Result<(), RunError> {
    if n > max as usize {
        return Err(RunError::TooManyObjects {
            given: u32::try_from(n).unwrap_or(u32::MAX),
            max,
        });
    }
    Ok(())
}

pub use crate::limits::{D_MODEL, MAX_OBJECTS, SELECTION_SENTENCE, STRUCTURE_SENTENCE};
const _: () = assert!(
    crate::layers::embeddings::TOKEN_CONTENT
        + crate::layers::embeddings::TOKEN_POSITION
        + crate::layers::embeddings::TOKEN_TYPE
        == D_MODEL
);

/// One object's point cloud. `xyz.len()` must equal the model's `num_pts`; `rgb`, when the
/// network uses colour, must have the same length.
#[derive(Clone, Copy, Debug)]
pub struct ObjectCloud<'a> {
    pub xyz: &'a [[f32; 3]],
    pub rgb: Option<&'a [[f32; 3]]>,
}

/// Visitor of [`for_each_tensor`]: `(full name, shape)`.
pub type TensorVisitor<'f> = dyn FnMut(&str, &[u32]) -> Result<(), LoadError> + 'f;
/// Visitor of [`for_each_tensor_role`]: `(full name, shape, role)`.
pub type RoleVisitor<'f> = dyn FnMut(&str, &[u32], TensorRole) -> Result<(), LoadError> + 'f;

/// Calls `f(full_name, shape)` for every tensor of the network, in canonical file order.
/// Used by writers to lay out a file the loader accepts. `cfg` must already be valid.
pub fn for_each_tensor(cfg: &NetworkConfig, f: &mut TensorVisitor<'_>) -> Result<(), LoadError> {
    for_each_tensor_role(cfg, &mut |n, s, _| f(n, s))
}

/// [`for_each_tensor`] with each tensor's [`TensorRole`] (what a writer may quantise).
pub fn for_each_tensor_role(cfg: &NetworkConfig, f: &mut RoleVisitor<'_>) -> Result<(), LoadError> {
    struct Rec<'f, 'g> {
        f: &'f mut RoleVisitor<'g>,
    }
    impl<'a> TensorSource<'a> for Rec<'_, '_> {
        fn take(
            &mut self,
            _kind: NetworkKind,
            name: &str,
            shape: &[u32],
        ) -> Result<&'a [f32], LoadError> {
            (self.f)(name, shape, TensorRole::F32Only)?;
            Ok(&[])
        }
        fn take_weight(
            &mut self,
            _kind: NetworkKind,
            name: &str,
            shape: &[u32],
        ) -> Result<Wt<'a>, LoadError> {
            (self.f)(name, shape, TensorRole::Weight)?;
            Ok(Wt::f32(&[]))
        }
    }
    let mut r = Rec { f };
    match cfg.kind {
        NetworkKind::Selection => selection::SelectionW::load(&mut r, cfg).map(|_| ()),
        NetworkKind::Pose => pose::PoseW::load(&mut r, cfg).map(|_| ()),
    }
}
