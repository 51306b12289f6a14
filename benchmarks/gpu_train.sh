#!/usr/bin/env bash
# Train the CPU-default network on one CUDA GPU in about seven minutes, from a fresh checkout
# with the README's install done (the venv active, or its bin/ on PATH):
#
#     benchmarks/gpu_train.sh            # tabletop, into runs/gpu-tabletop/
#     benchmarks/gpu_train.sh shelf      # shelf,    into runs/gpu-shelf/
#
# Stages, each under its own time limit (the limits add up to 10 minutes), each skipped or
# continued on a rerun:
#   generate-train  stow generate --workers 15 (one pool, one folder: no shards to copy together)
#   generate-test   the held-out set: unseen test objects and another seed
#   train           configs/cpu-SCENE.yaml at batch 16 with AMP (--resume continues a killed run);
#                   past its limit the newest checkpoint stands in for the weights, and a rerun
#                   trains on from it
#   track, eval     stow track --data on the held-out set, stow eval; prints video AP50
# OUT (runs/gpu-SCENE) ends with weights.safetensors (under 16 MiB), train/log.csv and val.csv
# (every loss term), logs/STAGE.log (each stage's output), timings.tsv (stage, seconds, exit
# status), eval.json and results/results.json. Delete a stage's output to redo it.
#
# Wall-time estimate for the defaults on 1 H100 and 16 cores, from CPU figures (no GPU was at
# hand to time it): generation at 7-8 frames/s per worker (docs/benchmarks.md) gives about
# 100 frames/s with 15 workers, so the 9,000 training frames (600 tabletop sequences of 15, or
# 1,800 shelf ones of 5) take ~100 s and the test set ~15 s.
# Training: a 320x240 sample loads in 40-75 ms on one core, so 12 loader workers fill a batch of
# 16 in 55-100 ms; the 4.1M-parameter network's step is bound by per-frame matching rather than
# the GPU, assumed 0.15-0.2 s, so 1,200 iterations take ~180-240 s, ~250 s with start-up,
# held-out losses and checkpoints. Tracking 50 sequences and scoring them: ~35 s. In all about
# 400 s (7 minutes); the stage limits stop it at about 600 s whatever the machine.
#
# Every size can be set from the environment (the test runs this on CPU at a tiny size):
#   STOW_SCENE (or the first argument), STOW_OUT, STOW_TRAIN_SEQUENCES, STOW_TEST_SEQUENCES,
#   STOW_FRAMES (per generated sequence), STOW_SIZE (generation and training, WxH),
#   STOW_GENERATE_WORKERS, STOW_ITERATIONS, STOW_BATCH, STOW_LR, STOW_LOADER_WORKERS,
#   STOW_OVERRIDES (more key=value config overrides, space-separated, applied last),
#   STOW_GENERATE_SECONDS, STOW_TEST_SECONDS, STOW_TRAIN_SECONDS, STOW_TRACK_SECONDS,
#   STOW_EVAL_SECONDS (the stage limits).
# The learning rate is 2e-4, twice the CPU run's 1e-4 at batch 1 and under the square-root rule's
# 4e-4 for 16x the batch; warm-up takes the first 1/12 of the iterations (the CPU configs' 1/40
# is short for the higher rate) and the rate drops x0.1 at 7/8 of them, as in the CPU configs.
set -euo pipefail

SCENE=${1:-${STOW_SCENE:-tabletop}}
case $SCENE in
  tabletop) frames=15 train_sequences=600 test_sequences=50 ;;
  shelf) frames=5 train_sequences=1800 test_sequences=100 ;;
  *) echo "gpu_train.sh: the scene must be tabletop or shelf, not '$SCENE'" >&2; exit 2 ;;
esac
OUT=${STOW_OUT:-runs/gpu-$SCENE}
TRAIN_SEQUENCES=${STOW_TRAIN_SEQUENCES:-$train_sequences}
TEST_SEQUENCES=${STOW_TEST_SEQUENCES:-$test_sequences}
FRAMES=${STOW_FRAMES:-$frames}
SIZE=${STOW_SIZE:-320x240}
GENERATE_WORKERS=${STOW_GENERATE_WORKERS:-15}
ITERATIONS=${STOW_ITERATIONS:-1200}
BATCH=${STOW_BATCH:-16}
LR=${STOW_LR:-2e-4}
LOADER_WORKERS=${STOW_LOADER_WORKERS:-12}
read -ra OVERRIDES <<< "${STOW_OVERRIDES:-}"
MAX_WEIGHTS_BYTES=$((16 * 1024 * 1024))

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
if ! STOW=$(command -v stow); then
  echo "gpu_train.sh: stow is not on PATH; activate the venv (source .venv/bin/activate)" >&2
  exit 2
fi
PYTHON=$(dirname "$STOW")/python
mkdir -p "$OUT/logs"

