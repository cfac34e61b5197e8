#!/usr/bin/env bash
# CI for the C ABI (runtime/capi): header matches the Rust signatures (cbindgen), the static
# library's symbol table holds no allocator, no std and no formatting or panic machinery,
# the packaged library (runtime/capi/dist.sh) exports exactly the header's functions and
# needs only the C library functions docs/firmware.md lists, the C test program, linked
# against it beside all of libgcc with --fatal-warnings, passes the golden cases and the
# bad-input checks, and the firmware example that docs/firmware.md quotes verbatim builds
# and runs on models/default.sfw. About 4 minutes on 2 cores from a clean clone (most of it
# compiling).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD

need=()
command -v cc >/dev/null || need+=(gcc libc6-dev)
command -v nm >/dev/null || need+=(binutils)
command -v arm-none-eabi-gcc >/dev/null || need+=(gcc-arm-none-eabi libnewlib-arm-none-eabi)
if ((${#need[@]})) || ! command -v cbindgen >/dev/null; then
    apt-get update -qq
    ((${#need[@]} == 0)) || apt-get install -y -qq "${need[@]}" >/dev/null
    command -v cbindgen >/dev/null || apt-get install -y -qq cbindgen >/dev/null || true
fi
[ -d "$(rustc --print sysroot)/lib/rustlib/thumbv7em-none-eabihf/lib" ] || rustup target add thumbv7em-none-eabihf
# the committed header is cbindgen 0.24.3's output (Debian 12's package); other versions
# format differently, so build that one where the distribution has another
cbindgen_version=0.24.3
if [[ "$(cbindgen --version 2>/dev/null || true)" != "cbindgen $cbindgen_version" ]]; then
    cargo install -q cbindgen --version "$cbindgen_version" --locked --root "target/cbindgen-$cbindgen_version"
    export PATH="$root/target/cbindgen-$cbindgen_version/bin:$PATH"
fi

echo "== capi: build the static library and its Rust unit tests"
(cd runtime/capi && cargo build --release --locked && cargo test --release --locked -q)
lib=runtime/capi/target/release/libstructformer.a
header=runtime/capi/include/structformer.h

echo "== capi: the committed header is what cbindgen generates ($(cbindgen --version))"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
(cd runtime/capi && cbindgen --quiet --config cbindgen.toml --output "$tmp/structformer.h")
diff -u "$header" "$tmp/structformer.h" || { echo "header out of date: cd runtime/capi && cbindgen --config cbindgen.toml --output include/structformer.h"; exit 1; }

echo "== capi: symbol table of $lib"
fail=0
# archive members: our LTO object and compiler_builtins (its Rust objects and the compiler-rt
# C objects it bundles) only: no std, no alloc crate
if ar t "$lib" | grep -Ev '^((structformer-[0-9a-f]+\.structformer|compiler_builtins-[0-9a-f]+\.compiler_builtins)\..*\.rcgu\.o|[0-9a-f]{16}-[a-z0-9_]+\.o)$'; then
    echo "unexpected archive members above"; fail=1
fi
nm -C "$lib" 2>/dev/null >"$tmp/nm.txt"
defined=$(awk 'NF == 3 && $2 !~ /^[Uu]$/ {print $3}' "$tmp/nm.txt" | sort -u)
undefined=$(awk 'NF == 2 && $1 ~ /^[Uu]$/ {print $2}' "$tmp/nm.txt" | sort -u)
for pat in 'core::fmt' 'panic_fmt' 'core::panicking' '__rust_alloc' '__rust_dealloc' '__rust_realloc' '__rg_alloc' '__rust_alloc_error_handler' '^std::' 'alloc::alloc' 'rust_eh_personality' '_Unwind_' '^(malloc|free|calloc|realloc|aligned_alloc|posix_memalign|memalign)$'; do
    if grep -E -- "$pat" <<<"$defined
$undefined" >/dev/null; then
        echo "forbidden symbol ($pat):"; grep -E -- "$pat" <<<"$defined
$undefined" | head -5; fail=1
    fi
done
# what our object needs from outside the archive (compiler-rt's unused C objects aside)
ours=$(ar t "$lib" | grep '^structformer-')
(cd "$tmp" && ar x "$root/$lib" $ours)
external=$(nm -u "$tmp"/$ours | awk '{print $2}' | sort -u | comm -23 - <(echo "$defined"))
for s in $external; do
    case $s in
        memcpy | memmove | memset | memcmp | bcmp) ;;
        *) echo "unexpected external symbol: $s (allowed: memcpy memmove memset memcmp bcmp)"; fail=1 ;;
    esac
done
# every exported function is in the header and vice versa
exported=$(awk '$2 == "T" && $3 ~ /^sf_/ {print $3}' "$tmp/nm.txt" | sort -u)
declared=$(grep -oE '\bsf_[a-z_0-9]+\(' "$header" | tr -d '(' | sort -u)
if [[ "$exported" != "$declared" ]]; then
    echo "exported and declared functions differ:"; diff <(echo "$exported") <(echo "$declared"); fail=1
fi
((fail == 0)) || exit 1
obj_text=$(size -A "$tmp"/$ours | awk '$1 ~ /^\.text/ {t += $2} END {print t}')
echo "ok: $(echo "$exported" | wc -l) functions, no allocator, no std, no core::fmt, no panic_fmt; archive $(stat -c %s "$lib") bytes, library code (.text) $obj_text bytes"

echo "== capi: the packaged library exports only the sf_ API"
dist=$(runtime/capi/dist.sh | tail -n 1)
dist=runtime/capi/$dist
nm "$dist" >"$tmp/dist_nm.txt"
dist_globals=$(awk 'NF == 3 && $2 ~ /^[A-TV-Z]$/ {print $3}' "$tmp/dist_nm.txt" | sort -u)
dist_undefined=$(awk 'NF == 2 && $1 ~ /^[Uuw]$/ {print $2}' "$tmp/dist_nm.txt" | sort -u | tr '\n' ' ')
if [[ "$dist_globals" != "$declared" ]]; then
    echo "$dist: global symbols other than the header's functions:"; diff <(echo "$declared") <(echo "$dist_globals"); exit 1
fi
# what the C runtime must provide: exactly the list in docs/firmware.md ("Linking from C")
[[ "$dist_undefined" == "bcmp memcpy memset " ]] || { echo "$dist needs: $dist_undefined(docs/firmware.md lists bcmp memcpy memset)"; exit 1; }
echo "ok: $dist: $(echo "$dist_globals" | wc -l) global symbols, all sf_; undefined: $dist_undefined"

echo "== capi: C test against the golden cases"
cargo build --release --locked -p weights-tool --bin weights-tool
cargo build --release --locked --example capi_cases --example golden_digest
./target/release/weights-tool convert tests/golden/selection tests/golden/pose -o "$tmp/golden.sfw"
./target/release/examples/capi_cases "$tmp/cases.bin"
cflags=(-std=c11 -O2 -Wall -Wextra -Werror -pedantic -I runtime/capi/include)
# every object of libgcc linked too: a symbol both define is a "multiple definition" error
# (cargo's own libstructformer.a fails this: it carries compiler-rt's copies)
libgcc=(-static-libgcc -Wl,--fatal-warnings -Wl,--whole-archive "$dist" "$(cc -print-libgcc-file-name)" -Wl,--no-whole-archive)
cc "${cflags[@]}" runtime/capi/tests/golden.c "${libgcc[@]}" -lm -o "$tmp/golden"
"$tmp/golden" "$tmp/golden.sfw" "$tmp/cases.bin" | tee "$tmp/c.txt"
echo "linked C test binary: $(stat -c %s "$tmp/golden") bytes"
# the comparison must be able to fail: with a 1e-6 tolerance the f32 errors (~1e-5) fail it
cc "${cflags[@]}" -DTOL=1e-6f runtime/capi/tests/golden.c "$dist" -lm -o "$tmp/golden_strict"
if "$tmp/golden_strict" "$tmp/golden.sfw" "$tmp/cases.bin" >/dev/null 2>&1; then
    echo "the C test passed with a 1e-6 tolerance: it cannot fail"; exit 1
fi

echo "== capi: the C ABI passes the runtime's bits through unchanged (digest)"
rust=$(./target/release/examples/golden_digest | grep '^digest f32 ')
c=$(grep '^digest f32 ' "$tmp/c.txt")
echo "Rust: $rust; C: $c"
[[ "$rust" == "$c" ]] || { echo "C ABI outputs differ from the Rust API's"; exit 1; }

echo "== capi: the firmware example of docs/firmware.md, every buffer static, on models/default.sfw"
./target/release/weights-tool header models/default.sfw --prefix SF_DEFAULT -o "$tmp/default_model.h"
diff -u runtime/capi/examples/default_model.h "$tmp/default_model.h" || { echo "runtime/capi/examples/default_model.h is out of date: target/release/weights-tool header models/default.sfw --prefix SF_DEFAULT -o runtime/capi/examples/default_model.h"; exit 1; }
bash .ci/verbatim.sh docs/firmware.md
want=$(./target/release/examples/capi_cases --scene tests/golden/default_cases/sel_real_test_tower_0.safetensors "$tmp/scene.bin")
cc "${cflags[@]}" -I runtime/capi/examples runtime/capi/examples/firmware.c "${libgcc[@]}" -o "$tmp/firmware"
"$tmp/firmware" models/default.sfw "$tmp/scene.bin" | tee "$tmp/firmware.txt"
# its sentence, built from words, is the one recorded with the scene
grep -qx "$want" "$tmp/firmware.txt" || { echo "the example's sentence is not the scene's ($want)"; exit 1; }

echo "== capi: Cortex-M7 (thumbv7em-none-eabihf, feature armv7em): symbols, and the example linked with newlib and libgcc"
m7=runtime/capi/$(runtime/capi/dist.sh thumbv7em-none-eabihf --features armv7em | tail -n 1)
arm-none-eabi-nm "$m7" >"$tmp/m7_nm.txt"
m7_globals=$(awk 'NF == 3 && $2 ~ /^[A-TV-Z]$/ {print $3}' "$tmp/m7_nm.txt" | sort -u)
m7_undefined=$(awk 'NF == 2 {print $2}' "$tmp/m7_nm.txt" | sort -u | tr '\n' ' ')
[[ "$m7_globals" == "$declared" ]] || { echo "$m7: global symbols other than the header's functions:"; diff <(echo "$declared") <(echo "$m7_globals"); exit 1; }
# docs/firmware.md: on Cortex-M the library needs nothing from the C runtime
[[ -z "$m7_undefined" ]] || { echo "$m7 needs: $m7_undefined(docs/firmware.md says nothing)"; exit 1; }
# no f64 on the Cortex-M paths but the two argued in docs/firmware.md ("No f64 on Cortex-M")
bash .ci/f64-calls.sh "$m7" '^structformer_runtime::(layers::point_geometry::center|tokenizer::Tokenizer::bin)$'
m7flags=(-mcpu=cortex-m7 -mthumb -mfpu=fpv5-sp-d16 -mfloat-abi=hard)
# -z noexecstack: newlib's own crt objects lack .note.GNU-stack, which ld warns about
arm-none-eabi-gcc "${m7flags[@]}" "${cflags[@]}" -I runtime/capi/examples --specs=rdimon.specs runtime/capi/examples/firmware.c \
    -Wl,-z,noexecstack -Wl,--fatal-warnings -Wl,--whole-archive "$m7" "$(arm-none-eabi-gcc "${m7flags[@]}" -print-libgcc-file-name)" -Wl,--no-whole-archive \
    -o "$tmp/firmware_m7.elf"
echo "ok: $m7: $(echo "$m7_globals" | wc -l) global symbols, all sf_, nothing undefined; firmware example linked for the Cortex-M7 ($(arm-none-eabi-size "$tmp/firmware_m7.elf" | awk 'NR == 2 {print $1}') bytes of text)"
echo "capi: ok"
