#!/usr/bin/env bash
# The pick-and-place tables (issues 12, 13): the demonstrator's dataset, a small Diffusion
# Policy (T_p 32) and ACT trained on it with `rail train`, and `rail pickplace eval` of the expert,
# DP with T_a 8 and 16, and ACT, unfiltered, with `--filter rail` and with `--filter
# rail-paper` (the gripper may push the free can uncertified, as in the paper), over SEEDS seeds of
# EPISODES (expert) or LEARNED_EPISODES (DP, ACT) episodes each; prints mean +- std over the
# seeds. Everything is skipped where its output exists; a training cut short continues
# with `--resume` (its train_state/ is kept beside the checkpoint).
#
#   scripts/pickplace-policies.sh [WORK_DIR]    (defaults: runs/pickplace, EPISODES=50 for the
#                                                expert, LEARNED_EPISODES=10, SEEDS=5)
#   CKPT=checkpoints/pickplace scripts/pickplace-policies.sh runs/pp   (evaluate the shipped ones)
#
# Both policies see observation.state and observation.joints (q, qd: 90 numbers). The shipped
# checkpoints (checkpoints/pickplace/README.md) are DP_STEPS=6000 and ACT_STEPS=8000 of these
# runs. Beyond the table: RAIL + DP and ACT with certified resampling (K in RESAMPLE) and RAIL + expert
# in real time (`--realtime`, 20 Hz).
#
# Long on 2 shared cores: training about an hour per policy, and an episode of a learned
# policy that never succeeds runs its 1000 steps (about 2-4 s each).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
cd "$ROOT"
W=${1:-runs/pickplace}
CKPT=${CKPT:-$W}
EPISODES=${EPISODES:-50}
SEEDS=${SEEDS:-5}
LEARNED_EPISODES=${LEARNED_EPISODES:-10}
DP_STEPS=${DP_STEPS:-6000}
ACT_STEPS=${ACT_STEPS:-8000}
RESAMPLE=${RESAMPLE:-1 4 16}
# Learned chunks brought onto the controller's target over BLEND actions (`--blend`; 0: as the
# policy made them, the rows marked "unblended" in the README).
BLEND=${BLEND:-8}
B=""; [ "$BLEND" = 0 ] || B="-blend$BLEND"
mkdir -p "$W" "$CKPT"
scripts/setup-mujoco.sh
export MUJOCO_DYNAMIC_LINK_DIR="$ROOT/.deps/mujoco/lib"
cargo build --release -p rail-cli --features mujoco
R=target/release/rail
[ -f "$W/data/meta/info.json" ] || nice -n 10 $R pickplace data --episodes 200 --seed 0 --out "$W/data"
train() { # policy out steps args...
  local p=$1 out=$2 steps=$3; shift 3
  local done=0
  [ -f "$out/train_state/state.json" ] && done=$(jq '.steps_done // .step // 0' "$out/train_state/state.json" 2>/dev/null || echo 0)
  if [ -f "$out/config.json" ] && [ -d "$out/train_state" ]; then
    [ "$done" -ge "$steps" ] || nice -n 10 $R train --policy "$p" --dataset "$W/data" --out "$out" --steps "$steps" --resume "$@"
  elif [ ! -f "$out/config.json" ]; then
    nice -n 10 $R train --policy "$p" --dataset "$W/data" --out "$out" --steps "$steps" "$@"
  fi
}
# Diffusion Policy: horizon (T_p) 32, 2 observations, U-Net 64/128, batch 64, lr 3e-4 (cosine,
# warm-up 10 %), 10 DDIM steps stored for inference.
train diffusion "$CKPT/diffusion" "$DP_STEPS" --horizon 32 --n-obs-steps 2 --batch 64 --lr 3e-4 \
  --inference-steps 10 --save-every 500 --observation-extra observation.joints --seed 0
# ACT: chunk 32, width 96, 3 layers, batch 64, lr 3e-4.
train act "$CKPT/act" "$ACT_STEPS" --horizon 32 --batch 64 --lr 3e-4 --dim-model 96 --act-layers 3 \
  --save-every 500 --observation-extra observation.joints --seed 0
