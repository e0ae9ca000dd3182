#!/usr/bin/env bash
# Evaluate every finished training run of a runs folder (train_runs.sh's RUNS_DIR): its final
# policy (policy.pt, or independent PPO's ppo_policies.pt, which are not kept in reports/) into
# OUT_DIR/<algo>-seed<k>/ as its train.json names it, the folder layout compare's --learning
# reads. Runs not finished are skipped with a line on stderr.
#   reports/learning/evaluate_runs.sh RUNS_DIR OUT_DIR [scripts/evaluate ARGS ...]
# e.g. reports/learning/evaluate_runs.sh runs/learning-presence runs/eval --days december --resume
set -euo pipefail
[ $# -ge 2 ] || { echo "usage: evaluate_runs.sh RUNS_DIR OUT_DIR [scripts/evaluate ARGS ...]" >&2; exit 2; }
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
RUNS=$1
OUT=$2
shift 2
compgen -G "$RUNS/*/train.json" > /dev/null || {
  echo "evaluate_runs.sh: $RUNS holds no run folders (*/train.json): train them first (reports/learning/train_runs.sh) or name the runs folder they are in" >&2
  exit 2
}
for tj in "$RUNS"/*/train.json; do
  dir=$(dirname "$tj")
  pt=$(ls "$dir"/policy.pt "$dir"/ppo_policies.pt 2>/dev/null | head -1 || true)
  [ -n "$pt" ] || { echo "evaluate_runs.sh: $dir has not finished; skipped" >&2; continue; }
  name=$(python3 -c "import json,sys; c=json.load(open(sys.argv[1]))['config']; print(f\"{c['algo']}-seed{c['seed']}\")" "$tj")
  "$ROOT/scripts/evaluate" --policy "$pt" --out "$OUT/$name" "$@"
done