# stage NAME SECONDS COMMAND...: run COMMAND under a time limit, its output shown and kept in
# logs/NAME.log; returns the command's status (124 past the limit).
stage() {
  local name=$1 limit=$2 start=$SECONDS status=0
  shift 2
  echo "== $name (limit ${limit} s): $*"
  timeout --kill-after=20 "$limit" "$@" 2>&1 | tee "$OUT/logs/$name.log" || status=$?
  printf '%s\t%s\t%s\n' "$name" $((SECONDS - start)) "$status" >> "$OUT/timings.tsv"
  if [ "$status" = 124 ]; then
    echo "== $name: stopped at its ${limit} s limit; finished work is kept, rerun to continue"
  elif [ "$status" != 0 ]; then
    echo "== $name: failed with status $status (output in $OUT/logs/$name.log)"
  fi
  return "$status"
}

# fresh TARGET SOURCE: TARGET exists and is newer than SOURCE.
fresh() { [ -e "$1" ] && [ "$1" -nt "$2" ]; }

echo "== stow GPU recipe: $SCENE into $OUT on $("$PYTHON" -c 'import torch; print(torch.cuda.get_device_name() if torch.cuda.is_available() else "CPU (no CUDA GPU: AMP off)")')"

stage generate-train "${STOW_GENERATE_SECONDS:-170}" "$STOW" generate --scene "$SCENE" --split train \
  --sequences "$TRAIN_SEQUENCES" --frames "$FRAMES" --size "$SIZE" --seed 0 --workers "$GENERATE_WORKERS" \
  --out "$OUT/data/train"
stage generate-test "${STOW_TEST_SECONDS:-50}" "$STOW" generate --scene "$SCENE" --split test \
  --sequences "$TEST_SEQUENCES" --frames "$FRAMES" --size "$SIZE" --seed 1 --workers "$GENERATE_WORKERS" \
  --out "$OUT/data/test"

RUN=$OUT/train
WEIGHTS=$OUT/weights.safetensors
if [ -e "$RUN/weights.safetensors" ]; then
  echo "== train: done before ($RUN/weights.safetensors)"
else
  status=0
  stage train "${STOW_TRAIN_SECONDS:-280}" "$STOW" train --config "$ROOT/configs/cpu-$SCENE.yaml" --resume \
    --data "$OUT/data/train" --out "$RUN" "train.val_data=$OUT/data/test" "train.size=[${SIZE/x/,}]" \
    "train.batch_size=$BATCH" "train.iterations=$ITERATIONS" "train.lr=$LR" "train.warmup_iters=$((ITERATIONS / 12))" \
    "train.lr_steps=[$((ITERATIONS * 7 / 8))]" train.amp=true "train.workers=$LOADER_WORKERS" \
    train.checkpoint_every=100 "train.eval_every=$(( ITERATIONS >= 4 ? ITERATIONS / 4 : ITERATIONS ))" "${OVERRIDES[@]}" \
    || status=$?
  if [ "$status" = 124 ] && [ -e "$RUN/checkpoint.json" ]; then
    checkpoint=$RUN/checkpoints/$("$PYTHON" -c 'import json, sys; print(json.load(open(sys.argv[1]))["weights"])' "$RUN/checkpoint.json")
    echo "== train: the newest checkpoint, $checkpoint, stands in for the weights; rerun to train on"
    cp "$checkpoint" "$WEIGHTS"
  elif [ "$status" != 0 ]; then
    exit 1
  fi
fi
if [ -e "$RUN/weights.safetensors" ] && ! fresh "$WEIGHTS" "$RUN/weights.safetensors"; then
  cp "$RUN/weights.safetensors" "$WEIGHTS"
fi
bytes=$(stat -c %s "$WEIGHTS")
if [ "$bytes" -ge "$MAX_WEIGHTS_BYTES" ]; then
  echo "gpu_train.sh: $WEIGHTS is $bytes bytes, over the 16 MiB limit for a shipped weights file; choose a smaller network" >&2
  exit 1
fi

if fresh "$OUT/results/results.json" "$WEIGHTS"; then
  echo "== track: done before ($OUT/results/results.json)"
else
  stage track "${STOW_TRACK_SECONDS:-50}" "$STOW" track --weights "$WEIGHTS" --data "$OUT/data/test" \
    --out "$OUT/results" --quiet
fi
if fresh "$OUT/eval.json" "$OUT/results/results.json"; then
  echo "== eval: done before ($OUT/eval.json)"
else
  stage eval "${STOW_EVAL_SECONDS:-50}" bash -c '"$0" eval --gt "$1" --results "$2" --json > "$3.tmp" && mv "$3.tmp" "$3"' \
    "$STOW" "$OUT/data/test/annotations.json" "$OUT/results/results.json" "$OUT/eval.json"
fi

"$PYTHON" - "$OUT/eval.json" "$WEIGHTS" <<'EOF'
import json
import sys

from stow.eval.evaluate import format_table, percent
from stow.weights import read_metadata

metrics = json.load(open(sys.argv[1]))
print(format_table(metrics))
print(f"video AP50 {percent(metrics['video']['AP50'])} on the held-out set, weights {sys.argv[2]} "
      f"(iteration {read_metadata(sys.argv[2]).get('iteration', '?')})")
EOF
echo "== done in $SECONDS s (stage times: $OUT/timings.tsv)"
