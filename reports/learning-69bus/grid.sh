#!/usr/bin/env bash
# Issue 21 §4: does seeing the feeder's voltages keep the 700-EV fleet off the voltage slack?
# The fine-tuned policy (finetune-lr1e-4/, sampled.sh's and noise.sh's start) trained on for
# ITERATIONS more at 700 EVs (finetune.sh: actor rate LR, default 3e-4, KL-guarded, the 48
# Wednesdays, seed 0) twice from the same start, the same days and the same noise:
#   more: on its own layout (base), the control: what the iterations alone give;
#   grid: on ev.observation=grid, the start widened by the voltages settled last tick at the
#         EV's bus and the feeder's lowest (ev_agents.observation; zero weights on them at first).
# Then the start, more and grid, each at its mean and at noise.sh's chosen noise scale (0.75:
# the start's at that scale is noise.sh's choice), on the 30 November training days at 500 and
# 700 EVs
# (grid-lr$LR/november-<n>ev/); the highest November total over both sizes is chosen
# (grid-lr$LR/november.json, noise.sh's rule) and evaluated over December at 500, 600 and 700 EVs
# against the oracle's month (december.sh: grid-lr$LR/december-<n>ev/compare/).
#   reports/learning-69bus/grid.sh [ITERATIONS] [STEP ...]
#   (default 300 iterations; steps: train november december; default all)
# train runs more and grid side by side (two jobs); PARALLEL=1 one after the other.
# Resumable: finetune.sh's runs resume from their checkpoints, the evaluations with --resume.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
ITER=${1:-300}
steps=("${@:2}")
[ ${#steps[@]} -eq 0 ] && steps=(train november december)
SCENARIO=config/scenarios/ieee69_train.yaml
START=reports/learning-69bus/finetune-lr1e-4/policies/la-dppo-seed0.pt
LR=${LR:-3e-4}  # the zero-initialised voltage weights move by about LR an iteration (Adam)
OUT=reports/learning-69bus/grid-lr$LR
MORE=reports/learning-69bus/finetune-lr$LR-more/policies/la-dppo-seed0.pt
GRID=reports/learning-69bus/finetune-lr$LR-grid/policies/la-dppo-seed0.pt
./scripts/bootstrap >&2
mkdir -p "$OUT"
for step in "${steps[@]}"; do
  case "$step" in
    train)
      run() { INIT=$START TAG=-$1 OBS=$2 LR=$LR reports/learning-69bus/finetune.sh "$ITER" train; }
      if [ "${PARALLEL:-2}" -ge 2 ]; then
        run more "" & a=$!
        run grid grid & b=$!
        wait $a && wait $b
      else
        run more "" && run grid grid
      fi ;;
    november)
      m=$START,$START@sample:0:0.75,$MORE,$MORE@sample:0:0.75,$GRID,$GRID@sample:0:0.75
      reports/learning-69bus/november.sh "$m" "$OUT" ;;
    december)
      reports/learning-69bus/december.sh "$(python3 reports/learning-69bus/choose.py "$OUT" --show)" "$OUT" ;;
    *) echo "grid.sh: unknown step '$step' (train november december)" >&2; exit 2 ;;
  esac
done
