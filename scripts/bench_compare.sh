#!/usr/bin/env bash
# Speed table of docs/runtime.md: in one go on this machine, on the same inputs (golden cases
# sel_max_objects_relational, 11 objects, and pose_max_objects, 7 + 5; original configuration,
# 8 layers, 1024 points per object; one thread everywhere):
#   1. criterion, benches/inference.rs: groups original_config_f32, _f16 and _int8;
#   2. the original StructFormer code (wliu88/StructFormer, its own decoding loop), on the CPU,
#      and ONNX Runtime on an ONNX export of the original's selection network
#      (reference/bench_original.py);
#   3. this project's PyTorch reference (reference/bench_reference.py; skip with --no-reference).
# Prints one markdown table of medians (ms) and the original code's time over the runtime's.
#
# Usage: bash scripts/bench_compare.sh [--repeats N] [--no-reference] [--original DIR]
#   --repeats N      Python timers' repeats per benchmark (default 5; criterion takes 20 samples)
#   --original DIR   checkout of wliu88/StructFormer (default $STRUCTFORMER_ORIGINAL,
#                    else ~/src/StructFormer)
#   --no-reference   leave out the project's PyTorch reference column
# Needs the venv of reference/setup.sh ($STRUCTFORMER_VENV, else ~/.venvs/structformer) with
# torch, onnx and onnxruntime. Raw results: target/criterion/, target/original_bench.json,
# target/pytorch_bench.json. About 6 minutes on a 2-core machine.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="${STRUCTFORMER_VENV:-$HOME/.venvs/structformer}"
original="${STRUCTFORMER_ORIGINAL:-$HOME/src/StructFormer}"
repeats=5
reference=1
while [ $# -gt 0 ]; do
    case "$1" in
        -h|--help) sed -n '2,19p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        --repeats) repeats="$2"; shift 2 ;;
        --original) original="$2"; shift 2 ;;
        --no-reference) reference=0; shift ;;
        *) echo "error: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done
py="$venv/bin/python"
if [ ! -x "$py" ]; then
    echo "error: no Python venv at $venv; create it with: bash reference/setup.sh (or set STRUCTFORMER_VENV)" >&2
    exit 2
fi
if ! "$py" -c "import torch, onnx, onnxruntime, safetensors" 2>/dev/null; then
    echo "error: $venv lacks torch, onnx, onnxruntime or safetensors; install them with: bash reference/setup.sh" >&2
    exit 2
fi
if [ ! -f "$original/src/structformer/models/object_selection_network.py" ]; then
    echo "error: no checkout of the original StructFormer code at $original; get it with:" >&2
    echo "  git clone https://github.com/wliu88/StructFormer \"$original\"   (or pass --original DIR / set STRUCTFORMER_ORIGINAL)" >&2
    exit 2
fi
cd "$root"
echo "started $(date -u '+%Y-%m-%d %H:%M UTC')" >&2
nice cargo bench --bench inference --no-run --quiet 2>/dev/null
cargo bench --bench inference -- --noplot >target/criterion_inference.log 2>&1 ||
    { tail -n 20 target/criterion_inference.log >&2; exit 1; }
"$py" reference/bench_original.py --checkout "$original" --onnx --repeats "$repeats" --json target/original_bench.json >&2
if [ "$reference" = 1 ]; then
    "$py" reference/bench_reference.py --repeats "$repeats" --json target/pytorch_bench.json >&2
else
    rm -f target/pytorch_bench.json
fi
echo "finished $(date -u '+%Y-%m-%d %H:%M UTC')" >&2
"$py" - "$original" <<'PY'
import json, os, platform, subprocess, sys

orig = json.load(open("target/original_bench.json"))
ref = json.load(open("target/pytorch_bench.json")) if os.path.exists("target/pytorch_bench.json") else None
commit = subprocess.run(["git", "-C", sys.argv[1], "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.machine()) \
    if os.path.exists("/proc/cpuinfo") else platform.machine()


def crit(group, name):
    est = json.load(open(os.path.join("target", "criterion", group, name, "new", "estimates.json")))
    return est["median"]["point_estimate"] / 1e6


print(f"machine: {cpu}, {os.cpu_count()} cores; one thread everywhere; torch {orig['torch']}, "
      f"onnxruntime {orig['onnx']['onnxruntime']}; original code {orig['code']}@{commit or '?'}")
print()
head = "| benchmark | runtime f32 | runtime f16 | runtime int8 | original code | ONNX Runtime |"
sep = "|---|---|---|---|---|---|"
if ref:
    head += " PyTorch reference |"
    sep += "---|"
print(head + " original / f32 | original / f16 | original / int8 |")
print(sep + "---|---|---|")
for name in ["pct_one_object", "selection_11_objects", "pose_7q_5o_b1", "pose_7q_5o_b8", "full_pipeline"]:
    ours = [crit(f"original_config_{q}", name) for q in ("f32", "f16", "int8")]
    o = orig["results"][name]
    onnx = f"{orig['onnx'][name]:.1f} ms" if name in orig["onnx"] else "-"
    row = f"| {name} | " + " | ".join(f"{t:.2f} ms" for t in ours) + f" | {o:.1f} ms | {onnx} |"
    if ref:
        row += f" {ref['results'][name]:.1f} ms |"
    print(row + " " + " | ".join(f"{o / t:.0f}x" for t in ours) + " |")
PY
