"""Benchmark: the oracle's day program (all EVs and the feeder, one Clarabel solve) with the EV
variables on their support against a variable on every tick and EV, side by side.

``tsodso_baselines.day_problem.EvBlock`` (``supported=True``, the default) makes P^c, P^d, Q a
variable only where an EV is plugged in, R only where its cap is positive and the stranded trip
energy only on trip ticks; ``EvBlock(supported=False)`` is the plain statement a user would
write first (and this project did until 2026-12-25): a (T, n) variable each, pinned to 0 where
the EV is away by 0 ≤ x ≤ 0 bounds and cones of radius 0, which leave the interior-point method
no interior. Both are the same program; the table gives per formulation the program's size,
Clarabel's iterations and status, the solve seconds (compilation apart) and the optimum, and
the ratio of the solve times.

Configurations (December days of the scenario files, each day's TSO schedule from the
day-ahead cache, solved first if missing, not timed):

* ``ieee33:120``: 120 EVs on the 33-bus feeder (``config/scenarios/ieee33_test_day.yaml``);
* ``ieee69:500``: 500 EVs on the 69-bus feeder (``ieee69_test_day.yaml``; the dense solve
  takes minutes).

Rerun: ``.venv/bin/python benchmarks/oracle_day.py`` (``--only ieee33:120``, ``--day
2016-12-01``; the cache is ``TSODSO_CACHE_DIR`` or ~/.cache/tsodso). Last line: the figures as
JSON.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import time
from pathlib import Path

import _paths  # noqa: F401  (the workspace's packages on sys.path)

ROOT = Path(__file__).resolve().parents[1]

from tsodso_baselines.clarabel_solver import CLARABEL_SOLVER  # noqa: E402
from tsodso_baselines.oracle import centralised_program, ev_day_of, grid_day_of  # noqa: E402
from tsodso_core.scenario import load_scenario  # noqa: E402
from tsodso_env.env import TsoDsoEvEnv  # noqa: E402

SCENARIOS = {"ieee33": "ieee33_test_day.yaml", "ieee69": "ieee69_test_day.yaml"}
TOL = 1e-7  # the oracle's tolerance (day_problem.solve)


def measure(core, supported: bool) -> dict:
    """Size, compile and solve seconds, iterations, status and optimum of one formulation."""
    prob = centralised_program(ev_day_of(core), grid_day_of(core), supported).problem
    t0 = time.perf_counter()
    data, _, _ = prob.get_problem_data(CLARABEL_SOLVER)
    compile_s = time.perf_counter() - t0
    prob.solve(solver=CLARABEL_SOLVER, tol_gap_abs=TOL, tol_gap_rel=TOL, tol_feas=TOL)
    stats = prob.solver_stats
    return {
        "variables": int(data["A"].shape[1]),
        "rows": int(data["A"].shape[0]),
        "compile_s": compile_s,
        "solve_s": float(stats.solve_time),
        "iterations": int(stats.num_iters),
        "status": prob.status,
        "welfare_gbp": -float(prob.value),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="ieee33:120,ieee69:500", help="feeder:n_ev, comma-separated")
    ap.add_argument("--day", default="2016-12-01", help="a December day")
    args = ap.parse_args()
    day = dt.date.fromisoformat(args.day)
    out = {}
    head = (
        f"{'config':<12}{'formulation':<12}{'vars':>9}{'rows':>9}{'iter':>6}  {'status':<20}"
        f"{'solve s':>9}{'welfare GBP':>14}"
    )
    print(head)
    print("-" * len(head))
    for spec in args.only.split(","):
        feeder, n_ev = spec.split(":")
        scenario = load_scenario(
            ROOT / "config/scenarios" / SCENARIOS[feeder], {"ev.n_ev": int(n_ev)}
        )
        env = TsoDsoEvEnv(scenario, split="test", days=[day])  # the evaluation's TSO settings
        env.core.reset_arrays(day=day)
        res = {}
        for name, supported in (("supported", True), ("dense", False)):
            res[name] = r = measure(env.core, supported)
            print(
                f"{spec:<12}{name:<12}{r['variables']:>9}{r['rows']:>9}{r['iterations']:>6}  "
                f"{r['status']:<20}{r['solve_s']:>9.1f}{r['welfare_gbp']:>14.4f}"
            )
        res["dense_over_supported_solve_s"] = res["dense"]["solve_s"] / res["supported"]["solve_s"]
        res["welfare_diff_gbp"] = res["supported"]["welfare_gbp"] - res["dense"]["welfare_gbp"]
        print(
            f"{spec}: dense / supported solve time ×{res['dense_over_supported_solve_s']:.1f}, "
            f"welfare supported − dense {res['welfare_diff_gbp']:+.2e} GBP"
        )
        out[spec] = res
    print(json.dumps({"day": args.day, **out}))


if __name__ == "__main__":
    main()
