#!/usr/bin/env bash
# Evaluate every finished training run of a runs folder (train_runs.sh's RUNS_DIR): its final
# policy (policy.pt, or independent PPO's ppo_policies.pt, which are not kept in reports/) into
# OUT_DIR/<algo>-seed<k>/, the folder layout compare's --learning reads. The runs are those
# python -m tsodso_experiments.finished_runs lists (the others are named on stderr).
#   reports/learning/evaluate_runs.sh RUNS_DIR OUT_DIR [scripts/evaluate ARGS ...]
# e.g. reports/learning/evaluate_runs.sh runs/learning-presence runs/eval --days december --resume
set -euo pipefail
[ $# -ge 2 ] || { echo "usage: evaluate_runs.sh RUNS_DIR OUT_DIR [scripts/evaluate ARGS ...]" >&2; exit 2; }
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
RUNS=$1
OUT=$2
shift 2
"$ROOT/scripts/bootstrap" >&2
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
finished=$(python -m tsodso_experiments.finished_runs "$RUNS")
while IFS=$'\t' read -r name pt <&3; do
  [ -n "$name" ] || continue
  "$ROOT/scripts/evaluate" --policy "$pt" --out "$OUT/$name" "$@"
done 3<<< "$finished"
