#!/usr/bin/env bash
# November's choice of noise.sh and grid.sh: METHODS (scripts/evaluate --policy entries, comma-
# separated) on the 30 November training days at 500 and 700 EVs on the 69-bus feeder
# (OUT/november-<n>ev/), then choose.py's rule into OUT/november.json. Resumable (--resume).
#   reports/learning-69bus/november.sh METHODS OUT
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
[ $# -eq 2 ] || { echo "usage: reports/learning-69bus/november.sh METHODS OUT" >&2; exit 2; }
# shellcheck disable=SC1091
source scripts/env.sh
for n in 500 700; do
  ./scripts/evaluate --scenario config/scenarios/ieee69_train.yaml --split train \
    --days november --set "ev.n_ev=$n" --policy "$1" --out "$2/november-${n}ev" --resume \
    --no-progress
done
python3 reports/learning-69bus/choose.py "$2"
