#!/usr/bin/env bash
# reports/evaluation-declared/: every method on the 31 December days under ev.forecast: declared
# (the drivers' declarations plan the day ahead; the day deviates by the ACN-fitted errors,
# docs/forecast.md). Each evaluation goes on with the days it lacks (--resume).
#   [PRESENCE=Q] reports/evaluation-declared/run.sh [STEP ...]
#   steps: reference admm firm admm-mpc compare firm-pool firm-backup frequency firm-learned
#   firm-admm firm-admm-mpc firm-compare (default: the first five, in order)
# firm-learned evaluates the finished training runs of FIRM_RUNS (runs folders, their policies
# not all kept in reports/) under per-EV firm FR; firm-compare writes firm-compare/table.md, every
# method under firm FR as compare writes it for priced FR.
# Since the TSO stops at a node count (tso.node_limit, the same schedules on any machine) the
# month is re-run into node-limit/; the folders beside it were made with the 30-s stop.
# The learned policies come from reports/learning/train_runs.sh 800 runs/learning-bound
# reports/learning-bound ev.forecast=declared train.mean_bound_coef=1.0 (its report step
# evaluates them on December).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
./scripts/bootstrap >&2
# shellcheck disable=SC1091
source scripts/env.sh
# node-limit/ was made before the presence filter existed, i.e. with
# ev.declarations.presence_min_share 0 (every declared tick counted on), which PRESENCE=0 (the
# default here) pins; PRESENCE=0.6 (the scenario default since 2026-12-24, reports/presence/)
# writes presence-0.6/ instead.
PRESENCE=${PRESENCE:-0}
OUT=reports/evaluation-declared/node-limit
[ "$PRESENCE" != 0 ] && OUT=reports/evaluation-declared/presence-$PRESENCE
D=(--days december --set ev.forecast=declared --set "ev.declarations.presence_min_share=$PRESENCE"
  --resume --no-progress)
SHIPPED=policies/la-dppo-ieee33-120ev-declared-seed0.pt
PERFECT_TRAINED=policies/la-dppo-ieee33-120ev-seed0.pt
LEARNING=reports/learning-bound/december
REFERENCE_POLICIES="$SHIPPED,$PERFECT_TRAINED"
PPO_LEARNING=""
FIRM_RUNS_DEFAULT=runs/learning-bound
if [ "$PRESENCE" != 0 ]; then  # the policy and the nine runs trained under the filter
  SHIPPED=policies/la-dppo-ieee33-120ev-presence-seed1.pt
  LEARNING=reports/learning-presence/december
  PPO_LEARNING=reports/learning-ppo/e4m4lr1e-4/december  # reports/learning-ppo/run.sh 800 4 4 1e-4
  FIRM_RUNS_DEFAULT="runs/learning-presence runs/learning-ppo/e4m4lr1e-4"
  REFERENCE_POLICIES="policies/la-dppo-ieee33-120ev-declared-seed0.pt,$PERFECT_TRAINED,$SHIPPED"
fi
FIRM_RUNS=${FIRM_RUNS:-$FIRM_RUNS_DEFAULT}
FIRM=(--set ev.fr_delivery=firm)
FIRM_BACKUP_MW=5  # benchmarks/README.md, firm_offer_draws.py: the least B of 2, 5, 10 leaving no period below
steps=("$@")
[ ${#steps[@]} -eq 0 ] && steps=(reference admm firm admm-mpc compare)
for step in "${steps[@]}"; do
  case "$step" in
    reference)  # the oracle, the rules and both shipped policies
      ./scripts/evaluate --policy "oracle,rule:price_following,rule:uncoordinated,$REFERENCE_POLICIES" \
        --out "$OUT/reference" "${D[@]}" ;;
    admm)  # the paper's benchmark: ADMM over 5 reduced joint EV/demand/PV scenarios
      ./scripts/evaluate --policy admm --out "$OUT/admm" "${D[@]}" ;;
    firm)  # firm FR: the hosts offer what their EVs can hold by their declarations, the TSO
      # re-plans with the offers; the frequency table's second half
      ./scripts/evaluate --policy "oracle,rule:price_following,$SHIPPED" --out "$OUT/firm" \
        "${FIRM[@]}" "${D[@]}" ;;
    firm-pool)  # firm FR answered for by each host (ev.firm_pool: host) with the settings chosen
      # on four November training days (benchmarks/firm_offer_draws.py): offers over 20 draws,
      # the EVs' energies planned for a 60 % margin above the award
      ./scripts/evaluate --policy "oracle,rule:price_following,$SHIPPED" --out "$OUT/firm-pool" \
        --set ev.fr_delivery=firm --set ev.firm_pool=host --set ev.declarations.firm_offer_draws=20 \
        --set ev.firm_pool_margin=0.6 "${D[@]}" ;;
    firm-backup)  # firm-pool with the TSO holding B MW of units' reserve against the EVs'
      # shortfall (tso.firm_backup_mw), B chosen on the same four November days
      ./scripts/evaluate --policy "oracle,rule:price_following,$SHIPPED" --out "$OUT/firm-backup" \
        --set ev.fr_delivery=firm --set ev.firm_pool=host --set ev.declarations.firm_offer_draws=20 \
        --set ev.firm_pool_margin=0.6 --set tso.firm_backup_mw=$FIRM_BACKUP_MW "${D[@]}" ;;
    admm-mpc)  # the same plan re-planned hourly over the shrinking horizon (hours a day here)
      ./scripts/evaluate --policy admm-mpc --out "$OUT/admm-mpc" "${D[@]}" ;;
    compare)  # under the filter also independent PPO (4 epochs x 4 minibatches) where evaluated
      learning=(--learning "$LEARNING")
      [ -n "$PPO_LEARNING" ] && [ -d "$PPO_LEARNING" ] && learning+=(--learning "$PPO_LEARNING")
      python -m tsodso_experiments.compare "${learning[@]}" \
        --away-from "$OUT/reference" \
        --evaluations "$OUT/reference" "$OUT/admm" "$OUT/admm-mpc" --out "$OUT" ;;
    frequency)  # the frequency table: priced, firm per EV and pooled firm FR side by side
      python -m tsodso_experiments.frequency --folder "priced=$OUT/reference" \
        --folder "firm, per EV=$OUT/firm" \
        --folder "firm, pooled by host (20 draws, margin 0.6)=$OUT/firm-pool" \
        --folder "firm, pooled, units holding $FIRM_BACKUP_MW MW against a shortfall=$OUT/firm-backup" \
        --methods "oracle,rule:price_following,$SHIPPED" --out "$OUT" ;;
    firm-learned | firm-admm | firm-admm-mpc | firm-compare)  # every method under per-EV firm FR
      reports/evaluation-declared/firm_steps.sh "$step" "$OUT" "$FIRM_RUNS" "${D[@]}" ;;
    *) echo "run.sh: unknown step '$step' (reference admm firm admm-mpc compare firm-pool firm-backup frequency firm-learned firm-admm firm-admm-mpc firm-compare)" >&2
       exit 2 ;;
  esac
done
