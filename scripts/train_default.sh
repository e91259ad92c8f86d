#!/usr/bin/env bash
# Reproduce the shipped default network idol_core/assets/models/tiny.safetensors on a CPU
# (docs/TRAINING.md): fetch LPIPS, render the runner dataset, train `tiny`, evaluate, export.
#
#   scripts/train_default.sh            (from the repository root; ~2-3 h on 2 busy cores)
#
# Environment: PY (python, default .venv/bin/python), DATA (dataset folder), RUN (run folder),
# STEPS (training steps, default 1500). Every stage resumes where it stopped when rerun.
set -euo pipefail
PY=${PY:-.venv/bin/python}
DATA=${DATA:-data/runner_160x224}
RUN=${RUN:-runs/tiny_default}
STEPS=${STEPS:-1500}
export OMP_NUM_THREADS=1  # one intra-op thread: fastest on a shared CPU (docs/TRAINING.md)

$PY scripts/fetch_lpips.py
# 120 subjects (index-ordered split: 108 train, 2 val, 10 test), 24 ring views at 160x224
$PY -m idol_blender.runner dataset --out "$DATA" --num-subjects 120 --resolution 160x224 --supersample 1
$PY -m idol_core.train --threads 1 train --config idol_core/train/configs/tiny_default.json \
    --data "$DATA" -o "$RUN" --max-steps "$STEPS" --set optim.decay_steps="$STEPS"
$PY -m idol_core.train --threads 1 eval --data "$DATA" --split test \
    --model baseline --model untrained --model "$RUN/model.safetensors" \
    --views 3,6,9,12,15,18,21 --num-gaussians 50000 --refine-steps 50 -o "$RUN/eval"
$PY -m idol_core.train.export "$RUN/model.safetensors" idol_core/assets/models/tiny.safetensors --run "$RUN"
