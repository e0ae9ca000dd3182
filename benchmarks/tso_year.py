"""Which days of 2016 have a frequency-secure TSO schedule for a scenario's case and fleet.

Solves the FC-UC of every day (SCIP with a loose gap: only feasibility is asked) as the TSO node
would, with the day's draw of the scenario's fleet, and counts the days that are infeasible, each
with the constraint family and first period the solver or the analytic pre-checks name. With
--precheck-only it runs the analytic pre-checks alone (about 20 s for the year): they are
necessary conditions, so a day they reject is infeasible, but a day they pass may still be.
Prints a table and, as its last line, one JSON object of the figures.
Run: .venv/bin/python benchmarks/tso_year.py [--scenario config/scenarios/default.yaml]
     [--first 2016-01-01] [--days 366] [--gap 0.2] [--time-limit 60] [--precheck-only]
     [--case-set demand.simbench_profile=hv_mixed1 ...]   (override keys of the case YAML)
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import statistics
import time
from pathlib import Path

import _paths  # noqa: F401  (the workspace's packages on sys.path)

REPO = Path(__file__).resolve().parents[1]

import yaml  # noqa: E402
from tqdm import tqdm  # noqa: E402

from tso_node.case import TsoCase, load_tso_case  # noqa: E402
from tso_node.day_ahead import DayAheadPlanner  # noqa: E402
from tso_node.fcuc import (  # noqa: E402
    CommitmentTimeoutError,
    SecurityInfeasibleError,
    solve_day_ahead,
)
from tso_node.security import precheck_day  # noqa: E402
from tsodso_core.scenario import load_scenario  # noqa: E402


def verdict(
    planner: DayAheadPlanner, case: TsoCase, day: dt.date, args: argparse.Namespace
) -> dict:
    """One day's outcome: feasible / infeasible (family, period) / timeout, and the time."""
    fc = planner.forecast(day)
    t0 = time.perf_counter()
    out: dict = {"day": day.isoformat()}
    try:
        if args.precheck_only:
            precheck_day(case, fc, day)
        else:
            solve_day_ahead(
                case,
                fc,
                day,
                time_limit_s=args.time_limit,
                mip_gap=args.gap,
                ev_end_at_least_initial=False,  # as the node solves it (tso_node.day_ahead)
            )
        out["verdict"] = "feasible"
    except SecurityInfeasibleError as exc:
        out.update(verdict="infeasible", family=exc.family, period=exc.period)
    except CommitmentTimeoutError:
        out["verdict"] = "timeout"
    out["solve_s"] = round(time.perf_counter() - t0, 2)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(REPO / "config/scenarios/default.yaml"))
    ap.add_argument("--first", default="2016-01-01", help="first day (ISO date)")
    ap.add_argument("--days", type=int, default=366, help="number of days from --first")
    ap.add_argument("--gap", type=float, default=0.2, help="SCIP gap: feasibility only")
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--precheck-only", action="store_true")
    ap.add_argument(
        "--case-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a key of the scenario's case YAML (dotted; VALUE read as YAML)",
    )
    args = ap.parse_args()
    planner = DayAheadPlanner.from_scenario(load_scenario(args.scenario))
    overrides = {}
    for item in args.case_set:
        key, sep, value = item.partition("=")
        if not sep or not key:
            ap.error(f"--case-set {item!r}: write KEY=VALUE, e.g. demand.peak_mw=12000")
        overrides[key] = yaml.safe_load(value)
    case = planner.case
    if overrides:
        case = load_tso_case(planner.scenario["tso"]["case"], overrides)
    first = dt.date.fromisoformat(args.first)
    days = [first + dt.timedelta(i) for i in range(args.days)]
    if days[-1].year != first.year:
        ap.error("the profiles cover one year (2016): lower --days or move --first")
    rows = [verdict(planner, case, d, args) for d in tqdm(days, unit="day", desc="FC-UC")]
    bad = [r for r in rows if r["verdict"] != "feasible"]
    print(f"{'day':12s} {'verdict':11s} {'period':>6s}  family")
    for r in bad:
        period, family = r.get("period", ""), r.get("family", "")
        print(f"{r['day']:12s} {r['verdict']:11s} {period!s:>6s}  {family}")
    times = [r["solve_s"] for r in rows]
    figures = {
        "scenario": args.scenario,
        "case_overrides": overrides,
        "mode": "precheck_only" if args.precheck_only else f"fcuc_gap_{args.gap:g}",
        "n_days": len(rows),
        "n_feasible": len(rows) - len(bad),
        "n_infeasible": sum(r["verdict"] == "infeasible" for r in rows),
        "n_timeout": sum(r["verdict"] == "timeout" for r in rows),
        "n_infeasible_december": sum(
            r["verdict"] == "infeasible" and r["day"][5:7] == "12" for r in rows
        ),
        "solve_median_s": round(statistics.median(times), 2),
        "solve_max_s": round(max(times), 2),
        "not_feasible_days": [r["day"] for r in bad],
    }
    print(f"{figures['n_feasible']} of {figures['n_days']} days feasible")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
