#!/usr/bin/env bash
# Ship a weights file of the recipe (benchmarks/shipped_recipe.sh) as the registry's file for a scene
# and modality: choose its tracker thresholds on the scene's validation set (seed 200, generated
# when missing; never the test set), write that copy into src/stow/pretrained/, then score it on
# the recipe's 50 held-out test sequences (seed 100) and draw one tracked test sequence.
#
#   benchmarks/ship_weights.sh ~/stow-runs/shipped/tabletop-rgb/weights/0012000.safetensors tabletop rgb
#
# The figures go to docs/results/SCENE-MOD-scores.txt and the picture to docs/images/SCENE-MOD-tracked.png;
# the file's model card in docs/weights.md and its floor in MIN_VIDEO_AP50 are then updated by hand.
# Environment: STOW_DATA (default ~/stow-data), STOW_WORKERS (generation processes, default 1).
set -euo pipefail
weights=${1:?usage: ship_weights.sh WEIGHTS tabletop|shelf rgb|rgbd}
scene=${2:?usage: ship_weights.sh WEIGHTS tabletop|shelf rgb|rgbd}
modality=${3:?usage: ship_weights.sh WEIGHTS tabletop|shelf rgb|rgbd}
case $scene in tabletop) frames=15 ;; shelf) frames=5 ;; *) echo "scene must be tabletop or shelf" >&2; exit 2 ;; esac
case $modality in rgb|rgbd) ;; *) echo "modality must be rgb or rgbd" >&2; exit 2 ;; esac
data=${STOW_DATA:-$HOME/stow-data}
here=$(cd "$(dirname "$0")/.." && pwd)
val_sequences=50
val=$data/$scene-val-realistic-seed200-$val_sequences
test=$data/$scene-test-realistic-seed100-50
[ -f "$test/annotations.json" ] || { echo "$test is missing: run benchmarks/shipped_recipe.sh $scene $modality first" >&2; exit 2; }

stow generate --scene "$scene" --split test --sequences $val_sequences --frames $frames --size 320x240 --seed 200 \
  --out "$val" --workers "${STOW_WORKERS:-1}"
shipped=$here/src/stow/pretrained/$scene-$modality.safetensors
python "$here/benchmarks/tune_tracker.py" --weights "$weights" --data "$val" --write "$shipped" \
  | tee "$here/docs/results/$scene-$modality-tuning.txt"
python "$here/benchmarks/evaluate_weights.py" --weights "$shipped" --data "$test" \
  --sheet "$here/docs/images/$scene-$modality-tracked.png" | tee "$here/docs/results/$scene-$modality-scores.txt"
