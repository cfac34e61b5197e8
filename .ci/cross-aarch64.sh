#!/usr/bin/env bash
# The same bits on aarch64: cross-builds the runtime's tests and the root package's golden,
# determinism and quantisation tests for aarch64-unknown-linux-gnu, runs them under
# qemu-aarch64, then requires the golden-output digests (f32, f16, int8 model files;
# examples/golden_digest.rs) to equal x86-64's bit for bit; also runs the C ABI test
# (runtime/capi/tests/golden.c, cross-compiled) under qemu-aarch64 and compares its digest.
# Measured: 9.3 min of CPU (user), 34 min wall on 2 cores shared with other jobs (load ~10);
# expect about 12-15 min alone on 2 cores (`.ci/run` prints the step's time).
set -euo pipefail
cd "$(dirname "$0")/.."
target=aarch64-unknown-linux-gnu

rustup target add "$target"
if ! command -v qemu-aarch64 >/dev/null || ! command -v aarch64-linux-gnu-gcc >/dev/null; then
    apt-get update -qq && apt-get install -y -qq qemu-user gcc-aarch64-linux-gnu >/dev/null
fi
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu"

echo "== aarch64: runtime tests under qemu-aarch64"
cargo test --release --locked --target "$target" -p structformer-kernels -p structformer-runtime
echo "== aarch64: golden, determinism and quantisation tests under qemu-aarch64"
# Under emulation (measured under qemu-aarch64 on the loaded 2-core machine: 422 s for the
# whole quantisation binary): two quantisation tests that check nothing the target's
# arithmetic decides are skipped (file sizes, the converter's byte counts; allocation counts,
# of a runtime that cannot allocate), and the corrupted-file test runs the first quarter of
# its corruptions (161 s of it in full). All of them run in full natively
# (`cargo test --workspace`); the golden digests below compare every output bit.
export STRUCTFORMER_TEST_EMULATED=1
cargo test --release --locked --target "$target" -p structformer --test golden_conformance --test determinism --test quantized --test int8_scheme \
    -- --skip file_sizes_within_limits --skip quantised_inference_allocates_nothing
unset STRUCTFORMER_TEST_EMULATED

echo "== aarch64: output digests against x86-64"
x86=$(cargo run --release --locked --example golden_digest)
arm=$(cargo run --release --locked --target "$target" --example golden_digest)
echo "x86-64:  $(echo $x86)"
echo "aarch64: $(echo $arm)"
[[ -n "$x86" && "$x86" == "$arm" ]] || { echo "aarch64 outputs differ from x86-64's"; exit 1; }

echo "== aarch64: the C ABI test (runtime/capi/tests/golden.c) under qemu-aarch64"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
(cd runtime/capi && cargo build --release --locked --target "$target")
cargo build --release --locked -p weights-tool --bin weights-tool
cargo build --release --locked --example capi_cases
./target/release/weights-tool convert tests/golden/selection tests/golden/pose -o "$tmp/golden.sfw"
./target/release/examples/capi_cases "$tmp/cases.bin"
aarch64-linux-gnu-gcc -std=c11 -O2 -Wall -Wextra -Werror -pedantic -I runtime/capi/include \
    runtime/capi/tests/golden.c "runtime/capi/target/$target/release/libstructformer.a" -lm -o "$tmp/golden"
qemu-aarch64 -L /usr/aarch64-linux-gnu "$tmp/golden" "$tmp/golden.sfw" "$tmp/cases.bin" | tee "$tmp/c.txt" | grep -v 'max|err|'
c=$(grep '^digest f32 ' "$tmp/c.txt")
[[ "$c" == "$(grep '^digest f32 ' <<<"$x86")" ]] || { echo "aarch64 C ABI outputs differ from x86-64's"; exit 1; }
echo "aarch64: ok, bit-identical to x86-64 (Rust API and C ABI)"
