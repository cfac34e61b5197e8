#!/usr/bin/env bash
# Fine-tunes the shipped pose network on the simulator's dinner cutlery and writes the result as
# models/default.sfw, with its conformance cases. This is how the shipped default was made from
# the one before it (CPU, one thread for training; docs/training.md, "Fine-tuning on the
# cutlery").
# Needs the PyTorch venv (bash reference/setup.sh).
#   DATA=target/data40 OUT=target/ft40 bash scripts/finetune_cutlery.sh
# Steps:
# 1. data: 3000 scenes of every structure and 1200 more table settings (training dimensions),
#    combined: 3900 training scenes and 300 validation scenes (about 7 minutes on 2 cores);
# 2. both networks back from models/default.sfw as original-layout model directories
#    (`from_sfw`: the dequantised int8 weights, each folded BatchNorm an identity);
# 3. the pose network: 10 epochs (cosine from lr 1e-4), the shipped stages' loss with the
#    objects' positions weighted 30x instead of 3x (at 3x the network puts fork, knife and
#    spoon at the mean of their places), BatchNorm frozen, one thread, about 13 minutes; its
#    last epoch is kept;
# 4. the selection network as exported (a fine-tune on the same data changed nothing: 0.902 of
#    400 novel-object scenes right against 0.905), the pose network as trained, to int8;
# 5. the pose cases of tests/golden/default_cases/ recomputed by the reference on the same
#    scenes, and the int8 emulation's cases of tests/golden/default_int8_cases/.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PY=${STRUCTFORMER_VENV:-$HOME/.venvs/structformer}/bin/python
DATA=$(realpath -m "${DATA:-target/data40}")
OUT=$(realpath -m "${OUT:-target/ft40}")
mkdir -p "$OUT"
cargo build --release -p firmware-sim -p weights-tool
SIM=$ROOT/target/release/firmware-sim
WT=$ROOT/target/release/weights-tool

# 1. data
[ -f "$DATA-all/manifest.json" ] || "$SIM" gen-data --structure all --scenes 3000 --seed 2041 \
    --val-frac 0.1 --test-frac 0 --out "$DATA-all"
[ -f "$DATA-dinner/manifest.json" ] || "$SIM" gen-data --structure dinner --scenes 1200 --seed 2042 \
    --val-frac 0 --test-frac 0 --out "$DATA-dinner"
[ -f "$DATA/manifest.json" ] || python3 scripts/combine_data.py "$DATA" "$DATA-all" "$DATA-dinner"

# 2. the networks of the default before this fine-tune (blob e859914 in git) as model directories
[ -f "$OUT/before.sfw" ] || git cat-file blob e859914a23ce22459568243c09b28d40c9fe81f4 > "$OUT/before.sfw"
[ -d "$OUT/export/pose" ] || (cd reference && "$PY" -m structformer_ref.from_sfw "$OUT/before.sfw" --out "$OUT/export")

# 3. the pose fine-tune; model.tar of its last epoch
(cd reference && "$PY" -m structformer_ref.train --kind pose --out "$OUT/pose" --layers 4 --hidden 512 \
    --data "$DATA" --num-pts 512 --warmup 0 --batch-size 32 --threads 1 --lr 1e-4 --epochs 10 --lr-restart 10 \
    --pos-weight 30 --struct-pos-weight 1 --sym-loss --asym-rot-weight 3 --freeze-bn \
    --init-from "$OUT/export/pose") > "$OUT/pose.log" 2>&1
(cd reference && "$PY" -m structformer_ref.last_epoch "$OUT/pose" "$OUT/pose_last")

# 4. one int8 file with both networks
"$WT" convert "$OUT/export/selection" "$OUT/pose_last" --explicit-comparators --quant int8 -o models/default.sfw

# 5. conformance cases
(cd reference && "$PY" -m structformer_ref.cases_from_data --pose-dir "$OUT/pose_last" \
    --refresh-pose "$ROOT/tests/golden/default_cases")
(cd reference && "$PY" -m structformer_ref.int8_golden --sfw "$ROOT/models/default.sfw" \
    --cases "$ROOT/tests/golden/default_cases" --out "$ROOT/tests/golden/default_int8_cases" --no-linear)
"$WT" conform models/default.sfw tests/golden/default_cases/*.safetensors --tol 0.05
