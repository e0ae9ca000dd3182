#!/usr/bin/env bash
# Issue 21 §4 on the 69-bus feeder by fine-tuning: LA-DPPO with 700 EVs
# (config/scenarios/ieee69_train.yaml) that starts from the shipped 120-EV policy
# (train.init_policy; the best of the policies measured at 500 and 600 EVs, README.md) instead
# of a seeded init, at actor rate LR (default 1e-4) guarded by the step's KL (train.target_kl
# 0.01, the default), on run.sh's 48 training Wednesdays (warm them first: run.sh 800 warm).
#   reports/learning-69bus/finetune.sh [ITERATIONS] [STEP ...]
#   INIT=<policy.pt> TRAIN=winter TAG=-winter LR=1e-3 reports/learning-69bus/finetune.sh 300
# INIT (default the shipped policy) is the policy it starts from and is chosen against;
# TRAIN=wednesdays (default) or winter (every day of January and February, whose loads are
# December's: warm them with python -m tsodso_env.warm --scenario $SCENARIO --split train
# --days ...); OBS (default the start's layout) trains on another ev.observation, one that
# extends the start's (grid for a base start: the start widened, train.init_policy); NOISE
# (default 1) is train.action_noise_scale, the std's factor while training; TAG names the
# variant in the folders (default none).
#   (default 300 iterations; steps: train november december diagnostics; default the first three)
# train: the runs (SEEDS, default "0") into runs/learning-69bus-finetune-lr$LR/, their final
#   policies kept in finetune-lr$LR/policies/;
# november: each fine-tuned policy and the shipped one on the 30 November training days at
#   700 EVs (finetune-lr$LR/november/), where the choice between them is made;
# december: the November choice at 500, 600 and 700 EVs (finetune-lr$LR/december-<n>ev/; the
#   days' commitments solved first), then compare/ beside the seed trained from scratch, the
#   shipped policy, price-following (december-seed0-<n>ev/) and the oracle's days
#   (december-seed0-<n>ev/oracle/), on the days all of them have;
# diagnostics: tsodso_experiments.diagnostics of the November choice at 700 EVs over December,
#   with the oracle beside it on DIAG_DAY (default 2016-12-11, the month's worst day for it),
#   into finetune-lr$LR/diagnostics-700ev/.
# Resumable: a finished run is kept, one cut off resumes from its checkpoint, evaluations go on
# with the days they lack. PARALLEL (default 1) is how many warm-up jobs share the machine.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
ITER=${1:-300}
steps=("${@:2}")
[ ${#steps[@]} -eq 0 ] && steps=(train november december)
LR=${LR:-1e-4}
SEEDS=${SEEDS:-0}
P=${PARALLEL:-1}
SCENARIO=config/scenarios/ieee69_train.yaml
TEST=config/scenarios/ieee69_test_day.yaml
SHIPPED=${INIT:-policies/la-dppo-ieee33-120ev-guarded-seed1.pt}
TAG=${TAG:-}
RUNS=runs/learning-69bus-finetune-lr$LR$TAG
OUT=reports/learning-69bus/finetune-lr$LR$TAG
START=$OUT/november/shipped  # the start policy's November (named for the default start)
[ -n "${INIT:-}" ] && START=$OUT/november/start
EXTRA_SET=()
[ -n "${OBS:-}" ] && EXTRA_SET=(--set "ev.observation=$OBS")
[ -n "${NOISE:-}" ] && EXTRA_SET+=(--set "train.action_noise_scale=$NOISE")
REF=reports/learning-69bus/december-seed0  # + -<n>ev: the policies' and the oracle's days
case "${TRAIN:-wednesdays}" in
  wednesdays) DAYS=$(python3 -c "import datetime as d; s=d.date(2016,1,6); print(' '.join(str(s+d.timedelta(weeks=k)) for k in range(48)))") ;;
  winter) DAYS=$(python3 -c "import datetime as d; s=d.date(2016,1,1); print(' '.join(str(s+d.timedelta(days=k)) for k in range(60)))") ;;
  *) echo "finetune.sh: TRAIN must be wednesdays or winter, not '$TRAIN'" >&2; exit 2 ;;
