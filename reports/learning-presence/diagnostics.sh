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
./scripts/bootstrap >&2
# shellcheck disable=SC1091
source scripts/env.sh
finished=$(python -m tsodso_experiments.finished_runs "$RUNS")
while IFS=$'\t' read -r name pt <&3; do
  [ -n "$name" ] || continue
  [ -f "$OUT/$name/diagnostics.json" ] && { echo "kept: $OUT/$name"; continue; }
  python -m tsodso_experiments.diagnostics --policy "$pt" --days december --day 2016-12-07 \
    --out "$OUT/$name"
done 3<<< "$finished"
