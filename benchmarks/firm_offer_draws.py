"""Choose ``ev.firm_pool``, ``ev.declarations.firm_offer_draws``, ``ev.firm_pool_margin`` and
``tso.firm_backup_mw`` on training days (never December): firm FR under ``ev.forecast:
declared``, for each pooling, N, margin and backup, the periods whose delivered nadir falls below
its limit, the reserve delivered against R̃', the largest shortfall of a period, and the revenue
of a method.

    .venv/bin/python benchmarks/firm_offer_draws.py --pool ev host --draws 0 5 20 --margin 0 \
        --method rule:price_following --days 2016-11-02,2016-11-09,2016-11-16,2016-11-23

Prints one JSON line per (pooling, N, margin, backup) (sums over the days) and the wall time. Each
re-plans the TSO with its own offers (new cache entries; the first rounds are shared).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import time
import warnings
from pathlib import Path

import _paths  # noqa: F401  (puts the workspace on sys.path)

from tsodso_core.scenario import load_scenario
from tsodso_env.env import TsoDsoEvEnv
from tsodso_experiments.evaluate import evaluate_day, load_method

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=str(ROOT / "config/scenarios/ieee33_train.yaml"))
    p.add_argument("--draws", type=int, nargs="+", default=[0, 5, 20])
    p.add_argument("--pool", nargs="+", default=["ev"], choices=["ev", "host"])
    p.add_argument("--margin", type=float, nargs="+", default=[0.0], help="ev.firm_pool_margin")
    p.add_argument("--backup", type=float, nargs="+", default=[0.0], help="tso.firm_backup_mw")
    p.add_argument("--method", default="rule:price_following")
    p.add_argument("--days", default="2016-11-02,2016-11-09,2016-11-16,2016-11-23")
    args = p.parse_args()
    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    days = [dt.date.fromisoformat(d) for d in args.days.split(",")]
    runs = [
        (p_, n, m, b)
        for p_ in args.pool
        for n in args.draws
        for m in args.margin
        for b in args.backup
    ]
    for pool, n, margin, backup in runs:
        over = {
            "tso.firm_backup_mw": backup,
            "ev.forecast": "declared",
            "ev.fr_delivery": "firm",
            "ev.firm_pool": pool,
            "ev.firm_pool_margin": margin,
            "ev.declarations.firm_offer_draws": n,
        }
        scenario = load_scenario(Path(args.scenario), over)
        env = TsoDsoEvEnv(scenario, split="train", days=days)
        core = env.core
        t0 = time.perf_counter()
        out = {"firm_pool": pool, "firm_offer_draws": n, "firm_pool_margin": margin}
        out["firm_backup_mw"] = backup
        out["method"] = args.method
        out["days"] = len(days)
        sums: dict[str, float] = {}
        for day in days:
            row, freq = evaluate_day(core, load_method(args.method, core), day)
            keys = ("total_gbp", "fr_revenue_gbp", "penalty_gbp")
            for k in (*keys, "n_periods_nadir_below_limit_delivered"):
                sums[k] = sums.get(k, 0.0) + float(row[k])
            sched = sum(float(f["ev_reserve_scheduled_mw"]) for f in freq)
            deliv = sum(float(f["ev_reserve_delivered_mw"]) for f in freq)
            sums["reserve_scheduled_mw_periods"] = (
                sums.get("reserve_scheduled_mw_periods", 0) + sched
            )
            sums["reserve_delivered_mw_periods"] = (
                sums.get("reserve_delivered_mw_periods", 0) + deliv
            )
            short = max(
                float(f["ev_reserve_scheduled_mw"]) - float(f["ev_reserve_delivered_mw"])
                for f in freq
            )
            sums["largest_shortfall_mw"] = max(sums.get("largest_shortfall_mw", 0.0), short)
            sums["nadir_delivered_min_hz"] = min(
                sums.get("nadir_delivered_min_hz", 50.0),
                min(float(f["nadir_delivered_hz"]) for f in freq),
            )
        out.update({k: round(v, 3) for k, v in sums.items()})
        out["wall_s"] = round(time.perf_counter() - t0, 1)
        print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
