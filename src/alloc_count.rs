//! A counting global allocator, the one every no-heap check uses (the tests' and the fuzzer's):
//! install it with `#[global_allocator] static A: Counting = Counting;`, then read
//! [`calls`] or [`measure`] a call. Counters are per thread, so parallel test threads do not
//! see each other's allocations.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

pub struct Counting;

thread_local! {
    // const-initialised: touching them never allocates (required inside an allocator)
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
    static CALLS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(l) };
        if !p.is_null() {
            grow(l.size());
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) };
        shrink(l.size());
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        let q = unsafe { System.realloc(p, l, new) };
        if !q.is_null() {
            shrink(l.size());
            grow(new);
        }
        q
    }
}

fn grow(n: usize) {
    // try_with: the thread may be tearing down its locals
    let _ = CALLS.try_with(|c| c.set(c.get() + 1));
    let _ = LIVE.try_with(|live| {
        let v = live.get() + n as isize;
        live.set(v);
        let _ = PEAK.try_with(|p| p.set(p.get().max(v)));
    });
}

fn shrink(n: usize) {
    let _ = LIVE.try_with(|live| live.set(live.get() - n as isize));
}

/// Allocation calls made so far on this thread (allocations and reallocations).
pub fn calls() -> usize {
    CALLS.with(Cell::get)
}

/// What a measured call allocated.
#[derive(Clone, Copy, Debug)]
pub struct Usage {
    /// Highest live heap above the level at the start of the call, in bytes.
    pub peak: usize,
    /// Allocation calls made during the call.
    pub calls: usize,
}

/// Runs `f` on this thread, measuring its heap use.
pub fn measure<T>(f: impl FnOnce() -> T) -> (T, Usage) {
    let base = LIVE.with(Cell::get);
    let outer_peak = PEAK.with(Cell::get);
    PEAK.with(|p| p.set(base));
    let calls = CALLS.with(Cell::get);
    let r = f();
    let peak = PEAK.with(Cell::get);
    // keep an enclosing measurement's peak correct
    PEAK.with(|p| p.set(outer_peak.max(peak)));
    let u = Usage {
        peak: (peak - base).max(0) as usize,
        calls: CALLS.with(Cell::get) - calls,
    };
    (r, u)
}
