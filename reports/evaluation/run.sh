#!/usr/bin/env bash
# reports/evaluation/: the oracle, ADMM and the rules on the 31 December days, then one table
# and one figure with the trained policies of reports/learning/december:
#   reports/evaluation/run.sh
# Each evaluation goes on with the days it lacks (--resume), so a run cut off is continued.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
./scripts/bootstrap >&2
source scripts/env.sh
OUT=reports/evaluation
./scripts/evaluate --policy oracle,rule:price_following,rule:uncoordinated --days december \
  --out "$OUT/oracle-and-rules" --resume --no-progress
./scripts/evaluate --policy admm --days december --out "$OUT/admm" --resume --no-progress
python -m lapg_trainer.compare --learning reports/learning/december \
  --evaluations "$OUT/oracle-and-rules" "$OUT/admm" --out "$OUT"
for policy in policies/la-dppo-ieee33-120ev-seed0.pt oracle; do
  python -m lapg_trainer.day_figures --policy "$policy" --day 2016-12-07 \
    --out "$OUT/day-2016-12-07-$(basename "$policy" .pt)"
done
