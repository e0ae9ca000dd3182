#!/usr/bin/env bash
# Issue 21 §2 under `perfect`: does training longer reach the oracle? The November choice among
# the `time` runs with the reference's std floor (KL=0.01 FORECAST=perfect TAG=floor1e-3
# EXTRA="train.min_std=0.001 train.mean_bound_coef=0" run.sh 800 time: seed 1, November
# 8,271.5 against seed 0's 8,242.0) continued to ITERATIONS in all: its run folder copied to
# runs/learning-obs-kl0.01-perfect-floor1e-3-long/ and resumed there (scripts/train --resume
# --episodes: bit-identical to one uninterrupted run), so the 800-iteration run stays as it was.
# Its policy is kept in kl0.01/perfect/floor1e-3/long/policies/ and evaluated under perfect on
# the 30 November training days (long/november/, beside the 800-iteration policies' and the
# references' rows in ../november/ and ../november-reference/) and on December (long/december/,
# reported, never used to choose).
#   reports/learning-obs/long.sh [ITERATIONS]   (default 2400)
# Resumable: the copy is made once, a run cut off resumes from its checkpoint.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
ITER=${1:-2400}
SRC=$(grep -l '"seed": 1,' runs/learning-obs-kl0.01-perfect-floor1e-3/time/*/train.json | head -1 | xargs -r dirname)
[ -n "$SRC" ] || { echo "long.sh: seed 1's run is not in runs/learning-obs-kl0.01-perfect-floor1e-3/time/ (run.sh first)" >&2; exit 2; }
RUNS=runs/learning-obs-kl0.01-perfect-floor1e-3-long
OUT=reports/learning-obs/kl0.01/perfect/floor1e-3/long
RUN=$RUNS/$(basename "$SRC")
./scripts/bootstrap >&2
# shellcheck disable=SC1091
source scripts/env.sh
mkdir -p "$RUNS" "$OUT/policies"
[ -d "$RUN" ] || cp -r "$SRC" "$RUN"
./scripts/train --resume "$RUN" --episodes "$ITER" --no-progress > "$RUNS/log.txt" 2>&1
cp "$RUN/policy.pt" "$OUT/policies/la-dppo-seed1-$ITER.pt"
for split in november december; do
  s=train
  [ "$split" = december ] && s=test
  ./scripts/evaluate --policy "$OUT/policies/la-dppo-seed1-$ITER.pt" --split "$s" \
    --days "$split" --out "$OUT/$split" --resume --no-progress --set ev.forecast=perfect
done
