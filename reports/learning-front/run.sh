#!/usr/bin/env bash
# Issue 21 §1, the communication-reward front of LA-DPPO: one setting changed at a time from the
# defaults (S = train.max_staleness 2, ξ = train.lapg_xi 0.1, σ² estimated; the rate tags
# change the actor's rate with S, the kl tags guard it by the step's KL), seeds 0-2, the same
# iterations, under the defaults otherwise; DPPO and PPO are the anchors of reports/learning-bound/
# (retrained under the same reward by reports/learning/train_runs.sh). Per setting the run
# folders' metrics.csv hold uploads, skipped, forced (by the staleness clock), upload_bytes and
# the training reward per iteration; train_runs.sh's report step evaluates December (reported,
# never used to choose: the default is chosen on the training reward).
#   reports/learning-front/run.sh [ITERATIONS] [TAG ...]   (default 800; all tags below)
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
ITER=${1:-800}
declare -A SETTINGS=(
  [default]=""
  [S1]="train.max_staleness=1"
  [S4]="train.max_staleness=4"
  [S8]="train.max_staleness=8"
  [Sinf]="train.max_staleness=100000"
  [xi0.01]="train.lapg_xi=0.01"
  [xi1]="train.lapg_xi=1.0"
  [xi10]="train.lapg_xi=10.0"
  [sigma0]="train.lapg_sigma2=0.0"
  [sigma0.1]="train.lapg_sigma2=0.1"
  [step]="train.threshold_basis=step"
  # the actor's rate scaled down with the staleness (a gradient up to S iterations old in
  # Adam's step: delayed-gradient methods are stable only at a rate that falls with the delay)
  [S4lr5e-4]="train.max_staleness=4 train.actor_lr=0.0005"
  [S8lr2.5e-4]="train.max_staleness=8 train.actor_lr=0.00025"
  [lr5e-4]="train.actor_lr=0.0005"
  # the rate left at 1e-3 but guarded by the step's KL (train.target_kl 0.01, rsl_rl's
  # desired_kl): divided by 1.5 after a step of KL > 0.02, back towards 1e-3 below 0.005
  [kl0.01]="train.target_kl=0.01"
  [S4kl0.01]="train.max_staleness=4 train.target_kl=0.01"
  [S8kl0.01]="train.max_staleness=8 train.target_kl=0.01"
)
tags=("${@:2}")
[ ${#tags[@]} -eq 0 ] && tags=(default Sinf S8 S4 S1 xi1 xi10 xi0.01 sigma0 sigma0.1 step lr5e-4 S4lr5e-4 S8lr2.5e-4 kl0.01 S4kl0.01 S8kl0.01)
for tag in "${tags[@]}"; do
  [[ -v "SETTINGS[$tag]" ]] || { echo "run.sh: unknown tag '$tag' (${!SETTINGS[*]})" >&2; exit 2; }
  # shellcheck disable=SC2086
  ALGOS=la-dppo reports/learning/train_runs.sh "$ITER" "runs/learning-front/$tag" \
    "reports/learning-front/$tag" ${SETTINGS[$tag]}
done
