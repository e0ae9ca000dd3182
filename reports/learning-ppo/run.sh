#!/usr/bin/env bash
# Issue 21 §3, PPO as PPO: independent PPO (one network per EV) and shared-policy PPO (DPPO's
# one network, every agent uploading) with several epochs and minibatches per iteration, so the
# probability ratio moves away from 1 and the clip binds; the same data per iteration, seeds 0-2,
# the same iterations as reports/learning-bound/, under the defaults. metrics.csv of each run
# logs clip_fraction and approx_kl per iteration. The one-step variants stay in
# reports/learning-bound/ under their own names (ppo, dppo).
#   reports/learning-ppo/run.sh [ITERATIONS] [EPOCHS] [MINIBATCHES] [ACTOR_LR]
#   (default 800 4 4 and the scenario's train.actor_lr; the README says which one was chosen)
# Resumable, as reports/learning/train_runs.sh, whose report step evaluates December.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
ITER=${1:-800}
EPOCHS=${2:-4}
MINIBATCHES=${3:-4}
LR=${4:-}
TAG="e${EPOCHS}m${MINIBATCHES}${LR:+lr$LR}"
ALGOS="ppo dppo" reports/learning/train_runs.sh "$ITER" "runs/learning-ppo/$TAG" \
  "reports/learning-ppo/$TAG" "train.epochs=$EPOCHS" "train.minibatches=$MINIBATCHES" \
  ${LR:+"train.actor_lr=$LR"}
