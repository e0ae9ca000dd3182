#!/usr/bin/env bash
# November's choice of noise.sh, grid.sh and narrow.sh: METHODS (scripts/evaluate --policy
# entries, comma-separated) on the 30 November training days at 500 and 700 EVs on the 69-bus
# feeder (OUT/november-<n>ev/), then choose.py's rule into OUT/november.json. Resumable
# (--resume). The two sizes run side by side (PARALLEL=1: one after the other).
#   reports/learning-69bus/november.sh METHODS OUT
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
[ $# -eq 2 ] || { echo "usage: reports/learning-69bus/november.sh METHODS OUT" >&2; exit 2; }
# shellcheck disable=SC1091
source scripts/env.sh
size() {
  ./scripts/evaluate --scenario config/scenarios/ieee69_train.yaml --split train \
    --days november --set "ev.n_ev=$1" --policy "$2" --out "$3/november-$1ev" --resume \
    --no-progress
}
if [ "${PARALLEL:-2}" -ge 2 ]; then
  size 500 "$1" "$2" & a=$!
  size 700 "$1" "$2" & b=$!
  wait $a && wait $b
else
  size 500 "$1" "$2" && size 700 "$1" "$2"
fi
python3 reports/learning-69bus/choose.py "$2"
