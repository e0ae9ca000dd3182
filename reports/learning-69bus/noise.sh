#!/usr/bin/env bash
# Issue 21 §4: how much noise breaks the 700-EV swing. The fine-tuned policy (sampled.sh's
# November choice) acts with u = mean + SCALE·std·ε (scripts/evaluate POLICY@sample:0:SCALE;
# 0 is its mean, 1 the Gaussian it was trained with) for SCALES on the 30 November training
# days at 500 and 700 EVs; the scale with the highest November total over both sizes is chosen,
# and evaluated over December at 500, 600 and 700 EVs against the oracle's month.
#   reports/learning-69bus/noise.sh [STEP ...]   (steps: warm november december; default all)
# warm: November's TSO schedules at 500 EVs (those at 700 are run.sh's warm step's);
# november: noise/november-<n>ev/ and the choice in noise/november.json;
# december: noise/december-<n>ev/ and its compare/ beside december-seed0-<n>ev/ (oracle/ there).
# SCALES (default "0 0.25 0.5 0.75 1"). Resumable (--resume).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
steps=("$@")
[ ${#steps[@]} -eq 0 ] && steps=(warm november december)
SCENARIO=config/scenarios/ieee69_train.yaml
TUNED=reports/learning-69bus/finetune-lr1e-4/policies/la-dppo-seed0.pt
OUT=reports/learning-69bus/noise
read -r -a scales <<< "${SCALES:-0 0.25 0.5 0.75 1}"
./scripts/bootstrap >&2
# shellcheck disable=SC1091
source scripts/env.sh
mkdir -p "$OUT"
specs=$(printf "$TUNED@sample:0:%s," "${scales[@]}")
for step in "${steps[@]}"; do
  case "$step" in
    warm)
      python -m tsodso_env.warm --scenario "$SCENARIO" --split train --days november \
        --set ev.n_ev=500 --jobs "${PARALLEL:-1}" --no-progress ;;
    november)
      reports/learning-69bus/november.sh "${specs%,}" "$OUT" ;;
    december)
      reports/learning-69bus/december.sh "$(python3 reports/learning-69bus/choose.py "$OUT" --show)" "$OUT" ;;
    *) echo "noise.sh: unknown step '$step' (warm november december)" >&2; exit 2 ;;
  esac
done
