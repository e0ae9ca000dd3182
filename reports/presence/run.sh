#!/usr/bin/env bash
# reports/presence/: choosing ev.declarations.presence_min_share q on the 30 November training
# days (never December): the TSO counts on an EV only at ticks where it is plugged in in at
# least q of 20 scenario draws (tsodso_core.fleet.likely_presence). For each q, the oracle,
# price-following and the shipped policy under ev.forecast: declared, priced FR (each folder
# resumable), then the table (table.md) of totals, FR revenue, the κ owed by EVs away and the
# periods whose delivered nadir falls below 49.2 Hz, per method and q. The criterion, stated
# before the runs: the largest mean total of the three methods.
#   reports/presence/run.sh [Q ...]   (default 0 0.5 0.6 0.7 0.8 0.9)
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$ROOT"
./scripts/bootstrap >&2
# shellcheck disable=SC1091
source scripts/env.sh
OUT=reports/presence
SHIPPED=policies/la-dppo-ieee33-120ev-declared-seed0.pt
qs=("$@")
[ ${#qs[@]} -eq 0 ] && qs=(0 0.5 0.6 0.7 0.8 0.9)
for q in "${qs[@]}"; do
  ./scripts/evaluate --policy "oracle,rule:price_following,$SHIPPED" --split train \
    --days november --set ev.forecast=declared --set "ev.declarations.presence_min_share=$q" \
    --out "$OUT/q$q" --resume --no-progress
done
python - "$OUT" "${qs[@]}" <<'PY'
import json, sys
from pathlib import Path
out, qs = Path(sys.argv[1]), sys.argv[2:]
cols = [("total GBP", "cumulative_total_gbp"), ("FR", "cumulative_fr_revenue_gbp"),
        ("penalty", "cumulative_penalty_gbp"), ("of which EVs away", "cumulative_penalty_away_gbp"),
        ("satisfaction", "mean_user_satisfaction"),
        ("periods below 49.2 Hz", "n_periods_nadir_below_limit_delivered")]
lines = ["| q | method | days | " + " | ".join(c for c, _ in cols) + " |",
         "|---|---|---|" + "---|" * len(cols)]
means = {}
for q in qs:
    s = json.loads((out / f"q{q}" / "summary.json").read_text())
    for name, m in s["methods"].items():
        vals = [f"{m[k]:.3f}" if k == "mean_user_satisfaction" else f"{m[k]:,.1f}"
                if isinstance(m[k], float) else f"{m[k]:,}" for _, k in cols]
        lines.append(f"| {q} | {name} | {m['days']} | " + " | ".join(vals) + " |")
    means[q] = sum(m["cumulative_total_gbp"] for m in s["methods"].values()) / len(s["methods"])
best = max(means, key=means.get)
lines += ["", "| q | mean total of the three methods (GBP) |", "|---|---|"]
lines += [f"| {q} | {v:,.1f}{' (largest)' if q == best else ''} |" for q, v in means.items()]
(out / "table.md").write_text("`reports/presence/run.sh " + " ".join(qs) + "`\n\n" + "\n".join(lines) + "\n")
print("\n".join(lines))
PY
