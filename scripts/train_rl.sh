#!/usr/bin/env bash
# The shielded-RL comparison: PPO for 100k env steps per run on Static, 8 envs, held-out
# evaluations every 20k steps (20 episodes), seeds 0-2 of unshielded PPO, PPO-Lag and the floor
# shield (early warning, batched) and of the floor shield whose stops turn at least 1 rad/s
# (--stop-turn 1.0: a stopped policy turns away from what it faces instead of pushing on into
# it), seed 0 of the oracle shield and of the floor shield with an intervention penalty of 0.1
# per intervened (in early warning: stopped) step, in two single-threaded lanes (about 13 h on 2
# AVX2 cores). Every run resumes from OUT/<run>/ if interrupted: rerun the script. Then rewrites
# OUT/train_rl.{md,json,png}.
# Usage: bash scripts/train_rl.sh [OUT]   (default out/train_rl; SEEDS="0 1 2" to override)
set -euo pipefail
out=${1:-out/train_rl}
seeds=${SEEDS:-0 1 2}
mkdir -p "$out"
common=(--envs 8 --steps 100000 --eval-every 20000 --eval-episodes 20 --out "$out")
lag=(--shield none --lagrangian --cost-limit 0.05 --lambda-lr 5)
export OMP_NUM_THREADS=1

lane_a() {
  set -e
  for s in $seeds; do
    vunet-gym train-rl --shield floor --mode early_warning --batched --seed "$s" "${common[@]}"
  done
  for s in $seeds; do
    vunet-gym train-rl --shield floor --mode early_warning --batched --stop-turn 1.0 --seed "$s" \
      "${common[@]}"
  done
  vunet-gym train-rl --shield floor --mode early_warning --batched --intervention-penalty 0.1 \
    --seed 0 "${common[@]}"
}

lane_b() {
  set -e
  for s in $seeds; do
    vunet-gym train-rl --shield none --seed "$s" "${common[@]}"
    vunet-gym train-rl "${lag[@]}" --seed "$s" "${common[@]}"
  done
  vunet-gym train-rl --shield oracle --mode early_warning --seed 0 "${common[@]}"
}

source "$(dirname "$0")/lanes.sh"
run_lanes train_rl.sh "$out" lane_a lane_b
vunet-gym train-rl --compare --out "$out"