esac
./scripts/bootstrap >&2
# shellcheck disable=SC1091
source scripts/env.sh
mkdir -p "$RUNS" "$OUT"
choice() {  # November's choice: the fine-tuned seed with the highest total, or "shipped" (INIT)
  python3 -c "
import json
d = json.load(open('$OUT/november/summary.json'))['methods']
seeds = d['la-dppo']['cumulative_total_gbp_per_seed']
k = max(seeds, key=seeds.get)
shipped = [v['cumulative_total_gbp'] for m, v in d.items() if m == '$SHIPPED']
print(k if not shipped or seeds[k] > shipped[0] else 'shipped')"
}
for step in "${steps[@]}"; do
  case "$step" in
    train)
      for seed in $SEEDS; do
        dir=$(grep -l "\"seed\": $seed," "$RUNS"/*/train.json 2>/dev/null | head -1 | xargs -r dirname || true)
        if [[ -n "$dir" && -f "$dir/policy.pt" ]]; then
          echo "done: $dir"
        elif [[ -n "$dir" && -f "$dir/checkpoint.pt" ]]; then
          ./scripts/train --resume "$dir" --no-progress > "$RUNS/log-seed$seed.txt" 2>&1
        else
          # shellcheck disable=SC2086
          ./scripts/train --scenario "$SCENARIO" --algo la-dppo --episodes "$ITER" --seed "$seed" \
            --days $DAYS --warm-only --out-dir "$RUNS" --no-progress \
            --set "train.init_policy=$SHIPPED" --set "train.actor_lr=$LR" "${EXTRA_SET[@]}" \
            > "$RUNS/log-seed$seed.txt" 2>&1
        fi
      done
      reports/learning/keep_policies.sh "$RUNS" "$OUT/policies" ;;
    november)
      ./scripts/evaluate --scenario "$SCENARIO" --policy "$SHIPPED" --split train \
        --days november --out "$START" --resume --no-progress
      for seed in $SEEDS; do
        ./scripts/evaluate --scenario "$SCENARIO" --policy "$OUT/policies/la-dppo-seed$seed.pt" \
          --split train --days november --out "$OUT/november/la-dppo-seed$seed" --resume \
          --no-progress
      done
      python -m tsodso_experiments.compare --learning "$OUT/november" \
        --evaluations "$START" --out "$OUT/november" ;;
    december)  # the November choice: the fine-tuned seed with the highest total, or the
      # shipped policy where it is higher (then nothing new to evaluate)
      best=$(choice)
      echo "finetune.sh: November's choice: $best" >&2
      [ "$best" = shipped ] && { echo "finetune.sh: the start policy ($SHIPPED) stays: no December step" >&2; continue; }
      for n in 500 600 700; do
        python -m tsodso_env.warm --scenario "$TEST" --set "ev.n_ev=$n" --split test \
          --jobs "$P" --no-progress
        ./scripts/evaluate --scenario "$TEST" --set "ev.n_ev=$n" \
          --policy "$OUT/policies/la-dppo-seed$best.pt" --days december \
          --out "$OUT/december-${n}ev" --resume --no-progress
        evals=("$OUT/december-${n}ev" "$REF-${n}ev")
        [ -f "$REF-${n}ev/oracle/evaluation.csv" ] && evals+=("$REF-${n}ev/oracle")
        python -m tsodso_experiments.compare --evaluations "${evals[@]}" \
          --out "$OUT/december-${n}ev/compare" > /dev/null
        python -m tsodso_experiments.compare --evaluations "$OUT/december-${n}ev" "$REF-${n}ev" \
          --out "$OUT/december-${n}ev/compare-month" > /dev/null
      done ;;
    diagnostics)
      best=$(choice)
      pt=$OUT/policies/la-dppo-seed$best.pt
      [ "$best" = shipped ] && pt=$SHIPPED
      python -m tsodso_experiments.diagnostics --scenario "$TEST" --set ev.n_ev=700 \
        --policy "$pt" --days december \
        --day "${DIAG_DAY:-2016-12-11}" --out "$OUT/diagnostics-700ev" ;;
    *) echo "finetune.sh: unknown step '$step' (train november december diagnostics)" >&2; exit 2 ;;
  esac
done
