//! The English instruction parser allocates nothing: a counting global allocator wraps the
//! system one, and parsing (successes and every kind of error) must leave the count unchanged.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use structformer_runtime::language::parse;

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn parsing_allocates_nothing() {
    let sentences = [
        "Could you please stack the objects taller than the red glass mug in the top right corner, facing west?",
        "put all the blue things in a line on the left",
        "set the table with the objects of the same material as the cyan bowl",
        "put the blu things in a cirlce",
        "a circle and a line",
        "the objects bigger than",
        "a small tower",
        "",
    ];
    let before = ALLOCS.load(Ordering::SeqCst);
    let mut ok = 0;
    for s in sentences {
        ok += usize::from(parse(s).is_ok());
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    assert_eq!(ok, 3);
    assert_eq!(after, before, "the parser allocated");
}
