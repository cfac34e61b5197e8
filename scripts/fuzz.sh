#!/usr/bin/env bash
# A long fuzzing campaign over every target: model loader, model run, runtime inputs,
# checkpoint reader, link (both ends). Every failing input is written to
# tests/fuzz_corpus/<target>/ (commit the ones worth keeping once fixed:
# `cargo test -p structformer-fuzz` replays that folder).
#
# Usage: scripts/fuzz.sh [CPU_MINUTES_TOTAL=30] [SEED=date-based]
# The CPU minutes are split evenly over the five targets; each target stops when it has used
# its share of CPU time (`fuzz --cpu-seconds`), so the campaign's size does not depend on how
# busy the machine is. Environment:
#   FUZZ_PARALLEL=1   run the five targets at once (one process each) instead of one after another
#   FUZZ_WALL=SECONDS also stop each target after this much wall time (default: no limit)
#   FUZZ_NO_BUILD=1   use the fuzz binary already in target/release (e.g. while cargo is busy)
# Everything runs under `nice -n 19`. Exit status 1 if anything failed. A log with per-target
# iterations, wall and CPU time goes to target/fuzz_campaign-SEED.log.
set -euo pipefail
cd "$(dirname "$0")/.."
minutes=${1:-30}
seed=${2:-$(date +%s)}
per_target=$(awk -v m="$minutes" 'BEGIN { printf "%.0f", m * 60 / 5 }')
wall=${FUZZ_WALL:-1e12}
[ "${FUZZ_NO_BUILD:-0}" = 1 ] || cargo build --release -p structformer-fuzz
# run a copy, so that building or testing during the campaign cannot replace the binary
bin=target/fuzz-campaign-bin-$$
cp target/release/fuzz "$bin"
trap 'rm -f "$bin"' EXIT
log=target/fuzz_campaign-$seed.log
echo "fuzz campaign: $minutes CPU minutes, $per_target CPU s per target, seed $seed, started $(date -u +%FT%TZ)" | tee "$log"
one() {
    nice -n 19 "$bin" --target "$1" --cpu-seconds "$per_target" --seconds "$wall" --seed "$seed" \
        --corpus tests/fuzz_corpus --quiet
}
status=0
if [ "${FUZZ_PARALLEL:-0}" = 1 ]; then
    pids=()
    for t in loader model-run inputs checkpoint link; do
        one "$t" >"$log.$t" 2>&1 &
        pids+=($!)
    done
    for p in "${pids[@]}"; do wait "$p" || status=1; done
    for t in loader model-run inputs checkpoint link; do cat "$log.$t" | tee -a "$log"; rm -f "$log.$t"; done
else
    for t in loader model-run inputs checkpoint link; do
        one "$t" | tee -a "$log" || status=1
    done
fi
echo "finished $(date -u +%FT%TZ), status $status" | tee -a "$log"
exit $status
