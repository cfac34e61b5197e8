//! Bump allocator over the caller's working memory.
//!
//! The caller gives one `&mut [u8]`; the runtime aligns it for f32 once and hands out
//! disjoint `&mut [f32]` pieces. [`Arena::scope`] opens a child arena over the remaining
//! space; everything taken from the child is released when the child is dropped, so phases
//! (one object's point encoder, the encoder pass, ...) reuse the same bytes.
//! The high-water mark is tracked so tests can check the up-front size computation.

use core::cell::Cell;

use crate::error::RunError;

/// Size bookkeeping in f32 elements, with checked arithmetic.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Floats(pub usize);

impl Floats {
    pub fn plus(self, n: usize) -> Result<Floats, RunError> {
        self.0
            .checked_add(n)
            .map(Floats)
            .ok_or(RunError::SizeOverflow)
    }
    pub fn max(self, o: Floats) -> Floats {
        Floats(self.0.max(o.0))
    }
}

/// Checked `a * b`.
pub fn mul(a: usize, b: usize) -> Result<usize, RunError> {
    a.checked_mul(b).ok_or(RunError::SizeOverflow)
}

/// Checked `a * b * c`.
pub fn mul3(a: usize, b: usize, c: usize) -> Result<usize, RunError> {
    mul(mul(a, b)?, c)
}

/// Row `i` of a row-major buffer of rows `w` wide (`Internal` past its end: the callers sized
/// the buffer).
#[inline]
pub(crate) fn row(buf: &[f32], i: usize, w: usize) -> Result<&[f32], RunError> {
    buf.get(i * w..i * w + w).ok_or(RunError::Internal)
}

/// [`row`], mutable.
#[inline]
pub(crate) fn row_mut(buf: &mut [f32], i: usize, w: usize) -> Result<&mut [f32], RunError> {
    buf.get_mut(i * w..i * w + w).ok_or(RunError::Internal)
}

/// Usable f32 elements of a byte buffer and the bytes lost to alignment.
pub fn f32_capacity(buf: &[u8]) -> (usize, usize) {
    let addr = buf.as_ptr() as usize;
    let pad = (4 - addr % 4) % 4;
    if pad > buf.len() {
        return (0, buf.len());
    }
    ((buf.len() - pad) / 4, pad)
}

/// Bytes a caller must provide for `floats` elements in the worst alignment case.
pub fn bytes_for(floats: usize) -> Result<usize, RunError> {
    mul(floats, 4)?.checked_add(3).ok_or(RunError::SizeOverflow)
}

/// Views the caller's bytes as f32 storage, or says how many bytes would be needed.
pub fn as_f32_storage(buf: &mut [u8], floats_needed: usize) -> Result<&mut [f32], RunError> {
    let given = buf.len();
    let (cap, pad) = f32_capacity(buf);
    if cap < floats_needed {
        let needed = mul(floats_needed, 4)?
            .checked_add(pad)
            .ok_or(RunError::SizeOverflow)?;
        return Err(RunError::ArenaTooSmall { needed, given });
    }
    let body = buf.get_mut(pad..).ok_or(RunError::Internal)?;
    let n = cap.checked_mul(4).ok_or(RunError::SizeOverflow)?;
    let body = body.get_mut(..n).ok_or(RunError::Internal)?;
    // `body` starts at a 4-byte aligned address (pad computed from the address) and has
    // exactly `cap * 4` bytes, so the cast cannot fail
    bytemuck::try_cast_slice_mut(body).map_err(|_| RunError::Internal)
}

/// A bump allocator over `&mut [f32]`.
pub struct Arena<'a> {
    rest: &'a mut [f32],
    offset: usize,
    peak: &'a Cell<usize>,
    mode: Mode,
}

/// What running out means.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Mode {
    /// The caller's buffer: `ArenaTooSmall`.
    Caller,
    /// A region a layout sized: a sizing bug, `Internal`.
    Region,
    /// No storage: `take` only counts (see [`Arena::count`]).
    Count,
}

impl core::fmt::Debug for Arena<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Arena")
            .field("used", &self.offset)
            .field("remaining", &self.rest.len())
            .finish()
    }
}

impl<'a> Arena<'a> {
    /// Wraps f32 storage; `peak` receives the high-water mark (in f32 elements).
    pub fn new(storage: &'a mut [f32], peak: &'a Cell<usize>) -> Self {
        Arena {
            rest: storage,
            offset: 0,
            peak,
            mode: Mode::Caller,
        }
    }

    /// An arena over a region that a layout sized (a network's `State`): running out of it
    /// is a bug in that sizing and fails with `Internal`.
    pub fn region(storage: &'a mut [f32], peak: &'a Cell<usize>) -> Self {
        Arena {
            mode: Mode::Region,
            ..Arena::new(storage, peak)
        }
    }

