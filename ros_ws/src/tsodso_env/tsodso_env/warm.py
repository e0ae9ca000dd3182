"""Warm the day-ahead cache: solve (or find) the TSO schedule of every day of a split, in
parallel processes.

    python -m tsodso_env.warm --scenario config/scenarios/ieee33_train.yaml --split train \\
        [--jobs 2] [--days YYYY-MM-DD,...|MONTH] [--set KEY=VALUE ...] [--cache-dir DIR] \\
        [--no-progress]

Training draws a day per episode; a day whose FC-UC is not cached costs a commitment solve in the
middle of training, and ``scripts/train --warm-only`` trains only on the cached days, so a
training campaign warms the cache first (``reports/learning/train_runs.sh`` does). Under
``ev.fr_delivery: firm`` a day is warm when its re-plan with the EVs' offers is cached too (a
training episode under firm FR needs both). Each of
``--jobs`` processes solves every ``jobs``-th cold day (FC-UC, SCIP then Clarabel) into the cache
(``--cache-dir``, else ``$TSODSO_CACHE_DIR`` or ~/.cache/tsodso/day_ahead); days the TSO proves
infeasible are remembered there too. The last line printed is one JSON object: days, already
warm, solved, infeasible, cold left, wall seconds and seconds per solved day per job (the
re-warm time after a cache-key change), and the cache folder.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import json
import multiprocessing
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from dso_node.profiles import parse_days
from tso_node.schedules import DayAheadProvider, DayInfeasibleError
from tsodso_core.scenario import ScenarioError, load_scenario, parse_override
from tsodso_env.env import EnvConfigError, TsoDsoEvEnv

SPLITS = ("train", "test", "all")


def day_state(env: TsoDsoEvEnv, day: dt.date) -> str:
    """'warm' (schedule cached, and under firm FR its re-plan), 'infeasible' (proven, cached)
    or 'cold' (needs a solve)."""
    core = env.core
    provider = core.provider
    forecast = core.fleet.day_ahead(day)
    key = provider.key(forecast, day, core.n_ticks)
    path = provider.cache_file(key, day)
    if path.with_suffix(".infeasible").exists():
        return "infeasible"
    if not path.exists():
        return "cold"
    if core.fr_delivery != "firm":
        return "warm"
    offer = core.firm_offer(day, provider.schedule(forecast, day, core.n_ticks))
    return "warm" if provider.replan_cached(forecast, day, offer, core.n_ticks) else "cold"


def _env(scenario: dict[str, Any], split: str, cache_dir: str | None) -> TsoDsoEvEnv:
    provider = DayAheadProvider.from_scenario(scenario, cache_dir=cache_dir)
    return TsoDsoEvEnv(scenario, provider=provider, split=split)


def _warm_shard(args: tuple[dict[str, Any], str, list[str], int, bool, str | None]) -> None:
    scenario, split, days, position, progress, cache_dir = args
    env = _env(scenario, split, cache_dir)
    bar = tqdm(
        days, desc=f"day-ahead {position}", position=position, disable=not progress, unit="day"
    )
    for d in bar:
        with contextlib.suppress(DayInfeasibleError):  # remembered in the cache
            env.core.warm_cache([dt.date.fromisoformat(d)])


def warm(
    scenario: dict[str, Any],
    split: str,
    jobs: int,
    progress: bool,
    only: set[dt.date] | None = None,
    cache_dir: str | None = None,
) -> dict[str, Any]:
    """Solve every cold day of ``split`` (or of ``only`` among them) in ``jobs`` processes;
    the counts and times."""
    if split not in SPLITS or jobs < 1:
        raise ValueError(f"need split in {SPLITS} and jobs >= 1, got {split!r}, {jobs}")
    splits = ("train", "test") if split == "all" else (split,)
    envs = {s: _env(scenario, s, cache_dir) for s in splits}
    days = {s: [d for d in envs[s].core.days if only is None or d in only] for s in splits}
    if only is not None and sum(map(len, days.values())) < len(only):
        raise ValueError(f"--days: some of {sorted(map(str, only))} are not {split} days")
    before = {s: {d: day_state(envs[s], d) for d in days[s]} for s in splits}
    cold = [(s, d) for s in splits for d, state in before[s].items() if state == "cold"]
    t0 = time.perf_counter()
    work = [
        (
            scenario,
            s,
            [d.isoformat() for (s2, d) in cold[k::jobs] if s2 == s],
            k,
            progress,
            cache_dir,
        )
        for k in range(jobs)
        for s in splits
    ]
    work = [w for w in work if w[2]]
    if len(work) == 1:  # one job: in this process
        _warm_shard(work[0])
    elif work:
        with multiprocessing.get_context("spawn").Pool(min(jobs, len(work))) as pool:
            pool.map(_warm_shard, work, chunksize=1)
    wall = time.perf_counter() - t0
    # nothing solved, nothing changed: under firm FR a day's state costs its offer's draws
    # (about 1.5 s a day, 8 minutes over the training days), so it is not asked twice
    after = before if not cold else {s: {d: day_state(envs[s], d) for d in days[s]} for s in splits}
    states = [st for s in splits for st in after[s].values()]
    return {
        "split": split,
        "days": len(states),
        "warm_before": sum(st == "warm" for s in splits for st in before[s].values()),
        "solved": len(cold) - sum(after[s][d] == "cold" for s, d in cold),
        "infeasible": states.count("infeasible"),
        "cold_left": states.count("cold"),
        "jobs": jobs,
        "wall_s": round(wall, 1),
        "s_per_solved_day_per_job": round(wall * jobs / len(cold), 2) if cold else 0.0,
        "cache_dir": str(Path(envs[splits[0]].core.provider.cache_dir)),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tsodso_env.warm", description=__doc__)
    p.add_argument("--scenario", required=True, help="scenario YAML whose fleet is cached")
    p.add_argument("--split", default="train", choices=SPLITS)
    p.add_argument("--jobs", type=int, default=2, help="processes (default 2)")
    p.add_argument(
        "--days",
        default="",
        help="only these days of the split: YYYY-MM-DD,... or a month's name (november)",
    )
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--cache-dir", help="cache folder (default $TSODSO_CACHE_DIR or ~/.cache)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    try:
        overrides = dict(parse_override(s) for s in args.set)
        scenario = load_scenario(Path(args.scenario), overrides)
        only = set(parse_days(args.days, args.split)) if args.days else None
        out = warm(scenario, args.split, args.jobs, not args.no_progress, only, args.cache_dir)
    except (ScenarioError, EnvConfigError, ValueError) as exc:
        print(f"tsodso_env.warm: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
