#!/usr/bin/env bash
# A long fuzzing campaign over every target (issue 18): model loader, model run, runtime
# inputs, checkpoint reader, link. Every failing input is written to tests/fuzz_corpus/<target>/
# (commit the ones worth keeping: `cargo test -p structformer-fuzz` replays that folder).
#
# Usage: scripts/fuzz.sh [MINUTES_TOTAL=30] [SEED=date-based]
# The minutes are split evenly over the five targets, run one after another under `nice`.
# Exit status 1 if anything failed. A log with per-target counts goes to target/fuzz_campaign-SEED.log.
set -euo pipefail
cd "$(dirname "$0")/.."
minutes=${1:-30}
seed=${2:-$(date +%s)}
per_target=$(awk -v m="$minutes" 'BEGIN { printf "%.0f", m * 60 / 5 }')
# FUZZ_NO_BUILD=1: use the fuzz binary already in target/release (e.g. while cargo is busy)
[ "${FUZZ_NO_BUILD:-0}" = 1 ] || cargo build --release -p structformer-fuzz
# run a copy, so that building or testing during the campaign cannot replace the binary
bin=target/fuzz-campaign-bin-$$
cp target/release/fuzz "$bin"
trap 'rm -f "$bin"' EXIT
log=target/fuzz_campaign-$seed.log
echo "fuzz campaign: $minutes min, $per_target s per target, seed $seed, started $(date -u +%FT%TZ)" | tee "$log"
status=0
for t in loader model-run inputs checkpoint link; do
  nice -n 10 "$bin" --target "$t" --seconds "$per_target" --seed "$seed" \
    --corpus tests/fuzz_corpus --quiet | tee -a "$log" || status=1
done
echo "finished $(date -u +%FT%TZ), status $status" | tee -a "$log"
exit $status
