"""Choose ADMM's ρ and over-relaxation on a training day (never December): iterations, wall
time and the gap to the centralised optimum of the same scenario problem.

    .venv/bin/python benchmarks/admm_tune.py --day 2016-11-16 --n-ev 8 --rho 1e-3 3e-3 1e-2 \
        --relaxation 1.0 1.6

Prints one JSON line per setting. The same reduced scenarios (``tsodso_baselines.scenarios``,
drawn from the day's neighbouring months, the day itself excluded) feed both solves.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import warnings
from pathlib import Path

import _paths  # noqa: F401  (puts the workspace on sys.path)

from tsodso_baselines.admm import AdmmConfig, solve_admm, station_groups
from tsodso_baselines.oracle import ev_day_of, grid_day_of, solve_centralised
from tsodso_baselines.scenarios import reduced_cases
from tsodso_core.scenario import load_scenario
from tsodso_env.env import TsoDsoEvEnv

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=str(ROOT / "config/scenarios/ieee33_train.yaml"))
    p.add_argument("--day", default="2016-11-16")
    p.add_argument("--n-ev", type=int, default=8)
    p.add_argument("--scenarios", type=int, default=5)
    p.add_argument(
        "--rho",
        type=float,
        nargs="+",
        default=[1e-3, 3e-3, 1e-2],
        help="ρ·c̄, GBP per kW per tick (AdmmConfig.rho_gbp_per_kw)",
    )
    p.add_argument("--relaxation", type=float, nargs="+", default=[1.0])
    p.add_argument("--max-iterations", type=int, default=60, help="cut a setting off here")
    args = p.parse_args()
    warnings.simplefilter("ignore", UserWarning)  # Clarabel's "may be inaccurate" notes
    day = dt.date.fromisoformat(args.day)
    scenario = load_scenario(args.scenario, {"ev.n_ev": args.n_ev})
    env = TsoDsoEvEnv(scenario, split="train", days=[day])
    core = env.core
    core.reset_arrays(day=day)
    ev = ev_day_of(core)
    grid = grid_day_of(core, reduced_cases(core.dso, day, args.scenarios))
    central = solve_centralised(ev, grid)
    groups = station_groups(core.fleet.station_index)
    for rho in args.rho:
        for alpha in args.relaxation:
            res = solve_admm(
                ev,
                grid,
                groups,
                AdmmConfig(
                    rho_gbp_per_kw=rho, relaxation=alpha, max_iterations=args.max_iterations
                ),
            )
            gap = (central.welfare_gbp - res.welfare_gbp) / abs(central.welfare_gbp)
            rec = {
                "day": args.day,
                "n_ev": args.n_ev,
                "rho_gbp_per_kw": rho,
                "relaxation": alpha,
                "converged": res.converged,
                "iterations": res.iterations,
                "wall_s": round(res.wall_s, 1),
                "relative_gap": gap,
                "central_s": round(central.solve_s, 1),
            }
            print(json.dumps(rec), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
