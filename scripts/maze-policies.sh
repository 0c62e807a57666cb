#!/usr/bin/env bash
# The PointMaze tables (paper Tables I-II, issue 14): demonstrations with walls that stop the
# ball (rail's default), Diffusion Policy, classifier-guided diffusion and ACT trained on them,
# then every method with and without the RAIL filter over SEEDS x EPISODES, and the table
# (mean +- population std over the seeds) printed as Markdown.
#
# Long: the trainings take about an hour of the 2 cores, the evaluations more. Everything is
# resumable: a dataset, a finished training or an evaluation already in WORK_DIR is kept
# (an interrupted training continues with --resume).
#
# Usage: scripts/maze-policies.sh [WORK_DIR]
#   MAZES="medium large" POLICIES="diffusion guided act" SEEDS="1 2 3" EPISODES=100
#   DP_STEPS=6000 ACT_STEPS=4000 FRAMES=300000 TRAIN_JOBS=2 (trainings at once) RAIL=binary
set -euo pipefail
W=${1:-runs/maze}
MAZES=${MAZES:-medium large}
POLICIES=${POLICIES:-diffusion guided act}
SEEDS=${SEEDS:-1 2 3}
EPISODES=${EPISODES:-100}
DP_STEPS=${DP_STEPS:-6000}
ACT_STEPS=${ACT_STEPS:-4000}
FRAMES=${FRAMES:-300000}
TRAIN_JOBS=${TRAIN_JOBS:-2}
mkdir -p "$W"
# RAIL=PATH runs that binary (one built apart, so a rebuild of the tree cannot change it midway).
if [ -z "${RAIL:-}" ]; then
  cargo build --release -p rail-cli
  RAIL=target/release/rail
fi
R=$RAIL

# A training is run, resumed where its train_state is, or left alone once its saved step has
# reached STEPS; its log goes to OUT.log.
train() { # out steps args...
  local out=$1 steps=$2
  shift 2
  local st="$out/train_state/state.json" resume=()
  if [ -f "$st" ]; then
    [ "$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["step"])' "$st")" -ge "$steps" ] && return
    resume=(--resume)
  elif [ -f "$out/config.json" ]; then
    return
  fi
  $R train "$@" --steps "$steps" --out "$out" "${resume[@]}" >"$out.log" 2>&1
}

for m in $MAZES; do
  [ -f "$W/ds-$m/meta/info.json" ] || $R data maze --maze "$m" --steps "$FRAMES" --seed 0 --out "$W/ds-$m"
done

# Diffusion Policy: U-Net 64/128, batch 64, lr 5e-4 (cosine, 500 warm-up); ACT: width 64,
# 2 encoder + 2 CVAE layers, lr 2e-4. TRAIN_JOBS trainings at a time.
jobs_run=0
for m in $MAZES; do
  for p in $POLICIES; do
    case $p in
      diffusion) train "$W/dp-$m" "$DP_STEPS" --policy diffusion --dataset "$W/ds-$m" \
                   --batch 64 --lr 5e-4 --seed 0 --save-every 500 & ;;
      act) train "$W/act-$m" "$ACT_STEPS" --policy act --dataset "$W/ds-$m" --batch 64 \
             --lr 2e-4 --dim-model 64 --act-layers 2 --seed 0 --save-every 500 & ;;
      *) continue ;;
    esac
    jobs_run=$((jobs_run + 1))
    if [ "$jobs_run" -ge "$TRAIN_JOBS" ]; then wait -n; jobs_run=$((jobs_run - 1)); fi
  done
done
wait
# Guided: a noisy-input safety classifier on plans of the DP above, labelled by the monitor.
for m in $MAZES; do
  case " $POLICIES " in *" guided "*)
    train "$W/guided-$m" 3000 --policy guided --base "$W/dp-$m" --dataset "$W/ds-$m" \
      --plans 20000 --scale 1 --seed 0 ;;
  esac
done

run_eval() { # file args...
  local f=$1
  shift
  [ -f "$f" ] && return
  $R maze eval "$@" --out "$f.part" --force | tail -1
  mv "$f.part" "$f"
}
for m in $MAZES; do
  for s in $SEEDS; do
    run_eval "$W/eval-$m-expert-none-$s.json" --maze "$m" --policy expert --filter none --episodes "$EPISODES" --seed "$s"
    run_eval "$W/eval-$m-backup-none-$s.json" --maze "$m" --policy backup --filter none --episodes "$EPISODES" --seed "$s"
    run_eval "$W/eval-$m-expert-rail-$s.json" --maze "$m" --policy expert --filter rail --episodes "$EPISODES" --seed "$s"
    for p in $POLICIES; do
      ck="$W/dp-$m"; [ "$p" = guided ] && ck="$W/guided-$m"; [ "$p" = act ] && ck="$W/act-$m"
      for f in none rail; do
        run_eval "$W/eval-$m-$p-$f-$s.json" --maze "$m" --policy "$p" --checkpoint "$ck" --filter "$f" \
          --episodes "$EPISODES" --seed "$s"
      done
    done
  done
done

python3 - "$W" "$MAZES" "$SEEDS" <<'EOF'
import json, os, statistics, sys
w, mazes, seeds = sys.argv[1], sys.argv[2].split(), sys.argv[3].split()
names = {"expert": "expert (noise 0.5)", "backup": "backup planner alone", "diffusion": "Diffusion Policy",
         "guided": "guided diffusion", "act": "ACT"}
print("| maze | method | seeds | Succ % | Col % | paper Col % | SSucc % | paper SSucc % | Horizon | interventions/ep | filter step us (median) |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
def ms(xs, digits):
    if not xs:
        return "-"
    return f"{statistics.mean(xs):.{digits}f} +- {statistics.pstdev(xs):.{digits}f}"
for m in mazes:
    for p in ["expert", "backup", "diffusion", "guided", "act"]:
        for f in ["none", "rail"]:
            rs = [json.load(open(x)) for s in seeds
                  if os.path.exists(x := f"{w}/eval-{m}-{p}-{f}-{s}.json")]
            if not rs:
                continue
            g = lambda k: [r[k] for r in rs]
            hor = [r["mean_horizon"] for r in rs if r["success_rate"] > 0]
            fs = [r["filter_step_us_median"] for r in rs if r.get("filter_step_us_median") is not None]
            cells = [m, names[p] + (" + RAIL" if f == "rail" else ""), str(len(rs)),
                     ms(g("success_rate"), 1), ms(g("collision_rate"), 2), ms(g("paper_collision_rate"), 2),
                     ms(g("safe_success_rate"), 1), ms(g("paper_safe_success_rate"), 1),
                     f"{statistics.mean(hor):.1f}" if hor else "-",
                     f"{statistics.mean(g('interventions_per_episode')):.1f}",
                     f"{statistics.median(fs):.0f}" if fs else "-"]
            print("| " + " | ".join(cells) + " |")
EOF
