#!/usr/bin/env bash
# Prints the Cortex-M7 instruction counts (QEMU mps2-an500, -icount shift=0: one instruction per
# virtual nanosecond) of a model's selection and pose calls on the firmware (firmware-sim/mcu),
# the way .ci/cortex-m.sh runs it: mcu-golden boots the firmware with the model in PSRAM, runs
# every case on the board, checks each output digest against this host's and reports the
# firmware's own instruction count per call.
#
# Usage: bash scripts/mcu_icount.sh [--model FILE.sfw] [CASE.safetensors ...]
#   default: --model models/default.sfw and tests/golden/default_cases/*.safetensors
#   (16 cases: 8 select, 8 generate poses, 512 points per object, deterministic poses).
# Installs qemu-system-arm (apt) and the thumbv7em-none-eabihf target if missing, builds the
# firmware and mcu-golden (release), then prints one markdown table: per case the objects,
# the instructions and whether the board's digest equals the host's, and a summary line
# (select, poses, and select + poses of the same scene, min / median / max).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"

model=models/default.sfw
cases=()
while [ $# -gt 0 ]; do
    case "$1" in
        -h|--help) sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        --model) model="$2"; shift 2 ;;
        -*) echo "error: unknown option $1 (see --help)" >&2; exit 2 ;;
        *) cases+=("$1"); shift ;;
    esac
done
[ ${#cases[@]} -gt 0 ] || cases=(tests/golden/default_cases/*.safetensors)
[ -f "$model" ] || { echo "error: no model file $model" >&2; exit 2; }

sudo=""
[ "$(id -u)" -ne 0 ] && sudo="sudo"
if ! command -v qemu-system-arm >/dev/null; then
    $sudo apt-get update -qq
    $sudo apt-get install -y -qq qemu-system-arm >/dev/null
fi
[ -d "$(rustc --print sysroot)/lib/rustlib/thumbv7em-none-eabihf/lib" ] || rustup target add thumbv7em-none-eabihf
(cd firmware-sim/mcu && cargo build --release --quiet)
cargo build --release --quiet -p firmware-sim --bin mcu-golden

log="$(mktemp)"
trap 'rm -f "$log"' EXIT
status=0
target/release/mcu-golden --model "$model" "${cases[@]}" >"$log" || status=$?
python3 - "$log" "$model" "$(qemu-system-arm --version | head -n1)" "${cases[@]}" <<'PY'
import json, os, statistics, struct, sys

log, model, qemu, paths = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]


def shapes(path):
    """Tensor shapes from the safetensors header (8-byte length, then JSON)."""
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        head = json.loads(f.read(n))
    return {k: v["shape"] for k, v in head.items() if k != "__metadata__"}


objs = {}
for p in paths:
    s = shapes(p)
    name = os.path.basename(p).removesuffix(".safetensors")
    n, pts = s["xyzs"][0], s["xyzs"][1]
    objs[name] = (f"{n} + {s['other_xyzs'][0]}" if "other_xyzs" in s else f"{n}", pts)
rows, summary = [], None
for line in open(log):
    w = line.split()
    if len(w) >= 5 and w[0] in objs and w[3].isdigit():
        rows.append((w[0], int(w[3]), w[4]))
    elif ": " in line and " cases, " in line:
        summary = line.strip()
print(f"model `{model}`, {qemu}, -M mps2-an500 (Cortex-M7), -icount shift=0")
print()
print("| case | objects | points | instructions | digest |")
print("|---|---|---|---|---|")
for name, insns, same in rows:
    print(f"| {name} | {objs[name][0]} | {objs[name][1]} | {insns / 1e6:.1f} M | {same} |")
sel = {n.removeprefix("sel_"): i for n, i, _ in rows if n.startswith("sel_")}
pose = {n.removeprefix("pose_"): i for n, i, _ in rows if n.startswith("pose_")}
both = [sel[k] + pose[k] for k in sel if k in pose]
print()
for label, v in (("select", list(sel.values())), ("poses", list(pose.values())), ("select + poses, same scene", both)):
    if v:
        print(f"{label}: min {min(v) / 1e6:.1f} M, median {statistics.median(v) / 1e6:.1f} M, max {max(v) / 1e6:.1f} M "
              f"({len(v)} cases)")
if summary:
    print(summary)
PY
exit $status
