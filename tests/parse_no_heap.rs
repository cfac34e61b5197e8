//! The English instruction parser allocates nothing: a counting global allocator wraps the
//! system one, and parsing (successes and every kind of error) must leave the count unchanged.

use structformer::alloc_count::{calls, Counting};
use structformer_runtime::language::parse;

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
    let before = calls();
    let mut ok = 0;
    for s in sentences {
        ok += usize::from(parse(s).is_ok());
    }
    let after = calls();
    assert_eq!(ok, 3);
    assert_eq!(after, before, "the parser allocated");
}
