#!/usr/bin/env bash
# Rebuilds models/default.sfw from scratch: training data, both networks, evaluation, int8
# conversion. This is how the shipped default was made (CPU only, 2 cores, about 2.5 hours in
# all). Needs the PyTorch venv (bash reference/setup.sh). One difference from the shipped run:
# its pose stages 1 and 2 were trained on gen-data format v1 (rotation labels not yet canonical
# modulo object symmetry), stage 3 on v2; from scratch all three see v2 labels.
#   DATA=target/data OUT=target/trained BUDGET=52 bash scripts/train_default.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PY=${STRUCTFORMER_VENV:-$HOME/.venvs/structformer}/bin/python
DATA=$(realpath -m "${DATA:-target/data}")
OUT=$(realpath -m "${OUT:-target/trained}")
BUDGET=${BUDGET:-52}   # minutes per network; both train at once, one thread each
mkdir -p "$OUT"

# last_epoch_dir SRC DST: a model directory whose model.tar is SRC's LAST epoch (last.tar, in
# the original layout) instead of its best-by-validation one
last_epoch_dir() {
  "$PY" - "$1" "$2" <<'PY'
import os, shutil, sys, torch
src, dst = sys.argv[1], sys.argv[2]
os.makedirs(dst, exist_ok=True)
ck = torch.load(os.path.join(src, "last.tar"), map_location="cpu", weights_only=False)
torch.save({k: ck[k] for k in ("epoch", "model_state_dict", "optimizer_state_dict", "scheduler_state_dict")},
           os.path.join(dst, "model.tar"))
for f in ("config.yaml", "type_vocabs.json", "log.csv", "train_args.json"):
    shutil.copy(os.path.join(src, f), dst)
PY
}

# 1. 8000 scenes: train 6400 / val 800 / test 800 (test: held-out object dimensions)
[ -f "$DATA/manifest.json" ] || cargo run --release -p firmware-sim -- gen-data --structure all \
    --scenes 8000 --seed 2026 --out "$DATA" --num-pts 512 --jobs 2

cd "$ROOT/reference"
# 2. the FPS/kNN grouping cache first, so that the two runs do not race to write it
"$PY" -c "
from structformer_ref.data import SceneSet
for s in ('train', 'val', 'test'):
    SceneSet('$DATA', s, num_pts=512, rgb=False).groups()"
common=(--data "$DATA" --num-pts 512 --warmup 0 --batch-size 32 --lr 2e-4 --threads 1)
# selection: 8 epochs (cosine over 8), about 45 minutes
"$PY" -m structformer_ref.train --kind selection --out "$OUT/selection" --layers 4 --hidden 128 "${common[@]}" \
    --epochs 8 --lr-restart 8 --time-budget-min 45 > "$OUT/selection.log" 2>&1 &
# pose, stage 1: the original loss; stopped after 4 epochs (the loss, dominated by the
# rotation term, had flattened); model.tar keeps the best by validation loss
"$PY" -m structformer_ref.train --kind pose --out "$OUT/pose_stage1" --layers 4 --hidden 512 "${common[@]}" \
    --epochs 4 --lr-restart 8 > "$OUT/pose_stage1.log" 2>&1
# pose, stage 2: position MSE weighted 20x (in metres it is ~20x below the rotation term,
# whose labels are ambiguous for symmetric objects), 4 epochs (cosine over 4)
"$PY" -m structformer_ref.train --kind pose --out "$OUT/pose_stage2" --layers 4 --hidden 512 "${common[@]}" \
    --epochs 4 --lr-restart 4 --pos-weight 20 --init-from "$OUT/pose_stage1" > "$OUT/pose_stage2.log" 2>&1
wait
# pose, stage 3: 12 more epochs (cosine over 12, stopped by a 62-minute budget), from stage 2's
# last epoch; both cores free of the selection run, one thread
last_epoch_dir "$OUT/pose_stage2" "$OUT/pose_stage2_last"
"$PY" -m structformer_ref.train --kind pose --out "$OUT/pose" --layers 4 --hidden 512 "${common[@]}" \
    --epochs 12 --lr-restart 12 --pos-weight 20 --init-from "$OUT/pose_stage2_last" --time-budget-min 62 \
    > "$OUT/pose.log" 2>&1
# the shipped pose model is the LAST epoch (the validation loss is dominated by the structure
# position, which the instruction's bins fix only to ~13 cm, so "best" tracks noise): an
# original-layout model.tar from last.tar
last_epoch_dir "$OUT/pose" "$OUT/pose_final"

# 3. Table II and selection F1 on the test split (novel objects)
"$PY" -m structformer_ref.evaluate --pose "$OUT/pose_final" --selection "$OUT/selection" --data "$DATA" \
    --split test --json "$OUT/eval_test.json" --markdown "$OUT/eval_test.md"

# 4. one int8 file with both networks (explicit comparator tokens, as in the data)
cd "$ROOT"
cargo run --release -p weights-tool -- convert "$OUT/selection" "$OUT/pose_final" --explicit-comparators --quant int8 -o models/default.sfw
# 5. real-scene conformance cases for tests/default_model.rs
(cd reference && "$PY" -m structformer_ref.cases_from_data --selection-dir "$OUT/selection" --pose-dir "$OUT/pose_final" \
    --data "$DATA" --split test --per-structure 2 --out "$ROOT/tests/golden/default_cases")
# 6. the simulator, model next to oracle, on novel objects
for p in oracle model; do
  cargo run --release -p firmware-sim -- eval --planner $p --objects test --structure all --episodes 20 --seed 11 --json "$OUT/sim_$p.json"
done
python3 scripts/summarize_eval.py "$OUT/sim_oracle.json" "$OUT/sim_model.json"
