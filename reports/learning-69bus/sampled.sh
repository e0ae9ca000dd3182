#!/usr/bin/env bash
# Issue 21 §4: the policies acting with their sampled actions (scripts/evaluate POLICY@sample,
# the way they were trained) instead of their mean, on the 69-bus feeder.
#   reports/learning-69bus/sampled.sh [STEP ...]   (steps: november december; default both)
# november: the three candidates (the shipped 120-EV policy, it fine-tuned at 700 EVs, the
#   700-EV seed 0 trained from scratch), each @sample and the scratch seed at its mean, on the
#   30 November training days at 700 EVs (sampled/november/; the other two means are in
#   finetune-lr1e-4/november/); the shipped policy @sample on November at 120 EVs on the
#   33-bus feeder (sampled/november-ieee33-120ev/, beside its mean), for the default there;
# december: November's choice at 700 EVs (the highest total of the six ways of acting) at 500,
#   600 and 700 EVs over December (sampled/december-<n>ev/), compared with the oracle's month
#   (december-seed0-<n>ev/oracle/) and the other methods there (compare/).
# Resumable (--resume): each evaluation goes on with the days it lacks.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
steps=("$@")
[ ${#steps[@]} -eq 0 ] && steps=(november december)
SCENARIO=config/scenarios/ieee69_train.yaml
SHIPPED=policies/la-dppo-ieee33-120ev-guarded-seed1.pt
TUNED=reports/learning-69bus/finetune-lr1e-4/policies/la-dppo-seed0.pt
SCRATCH=reports/learning-69bus/policies/la-dppo-seed0.pt
OUT=reports/learning-69bus/sampled
MEANS=reports/learning-69bus/finetune-lr1e-4/november  # the shipped and fine-tuned means
./scripts/bootstrap >&2
# shellcheck disable=SC1091
source scripts/env.sh
mkdir -p "$OUT"
for step in "${steps[@]}"; do
  case "$step" in
    november)
      ./scripts/evaluate --scenario "$SCENARIO" --split train --days november \
        --policy "$SHIPPED@sample,$TUNED@sample,$SCRATCH@sample,$SCRATCH" \
        --out "$OUT/november" --resume --no-progress
      python -m tsodso_experiments.compare --evaluations "$OUT/november" "$MEANS/shipped" \
        "$MEANS/la-dppo-seed0" --out "$OUT/november/compare" > /dev/null
      ./scripts/evaluate --scenario config/scenarios/ieee33_train.yaml --split train \
        --days november --policy "$SHIPPED,$SHIPPED@sample" \
        --out "$OUT/november-ieee33-120ev" --resume --no-progress ;;
    december)
      best=$(python3 -c "
import json
t = {m: v['cumulative_total_gbp'] for m, v in json.load(open('$OUT/november/compare/summary.json'))['methods'].items()}
print(max(t, key=t.get))")
      echo "sampled.sh: November's choice at 700 EVs: $best" >&2
      reports/learning-69bus/december.sh "$best" "$OUT" ;;
    *) echo "sampled.sh: unknown step '$step' (november december)" >&2; exit 2 ;;
  esac
done
