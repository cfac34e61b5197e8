#!/usr/bin/env bash
# Regenerate everything under tests/golden/ from the PyTorch reference.
# Usage: bash reference/regenerate_golden.sh   (uses $STRUCTFORMER_VENV, default ~/.venvs/structformer)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
py="${STRUCTFORMER_VENV:-$HOME/.venvs/structformer}/bin/python"
cd "$root/reference"
"$py" -m structformer_ref.checkpoint --kind selection --layers 2 --seed 1 --out "$root/tests/golden/selection"
"$py" -m structformer_ref.checkpoint --kind pose --layers 2 --seed 2 --out "$root/tests/golden/pose"
"$py" -m structformer_ref.golden --selection-dir "$root/tests/golden/selection" \
    --pose-dir "$root/tests/golden/pose" --out "$root/tests/golden/cases" --seed 0
# the int8 cases: the reference's emulation of the runtime's int8 arithmetic on the golden
# checkpoints converted with --quant int8 (weights-tool does the quantising, the reference the
# computing), and on the shipped default
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
(cd "$root" && cargo run --release -q -p weights-tool -- convert tests/golden/selection tests/golden/pose \
    --quant int8 -o "$tmp/golden_int8.sfw")
"$py" -m structformer_ref.int8_golden --sfw "$tmp/golden_int8.sfw" --cases "$root/tests/golden/cases" \
    --out "$root/tests/golden/int8_cases"
"$py" -m structformer_ref.int8_golden --sfw "$root/models/default.sfw" --cases "$root/tests/golden/default_cases" \
    --out "$root/tests/golden/default_int8_cases" --no-linear
