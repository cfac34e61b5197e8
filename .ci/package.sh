#!/usr/bin/env bash
# CI for the publishable crates: `structformer-kernels` and `structformer-runtime` package as
# crates.io would take them (`cargo publish --dry-run`: the packaged sources, with the
# runtime's path dependency on the kernels replaced by the version, each built on its own
# from the package, kernels first through cargo's local staging registry). Their documentation,
# as docs.rs builds it (the runtime with `std`), is built with warnings denied by .ci/lint.sh
# (the workspace's `cargo doc`, where the root package turns `std` on).
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== package: cargo publish --dry-run (structformer-kernels, structformer-runtime)"
cargo publish --dry-run --locked -p structformer-kernels -p structformer-runtime
for c in structformer-kernels structformer-runtime; do
    echo "$c: $(cargo package --locked -p "$c" --list 2>/dev/null | wc -l) files"
done

echo "package: ok"
