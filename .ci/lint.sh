#!/usr/bin/env bash
# CI's static checks, before any test: formatting (rustfmt's defaults), clippy with every
# warning an error (the lints of [workspace.lints] in Cargo.toml, and clippy's
# `incompatible_msrv`: no std API newer than a crate's `rust-version`), the documentation with
# rustdoc's warnings denied, and each crate's `rust-version` against what its locked
# dependencies declare (.ci/msrv.py). For the root workspace and the two no_std workspaces
# outside it (runtime/capi; firmware-sim/mcu, for thumbv7em-none-eabihf: the Cortex-M-only
# code paths). The Python extension (python/) is built and tested by .ci/python.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD

echo "== lint: cargo fmt --check"
cargo fmt --all --check
for ws in runtime/capi firmware-sim/mcu python; do
    (cd "$ws" && cargo fmt --all --check)
done

echo "== lint: clippy, warnings denied"
cargo clippy --workspace --all-targets --locked -- -D warnings
(cd runtime/capi && cargo clippy --all-targets --locked -- -D warnings)
[ -d "$(rustc --print sysroot)/lib/rustlib/thumbv7em-none-eabihf/lib" ] || rustup target add thumbv7em-none-eabihf
# from its own directory: its .cargo/config.toml picks the target
(cd firmware-sim/mcu && cargo clippy --locked -- -D warnings)

echo "== lint: cargo doc, warnings denied"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked

echo "== lint: rust-version against the locked dependencies"
for ws in . runtime/capi python firmware-sim/mcu; do
    (cd "$ws" && python3 "$root/.ci/msrv.py")
done
echo "lint: ok"
