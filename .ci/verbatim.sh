#!/usr/bin/env bash
# Checks that code quoted in the docs is the code CI builds: in each DOC, a line
# `<!-- verbatim: PATH -->` must be followed by a fenced block whose lines equal the file PATH
# (relative to the repository root), and every ```c block must be such a quote, so no C in the
# docs goes unbuilt. Usage: .ci/verbatim.sh DOC...
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
fail=0
for doc in "$@"; do
    # writes block N to $tmp/N.txt and "N PATH" (PATH "-" when unmarked) to $tmp/index, one per ```c
    # or marked block
    rm -f "$tmp"/*.txt "$tmp/index"
    awk -v dir="$tmp" '
        skipping { if (/^```$/) skipping = 0; next }
        /^<!-- verbatim: [^ ]+ -->$/ { path = $3; next }
        !inside && /^```/ {
            lang = substr($0, 4)
            if (path != "" || lang == "c") { n++; inside = 1; out = dir "/" n ".txt"; printf "" > out; print n, (path == "" ? "-" : path) >> (dir "/index") }
            else { skipping = 1 }
            path = ""; next
        }
        inside && /^```$/ { inside = 0; close(out); next }
        inside { print >> out }
        !inside && NF { path = "" }
    ' "$doc"
    [[ -f "$tmp/index" ]] || continue
    while read -r n path; do
        if [[ "$path" == "-" ]]; then
            echo "$doc: C block $n is not a verbatim quote of a file CI builds (precede it by <!-- verbatim: PATH -->)"; fail=1
        elif ! diff -u "$path" "$tmp/$n.txt" >"$tmp/diff"; then
            echo "$doc: the block quoting $path differs from the file:"; head -n 40 "$tmp/diff"; fail=1
        else
            echo "$doc: quotes $path verbatim ($(wc -l <"$path") lines)"
        fi
    done <"$tmp/index"
done
exit $fail
