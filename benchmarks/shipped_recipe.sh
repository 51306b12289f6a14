#!/usr/bin/env bash
# The recipe of stow's shipped CPU weights, on a 2-core CPU: the scene's realistic training data
# and held-out test set (both resumable), then a long training run of configs/cpu-SCENE.yaml from
# ImageNet (resumable), then its scores on the held-out set.
# Rerun the same command after an interruption: finished data is kept and training continues
# from its newest checkpoint (one every 100 iterations).
#
#   benchmarks/shipped_recipe.sh tabletop rgb     # or: tabletop rgbd | shelf rgb | shelf rgbd
#
# On a machine that lost the run folder, carry the run on from weights it left, e.g. the shipped
# file it produced: STOW_CONTINUE=src/stow/pretrained/tabletop-rgb.safetensors. The whole network
# starts from that file (train.init_weights) and trains the iterations left of the recipe, with
# the learning-rate drop at the same total iteration; only the optimiser's moments start afresh.
# A larger STOW_ITERATIONS carries a file on past its recipe, e.g. an RGB file with depth (the shipped
# shelf RGB-D file: STOW_CONTINUE=RGB-FILE STOW_ITERATIONS=10000 benchmarks/shipped_recipe.sh shelf rgbd).
#
# To start a run from another run's weights instead of ImageNet (the shelf from the tabletop file,
# RGB-D from its RGB sibling: the depth channel's first-layer weights start at zero), set
# STOW_INIT=FILE: the whole recipe is trained from there, in $runs/shipped/SCENE-MOD-init-NAME.
#
# Environment: STOW_DATA (default ~/stow-data), STOW_RUNS (default ~/stow-runs), STOW_WORKERS
# (generation processes, default 2), STOW_ITERATIONS (default 20000 tabletop, 12000 shelf),
# STOW_THREADS (torch threads for training and the final scoring, default 1: one core works, the
# other stays free for generation or a second run, and no thread waits on a busy core), STOW_OVERRIDES
# (more `stow train` overrides, space-separated, e.g. "loss.frame_attention_weight=1"; give such a
# run its own STOW_RUNS, since the run folder's name does not say them).
set -euo pipefail
scene=${1:?usage: shipped_recipe.sh tabletop|shelf rgb|rgbd}
modality=${2:?usage: shipped_recipe.sh tabletop|shelf rgb|rgbd}
case $scene in tabletop) frames=15 ;; shelf) frames=5 ;; *) echo "scene must be tabletop or shelf" >&2; exit 2 ;; esac
case $modality in rgb) channels=3 ;; rgbd) channels=4 ;; *) echo "modality must be rgb or rgbd" >&2; exit 2 ;; esac
data=${STOW_DATA:-$HOME/stow-data}
runs=${STOW_RUNS:-$HOME/stow-runs}
workers=${STOW_WORKERS:-2}
threads=${STOW_THREADS:-1}
if [ "$scene" = tabletop ]; then iterations=${STOW_ITERATIONS:-20000}; else iterations=${STOW_ITERATIONS:-12000}; fi
here=$(cd "$(dirname "$0")/.." && pwd)

train_data=$data/$scene-train-realistic-seed0-1000
test_data=$data/$scene-test-realistic-seed100-50
stow generate --scene "$scene" --split test --sequences 50 --frames $frames --size 320x240 --seed 100 \
  --out "$test_data" --workers "$workers"
stow generate --scene "$scene" --split train --sequences 1000 --frames $frames --size 320x240 --seed 0 \
  --out "$train_data" --workers "$workers"

run=$runs/shipped/$scene-$modality
start=(train.iterations="$iterations" train.lr_steps="[$((iterations * 9 / 10))]")
[ -z "${STOW_CONTINUE:-}" ] || [ -z "${STOW_INIT:-}" ] || { echo "set STOW_CONTINUE or STOW_INIT, not both" >&2; exit 2; }
if [ -n "${STOW_INIT:-}" ]; then
  run=$run-init-$(basename "$STOW_INIT" .safetensors)
  start+=(train.init_weights="$(realpath "$STOW_INIT")")
fi
if [ -n "${STOW_CONTINUE:-}" ]; then
  done=$(python -c "import sys; from stow.weights import read_metadata; m = read_metadata(sys.argv[1]); \
print(m.get('trained_iterations', m.get('iteration', 0)))" "$STOW_CONTINUE")
  left=$((iterations - done)); drop=$((iterations * 9 / 10 - done))
  [ $left -gt 0 ] || { echo "$STOW_CONTINUE has had $done of the recipe's $iterations iterations already" >&2; exit 2; }
  run=$run-from-$done
  start=(train.init_weights="$(realpath "$STOW_CONTINUE")" train.iterations=$left train.lr_steps="[$((drop > 0 ? drop : 0))]"
         train.warmup_iters=100)
fi
OMP_NUM_THREADS=$threads stow train --config "$here/configs/cpu-$scene.yaml" --resume \
  train.data="$train_data" train.val_data="$test_data" train.out="$run" model.in_channels=$channels "${start[@]}" ${STOW_OVERRIDES:-}

OMP_NUM_THREADS=$threads python "$here/benchmarks/evaluate_weights.py" --weights "$run/weights.safetensors" --data "$test_data" \
  --sheet "$run/tracked.png" | tee "$run/scores.txt"
