#!/usr/bin/env bash
# Issue 21 §4, a policy for firm FR by fine-tuning: LA-DPPO under ev.fr_delivery=firm that starts
# from the shipped policy (train.init_policy; trained under priced FR, it already earns more
# under firm FR than the runs trained there from scratch, README.md) instead of a seeded init,
# at actor rate LR (default 1e-4) guarded by the step's KL (train.target_kl 0.01), the defaults
# otherwise, on every training day.
#   reports/learning-firm/finetune.sh [ITERATIONS] [STEP ...]
#   (default 300 iterations; steps: train november compare; default all)
# train: the runs (SEEDS, default "0"; train_runs.sh: every training day's firm re-plan cached
#   first, then December evaluated per run into finetune-lr$LR/december/, reported only);
# november: each fine-tuned policy and the shipped one on the 30 November training days under
#   firm FR (finetune-lr$LR/november/), where the choice between them is made;
# compare: December beside the shipped policy (shipped-december/), the oracle, price-following
#   and the policy shipped before it under firm FR (reports/evaluation-declared/presence-0.6/firm/)
#   and the uncoordinated rule (rules/).
# Resumable: finished runs and evaluated days are kept, a run cut off resumes from its checkpoint.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
ITER=${1:-300}
steps=("${@:2}")
[ ${#steps[@]} -eq 0 ] && steps=(train november compare)
LR=${LR:-1e-4}
SEEDS=${SEEDS:-0}
SHIPPED=policies/la-dppo-ieee33-120ev-guarded-seed1.pt
RUNS=runs/learning-firm-finetune-lr$LR
OUT=reports/learning-firm/finetune-lr$LR
FIRM=ev.fr_delivery=firm
REF=reports/evaluation-declared/presence-0.6/firm
for step in "${steps[@]}"; do
  case "$step" in
    train)
      SEEDS=$SEEDS ALGOS=la-dppo reports/learning/train_runs.sh "$ITER" "$RUNS" "$OUT" "$FIRM" \
        train.target_kl=0.01 "train.actor_lr=$LR" "train.init_policy=$SHIPPED"
      reports/learning/keep_policies.sh "$RUNS" "$OUT/policies" ;;
    november)
      # shellcheck disable=SC1091
      source scripts/env.sh
      ./scripts/evaluate --policy "$SHIPPED" --split train --days november \
        --out "$OUT/november/shipped" --set "$FIRM" --resume --no-progress
      for seed in $SEEDS; do
        ./scripts/evaluate --policy "$OUT/policies/la-dppo-seed$seed.pt" --split train \
          --days november --out "$OUT/november/la-dppo-seed$seed" --set "$FIRM" --resume \
          --no-progress
      done
      python -m tsodso_experiments.compare --learning "$OUT/november" \
        --evaluations "$OUT/november/shipped" --out "$OUT/november" ;;
    compare)
      [ -f "$REF/evaluation.csv" ] || {
        echo "finetune.sh: $REF/evaluation.csv is missing: run PRESENCE=0.6 reports/evaluation-declared/run.sh firm first" >&2
        exit 2
      }
      # shellcheck disable=SC1091
      source scripts/env.sh
      ./scripts/evaluate --policy "$SHIPPED" --days december --out "$OUT/shipped-december" \
        --set "$FIRM" --resume --no-progress
      python -m tsodso_experiments.compare --learning "$OUT/december" \
        --evaluations "$REF" "$OUT/shipped-december" reports/learning-firm/rules --out "$OUT" ;;
    *) echo "finetune.sh: unknown step '$step' (train november compare)" >&2; exit 2 ;;
  esac
done
