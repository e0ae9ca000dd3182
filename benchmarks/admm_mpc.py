"""Benchmark: seconds of ADMM-MPC's day plan and hourly re-plans (``--policy admm-mpc``) on a
training day (never December), split into cvxpy compilation, Clarabel and the rest.

    .venv/bin/python benchmarks/admm_mpc.py --day 2016-11-16 --replans 2 --repeats 3

What ``scripts/evaluate --policy admm-mpc`` runs on a day, cut short: the training scenario's
120 EVs under ``ev.forecast: declared``, ``AdmmMpc`` with the evaluation's 5 reduced feeder
cases, its plan at tick 0 and its first ``--replans`` re-plans (ticks 4, 8, …), the environment
stepped on the plans' actions in between (each tick's group split is timed apart). Per plan:

* ``compile``: cvxpy's compilation in the first solve of each program (the DSO's Z-update and
  each station group's X-update, built anew for every shrinking horizon), DPP tensors included;
* ``solve``: the rest of every solve, which is Clarabel's set-up and solve (cvxpy's parameter
  update and read-out around it are milliseconds);
* ``rest``: building the cvxpy programs, the plan's bookkeeping (the wall time less the two
  above).

(Clarabel's own ``solve_time`` is not used: on this machine it exceeds the wall time of the
call, being summed over Clarabel's threads.)

``wall`` and ``cpu`` (this process's CPU seconds, all threads: on a shared machine the steadier
figure) are the plan's as a whole. ``--repeats`` runs the whole thing that many times in one
process (each from a reset day) and reports medians. ``--save FILE.npz`` keeps every plan's
schedule (P, Q, R of every EV and tick), iterations and residuals; ``--compare FILE.npz`` then
prints the largest differences of this run's plans from a saved run (e.g. of another commit, in
a ``git worktree``).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import statistics
import time
import warnings
from pathlib import Path

import _paths  # noqa: F401  (the workspace's packages on sys.path)
import numpy as np

from tsodso_baselines import admm
from tsodso_baselines.mpc import AdmmMpc
from tsodso_baselines.oracle import grid_day_of
from tsodso_baselines.scenarios import reduced_cases
from tsodso_core.scenario import load_scenario
from tsodso_env.env import TsoDsoEvEnv

ROOT = Path(__file__).resolve().parents[1]
ADMM_SCENARIOS = 5  # tsodso_experiments.evaluate.ADMM_SCENARIOS


class SolveLog:
    """Wraps ``admm.solve`` (the solves of ADMM's programs) to split their wall time into the
    first solve's compilation and the rest; the solves themselves are unchanged."""

    def __init__(self) -> None:
        self.compile_s = self.solve_s = 0.0
        self.solves = 0
        self._solve = admm.solve
        admm.solve = self._timed

    def _timed(self, problem, tol: float = 1e-7) -> float:
        first = problem._cache.param_prog is None  # compiled at this solve
        secs = self._solve(problem, tol)
        compile_s = (problem.compilation_time or 0.0) if first else 0.0
        self.compile_s += compile_s
        self.solve_s += secs - compile_s
        self.solves += 1
        return secs

    def take(self) -> dict[str, float]:
        out = {"compile_s": self.compile_s, "solve_s": self.solve_s, "solves": self.solves}
        self.compile_s = self.solve_s = 0.0
        self.solves = 0
        return out


def run_once(core, day: dt.date, replans: int, log: SolveLog) -> tuple[list[dict], list[float]]:
    """The plan and ``replans`` re-plans: one record per plan, and the seconds of the other
    ticks' actions (the group split)."""
    mpc = AdmmMpc(lambda c: grid_day_of(c, reduced_cases(c.dso, c.day, ADMM_SCENARIOS)))
    core.reset_arrays(day=day)
    plans, split_s = [], []

    def record(tick: int, wall: float, cpu: float) -> None:
        res = mpc.last
        plans.append(
            {
                "tick": tick,
                "wall_s": wall,
                "cpu_s": cpu,
                "iterations": res.iterations,
                **log.take(),
                "schedule": (res.schedule.p_kw, res.schedule.q_kvar, res.schedule.fr_kw),
                "primal_residual_kw": np.array(res.primal_residual_kw),
                "dual_residual_gbp_per_kw": np.array(res.dual_residual_gbp_per_kw),
                "objective_gbp": np.array(res.objective_gbp),
            }
        )

    log.take()
    t0, c0 = time.perf_counter(), time.process_time()
    mpc.begin_day(core)
    record(0, time.perf_counter() - t0, time.process_time() - c0)
    done = False
    while not done and len(plans) <= replans:
        n_before = len(mpc.replan_ticks)
        t0, c0 = time.perf_counter(), time.process_time()
        actions = mpc.act()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if len(mpc.replan_ticks) > n_before:
            record(core.tick, wall, cpu)
        else:
            split_s.append(wall)
        _, _, done, _ = core.step_arrays(actions)
    return plans, split_s


def _compare(plans: list[dict], path: Path) -> dict[str, float]:
    """Largest differences of ``plans`` (the first run's) from a ``--save`` file."""
    other = np.load(path)
    worst = {"schedule_max_abs": 0.0, "schedule_max_rel": 0.0, "residual_max_rel": 0.0}
    for k, p in enumerate(plans):
        if int(other[f"iterations_{k}"]) != p["iterations"]:
            worst["iterations_differ_at_plan"] = k
        for name, arr in zip(("p", "q", "r"), p["schedule"], strict=True):
            ref = other[f"{name}_{k}"]
            d = np.abs(arr - ref)
            worst["schedule_max_abs"] = max(worst["schedule_max_abs"], float(d.max()))
            scale = max(float(np.abs(ref).max()), 1e-12)
            worst["schedule_max_rel"] = max(worst["schedule_max_rel"], float(d.max()) / scale)
        for name in ("primal_residual_kw", "dual_residual_gbp_per_kw", "objective_gbp"):
            ref = other[f"{name}_{k}"]
            if ref.shape != p[name].shape:
                worst["residual_max_rel"] = float("inf")
                continue
            rel = np.abs(p[name] - ref) / np.maximum(np.abs(ref), 1e-12)
            worst["residual_max_rel"] = max(worst["residual_max_rel"], float(rel.max()))
    return worst


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=str(ROOT / "config/scenarios/ieee33_train.yaml"))
    p.add_argument("--day", default="2016-11-16", help="a training day (January-November)")
    p.add_argument("--replans", type=int, default=2, help="re-plans after the tick-0 plan")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--save", type=Path, help="write the first run's plans to this .npz")
    p.add_argument("--compare", type=Path, help="compare the first run's plans with this .npz")
    args = p.parse_args()
    day = dt.date.fromisoformat(args.day)
    if day.month == 12:
        p.error("December is the test month: benchmark on a training day")
    warnings.simplefilter("ignore", UserWarning)  # Clarabel's "may be inaccurate" notes
    scenario = load_scenario(args.scenario, {"ev.forecast": "declared"})
    core = TsoDsoEvEnv(scenario, split="train", days=[day]).core
    log = SolveLog()
    runs = [run_once(core, day, args.replans, log) for _ in range(args.repeats)]
    keys = ("wall_s", "cpu_s", "compile_s", "solve_s")
    print(
        f"{args.day}, {core.n} EVs, plan at tick 0 and {args.replans} re-plans, "
        f"{args.repeats} run(s); medians over runs, seconds"
    )
    print(
        f"{'tick':>5} {'iters':>5} {'wall':>8} {'cpu':>8} {'compile':>8} {'solve':>8} {'rest':>8}"
    )
    table = []
    for k in range(len(runs[0][0])):
        med = {key: statistics.median(r[0][k][key] for r in runs) for key in keys}
        first = runs[0][0][k]
        rest = med["wall_s"] - med["compile_s"] - med["solve_s"]
        table.append({"tick": first["tick"], "iterations": first["iterations"], **med})
        print(
            f"{first['tick']:>5} {first['iterations']:>5} {med['wall_s']:>8.2f} "
            f"{med['cpu_s']:>8.2f} {med['compile_s']:>8.2f} {med['solve_s']:>8.2f} {rest:>8.2f}"
        )
    split = statistics.median(s for r in runs for s in r[1]) if runs[0][1] else float("nan")
    print(f"group split, the other ticks: median {split * 1e3:.1f} ms")
    summary = {
        "day": args.day,
        "n_ev": int(core.n),
        "repeats": args.repeats,
        "plan_s_median": table[0]["wall_s"],
        "replan_s_median": statistics.median(t["wall_s"] for t in table[1:]) if table[1:] else None,
        "plan_cpu_s_median": table[0]["cpu_s"],
        "replan_cpu_s_median": (
            statistics.median(t["cpu_s"] for t in table[1:]) if table[1:] else None
        ),
        "plan_compile_s": table[0]["compile_s"],
        "replan_compile_s_median": (
            statistics.median(t["compile_s"] for t in table[1:]) if table[1:] else None
        ),
        "plan_solve_s": table[0]["solve_s"],
        "iterations": [t["iterations"] for t in table],
        "split_ms_median": split * 1e3,
        "wall_s_per_plan": [[round(r[0][k]["wall_s"], 2) for r in runs] for k in range(len(table))],
    }
    plans = runs[0][0]
    if args.save:
        arrays = {}
        for k, rec in enumerate(plans):
            for name, arr in zip(("p", "q", "r"), rec["schedule"], strict=True):
                arrays[f"{name}_{k}"] = arr
            arrays[f"iterations_{k}"] = np.array(rec["iterations"])
            for name in ("primal_residual_kw", "dual_residual_gbp_per_kw", "objective_gbp"):
                arrays[f"{name}_{k}"] = rec[name]
        np.savez(args.save, **arrays)
    if args.compare:
        diff = _compare(plans, args.compare)
        print(f"against {args.compare}: {diff}")
        summary["compare"] = diff
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