    /// f32 elements `lay_out` takes, from running it on an arena without storage that only
    /// counts (its slices are empty). A layout sized this way and the same layout run on
    /// real storage cannot disagree.
    pub fn count(
        lay_out: impl FnOnce(&mut Arena<'_>) -> Result<(), RunError>,
    ) -> Result<usize, RunError> {
        let peak = Cell::new(0);
        let mut a = Arena {
            rest: &mut [],
            offset: 0,
            peak: &peak,
            mode: Mode::Count,
        };
        lay_out(&mut a)?;
        Ok(peak.get())
    }

    /// Takes `n` zeroed elements.
    pub fn take(&mut self, n: usize) -> Result<&'a mut [f32], RunError> {
        self.take_filled(n, true)
    }

    /// Takes `n` elements holding whatever the arena held (earlier calls' values): for a
    /// buffer its caller writes in full before reading any of it, where zeroing would be
    /// wasted work (the point cloud encoder's per-point features, 256 KiB an object at the
    /// original configuration). Results never depend on the old contents.
    pub fn take_overwritten(&mut self, n: usize) -> Result<&'a mut [f32], RunError> {
        self.take_filled(n, false)
    }

    fn take_filled(&mut self, n: usize, zero: bool) -> Result<&'a mut [f32], RunError> {
        if self.mode == Mode::Count {
            self.offset = self.offset.checked_add(n).ok_or(RunError::SizeOverflow)?;
            if self.offset > self.peak.get() {
                self.peak.set(self.offset);
            }
            return Ok(Default::default());
        }
        let rest = core::mem::take(&mut self.rest);
        if n > rest.len() {
            if self.mode == Mode::Region {
                self.rest = rest;
                return Err(RunError::Internal);
            }
            let given = self.offset.saturating_add(rest.len());
            self.rest = rest;
            let needed = self.offset.saturating_add(n);
            return Err(RunError::ArenaTooSmall {
                needed: needed.saturating_mul(4),
                given: given.saturating_mul(4),
            });
        }
        let (a, b) = rest.split_at_mut(n);
        self.rest = b;
        self.offset += n;
        if self.offset > self.peak.get() {
            self.peak.set(self.offset);
        }
        if zero {
            a.fill(0.0);
        }
        Ok(a)
    }

    /// `n` zeroed u32 (index arrays) from the same storage, counted as `n` floats.
    pub fn take_u32(&mut self, n: usize) -> Result<&'a mut [u32], RunError> {
        // f32 and u32 have the same size and alignment: the cast cannot fail
        bytemuck::try_cast_slice_mut(self.take(n)?).map_err(|_| RunError::Internal)
    }

    /// A child arena over the remaining space; its allocations end when it is dropped.
    pub fn scope(&mut self) -> Arena<'_> {
        Arena {
            rest: &mut *self.rest,
            offset: self.offset,
            peak: self.peak,
            mode: self.mode,
        }
    }

    /// Elements taken so far (including by parents).
    pub fn used(&self) -> usize {
        self.offset
    }

    /// Elements still available.
    pub fn remaining(&self) -> usize {
        self.rest.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn take_scope_peak() {
        let mut storage = [1.0f32; 100];
        let peak = Cell::new(0);
        let mut a = Arena::new(&mut storage, &peak);
        let x = a.take(10).unwrap();
        assert!(x.iter().all(|&v| v == 0.0));
        x[0] = 5.0;
        {
            let mut s = a.scope();
            let y = s.take(50).unwrap();
            assert_eq!(y.len(), 50);
            assert_eq!(s.used(), 60);
            assert!(matches!(
                s.take(41),
                Err(RunError::ArenaTooSmall {
                    needed: 404,
                    given: 400
                })
            ));
        }
        assert_eq!(a.used(), 10);
        assert_eq!(a.remaining(), 90);
        let z = a.take(90).unwrap();
        assert_eq!(z.len(), 90);
        assert_eq!(peak.get(), 100);
        assert_eq!(x[0], 5.0);
    }

    #[test]
    fn storage_alignment() {
        let mut buf = [0u8; 67];
        for off in 0..4 {
            let b = &mut buf[off..off + 64];
            let (cap, pad) = f32_capacity(b);
            assert!(pad < 4);
            assert_eq!(cap, (64 - pad) / 4);
            let s = as_f32_storage(b, cap).unwrap();
            assert_eq!(s.len(), cap);
        }
        let b = &mut buf[1..9];
        let e = as_f32_storage(b, 10).unwrap_err();
        assert!(matches!(e, RunError::ArenaTooSmall { given: 8, .. }));
    }
}
