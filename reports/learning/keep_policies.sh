#!/usr/bin/env bash
# Keep the final policy of every finished training run of a runs folder (train_runs.sh's
# RUNS_DIR) as POLICIES_DIR/<algo>-seed<k>.pt, the small files reports/ commits. The runs are
# those python -m tsodso_experiments.finished_runs lists (the others are named on stderr).
#   reports/learning/keep_policies.sh RUNS_DIR POLICIES_DIR
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: keep_policies.sh RUNS_DIR POLICIES_DIR" >&2; exit 2; }
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
"$ROOT/scripts/bootstrap" >&2
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
finished=$(python -m tsodso_experiments.finished_runs "$1")
mkdir -p "$2"
while IFS=$'\t' read -r name pt; do
  [ -n "$name" ] || continue
  cp "$pt" "$2/$name.pt"
done <<< "$finished"
