//! Checked conversions of C pointer arguments into Rust references and slices.

use core::mem::{align_of, size_of};

use structformer_runtime::{ObjectCloud, RunError};

use crate::status::{Fail, SfStatus};
use crate::types::{SfObject, SfStr, SF_MAX_OBJECTS};

/// `&*p`, or `NullPointer`.
///
/// # Safety
/// `p` is null or valid for reads of `T` for `'a`.
pub(crate) unsafe fn get<'a, T>(p: *const T) -> Result<&'a T, Fail> {
    // SAFETY: the caller's contract; null is rejected.
    unsafe { p.as_ref() }.ok_or(Fail::Layer(SfStatus::NullPointer))
}

/// Writes `v` to `*p` (which may be uninitialised).
///
/// # Safety
/// `p` is null or valid for writes of `T`.
pub(crate) unsafe fn put<T>(p: *mut T, v: T) -> Result<(), Fail> {
    if p.is_null() {
        return Err(SfStatus::NullPointer.into());
    }
    // SAFETY: non-null, and valid for writes by the caller's contract.
    unsafe { p.write(v) };
    Ok(())
}

/// `len` elements at `p`; `len == 0` gives an empty slice whatever `p` is.
///
/// # Safety
/// If `len > 0`, `p` is null or valid for reads of `len` elements for `'a`.
pub(crate) unsafe fn slice<'a, T>(p: *const T, len: usize) -> Result<&'a [T], Fail> {
    if len == 0 {
        return Ok(&[]);
    }
    if p.is_null() {
        return Err(SfStatus::NullPointer.into());
    }
    // a length no allocation can have (from_raw_parts requires <= isize::MAX bytes)
    let fits = len
        .checked_mul(size_of::<T>())
        .is_some_and(|b| b <= isize::MAX as usize);
    if !p.is_aligned() || !fits {
        return Err(SfStatus::InvalidArgument.into());
    }
    // SAFETY: non-null, aligned, valid for `len` reads by the caller's contract.
    Ok(unsafe { core::slice::from_raw_parts(p, len) })
}

/// The caller's arena as a byte slice.
///
/// # Safety
/// If `len > 0`, `p` is null or valid for reads and writes of `len` bytes, not aliased
/// during the call.
pub(crate) unsafe fn arena<'a>(p: *mut u8, len: usize) -> Result<&'a mut [u8], Fail> {
    if len == 0 {
        return Ok(&mut []);
    }
    if p.is_null() {
        return Err(SfStatus::NullPointer.into());
    }
    if len > isize::MAX as usize {
        return Err(SfStatus::InvalidArgument.into());
    }
    // SAFETY: the caller's contract.
    Ok(unsafe { core::slice::from_raw_parts_mut(p, len) })
}

/// A UTF-8 string argument.
///
/// # Safety
/// As [`slice`] for `s.ptr`, `s.len`.
pub(crate) unsafe fn str<'a>(s: SfStr) -> Result<&'a str, Fail> {
    // SAFETY: forwarded.
    let b = unsafe { slice(s.ptr.cast::<u8>(), s.len) }?;
    core::str::from_utf8(b).map_err(|_| SfStatus::InvalidUtf8.into())
}

/// One object as a runtime view.
///
/// # Safety
/// `o.xyz` (and `o.rgb` if non-null) valid for `3 * o.num_points` floats for `'a`.
pub(crate) unsafe fn object<'a>(o: &SfObject) -> Result<ObjectCloud<'a>, Fail> {
    const _: () = assert!(align_of::<[f32; 3]>() == align_of::<f32>());
    // SAFETY: `[f32; 3]` has the layout of 3 consecutive floats; forwarded contract.
    let xyz = unsafe { slice(o.xyz.cast::<[f32; 3]>(), o.num_points) }?;
    let rgb = if o.rgb.is_null() {
        None
    } else {
        // SAFETY: as above.
        Some(unsafe { slice(o.rgb.cast::<[f32; 3]>(), o.num_points) }?)
    };
    Ok(ObjectCloud { xyz, rgb })
}

/// Runtime views of `n` objects at `p`.
///
/// # Safety
/// As [`slice`] for `p`, `n`, and [`object`] for each element.
pub(crate) unsafe fn objects<'a>(
    p: *const SfObject,
    n: usize,
) -> Result<heapless::Vec<ObjectCloud<'a>, SF_MAX_OBJECTS>, Fail> {
    if n > SF_MAX_OBJECTS {
        return Err(RunError::TooManyObjects {
            given: u32::try_from(n).unwrap_or(u32::MAX),
            max: SF_MAX_OBJECTS as u32,
        }
        .into());
    }
    // SAFETY: forwarded.
    let src = unsafe { slice(p, n) }?;
    let mut out = heapless::Vec::new();
    for o in src {
        // SAFETY: forwarded.
        let c = unsafe { object(o) }?;
        out.push(c).map_err(|_| RunError::Internal)?;
    }
    Ok(out)
}

/// A fixed-length token array argument.
///
/// # Safety
/// `p` is null or valid for reads of `N` `u32`s.
pub(crate) unsafe fn tokens<const N: usize>(p: *const u32) -> Result<[u32; N], Fail> {
    // SAFETY: forwarded.
    let s = unsafe { slice(p, N) }?;
    let mut out = [0u32; N];
    for (d, v) in out.iter_mut().zip(s) {
        *d = *v;
    }
    Ok(out)
}
