#!/usr/bin/env bash
# CI: a short, seeded, bounded fuzz pass of every target, then a replay of the committed
# failure corpus (tests/fuzz_corpus: a target folder that is missing or empty fails it).
# Fixed seed and iteration caps, so every run tries the same inputs (a slower machine stops
# at the time cap, i.e. on a prefix of the same sequence). At most 80 s of fuzzing, after the
# workspace build that `cargo test` already did. Needs only the Rust toolchain (the fuzzer is
# a stable-Rust workspace member: no nightly, no cargo-fuzz).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p structformer-fuzz
out=$(mktemp -d)
fz() { target/release/fuzz --quiet --seed 18 --corpus "$out" "$@"; }
fz --target loader --seconds 20 --max-iters 400
fz --target model-run --seconds 20 --max-iters 200
fz --target inputs --seconds 15 --max-iters 2000
fz --target checkpoint --seconds 15 --max-iters 2000
fz --target link --seconds 10 --max-iters 3000
target/release/fuzz --quiet --replay --corpus tests/fuzz_corpus
rm -rf "$out"
