#!/usr/bin/env bash
# Issue 21 §4: the shared LA-DPPO policy trained on the 69-bus feeder with 700 EVs
# (config/scenarios/ieee69_train.yaml), seeds 0-2, under the defaults, on one training day a
# week (the Wednesdays of January-November: each 69-bus day's TSO schedule takes minutes, so
# the 335 training days are not all solved), then each final policy evaluated on November
# (where the seed is chosen) and the chosen one on December at 500, 600 and 700 EVs beside the
# price-following rule and the oracle (reports/scale's feeder and cohort, ieee69_test_day.yaml).
#   reports/learning-69bus/run.sh [ITERATIONS] [STEP ...]   (default 800; steps: warm train
#                                                           november december; default all)
# Resumable: the warm step solves only the days not cached (the training days, then November),
# a finished run is kept, one cut off resumes from its checkpoint, evaluations go on with the
# days they lack. PARALLEL (default 2) is how many jobs share the machine. DAYS overrides the
# training days (comma-separated), RUNS and OUT the run and report folders (e.g. for a short
# check).
# SEED=k makes the december step evaluate seed k without the November choice, into
# december-seed<k>-<n>ev/ (a look at one seed, not a choice).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
ITER=${1:-800}
steps=("${@:2}")
[ ${#steps[@]} -eq 0 ] && steps=(warm train november december)
SCENARIO=config/scenarios/ieee69_train.yaml
TEST=config/scenarios/ieee69_test_day.yaml
SHIPPED=policies/la-dppo-ieee33-120ev-guarded-seed1.pt
RUNS=${RUNS:-runs/learning-69bus}
OUT=${OUT:-reports/learning-69bus}
P=${PARALLEL:-2}
if [ -z "${DAYS:-}" ]; then
  DAYS=$(python3 -c "import datetime as d; s=d.date(2016,1,6); print(','.join(str(s+d.timedelta(weeks=k)) for k in range(48)))")
fi
./scripts/bootstrap >&2
# shellcheck disable=SC1091
source scripts/env.sh
mkdir -p "$RUNS" "$OUT/policies"
for step in "${steps[@]}"; do
  case "$step" in
    warm)  # the training days, then the 30 November days the seed is chosen on
      python -m tsodso_env.warm --scenario "$SCENARIO" --split train --days "$DAYS" --jobs "$P" \
        --no-progress
      python -m tsodso_env.warm --scenario "$SCENARIO" --split train --days november --jobs "$P" \
        --no-progress ;;
    train)
      one() {
        local seed=$1 dir
        dir=$(grep -l "\"seed\": $seed," "$RUNS"/*/train.json 2>/dev/null | head -1 | xargs -r dirname)
        if [[ -n "$dir" && -f "$dir/policy.pt" ]]; then echo "done: $dir"; return 0; fi
        if [[ -n "$dir" && -f "$dir/checkpoint.pt" ]]; then
          ./scripts/train --resume "$dir" --no-progress
        else
          # shellcheck disable=SC2086
          # at a fixed rate (train.target_kl=0), as seed 0 trained before the guard was default
          ./scripts/train --scenario "$SCENARIO" --algo la-dppo --episodes "$ITER" --seed "$seed" \
            --days ${DAYS//,/ } --warm-only --out-dir "$RUNS" --no-progress --set train.target_kl=0
        fi
      }
      export -f one
      export RUNS SCENARIO ITER DAYS OUT
      printf '%s\n' 0 1 2 | xargs -P "$P" -L 1 bash -c 'one $0 > "$RUNS/log-seed$0.txt" 2>&1'
      reports/learning/keep_policies.sh "$RUNS" "$OUT/policies" ;;
    november)  # where the seed is chosen: 30 November days at 700 EVs
      for seed in 0 1 2; do
        ./scripts/evaluate --scenario "$SCENARIO" --policy "$OUT/policies/la-dppo-seed$seed.pt" \
          --split train --days november --out "$OUT/november/la-dppo-seed$seed" --resume \
          --no-progress
      done
      python -m tsodso_experiments.compare --learning "$OUT/november" --out "$OUT/november" ;;
    december)  # the seed with the highest November total (or SEED, named in the folder: a seed
      # looked at before the others are trained, not chosen), at 500, 600 and 700 EVs, beside
      # the shipped 120-EV policy, price-following and the oracle. The policies at every size
      # first (a few minutes a size once its days are warm), then the oracle day by day at each
      # size in turn (about 30 s a day at 500 EVs here since 2026-12-25, 5 minutes before the EV
      # block's supported variables; into oracle/), so a session cut short
      # leaves the same days at every size; compare/ then compares each size on the days all
      # methods have (summary.json stays the policies' month).
      if [ -n "${SEED:-}" ]; then
        best=$SEED; tag=-seed$SEED
      else
        best=$(python3 -c "import json; d=json.load(open('$OUT/november/summary.json')); s=d['methods']['la-dppo']['cumulative_total_gbp_per_seed']; print(max(s, key=s.get))")
        tag=
      fi
      policies="$OUT/policies/la-dppo-seed$best.pt,$SHIPPED,rule:price_following"
      for n in 500 600 700; do
        python -m tsodso_env.warm --scenario "$TEST" --set "ev.n_ev=$n" --split test \
          --jobs "$P" --no-progress
        ./scripts/evaluate --scenario "$TEST" --set "ev.n_ev=$n" --policy "$policies" \
          --days december --out "$OUT/december$tag-${n}ev" --resume --no-progress
      done
      upto=
      for k in $(seq 1 31); do
        upto=$upto${upto:+,}2016-12-$(printf %02d "$k")  # oracle/summary.json: days 1..k
        for n in 500 600 700; do
          ./scripts/evaluate --scenario "$TEST" --set "ev.n_ev=$n" --policy oracle \
            --days "$upto" --out "$OUT/december$tag-${n}ev/oracle" --resume --no-progress
          python -m tsodso_experiments.compare --evaluations "$OUT/december$tag-${n}ev" \
            "$OUT/december$tag-${n}ev/oracle" --out "$OUT/december$tag-${n}ev/compare" > /dev/null
        done
      done ;;
    *) echo "run.sh: unknown step '$step' (warm train november december)" >&2; exit 2 ;;
  esac
done
