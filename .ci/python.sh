#!/usr/bin/env bash
# CI for the Python package (python/): builds it with one `pip install ./python` into a fresh
# virtual environment outside the repository (maturin, pytest, numpy and safetensors from the
# package index; no torch), then runs its tests: the golden cases, the typed errors, the
# instruction forms, and the round trip through the simulator's PLY export against
# `firmware-sim plan` (the release binary the workspace tests built).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD

command -v python3 >/dev/null || { apt-get update -qq && apt-get install -y -qq python3 python3-venv >/dev/null; }
python3 -c 'import venv, ensurepip' 2>/dev/null || { apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null; }
venv=$(mktemp -d)/venv
trap 'rm -rf "$(dirname "$venv")"' EXIT
python3 -m venv "$venv"
"$venv/bin/pip" install -q --upgrade pip
"$venv/bin/pip" install -q maturin pytest numpy safetensors

echo "== python: pip install ./python"
"$venv/bin/pip" install -q ./python
"$venv/bin/python" -c 'import structformer, sys; print("structformer", structformer.__version__, "on Python", sys.version.split()[0])'

echo "== python: pytest"
cargo build --release --locked -p firmware-sim --bin firmware-sim
# from the repository root, so that `import structformer` is the installed package
FIRMWARE_SIM="$root/target/release/firmware-sim" "$venv/bin/pytest" -q python/tests
echo "python: ok"
