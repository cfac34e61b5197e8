//! Element-wise vector helpers and the panic-free slice copy.

#![allow(unused_imports)]
use super::*;
use crate::KernelError;

/// `copy_from_slice` that returns `Internal` on a length mismatch instead of panicking (the
/// panic path would pull `core::fmt` into firmware images).
pub trait CopyChecked {
    fn copy_checked(&mut self, src: &[f32]) -> Result<(), KernelError>;
}

impl CopyChecked for [f32] {
    #[inline]
    fn copy_checked(&mut self, src: &[f32]) -> Result<(), KernelError> {
        if self.len() != src.len() {
            return Err(KernelError::BadLayout);
        }
        self.copy_from_slice(src);
        Ok(())
    }
}

/// `y += x` element-wise.
#[inline]
pub fn add_assign(y: &mut [f32], x: &[f32]) {
    for (a, b) in y.iter_mut().zip(x.iter()) {
        *a += *b;
    }
}

/// `y += a * x` element-wise (separate multiply and add, no FMA).
#[inline]
pub fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    for (d, v) in y.iter_mut().zip(x.iter()) {
        *d += a * *v;
    }
}
