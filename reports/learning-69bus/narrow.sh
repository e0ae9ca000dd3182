#!/usr/bin/env bash
# Issue 21 §4: does training on a narrower Gaussian meet the voltage-slack ticks that the mean
# meets at 700 EVs, and keep the policy off them? Sampled rollouts spread the fleet, so no
# training day of the fine-tunes went negative, while the mean's December losses are single
# ticks where the EVs of a station charge together. With train.action_noise_scale s < 1 the
# rollouts sample u = mean + s·std·ε (and the loss, ratio and KL use that Gaussian), so the
# fleet trains closer to how it acts at evaluation.
# From grid.sh's start (the fine-tuned policy, widened to ev.observation=grid: the voltages settled
# last tick), finetune.sh at actor rate LR (default 1e-4, grid.sh's second rate), KL-guarded, the
# 48 Wednesdays, seed 0, once per scale in SCALES (default "0.5 0.25"). grid.sh's grid run at
# that rate (finetune-lr$LR-grid/, scale 1) is the control: the same start, days and noise ε.
# Then the start at noise.sh's scale 0.75, the control and each narrow run, each at its mean and
# at its training scale, on the 30 November training days at 500 and 700 EVs
# (narrow-lr$LR/november-<n>ev/); the highest November total over both sizes is chosen
# (narrow-lr$LR/november.json, noise.sh's rule) and evaluated over December at 500, 600 and 700
# EVs against the oracle's month (december.sh: narrow-lr$LR/december-<n>ev/compare/).
#   reports/learning-69bus/narrow.sh [ITERATIONS] [STEP ...]
#   (default 300 iterations; steps: train november december; default all)
# train runs the scales side by side (one job each); PARALLEL=1 one after the other.
# Resumable: finetune.sh's runs resume from their checkpoints, the evaluations with --resume.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
ITER=${1:-300}
steps=("${@:2}")
[ ${#steps[@]} -eq 0 ] && steps=(train november december)
START=reports/learning-69bus/finetune-lr1e-4/policies/la-dppo-seed0.pt
LR=${LR:-1e-4}
SCALES=${SCALES:-0.5 0.25}
OUT=reports/learning-69bus/narrow-lr$LR
CONTROL=reports/learning-69bus/finetune-lr$LR-grid/policies/la-dppo-seed0.pt
policy() { echo "reports/learning-69bus/finetune-lr$LR-grid-noise$1/policies/la-dppo-seed0.pt"; }
./scripts/bootstrap >&2
mkdir -p "$OUT"
for step in "${steps[@]}"; do
  case "$step" in
    train)
      run() { INIT=$START TAG=-grid-noise$1 OBS=grid NOISE=$1 LR=$LR reports/learning-69bus/finetune.sh "$ITER" train; }
      pids=()
      for s in $SCALES; do
        if [ "${PARALLEL:-2}" -ge 2 ]; then run "$s" & pids+=($!); else run "$s"; fi
      done
      for p in "${pids[@]}"; do wait "$p"; done ;;
    november)
      [ -f "$CONTROL" ] || { echo "narrow.sh: no control $CONTROL: run LR=$LR reports/learning-69bus/grid.sh 300 train" >&2; exit 2; }
      m=$START@sample:0:0.75,$CONTROL,$CONTROL@sample:0:0.75
      for s in $SCALES; do m=$m,$(policy "$s"),$(policy "$s")@sample:0:$s; done
      reports/learning-69bus/november.sh "$m" "$OUT" ;;
    december)
      reports/learning-69bus/december.sh "$(python3 reports/learning-69bus/choose.py "$OUT" --show)" "$OUT" ;;
    *) echo "narrow.sh: unknown step '$step' (train november december)" >&2; exit 2 ;;
  esac
done
