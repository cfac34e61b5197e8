//! The vocabulary of the small synthetic models (the runtime's tests, the fuzzer's seed
//! model): 12 tokens over a discrete `shape`, a continuous `radius` in 3 bins and a `color`,
//! comparators as mask tokens.

use structformer_runtime::format::TypeKind;

/// Tokens (id = index).
pub const TOKENS: [&str; 12] = [
    "PAD",
    "CLS",
    "shape:MASK",
    "shape:circle",
    "shape:line",
    "radius:MASK",
    "radius:less",
    "radius:greater",
    "radius:0",
    "radius:1",
    "radius:2",
    "color:red",
];

/// The comparator words.
pub fn comparators() -> Vec<String> {
    vec!["less".into(), "greater".into()]
}

/// The types, in order: `shape`, `radius` (0 to 0.3 m, 3 bins), `color`.
pub fn types() -> Vec<(String, TypeKind)> {
    vec![
        ("shape".into(), TypeKind::Discrete),
        (
            "radius".into(),
            TypeKind::Continuous {
                min: 0.0,
                max: 0.3,
                bins: 3,
            },
        ),
        ("color".into(), TypeKind::Discrete),
    ]
}

/// [`TOKENS`] as owned strings.
pub fn tokens() -> Vec<String> {
    TOKENS.iter().map(|t| t.to_string()).collect()
}
