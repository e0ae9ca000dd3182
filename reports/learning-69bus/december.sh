#!/usr/bin/env bash
# One way of acting over December at 500, 600 and 700 EVs on the 69-bus feeder, compared with
# the oracle's month and the methods of december-seed0-<n>ev/ (issue 21 §4's target):
#   reports/learning-69bus/december.sh METHOD OUT
# METHOD is a scripts/evaluate --policy entry (e.g. POLICY@sample:0:0.75); writes
# OUT/december-<n>ev/ and OUT/december-<n>ev/compare/. Resumable (--resume). Called by
# sampled.sh and noise.sh with the method each chose on November.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
[ $# -eq 2 ] || { echo "usage: reports/learning-69bus/december.sh METHOD OUT" >&2; exit 2; }
TEST=config/scenarios/ieee69_test_day.yaml
REF=reports/learning-69bus/december-seed0  # + -<n>ev: the December months and oracle/
# shellcheck disable=SC1091
source scripts/env.sh
for n in 500 600 700; do
  ./scripts/evaluate --scenario "$TEST" --set "ev.n_ev=$n" --policy "$1" \
    --days december --out "$2/december-${n}ev" --resume --no-progress
  python -m tsodso_experiments.compare --evaluations "$2/december-${n}ev" "$REF-${n}ev" \
    "$REF-${n}ev/oracle" --out "$2/december-${n}ev/compare" > /dev/null
done
