#!/usr/bin/env bash
# Table revenue_big under today's defaults (issue 21 §4's refresh): the shipped default policy
# (policies/la-dppo-ieee33-120ev-guarded-seed1.pt: declared forecast, presence filter 0.6,
# KL-guarded rate) on the 31 December days at 120 EVs on the 33-bus feeder and at 500, 600 and
# 700 EVs on the 69-bus feeder, beside the price-following rule and the oracle's whole month at
# every size; then Figs. big_sum, big_cs and big_freq of 2016-12-07 at 500 EVs.
#   reports/scale/defaults.sh
# Into reports/scale/defaults/. The 69-bus months are those of reports/learning-69bus/run.sh's
# december step (december-seed0-<n>ev/: the shipped policy's and the rule's rows, oracle/ the
# oracle's), made under the same defaults; the 33-bus month is evaluated here (ieee33-120ev/,
# a few minutes), its oracle that of reports/evaluation-declared/presence-0.6/reference/.
# The rest of reports/scale/ stays the committed reproduction (scripts/reproduce --only scale,
# under the settings of 2026-12-16).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
OUT=reports/scale/defaults
SHIPPED=policies/la-dppo-ieee33-120ev-guarded-seed1.pt
L69=reports/learning-69bus/december-seed0  # + -<n>ev
ORACLE33=reports/evaluation-declared/presence-0.6/reference
./scripts/bootstrap >&2
# shellcheck disable=SC1091
source scripts/env.sh
for f in "$L69"-{500,600,700}ev "$L69"-{500,600,700}ev/oracle "$ORACLE33"; do
  [ -f "$f/summary.json" ] || {
    echo "defaults.sh: $f/summary.json missing: run SEED=0 reports/learning-69bus/run.sh 800 december (or reports/evaluation-declared/run.sh) first" >&2
    exit 2
  }
done
./scripts/evaluate --scenario config/scenarios/ieee33_train.yaml \
  --policy "$SHIPPED,rule:price_following" --days december --out "$OUT/ieee33-120ev" \
  --resume --no-progress
python -m tsodso_experiments.scale --policy "$SHIPPED" --out "$OUT" --day 2016-12-07 \
  --scenario config/scenarios/ieee69_test_day.yaml --n-ev 500 \
  --evaluations "$OUT/ieee33-120ev" "$L69"-{500,600,700}ev \
  --oracles "$ORACLE33" "$L69"-{500,600,700}ev/oracle
