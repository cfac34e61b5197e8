#!/usr/bin/env bash
# Rebuilds models/default.sfw from scratch: training data, both networks, evaluation, int8
# conversion. This is how the shipped default was made (CPU only, 2 cores, about 90 minutes in
# all). Needs the PyTorch venv (bash reference/setup.sh).
#   DATA=target/data OUT=target/trained BUDGET=52 bash scripts/train_default.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PY=${STRUCTFORMER_VENV:-$HOME/.venvs/structformer}/bin/python
DATA=$(realpath -m "${DATA:-target/data}")
OUT=$(realpath -m "${OUT:-target/trained}")
BUDGET=${BUDGET:-52}   # minutes per network; both train at once, one thread each
mkdir -p "$OUT"

# 1. 8000 scenes: train 6400 / val 800 / test 800 (test: held-out object dimensions)
[ -f "$DATA/manifest.json" ] || cargo run --release -p firmware-sim -- gen-data --structure all \
    --scenes 8000 --seed 2026 --out "$DATA" --num-pts 512 --jobs 2

cd "$ROOT/reference"
# 2. the FPS/kNN grouping cache first, so that the two runs do not race to write it
"$PY" -c "
from structformer_ref.data import SceneSet
for s in ('train', 'val', 'test'):
    SceneSet('$DATA', s, num_pts=512, rgb=False).groups()"
common=(--data "$DATA" --num-pts 512 --warmup 0 --batch-size 32 --lr 2e-4 --epochs 8 --lr-restart 8
        --threads 1 --time-budget-min "$BUDGET")
"$PY" -m structformer_ref.train --kind pose --out "$OUT/pose" --layers 4 --hidden 512 "${common[@]}" > "$OUT/pose.log" 2>&1 &
"$PY" -m structformer_ref.train --kind selection --out "$OUT/selection" --layers 4 --hidden 128 "${common[@]}" > "$OUT/selection.log" 2>&1 &
wait

# 3. Table II and selection F1 on the test split (novel objects)
"$PY" -m structformer_ref.evaluate --pose "$OUT/pose" --selection "$OUT/selection" --data "$DATA" \
    --split test --json "$OUT/eval_test.json" --markdown "$OUT/eval_test.md"

# 4. one int8 file with both networks (explicit comparator tokens, as in the data)
cd "$ROOT"
cargo run --release -p weights-tool -- convert "$OUT/selection" "$OUT/pose" --explicit-comparators --quant int8 -o models/default.sfw
