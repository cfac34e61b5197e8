#!/usr/bin/env bash
# Runs the criterion benchmarks and the PyTorch reference timer on the same inputs, one after
# the other on this machine, and prints the speed table of docs/runtime.md (median times and ratios).
# Usage: bash scripts/bench_compare.sh   (needs the reference venv: bash reference/setup.sh)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
py="${STRUCTFORMER_VENV:-$HOME/.venvs/structformer}/bin/python"
cd "$root"
cargo bench --bench inference -- --noplot >/dev/null
"$py" reference/bench_reference.py --repeats "${REPEATS:-5}" --json target/pytorch_bench.json >/dev/null
"$py" - <<'PY'
import json, os, platform
crit = "target/criterion/original_config_f32"
torch = json.load(open("target/pytorch_bench.json"))
print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; torch {torch['torch']}, 1 thread")
print("| benchmark | runtime (median) | PyTorch reference (median) | speed-up |")
print("|---|---|---|---|")
for name in ["pct_one_object", "selection_11_objects", "pose_7q_5o_b1", "pose_7q_5o_b8", "full_pipeline"]:
    est = json.load(open(os.path.join(crit, name, "new", "estimates.json")))
    ours = est["median"]["point_estimate"] / 1e6
    ref = torch["results"][name]
    print(f"| {name} | {ours:.2f} ms | {ref:.1f} ms | {ref / ours:.0f}x |")
PY
