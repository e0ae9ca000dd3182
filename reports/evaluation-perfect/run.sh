#!/usr/bin/env bash
# reports/evaluation-perfect/: December under ev.forecast: perfect, on this machine kind (2-core
# AMD EPYC, CI's), where the TSO's commitments differ from those of reports/evaluation/
# (reports/README.md, "On another machine"). tests/tsodso_experiments/test_perfect_reproduces.py
# re-evaluates one day of the reference step.
#   reports/evaluation-perfect/run.sh [STEP ...]   steps: reference shipped admm firm admm-mpc
#                                                  learned compare frequency firm-learned
#                                                  firm-admm firm-admm-mpc firm-compare
#                                                  (default: reference, the committed table)
# reference: the oracle, the policy trained under perfect and the rules, into this folder (as
# committed on 2026-12-18); shipped: the shipped default policy into shipped/; admm, firm,
# admm-mpc: into admm/, firm/, admm-mpc/ (each resumable);
# learned: the declared-trained LA-DPPO and DPPO seeds of reports/learning-bound/ (its kept
# policies; PPO's policy sets are not kept) into learned/<algo>-seed<k>/; compare: the table
# (table.md, summary.json) over the days every folder has. LEARNED_FROM and LEARNED_TO name
# another set: the policy files (*.pt) of a folder, or the finished runs (policy.pt,
# ppo_policies.pt) of a runs folder, each into LEARNED_TO/<algo>-seed<k>/ (as train.json says),
# e.g. LEARNED_FROM=runs/learning-presence LEARNED_TO=learned-presence (LA-DPPO and DPPO
# trained under the default settings) or LEARNED_FROM=runs/learning-ppo/e4m4lr1e-4
# LEARNED_TO=learned-ppo; compare then reads LEARNED_TO and writes compare-presence/ (the
# suffix of LEARNED_TO) beside compare/. EXTRA_LEARNED (space-separated folders of
# <algo>-seed<k> evaluations) joins compare's table, e.g. LEARNED_TO=learned-presence
# EXTRA_LEARNED=reports/evaluation-perfect/learned-ppo: PPO's rows beside LA-DPPO's and DPPO's.
# firm-learned, firm-admm, firm-admm-mpc: the finished runs of FIRM_RUNS (runs folders; default
# the LA-DPPO, DPPO and PPO runs trained under the default settings), the uncoordinated rule
# with admm, and admm-mpc under per-EV firm FR, into firm-learned/, firm-admm/, firm-admm-mpc/
# (reports/evaluation-declared/firm_steps.sh); firm-compare: firm-compare/table.md, every
# method under firm FR.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
./scripts/bootstrap >&2
# shellcheck disable=SC1091
source scripts/env.sh
OUT=reports/evaluation-perfect
D=(--days december --set ev.forecast=perfect --resume --no-progress)
PERFECT_TRAINED=policies/la-dppo-ieee33-120ev-seed0.pt
SHIPPED=policies/la-dppo-ieee33-120ev-guarded-seed1.pt  # today's default (declared-trained)
LEARNED_FROM=${LEARNED_FROM:-reports/learning-bound/policies}
LEARNED_TO=$OUT/${LEARNED_TO:-learned}
FIRM_RUNS=${FIRM_RUNS:-runs/learning-presence runs/learning-ppo/e4m4lr1e-4}
FIRM=(--set ev.fr_delivery=firm)
steps=("$@")
[ ${#steps[@]} -eq 0 ] && steps=(reference)
for step in "${steps[@]}"; do
  case "$step" in
    reference)
      ./scripts/evaluate \
        --policy "$PERFECT_TRAINED,oracle,rule:price_following,rule:uncoordinated" \
        --out "$OUT" "${D[@]}" ;;
    shipped)  # the shipped default policy (trained under declared) under perfect: issue 21 §2
      ./scripts/evaluate --policy "$SHIPPED" --out "$OUT/shipped" "${D[@]}" ;;
    admm)  # the EVs known, the feeder's demand/PV over 5 reduced scenarios
      ./scripts/evaluate --policy admm,admm-perfect --out "$OUT/admm" "${D[@]}" ;;
    firm)
      ./scripts/evaluate --policy "oracle,rule:price_following,$PERFECT_TRAINED" \
        --out "$OUT/firm" "${FIRM[@]}" "${D[@]}" ;;
    firm-learned | firm-admm | firm-admm-mpc | firm-compare)  # every method under per-EV firm FR
      reports/evaluation-declared/firm_steps.sh "$step" "$OUT" "$FIRM_RUNS" "${D[@]}" ;;
    admm-mpc)  # re-plans correct only for the feeder's scenarios here
      ./scripts/evaluate --policy admm-mpc --out "$OUT/admm-mpc" "${D[@]}" ;;
    learned)
      compgen -G "$LEARNED_FROM/*.pt" > /dev/null || compgen -G "$LEARNED_FROM/*/train.json" > /dev/null || {
        echo "run.sh: LEARNED_FROM=$LEARNED_FROM holds no *.pt and no run folders (*/train.json): name a policies folder or a runs folder" >&2
        exit 2
      }
      if compgen -G "$LEARNED_FROM/*.pt" > /dev/null; then
        for pt in "$LEARNED_FROM"/*.pt; do
          ./scripts/evaluate --policy "$pt" --out "$LEARNED_TO/$(basename "$pt" .pt)" "${D[@]}"
        done
      else  # a runs folder: each finished run under its algorithm and seed
        reports/learning/evaluate_runs.sh "$LEARNED_FROM" "$LEARNED_TO" "${D[@]}"
      fi ;;
    compare)
      evals=("$OUT")
      for sub in admm admm-mpc; do [ -f "$OUT/$sub/evaluation.csv" ] && evals+=("$OUT/$sub"); done
      # --away-from: the reference rows predate the penalty of EVs away (0 under perfect: no EV
      # is scheduled while away), so admm/'s rows of the same days give it
      learning=(--learning "$LEARNED_TO")
      for extra in ${EXTRA_LEARNED:-}; do learning+=(--learning "$extra"); done
      python -m tsodso_experiments.compare "${learning[@]}" --evaluations "${evals[@]}" \
        --away-from "$OUT/admm" --out "$OUT/compare${LEARNED_TO#"$OUT"/learned}" ;;
    frequency)  # priced and per-EV firm FR side by side (compare/frequency.md)
      python -m tsodso_experiments.frequency --folder "priced=$OUT" --folder "firm, per EV=$OUT/firm" \
        --methods "oracle,rule:price_following,$PERFECT_TRAINED" --out "$OUT/compare" ;;
    *) echo "run.sh: unknown step '$step' (reference shipped admm firm admm-mpc learned compare frequency firm-learned firm-admm firm-admm-mpc firm-compare)" >&2
       exit 2 ;;
  esac
done
