#!/usr/bin/env bash
# The nine training runs behind reports/learning/ (3 algorithms x seeds 0, 1, 2, the same
# iteration count), two at a time on this 2-core machine, then the report:
#   reports/learning/train_runs.sh [ITERATIONS] [RUNS_DIR] [REPORT_DIR] [KEY=VALUE ...]
# KEY=VALUE are scenario overrides for every run (e.g. train.min_std=0.05). A run already
# finished in RUNS_DIR is kept; one cut off is resumed from its checkpoint. ALGOS (environment,
# default "la-dppo dppo ppo") trains only these algorithms, SEEDS (default "0 1 2") only these
# seeds (e.g. SEEDS=0 to see every setting of a sweep once before its other seeds); PARALLEL
# (default 2) is how many runs (and warm-up jobs) share the machine at a time, e.g. 1 beside
# another long job.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
ITER=${1:-800}
RUNS=${2:-$ROOT/runs/learning-$ITER}
REPORT=${3:-reports/learning}
# A fixed actor rate unless KEY=VALUE sets train.target_kl (the later --set wins): the reports
# made with this script before the KL guard became the default (2026-12-24) trained so, and a
# rerun reproduces them.
SETS="--set train.target_kl=0"
for kv in "${@:4}"; do SETS="$SETS --set $kv"; done
mkdir -p "$RUNS"
cd "$ROOT"
jobs=()
# LA-DPPO's seeds first, then DPPO's, then PPO's: a session cut short still has the method's
for algo in ${ALGOS:-la-dppo dppo ppo}; do
  for seed in ${SEEDS:-0 1 2}; do jobs+=("$algo $seed"); done
done
one() {
  local algo=$1 seed=$2 dir
  dir=$(grep -l "\"algo\": \"$algo\"" "$RUNS"/*/train.json 2>/dev/null | xargs -r grep -l "\"seed\": $seed," | head -1 | xargs -r dirname)
  if [[ -n "$dir" && ( -f "$dir/policy.pt" || -f "$dir/ppo_policies.pt" ) ]]; then
    echo "done: $dir"; return 0
  fi
  if [[ -n "$dir" && -f "$dir/checkpoint.pt" ]]; then
    ./scripts/train --resume "$dir" --no-progress
  else
    ./scripts/train --scenario config/scenarios/ieee33_train.yaml --algo "$algo" \
      --episodes "$ITER" --seed "$seed" --warm-only --out-dir "$RUNS" --no-progress $SETS
  fi
}
export -f one
export RUNS ITER SETS
./scripts/bootstrap >&2
# every training day's TSO schedule first (--warm-only trains on the cached days only)
(source scripts/env.sh && python -m tsodso_env.warm --scenario config/scenarios/ieee33_train.yaml \
  --split train --jobs "${PARALLEL:-2}" --no-progress $SETS)
printf '%s\n' "${jobs[@]}" | xargs -P "${PARALLEL:-2}" -L 1 bash -c 'one $0 $1 > "$RUNS/log-$0-$1.txt" 2>&1'
source scripts/env.sh
python -m tsodso_experiments.report --runs "$RUNS" --out "$REPORT" --evaluate --no-progress $SETS
