#!/usr/bin/env bash
# Create the reference's virtual environment OUTSIDE the repository (torch is several GB).
# Usage: bash reference/setup.sh   (then: source "$STRUCTFORMER_VENV/bin/activate")
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="${STRUCTFORMER_VENV:-$HOME/.venvs/structformer}"
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --upgrade pip
"$venv/bin/pip" install --quiet -r "$here/requirements.txt"
# the speed timers' extras (scripts/bench_compare.sh): ONNX export and ONNX Runtime
"$venv/bin/pip" install --quiet -r "$here/requirements-bench.txt"
"$venv/bin/pip" install --quiet --no-deps -e "$here"
echo "reference environment ready: $venv"
