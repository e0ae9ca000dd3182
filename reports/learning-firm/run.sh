#!/usr/bin/env bash
# Issue 21 §4, a policy for firm FR: LA-DPPO trained with ev.fr_delivery=firm (the EVs offer what
# their declarations let them hold, the TSO re-plans with the offers, the EVs hold the award),
# seeds 0-2, the same iterations, under the defaults otherwise. Each training day's re-plan is
# cached first (tsodso_env.warm under firm: train_runs.sh's warm step with the same --set).
# Each final policy is evaluated on the 30 November training days under firm FR (november/,
# where the seed is chosen) and, by train_runs.sh's report step, on December (december/,
# reported only), beside the rules under firm FR: the oracle, price-following and the shipped
# policy from reports/evaluation-declared/presence-0.6/firm/ (PRESENCE=0.6
# reports/evaluation-declared/run.sh firm) and the uncoordinated rule here (rules/).
#   reports/learning-firm/run.sh [ITERATIONS] [STEP ...]   (default 800; steps: train november
#                                                          rules compare; default all)
# Resumable: finished runs and evaluated days are kept, a run cut off resumes from its checkpoint.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
ITER=${1:-800}
steps=("${@:2}")
[ ${#steps[@]} -eq 0 ] && steps=(train november rules compare)
RUNS=runs/learning-firm
OUT=reports/learning-firm
FIRM=ev.fr_delivery=firm
REF=reports/evaluation-declared/presence-0.6/firm
for step in "${steps[@]}"; do
  case "$step" in
    train)
      ALGOS=la-dppo reports/learning/train_runs.sh "$ITER" "$RUNS" "$OUT" "$FIRM"
      reports/learning/keep_policies.sh "$RUNS" "$OUT/policies" ;;
    november)
      # shellcheck disable=SC1091
      source scripts/env.sh
      for seed in 0 1 2; do
        ./scripts/evaluate --policy "$OUT/policies/la-dppo-seed$seed.pt" --split train \
          --days november --out "$OUT/november/la-dppo-seed$seed" --set "$FIRM" --resume \
          --no-progress
      done
      python -m tsodso_experiments.compare --learning "$OUT/november" --out "$OUT/november" ;;
    rules)
      ./scripts/evaluate --policy rule:uncoordinated --days december --out "$OUT/rules" \
        --set "$FIRM" --resume --no-progress ;;
    compare)
      [ -f "$REF/evaluation.csv" ] || {
        echo "run.sh: $REF/evaluation.csv is missing: run PRESENCE=0.6 reports/evaluation-declared/run.sh firm first" >&2
        exit 2
      }
      # shellcheck disable=SC1091
      source scripts/env.sh
      python -m tsodso_experiments.compare --learning "$OUT/december" \
        --evaluations "$REF" "$OUT/rules" --out "$OUT" ;;
    *) echo "run.sh: unknown step '$step' (train november rules compare)" >&2; exit 2 ;;
  esac
done
