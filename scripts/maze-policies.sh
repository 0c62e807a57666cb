#!/usr/bin/env bash
# Trains Diffusion Policy, classifier-guided diffusion and ACT on the medium and large PointMaze
# demonstrations and evaluates each with and without the RAIL filter (issue 4's table).
# Long: about an hour of CPU on 2 cores. Usage: scripts/maze-policies.sh [WORK_DIR]
set -euo pipefail
W=${1:-runs}
mkdir -p "$W"
cargo build --release
R=target/release/rail
EPISODES=${EPISODES:-100}
SEED=${SEED:-1}
for m in medium large; do
  [ -d "$W/ds-$m" ] || $R data maze --maze $m --steps 300000 --seed 0 --out "$W/ds-$m"
  # Diffusion Policy: 6000 steps at batch 64, lr 5e-4 (cosine, 500 warm-up), U-Net 64/128.
  [ -f "$W/dp-$m/config.json" ] || $R train --policy diffusion --dataset "$W/ds-$m" --out "$W/dp-$m" \
      --steps 6000 --batch 64 --lr 5e-4 --seed 0
  # ACT: width 64, 2 encoder + 2 CVAE layers, 4000 steps at batch 64, lr 2e-4.
  [ -f "$W/act-$m/config.json" ] || $R train --policy act --dataset "$W/ds-$m" --out "$W/act-$m" \
      --steps 4000 --batch 64 --lr 2e-4 --dim-model 64 --act-layers 2 --seed 0
  # Guided: a noisy-input safety classifier on plans of the DP above, labelled by the monitor.
  [ -f "$W/guided-$m/config.json" ] || $R train --policy guided --base "$W/dp-$m" --dataset "$W/ds-$m" \
      --out "$W/guided-$m" --plans 20000 --steps 3000 --scale 1 --seed 0
  for p in diffusion guided act; do
    ck="$W/dp-$m"; [ $p = guided ] && ck="$W/guided-$m"; [ $p = act ] && ck="$W/act-$m"
    for f in none rail; do
      $R maze eval --maze $m --policy $p --checkpoint "$ck" --filter $f --episodes "$EPISODES" \
          --seed "$SEED" --out "$W/eval-$m-$p-$f.json" --force | tail -1
    done
  done
done
