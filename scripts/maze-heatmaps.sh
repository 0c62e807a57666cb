#!/usr/bin/env bash
# The paper's Fig. 4 (right): where the RAIL filter intervenes, for an early and a late
# checkpoint of the same Diffusion Policy run on the medium maze (issue 14). One training run
# (`--keep-checkpoints`, every EARLY steps), and its checkpoints at step EARLY and at the end
# drive the filtered ball for EPISODES episodes each: `maze plot` draws interventions.svg,
# `maze eval` writes the report. Everything is skipped where its output exists; a training cut
# short continues with --resume.
#
#   scripts/maze-heatmaps.sh [WORK_DIR]     (defaults: runs/heatmaps, EARLY=50, STEPS=2000,
#                                            EPISODES=50, SEED=1)
#
# About 15 minutes of training on a free core, then a minute or two per evaluation.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
cd "$ROOT"
W=${1:-runs/heatmaps}
EARLY=${EARLY:-50}
STEPS=${STEPS:-2000}
EPISODES=${EPISODES:-50}
SEED=${SEED:-1}
mkdir -p "$W"
cargo build --release -p rail-cli
R=target/release/rail
[ -f "$W/data/meta/info.json" ] || $R data maze --maze medium --steps 300000 --seed 0 --out "$W/data"
args=(--policy diffusion --dataset "$W/data" --out "$W/dp" --steps "$STEPS" --batch 64 --lr 5e-4 --seed 0
  --save-every "$EARLY" --keep-checkpoints)
if [ ! -f "$W/dp/config.json" ]; then
  $R train "${args[@]}"
elif [ "$(jq '.step' "$W/dp/train_state/state.json")" -lt "$STEPS" ]; then
  $R train "${args[@]}" --resume
fi
early="$W/dp/checkpoints/$(printf %06d "$EARLY")"
for ck in "$early" "$W/dp"; do
  label=$([ "$ck" = "$early" ] && echo "step-$EARLY" || echo "step-$STEPS")
  [ -f "$W/$label/interventions.svg" ] || $R maze plot --maze medium --policy diffusion --checkpoint "$ck" \
      --filter rail --seed "$SEED" --heatmap-episodes "$EPISODES" --out-dir "$W/$label"
  [ -f "$W/eval-$label.json" ] || $R maze eval --maze medium --policy diffusion --checkpoint "$ck" \
      --filter rail --episodes "$EPISODES" --seed "$SEED" --out "$W/eval-$label.json" | tail -2
done
echo "heatmaps: $W/step-$EARLY/interventions.svg and $W/step-$STEPS/interventions.svg"
