"""Warm the day-ahead cache: solve (or find) the TSO schedule of every day of a split.

Training draws a day per episode; a day whose FC-UC is not cached costs a commitment solve
(seconds) in the middle of training. Run this once per scenario fleet beforehand::

    python -m tsodso_env.warm --scenario config/scenarios/ieee33_test_day.yaml --split train

It prints the days solved, found and infeasible, and the wall time, as one JSON line at the end.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from tqdm import tqdm

from tso_node.schedules import DayAheadProvider, DayInfeasibleError
from tsodso_core.scenario import ScenarioError, load_scenario
from tsodso_env.env import EnvConfigError, TsoDsoEvEnv


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tsodso_env.warm", description=__doc__)
    ap.add_argument("--scenario", required=True, help="scenario YAML whose fleet is cached")
    ap.add_argument("--split", choices=("train", "test", "all"), default="train")
    ap.add_argument("--cache-dir", help="cache folder (default $TSODSO_CACHE_DIR or ~/.cache)")
    args = ap.parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"warm: error: {exc}", file=sys.stderr)
        return 2
    provider = DayAheadProvider.from_scenario(scenario, cache_dir=args.cache_dir)
    counts = {"solved": 0, "cached": 0, "infeasible": 0}
    t0 = time.perf_counter()
    for split in ("train", "test") if args.split == "all" else (args.split,):
        try:
            env = TsoDsoEvEnv(scenario, split=split, provider=provider)
        except EnvConfigError as exc:
            print(f"warm: error: {exc}", file=sys.stderr)
            return 2
        core = env.core
        for day in tqdm(core.days, desc=f"day-ahead {split}", unit="day", file=sys.stderr):
            before = provider.n_solves
            try:
                core.warm_cache([day])
            except DayInfeasibleError:
                counts["infeasible"] += 1
                continue
            counts["solved" if provider.n_solves > before else "cached"] += 1
    wall = time.perf_counter() - t0
    print(
        json.dumps({**counts, "wall_s": round(wall, 1), "cache_dir": str(Path(provider.cache_dir))})
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
