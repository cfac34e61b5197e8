#!/usr/bin/env bash
# Builds the C library and packages it for linking beside any C runtime: one relocatable object
# (a partial link of our LTO object with the compiler_builtins members it needs) whose only
# global symbols are the `sf_` functions of include/structformer.h; what it needs from
# outside stays undefined (memcpy, memset, bcmp, ...; docs/firmware.md lists them). cargo's
# libstructformer.a also exports compiler-rt's helpers (__mulsc3, __absvdi2, ...), which can
# collide with libgcc's in a C link.
#
#   runtime/capi/dist.sh [TRIPLE] [CARGO ARGS...]
#     -> runtime/capi/target/dist/TRIPLE/libstructformer.a (default TRIPLE: the host's)
#
# Tools: ld, objcopy and ar for the host; for another target TRIPLE's binutils, given as
# $LD, $OBJCOPY and $AR, or arm-none-eabi-ld/-objcopy/-ar for thumbv*-none-eabi*.
set -euo pipefail
cd "$(dirname "$0")"
host=$(rustc -vV | sed -n 's/^host: //p')
triple=${1:-$host}
shift || true
case $triple in
    "$host") cross=(); built=target/release/libstructformer.a; tools=("${LD:-ld}" "${OBJCOPY:-objcopy}" "${AR:-ar}") ;;
    thumbv*-none-eabi*) cross=(--target "$triple"); built=target/$triple/release/libstructformer.a
        tools=("${LD:-arm-none-eabi-ld}" "${OBJCOPY:-arm-none-eabi-objcopy}" "${AR:-arm-none-eabi-ar}") ;;
    *) cross=(--target "$triple"); built=target/$triple/release/libstructformer.a
        tools=("${LD:?set LD, OBJCOPY and AR to $triple binutils}" "${OBJCOPY:?set OBJCOPY}" "${AR:?set AR}") ;;
esac
ld=${tools[0]} objcopy=${tools[1]} ar=${tools[2]}
cargo build --release --locked "${cross[@]}" "$@"
out=target/dist/$triple
mkdir -p "$out"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
ours=$("$ar" t "$built" | grep '^structformer-')
[[ $(wc -w <<<"$ours") == 1 ]] || { echo "expected one structformer object in $built, found: $ours" >&2; exit 1; }
(cd "$work" && "$ar" x "$OLDPWD/$built" "$ours")
# the sf_ functions the header declares are the ones kept global
grep -oE '\bsf_[a-z_0-9]+\(' include/structformer.h | tr -d '(' | sort -u >"$work/keep.txt"
# the archive after our object: only the members our object needs are linked in
"$ld" -r -o "$work/combined.o" "$work/$ours" "$built"
# .llvmbc/.llvmcmd: LLVM bitcode that compiler_builtins' objects embed; no C linker needs it,
# and binutils' LLVMgold plugin (LLVM 14) aborts on it when it indexes the archive
"$objcopy" --keep-global-symbols="$work/keep.txt" --strip-debug --remove-section=.llvmbc --remove-section=.llvmcmd "$work/combined.o" "$work/structformer.o"
rm -f "$out/libstructformer.a"
"$ar" rcsD "$out/libstructformer.a" "$work/structformer.o"
echo "$out/libstructformer.a"
