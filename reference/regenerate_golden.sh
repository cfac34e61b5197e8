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
