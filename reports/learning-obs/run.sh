#!/usr/bin/env bash
# Issue 21 §2, the observation ablation: LA-DPPO, seeds 0-2, the same iterations, under the
# defaults (ev.forecast: declared, the actor's bound term), one run folder per ev.observation
# layout (docs/learning.md, "What a policy observes"). Each final policy is kept in
# reports/learning-obs/<layout>/policies/, evaluated on the 30 November training days (where the
# layout is chosen: november/<layout>-seed<k>/, compared in november/summary.json) and, by
# train_runs.sh's report step, on December (<layout>/december/: reported, never used to choose).
#   reports/learning-obs/run.sh [ITERATIONS] [LAYOUT ...]
#   (default 800 iterations; layouts paper base time price window)
# Resumable: finished runs and evaluated days are kept, a run cut off resumes from its checkpoint.
# These runs train at the fixed actor rate (train_runs.sh's pin). KL=0.01 trains with the
# KL-guarded rate of today's defaults instead (train.target_kl=0.01), into
# runs/learning-obs-kl0.01/ and reports/learning-obs/kl0.01/; SEEDS (default "0 1 2") trains and
# evaluates only these seeds. FORECAST=perfect trains and evaluates (November and December) every
# run under ev.forecast=perfect (each EV's session known: §2's 99 % target), into
# runs/learning-obs-<...>-perfect/ and reports/learning-obs/<...>/perfect/. EXTRA (space-separated
# KEY=VALUE) adds scenario overrides to every run and needs TAG, the name of its folders:
# runs/learning-obs-<...>-TAG/ and reports/learning-obs/<...>/TAG/.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
ITER=${1:-800}
layouts=("${@:2}")
[ ${#layouts[@]} -eq 0 ] && layouts=(paper base time price window)
if [ -n "${EXTRA:-}" ] && [ -z "${TAG:-}" ]; then
  echo "run.sh: EXTRA=\"$EXTRA\" needs TAG=<name> for its folders (the runs would mix with the untagged ones)" >&2
  exit 2
fi
OUT=reports/learning-obs${KL:+/kl$KL}${FORECAST:+/$FORECAST}${TAG:+/$TAG}
RUNS=runs/learning-obs${KL:+-kl$KL}${FORECAST:+-$FORECAST}${TAG:+-$TAG}
SETS=("ev.observation=LAYOUT")
[ -n "${KL:-}" ] && SETS+=("train.target_kl=$KL")
[ -n "${FORECAST:-}" ] && SETS+=("ev.forecast=$FORECAST")
# shellcheck disable=SC2206
[ -n "${EXTRA:-}" ] && SETS+=($EXTRA)
EVAL=()
[ -n "${FORECAST:-}" ] && EVAL=(--set "ev.forecast=$FORECAST")
for lay in "${layouts[@]}"; do
  ALGOS=la-dppo reports/learning/train_runs.sh "$ITER" "$RUNS/$lay" "$OUT/$lay" \
    "${SETS[@]/LAYOUT/$lay}"
  reports/learning/keep_policies.sh "$RUNS/$lay" "$OUT/$lay/policies"
done
# shellcheck disable=SC1091
source scripts/env.sh
for lay in "${layouts[@]}"; do
  for seed in ${SEEDS:-0 1 2}; do
    ./scripts/evaluate --policy "$OUT/$lay/policies/la-dppo-seed$seed.pt" --split train \
      --days november --out "$OUT/november/$lay-seed$seed" --resume --no-progress "${EVAL[@]}"
  done
done
python -m tsodso_experiments.compare --learning "$OUT/november" --out "$OUT/november"
if [ -n "${FORECAST:-}" ]; then  # beside them: the policy trained under perfect before the KL
  # guard (policies/README.md) and the shipped one (trained under declared), the same days
  for ref in unguarded-seed0:policies/la-dppo-ieee33-120ev-seed0.pt \
    shipped:policies/la-dppo-ieee33-120ev-guarded-seed1.pt; do
    ./scripts/evaluate --policy "${ref#*:}" --split train --days november \
      --out "$OUT/november-reference/${ref%%:*}" --resume --no-progress "${EVAL[@]}"
  done
fi
