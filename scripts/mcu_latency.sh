#!/usr/bin/env bash
# The worst-case latency study of the Cortex-M7 firmware (docs/firmware.md, "Worst-case
# latency"): instructions per select and per generate-poses call on the board (QEMU
# mps2-an500, -icount shift=0, counted by the firmware), as a function of the object count,
# and their maximum over hostile but valid clouds, against the typical ones.
#
# Usage: bash scripts/mcu_latency.sh [--model FILE.sfw] [--log FILE] [--from-log FILE]
#   --model     model file (default models/default.sfw)
#   --log       also keep mcu-golden's raw output in FILE
#   --from-log  make the tables from a raw output kept before (no build, no board run)
# Runs `mcu-golden --study` on tests/golden/default_cases/*.safetensors (the real cases are
# the typical reference; their fullest selection and pose sentences, 9 and 5 words, are the
# study's, since PAD words are left out of the sequence and cost nothing): every
# object count with random clouds, and at 1 object and at the maximum every hostile kind:
# all points equal, collinear, k distinct points resampled with replacement to the model's
# count (k = 2, 8, 64: the model's point count is fixed, the number of distinct observed
# points is what varies), a 1 cm lattice (distance ties everywhere), coordinates uniform over
# the legal cube (+-1e4) or at its corners, identical objects, a mix. Every board digest must
# equal the host's. Prints markdown tables; exit status 1 on a digest mismatch.
# Installs qemu-system-arm (apt) and the thumbv7em-none-eabihf target if missing, like
# scripts/mcu_icount.sh. About 10 minutes of one core (QEMU); instruction counts do not
# depend on the machine's load.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"

model=models/default.sfw
keep=""
from=""
while [ $# -gt 0 ]; do
    case "$1" in
        -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
        --model) model="$2"; shift 2 ;;
        --log) keep="$2"; shift 2 ;;
        --from-log) from="$2"; shift 2 ;;
        *) echo "error: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done

status=0
if [ -n "$from" ]; then
    log="$from"
else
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
    log="${keep:-$(mktemp)}"
    [ -n "$keep" ] || trap 'rm -f "$log"' EXIT
    target/release/mcu-golden --model "$model" --study tests/golden/default_cases/*.safetensors >"$log" || status=$?
fi

python3 - "$log" "$model" "$(qemu-system-arm --version 2>/dev/null | head -n1)" <<'PY'
import re, statistics, sys

log, model, qemu = sys.argv[1:4]
rows = {}
bad = []
for line in open(log):
    w = line.split()
    if len(w) >= 5 and w[3].isdigit() and w[4] in ("same", "DIFFERENT"):
        rows[w[0]] = int(w[3])
        if w[4] != "same":
            bad.append(w[0])
    elif "refused on this host" in line:
        print(f"refused on the host (not run): {line.strip()}")

M = 1e6
MHZ = 480.0


def ms(i):
    return f"{i / (MHZ * 1e3):.0f} ms"


print(f"model `{model}`, {qemu}, -M mps2-an500 (Cortex-M7), -icount shift=0; "
      f"ms at {MHZ:.0f} MHz assuming 1 instruction per cycle (an assumption, not a measurement)")
print()

real_sel = {k: v for k, v in rows.items() if k.startswith("sel_real")}
real_pose = {k: v for k, v in rows.items() if k.startswith("pose_real")}
sel = {}
pose = {}
for k, v in rows.items():
    m = re.fullmatch(r"study_sel_(\w+?)_n(\d+)", k)
    if m:
        sel[(m[1], int(m[2]))] = v
    m = re.fullmatch(r"study_pose_(\w+?)_q(\d+)_o(\d+)", k)
    if m:
        pose[(m[1], int(m[2]), int(m[3]))] = v

if sel:
    nmax = max(n for _, n in sel)
    print("Select, random clouds, by object count:")
    print()
    print("| objects | instructions | per object | at 480 MHz |")
    print("|---|---|---|---|")
    for n in sorted(n for k, n in sel if k == "random"):
        i = sel[("random", n)]
        print(f"| {n} | {i / M:.1f} M | {i / n / M:.1f} M | {ms(i)} |")
    print()
if pose:
    qmax = max(q for _, q, _ in pose)
    omax = max(o for _, _, o in pose)
    print("Generate poses (deterministic, 1 sample), random clouds, by query and other objects:")
    print()
    print("| query + other objects | instructions | at 480 MHz |")
    print("|---|---|---|")
    for (k, q, o), i in sorted(pose.items(), key=lambda t: (t[0][1], t[0][2])):
        if k == "random":
            print(f"| {q} + {o} | {i / M:.1f} M | {ms(i)} |")
    print()


def kinds(d, keyf, at):
    return sorted({k for k in (keyf(x) for x in d) if k != "random"} | {"random"},
                  key=lambda k: (k != "random", k))


worst = []
if sel:
    print("Select, hostile clouds (ratio: to random clouds of the same object count):")
    print()
    print(f"| clouds | 1 object | ratio | {nmax} objects | ratio | at 480 MHz |")
    print("|---|---|---|---|---|---|")
    for k in kinds(sel, lambda x: x[0], None):
        a, b = sel.get((k, 1)), sel.get((k, nmax))
        ra, rb = sel.get(("random", 1)), sel.get(("random", nmax))
        if a and b:
            print(f"| {k} | {a / M:.1f} M | {a / ra:.3f} | {b / M:.1f} M | {b / rb:.3f} | {ms(b)} |")
    hi = max((v, k) for (k, n), v in sel.items() if n == nmax)
    typ = sel[("random", nmax)]
    worst.append(("select", nmax, hi, typ, [v for k, v in real_sel.items()]))
    print()
if pose:
    print("Generate poses, hostile clouds (ratio: to random clouds of the same counts):")
    print()
    print(f"| clouds | 1 + 0 objects | ratio | {qmax} + {omax} objects | ratio | at 480 MHz |")
    print("|---|---|---|---|---|---|")
    for k in kinds(pose, lambda x: x[0], None):
        a, b = pose.get((k, 1, 0)), pose.get((k, qmax, omax))
        ra, rb = pose.get(("random", 1, 0)), pose.get(("random", qmax, omax))
        if a and b:
            print(f"| {k} | {a / M:.1f} M | {a / ra:.3f} | {b / M:.1f} M | {b / rb:.3f} | {ms(b)} |")
    hi = max((v, k) for (k, q, o), v in pose.items() if (q, o) == (qmax, omax))
    typ = pose[("random", qmax, omax)]
    worst.append(("poses", f"{qmax} + {omax}", hi, typ, [v for k, v in real_pose.items()]))
    print()
print("Worst case at the maximum object counts:")
print()
print("| call | objects | typical (random clouds) | worst (clouds) | worst / typical | worst at 480 MHz | real golden cases (any count) |")
print("|---|---|---|---|---|---|---|")
for call, n, (v, k), typ, real in worst:
    r = f"{min(real) / M:.0f} M to {max(real) / M:.0f} M" if real else "-"
    print(f"| {call} | {n} | {typ / M:.1f} M | {v / M:.1f} M ({k}) | {v / typ:.3f} | {ms(v)} | {r} |")
if len(worst) == 2:
    s = worst[0][2][0] + worst[1][2][0]
    print()
    print(f"select + poses, each at its worst: {s / M:.1f} M instructions, {ms(s)} at 480 MHz")
print()
print(f"{len(rows)} cases, {'every board digest equals the host' if not bad else 'DIGEST MISMATCH: ' + ', '.join(bad)}")
sys.exit(1 if bad else 0)
PY
py=$?
[ $status -eq 0 ] || exit $status
exit $py
