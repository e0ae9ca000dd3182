#!/usr/bin/env bash
# Issue 21 §6 for every policy trained here: tsodso_experiments.diagnostics of each finished run
# of RUNS (default runs/learning-presence, i.e. reports/learning/train_runs.sh 800
# runs/learning-presence reports/learning-presence) on December, with the oracle beside it on
# 2016-12-07, into diagnostics/<algo>-seed<k>/. A folder that already holds diagnostics.json is
# kept (la-dppo-seed1 was made from policies/la-dppo-ieee33-120ev-presence-seed1.pt, the same
# policy: the README's command).
#   reports/learning-presence/diagnostics.sh [RUNS]
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
RUNS=${1:-runs/learning-presence}
OUT=reports/learning-presence/diagnostics
compgen -G "$RUNS/*/train.json" > /dev/null || {
  echo "diagnostics.sh: $RUNS holds no run folders (*/train.json): train them first (reports/learning/train_runs.sh 800 $RUNS reports/learning-presence)" >&2
  exit 2
}
./scripts/bootstrap >&2
# shellcheck disable=SC1091
source scripts/env.sh
for tj in "$RUNS"/*/train.json; do
  dir=$(dirname "$tj")
  [ -f "$dir/policy.pt" ] || { echo "diagnostics.sh: $dir has not finished; skipped" >&2; continue; }
  name=$(python3 -c "import json,sys; c=json.load(open(sys.argv[1]))['config']; print(f\"{c['algo']}-seed{c['seed']}\")" "$tj")
  [ -f "$OUT/$name/diagnostics.json" ] && { echo "kept: $OUT/$name"; continue; }
  python -m tsodso_experiments.diagnostics --policy "$dir/policy.pt" --days december \
    --day 2016-12-07 --out "$OUT/$name"
done
