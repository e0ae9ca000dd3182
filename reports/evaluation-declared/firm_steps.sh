#!/usr/bin/env bash
# Every method under per-EV firm FR, the steps that evaluation-declared/run.sh and
# evaluation-perfect/run.sh share (each passes its OUT, its runs folders and its evaluate flags):
#   firm_steps.sh firm-learned OUT "RUNS ..." [scripts/evaluate ARGS ...]  the finished runs' seeds
#                                                                         into OUT/firm-learned/
#   firm_steps.sh firm-admm OUT - [scripts/evaluate ARGS ...]   the uncoordinated rule and admm
#                                  (it plans R within the EVs' offers R̂) into OUT/firm-admm/
#   firm_steps.sh firm-admm-mpc OUT - [ARGS ...]   admm-mpc into OUT/firm-admm-mpc/ (apart, so that
#                                  it can run beside firm-admm: each takes hours a month)
#   firm_steps.sh firm-compare OUT -   OUT/firm-compare/table.md over OUT/firm, firm-learned,
#                                      firm-admm and firm-admm-mpc (the days every method has)
# The evaluate ARGS are the caller's (--days, --set …, --resume); ev.fr_delivery=firm is added.
set -euo pipefail
[ $# -ge 3 ] || { echo "usage: firm_steps.sh firm-learned|firm-admm|firm-admm-mpc|firm-compare OUT RUNS|- [ARGS ...]" >&2; exit 2; }
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
step=$1
OUT=$2
RUNS=$3
shift 3
FIRM=(--set ev.fr_delivery=firm)
case "$step" in
  firm-learned)
    for runs in $RUNS; do
      reports/learning/evaluate_runs.sh "$runs" "$OUT/firm-learned" "${FIRM[@]}" "$@"
    done ;;
  firm-admm)
    ./scripts/evaluate --policy rule:uncoordinated,admm --out "$OUT/firm-admm" "${FIRM[@]}" "$@" ;;
  firm-admm-mpc)
    ./scripts/evaluate --policy admm-mpc --out "$OUT/firm-admm-mpc" "${FIRM[@]}" "$@" ;;
  firm-compare)
    evals=("$OUT/firm")
    for sub in firm-admm firm-admm-mpc; do
      [ -f "$OUT/$sub/evaluation.csv" ] && evals+=("$OUT/$sub")
    done
    # shellcheck disable=SC1091
    source scripts/env.sh
    python -m tsodso_experiments.compare --learning "$OUT/firm-learned" \
      --evaluations "${evals[@]}" --out "$OUT/firm-compare" ;;
  *) echo "firm_steps.sh: unknown step '$step' (firm-learned firm-admm firm-admm-mpc firm-compare)" >&2; exit 2 ;;
esac
