"""Benchmark: ticks per second of the stage-2 EV environment (DSO solve included), one process.

Configurations (the scenario files' test day, 2016-12-07, a full day of 96 ticks):

* 120 EVs on the modified IEEE 33-bus feeder (``config/scenarios/ieee33_test_day.yaml``);
* 500 and 700 EVs on the modified IEEE 69-bus feeder (``config/scenarios/ieee69_test_day.yaml``).

Every agent is one vehicle on the feeder and 6000 / n_ev vehicles at the TSO (the TSO case is
sized for 120 agents x 50 vehicles).

For each, the day-ahead TSO schedule comes from the disk cache (``DayAheadProvider``; solved
first if missing — that solve is reported but not part of the tick rate). Then ``--days``
episodes of the same day are stepped with seeded uniform random actions in the action box,
through both interfaces, side by side:

* the array path ``VectorEnvCore.step_arrays`` (what a batched trainer uses);
* the PettingZoo dict path ``TsoDsoEvEnv.step`` (action dicts built before the clock starts).

A tick = action mapping + per-bus aggregation + DistFlow solve + rewards + next observations.
"DSO ms" is ``TickResult.solve_time_ms`` (data update, Clarabel solve, read-out); "rest ms" is
the step time minus that. Resets are not timed into the rate. Memory: the process's resident
set after each config, and its growth during it.

Rerun: ``.venv/bin/python benchmarks/env_step.py`` (``--days 3``, ``--cache-dir DIR``,
``--only ieee33:120``, ``--tso-time-limit-s 120``). The first run solves the three day-ahead
schedules (about 2 minutes each); later runs read them from the cache.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import _paths  # noqa: F401  (the workspace's packages on sys.path)
import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from ev_agents.dispatch import ACTION_DIM, ACTION_HIGH, ACTION_LOW  # noqa: E402
from tso_node.schedules import DayAheadProvider  # noqa: E402
from tsodso_core.scenario import load_scenario  # noqa: E402
from tsodso_env.env import TsoDsoEvEnv  # noqa: E402

CONFIGS = (("ieee33", 120), ("ieee69", 500), ("ieee69", 700))
# Vehicles the TSO sees in every config: the TSO case is sized for 120 agents x 50 vehicles, so
# each agent stands for 6000 / n_ev vehicles (fleet cohort_size); the feeder sees one vehicle per
# agent either way.
TSO_VEHICLES = 6000.0
TARGET_TICKS_PER_S = 300.0  # for 120 EVs on ieee33


def _actions(rng: np.random.Generator, n: int, n_ticks: int) -> np.ndarray:
    return rng.uniform(ACTION_LOW, ACTION_HIGH, size=(n_ticks, n, ACTION_DIM))


def rss_mb() -> float:
    """This process's resident memory now (VmRSS of /proc/self/status), MB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def bench(
    feeder: str, n_ev: int, days: int, cache_dir: str | None, seed: int, tso_time_limit_s: float
) -> dict:
    """Time ``days`` episodes through each interface; returns the figures of one config."""
    rss_before = rss_mb()
    sc = load_scenario(ROOT / "config" / "scenarios" / f"{feeder}_test_day.yaml")
    provider = DayAheadProvider(cache_dir=cache_dir, time_limit_s=tso_time_limit_s)
    env = TsoDsoEvEnv(
        sc,
        fleet_cfg={"cohort_size": TSO_VEHICLES / n_ev},
        n_ev=n_ev,
        provider=provider,
        split="test",
        days=[sc["day"]],
    )
    core = env.core
    t0 = time.perf_counter()
    core.reset_arrays(seed=seed)  # the TSO solve, if the cache lacks this day
    first_reset_s = time.perf_counter() - t0
    solved = provider.n_solves
    rng = np.random.default_rng(seed)
    step_ms, dso_ms, reset_ms = [], [], []
    for _ in range(days):
        acts = _actions(rng, n_ev, core.n_ticks)
        t0 = time.perf_counter()
        core.reset_arrays(seed=seed)
        reset_ms.append((time.perf_counter() - t0) * 1e3)
        for a in acts:
            t0 = time.perf_counter()
            core.step_arrays(a)
            step_ms.append((time.perf_counter() - t0) * 1e3)
            dso_ms.append(core.last_result.solve_time_ms)
    dict_ms, dict_dso_ms = [], []
    for _ in range(days):
        acts = _actions(rng, n_ev, core.n_ticks)
        env.reset(seed=seed)
        dicts = [dict(zip(env.possible_agents, a, strict=True)) for a in acts]
        for ad in dicts:
            t0 = time.perf_counter()
            env.step(ad)
            dict_ms.append((time.perf_counter() - t0) * 1e3)
            dict_dso_ms.append(core.last_result.solve_time_ms)
    step, dso, dstep = np.array(step_ms), np.array(dso_ms), np.array(dict_ms)
    return {
        "feeder": feeder,
        "n_ev": n_ev,
        "n_ticks_timed": int(step.size),
        "tso_solved_now": bool(solved),
        "first_reset_s": first_reset_s,
        "reset_median_ms": float(np.median(reset_ms)),
        "array_ticks_per_s": float(step.size / (step.sum() / 1e3)),
        "array_step_mean_ms": float(step.mean()),
        "array_step_median_ms": float(np.median(step)),
        "dso_solve_mean_ms": float(dso.mean()),
        "dso_solve_median_ms": float(np.median(dso)),
        "rest_mean_ms": float((step - dso).mean()),
        "dict_ticks_per_s": float(dstep.size / (dstep.sum() / 1e3)),
        "dict_step_mean_ms": float(dstep.mean()),
        "dict_rest_mean_ms": float((dstep - np.array(dict_dso_ms)).mean()),
        # the process's memory after the config, and how much it grew while building and
        # stepping it (configs run in order, so an earlier config's memory is in the base)
        "rss_mb": rss_mb(),
        "rss_growth_mb": rss_mb() - rss_before,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=int, default=3, help="episodes per interface and config")
    ap.add_argument("--cache-dir", default=None, help="day-ahead cache (default ~/.cache/…)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--tso-time-limit-s",
        type=float,
        default=120.0,
        help="SCIP limit of the day-ahead commitment (700 agents found no incumbent in 60 s)",
    )
    ap.add_argument(
        "--only",
        action="append",
        default=None,
        help="feeder:n_ev to run, e.g. ieee33:120 (repeatable)",
    )
    args = ap.parse_args()
    if args.days < 1:
        ap.error("--days must be >= 1")
    configs = CONFIGS
    if args.only:
        try:
            configs = tuple((f, int(n)) for f, n in (s.split(":") for s in args.only))
        except ValueError:
            ap.error("--only takes feeder:n_ev, e.g. ieee69:500")
    rows = []
    failed: dict[str, str] = {}
    for feeder, n_ev in configs:
        try:
            r = bench(feeder, n_ev, args.days, args.cache_dir, args.seed, args.tso_time_limit_s)
        except Exception as exc:  # a config that cannot run is reported, the others still run
            failed[f"{feeder}_{n_ev}ev"] = f"{type(exc).__name__}: {str(exc).splitlines()[0]}"
            print(
                f"  {feeder} {n_ev} EVs: FAILED ({failed[f'{feeder}_{n_ev}ev']})",
                file=sys.stderr,
                flush=True,
            )
            continue
        rows.append(r)
        note = "TSO solved now" if r["tso_solved_now"] else "TSO from cache"
        print(
            f"  {feeder} {n_ev} EVs: first reset {r['first_reset_s']:.1f} s ({note})",
            file=sys.stderr,
            flush=True,
        )
    head = (
        f"{'feeder':8} {'EVs':>5} {'ticks':>6} {'array t/s':>10} {'step ms':>8} "
        f"{'DSO ms':>7} {'rest ms':>8} {'dict t/s':>9} {'dict rest ms':>13} {'reset ms':>9} "
        f"{'RSS MB':>7} {'+MB':>6}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['feeder']:8} {r['n_ev']:>5} {r['n_ticks_timed']:>6} "
            f"{r['array_ticks_per_s']:>10.0f} {r['array_step_mean_ms']:>8.2f} "
            f"{r['dso_solve_mean_ms']:>7.2f} {r['rest_mean_ms']:>8.2f} "
            f"{r['dict_ticks_per_s']:>9.0f} {r['dict_rest_mean_ms']:>13.2f} "
            f"{r['reset_median_ms']:>9.1f} {r['rss_mb']:>7.0f} {r['rss_growth_mb']:>6.0f}"
        )
    base = next((r for r in rows if (r["feeder"], r["n_ev"]) == ("ieee33", 120)), None)
    if base is not None:
        ok = base["array_ticks_per_s"] >= TARGET_TICKS_PER_S
        print(
            f"target >= {TARGET_TICKS_PER_S:.0f} ticks/s (ieee33, 120 EVs, array path): "
            f"{'met' if ok else 'NOT met'}"
        )
    for tag, why in failed.items():
        print(f"{tag}: not measured, {why}")
    figures: dict[str, float | int | bool] = {f"{tag}_failed": True for tag in failed}
    for r in rows:
        tag = f"{r['feeder']}_{r['n_ev']}ev"
        for k in (
            "array_ticks_per_s",
            "dict_ticks_per_s",
            "dso_solve_mean_ms",
            "dso_solve_median_ms",
            "rest_mean_ms",
            "dict_rest_mean_ms",
            "array_step_mean_ms",
            "reset_median_ms",
            "rss_mb",
            "rss_growth_mb",
        ):
            figures[f"{tag}_{k}"] = round(r[k], 4)
        figures[f"{tag}_n_ticks_timed"] = r["n_ticks_timed"]
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
