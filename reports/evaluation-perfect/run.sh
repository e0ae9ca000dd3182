#!/usr/bin/env bash
# reports/evaluation-perfect/: December under ev.forecast: perfect, on this machine kind (2-core
# AMD EPYC, CI's), where the TSO's commitments differ from those of reports/evaluation/
# (reports/README.md, "On another machine"). tests/tsodso_experiments/test_perfect_reproduces.py
# re-evaluates one day of the reference step.
#   reports/evaluation-perfect/run.sh [STEP ...]   steps: reference admm firm admm-mpc learned
#                                                  compare frequency (default: reference, the
#                                                  committed table)
# reference: the oracle, the policy trained under perfect and the rules, into this folder (as
# committed on 2026-12-18); admm, firm, admm-mpc: into admm/, firm/, admm-mpc/ (each resumable);
# learned: the declared-trained LA-DPPO and DPPO seeds of reports/learning-bound/ (its kept
# policies; PPO's policy sets are not kept) into learned/<algo>-seed<k>/; compare: the table
# (table.md, summary.json) over the days every folder has.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
./scripts/bootstrap >&2
# shellcheck disable=SC1091
source scripts/env.sh
OUT=reports/evaluation-perfect
D=(--days december --set ev.forecast=perfect --resume --no-progress)
PERFECT_TRAINED=policies/la-dppo-ieee33-120ev-seed0.pt
steps=("$@")
[ ${#steps[@]} -eq 0 ] && steps=(reference)
for step in "${steps[@]}"; do
  case "$step" in
    reference)
      ./scripts/evaluate \
        --policy "$PERFECT_TRAINED,oracle,rule:price_following,rule:uncoordinated" \
        --out "$OUT" "${D[@]}" ;;
    admm)  # the EVs known, the feeder's demand/PV over 5 reduced scenarios
      ./scripts/evaluate --policy admm,admm-perfect --out "$OUT/admm" "${D[@]}" ;;
    firm)
      ./scripts/evaluate --policy "oracle,rule:price_following,$PERFECT_TRAINED" \
        --out "$OUT/firm" --set ev.fr_delivery=firm "${D[@]}" ;;
    admm-mpc)  # re-plans correct only for the feeder's scenarios here
      ./scripts/evaluate --policy admm-mpc --out "$OUT/admm-mpc" "${D[@]}" ;;
    learned)
      for pt in reports/learning-bound/policies/*.pt; do
        ./scripts/evaluate --policy "$pt" --out "$OUT/learned/$(basename "$pt" .pt)" "${D[@]}"
      done ;;
    compare)
      evals=("$OUT")
      for sub in admm admm-mpc; do [ -f "$OUT/$sub/evaluation.csv" ] && evals+=("$OUT/$sub"); done
      # --away-from: the reference rows predate the penalty of EVs away (0 under perfect: no EV
      # is scheduled while away), so admm/'s rows of the same days give it
      python -m tsodso_experiments.compare --learning "$OUT/learned" --evaluations "${evals[@]}" \
        --away-from "$OUT/admm" --out "$OUT/compare" ;;
    frequency)  # priced and per-EV firm FR side by side (compare/frequency.md)
      python -m tsodso_experiments.frequency --folder "priced=$OUT" --folder "firm, per EV=$OUT/firm" \
        --methods "oracle,rule:price_following,$PERFECT_TRAINED" --out "$OUT/compare" ;;
    *) echo "run.sh: unknown step '$step' (reference admm firm admm-mpc learned compare frequency)" >&2
       exit 2 ;;
  esac
done
