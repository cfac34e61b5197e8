#!/usr/bin/env bash
# Lists the functions of a Cortex-M object or ELF that call a double-precision helper
# (__aeabi_d*, __aeabi_f2d, __aeabi_[u]i2d, __aeabi_[u]l2d: software f64 on a
# single-precision FPU) and fails if one is not matched by ALLOWED (an extended regex over
# the demangled names). Usage: .ci/f64-calls.sh FILE ALLOWED
set -euo pipefail
file=$1 allowed=$2
callers=$(arm-none-eabi-objdump -drC --no-show-raw-insn "$file" | awk '
    /^Disassembly of section / { fn = ""; next }
    /^[0-9a-f]+ <.*>:$/ { fn = substr($0, index($0, "<") + 1); sub(/>:$/, "", fn); next }
    /__aeabi_(d[a-z0-9]+|f2d|u?i2d|u?l2d)([^a-z0-9_]|$)/ && fn != "" && fn !~ /^(__aeabi_|__[a-z0-9]+df[0-9]|compiler_builtins)/ { print fn }
' | sort | uniq -c | sort -rn)
echo "$file: functions calling soft-double helpers (count, name):"
echo "${callers:-  none}"
bad=$(awk '{ $1 = ""; sub(/^ /, ""); print }' <<<"$callers" | grep -Ev -- "$allowed" | grep -v '^$' || true)
if [[ -n "$bad" ]]; then
    echo "FAIL: f64 on a Cortex-M path outside the argued uses ($allowed):"; echo "$bad"; exit 1
fi
