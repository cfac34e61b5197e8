#!/usr/bin/env bash
# Where the Cortex-M7 firmware spends its instructions: a PC-sampling profile of the board.
# Runs mcu-golden (as scripts/mcu_icount.sh does) with QEMU's monitor on a socket, reads the
# program counter (`info registers`) every few milliseconds of host time, and prints the share
# of samples per function of the firmware ELF (LTO inlines most of the runtime, so the kernels'
# non-inlined functions and the PCT's stages are what show). QEMU's translated code runs at a
# roughly even rate, so host-time samples approximate shares of guest instructions; about
# 3,000 samples per 8 cases, so shares under 1% are noise.
#
# Usage: bash scripts/mcu_profile.sh [--model FILE.sfw] [--top N] [CASE.safetensors ...]
#   default: --model models/default.sfw, --top 15, the 8 select cases of
#   tests/golden/default_cases/ (pass the pose_real_* cases for the pose network).
# Needs what mcu_icount.sh needs, plus python3 and llvm-nm (Debian: llvm).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"

model=models/default.sfw
top=15
cases=()
while [ $# -gt 0 ]; do
    case "$1" in
        -h|--help) sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        --model) model="$2"; shift 2 ;;
        --top) top="$2"; shift 2 ;;
        -*) echo "error: unknown option $1 (see --help)" >&2; exit 2 ;;
        *) cases+=("$1"); shift ;;
    esac
done
[ ${#cases[@]} -gt 0 ] || cases=(tests/golden/default_cases/sel_real_*.safetensors)
for tool in qemu-system-arm python3 llvm-nm; do
    command -v "$tool" >/dev/null || { echo "error: $tool not found (scripts/mcu_icount.sh installs QEMU; llvm-nm is in Debian's llvm)" >&2; exit 2; }
done
(cd firmware-sim/mcu && cargo build --release --quiet)
cargo build --release --quiet -p firmware-sim --bin mcu-golden
elf=firmware-sim/mcu/target/thumbv7em-none-eabihf/release/sf-mcu

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
sock="$tmp/monitor.sock"
qemu="$(command -v qemu-system-arm)"
# mcu-golden starts `qemu-system-arm ... -monitor unix:...` (its own socket, used only to
# reset the board under link faults): a wrapper first on PATH moves the monitor to this
# script's socket and leaves every other argument as it is
cat >"$tmp/qemu-system-arm" <<EOF
#!/usr/bin/env bash
args=(); prev=""
for a in "\$@"; do
    if [ "\$prev" = "-monitor" ]; then a="unix:$sock,server=on,wait=off"; fi
    args+=("\$a"); prev="\$a"
done
exec "$qemu" "\${args[@]}"
EOF
chmod +x "$tmp/qemu-system-arm"

python3 - "$sock" "$tmp/pcs" <<'PY' &
import os, re, socket, sys, time
path, out = sys.argv[1], open(sys.argv[2], "w")
for _ in range(2000):
    if os.path.exists(path):
        break
    time.sleep(0.01)
s = socket.socket(socket.AF_UNIX)
s.connect(path)
buf = b""
def prompt():
    global buf
    while b"(qemu)" not in buf:
        d = s.recv(65536)
        if not d:
            raise EOFError
        buf += d
    i = buf.index(b"(qemu)")
    r, buf = buf[:i], buf[i + 6:]
    return r.decode(errors="replace")
try:
    prompt()
    while True:
        s.sendall(b"info registers\n")
        m = re.search(r"R15=([0-9a-f]{8})", prompt())
        if m:
            out.write(m.group(1) + "\n")
        time.sleep(0.002)
except (EOFError, OSError):
    pass
PY
sampler=$!
PATH="$tmp:$PATH" target/release/mcu-golden --model "$model" "${cases[@]}" | tail -n1
wait "$sampler" || true

python3 - "$elf" "$tmp/pcs" "$top" <<'PY'
import bisect, collections, re, subprocess, sys
elf, pcs, top = sys.argv[1], sys.argv[2], int(sys.argv[3])
syms = []
for line in subprocess.run(["llvm-nm", "-n", "-C", "--defined-only", elf], capture_output=True, text=True, check=True).stdout.splitlines():
    p = line.split(" ", 2)
    if len(p) == 3 and p[1] in "tT":
        syms.append((int(p[0], 16) & ~1, re.sub(r"::h[0-9a-f]{16}$", "", p[2])))
syms.sort()
starts = [a for a, _ in syms]
count = collections.Counter()
for line in open(pcs):
    i = bisect.bisect_right(starts, int(line, 16)) - 1
    count[syms[i][1] if i >= 0 else "?"] += 1
total = sum(count.values())
if total == 0:
    sys.exit("error: no samples (did the board start?)")
print(f"{total} samples")
for name, n in count.most_common(top):
    print(f"{100 * n / total:5.1f}%  {name}")
PY