run() { # name episodes args...
  local name=$1 eps=$2; shift 2
  for s in $(seq 1 "$SEEDS"); do
    [ -f "$W/eval-$name-$s.json" ] || nice -n 10 $R pickplace eval "$@" --episodes "$eps" --seed "$s" \
      --out "$W/eval-$name-$s.json" | tail -1
  done
}
for f in none rail rail-paper; do
  sfx=""; [ "$f" = none ] || sfx="-$f"
  run "expert$sfx" "$EPISODES" --policy expert --filter "$f"
  run "act$B$sfx" "$LEARNED_EPISODES" --policy act --checkpoint "$CKPT/act" --action-steps 8 --filter "$f" --blend "$BLEND"
  run "dp16$B$sfx" "$LEARNED_EPISODES" --policy diffusion --checkpoint "$CKPT/diffusion" --action-steps 16 --filter "$f" \
    --blend "$BLEND"
  run "dp8$B$sfx" "$LEARNED_EPISODES" --policy diffusion --checkpoint "$CKPT/diffusion" --action-steps 8 --filter "$f" \
    --blend "$BLEND"
done
for K in $RESAMPLE; do
  run "dp8$B-rail-resample$K" "$LEARNED_EPISODES" --policy diffusion --checkpoint "$CKPT/diffusion" --action-steps 8 \
    --filter rail --resample "$K" --blend "$BLEND"
  # ACT resamples with latents drawn from its CVAE prior.
  for f in rail rail-paper; do
    run "act$B-$f-resample$K" "$LEARNED_EPISODES" --policy act --checkpoint "$CKPT/act" --action-steps 8 \
      --filter "$f" --resample "$K" --blend "$BLEND"
  done
done
run "expert-rail-realtime" "$LEARNED_EPISODES" --policy expert --filter rail --realtime --threads 4
python3 - "$W" "$RESAMPLE" "$B" "$BLEND" <<'EOF'
import json, statistics, sys, os
w, b = sys.argv[1], sys.argv[3]
bl = f", blend {sys.argv[4]}" if b else ""
print("| Method | episodes x seeds | Succ. (%) | Col. (%) | SSucc. (%) | Horizon | s / episode |")
print("|---|---|---|---|---|---|---|")
rows = [("expert", "Expert (scripted)"), ("dp8" + b, f"DP (T_a 8, DDIM 10{bl})"), ("dp16" + b, f"DP (T_a 16, DDIM 10{bl})"), ("act" + b, f"ACT (T_a 8{bl})")]
extra = [row for k in sys.argv[2].split() for row in [
             (f"dp8{b}-rail-resample{k}", f"RAIL + DP (T_a 8{bl}), certified resampling K = {k}"),
             (f"act{b}-rail-resample{k}", f"RAIL + ACT (T_a 8{bl}), certified resampling K = {k}"),
             (f"act{b}-rail-paper-resample{k}", f"RAIL (paper's can rule) + ACT (T_a 8{bl}), resampling K = {k}")]]
extra.append(("expert-rail-realtime", "RAIL + Expert, real time (20 Hz)"))
for name, label in rows + [(n + "-rail", "RAIL + " + l) for n, l in rows] + [(n + "-rail-paper", "RAIL (paper's can rule) + " + l) for n, l in rows] + extra:
    files = [f"{w}/eval-{name}-{s}.json" for s in range(1, 6) if os.path.exists(f"{w}/eval-{name}-{s}.json")]
    if not files: continue
    rs = [json.load(open(f))["summary"] for f in files]
    def f(k, d):
        v = [r[k] for r in rs]
        sd = statistics.stdev(v) if len(v) > 1 else 0.0
        return f"{statistics.mean(v):.{d}f} +- {sd:.{d}f}"
    print(f"| {label} | {rs[0]['episodes']} x {len(rs)} | {f('success_pct', 1)} | {f('collision_pct', 2)} | {f('safe_success_pct', 1)} | {f('horizon', 1)} | {f('seconds_per_episode', 1)} |")
EOF
