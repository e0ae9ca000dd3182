"""Benchmark: training iterations per second of LA-DPPO, DPPO and PPO at 120 EVs on ieee33.

One iteration = one full day (96 ticks) of the 120 EVs of ``config/scenarios/ieee33_train.yaml``
acting with θ^k (environment: day-ahead schedule from the disk cache, DistFlow every tick,
rewards, observations; policy: the batched forward and the sampling), then the update (per-agent
advantages, batched per-agent gradients, LAPG selection and aggregation or the stacked PPO step,
Adam). It runs ``lapg_trainer.train.Trainer.step``, the training loop's own iteration, on one
cached training day (solved first if it is not cached; that solve is reported, not timed).

For each algorithm: ``--warmup`` iterations untimed, then ``--iterations`` timed; the split is
environment (``env_s``: reset + steps), policy (the rollout's forward passes) and learning (the
update). The estimate of a paper-scale run is 10,000 × the median iteration time, in one process,
against the issue's target of ≤ 2 h.

Rerun: ``.venv/bin/python benchmarks/train_step.py`` (``--iterations 8``, ``--day 2016-03-02``,
``--algos la-dppo dppo ppo``, ``--torch-threads 1``, ``--set train.epochs=4`` and other scenario
overrides, as ``scripts/train --set``). Prints a table, then one JSON line.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import statistics
import tempfile
import time

import _paths  # puts ros_ws/src/<pkg> on sys.path
import torch

from lapg_trainer.config import TrainConfig
from lapg_trainer.train import Trainer, make_env
from tsodso_core.scenario import load_scenario, parse_override

SCENARIO = _paths.ROOT / "config/scenarios/ieee33_train.yaml"
PAPER_ITERATIONS = 10_000
TARGET_H = 2.0


def bench(
    algo: str, scenario: dict, day: dt.date, warmup: int, iterations: int, learn_threads: int
) -> dict:
    """Median seconds per iteration and its split for one algorithm."""
    env = make_env(scenario, [day])
    cfg = TrainConfig.from_section(scenario["train"], int(scenario["seed"])).replace(algo=algo)
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(scenario, cfg, tmp, [day], env, "benchmark", False, learn_threads)
        for _ in range(warmup):
            trainer.step()
        rows = [trainer.step() for _ in range(iterations)]
    med = {k: statistics.median(r[k] for r in rows) for k in ("env_s", "policy_s", "learn_s")}
    wall = statistics.median(r["wall_s"] for r in rows)
    return {
        "algo": algo,
        "n_agents": env.core.n,
        "n_ticks": env.core.n_ticks,
        "iteration_s": wall,
        **med,
        "iterations_per_s": 1.0 / wall,
        "paper_run_h": PAPER_ITERATIONS * wall / 3600.0,
        "uploads_per_iteration": statistics.mean(r["uploads"] for r in rows),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--iterations", type=int, default=8)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--day", default="2016-03-02", help="a training day (cached or solved once)")
    p.add_argument("--algos", nargs="+", default=["la-dppo", "dppo", "ppo"])
    p.add_argument("--torch-threads", type=int, default=1, help="threads of the rollout")
    p.add_argument("--learn-threads", type=int, default=1, help="threads of the update")
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override"
    )
    args = p.parse_args()
    torch.set_num_threads(args.torch_threads)
    scenario = load_scenario(SCENARIO, dict(parse_override(kv) for kv in args.set))
    day = dt.date.fromisoformat(args.day)
    t0 = time.perf_counter()
    solved = make_env(scenario, [day]).core.warm_cache([day])
    print(
        f"day-ahead schedule of {day}: {'solved' if solved else 'cached'} "
        f"({time.perf_counter() - t0:.1f} s)"
    )
    results = [
        bench(a, scenario, day, args.warmup, args.iterations, args.learn_threads)
        for a in args.algos
    ]
    print(
        f"\n{'algo':8} {'it/s':>6} {'iter s':>7} {'env s':>6} {'policy s':>8} {'learn s':>7} "
        f"{'10k it h':>8} {'uploads/it':>10}"
    )
    for r in results:
        print(
            f"{r['algo']:8} {r['iterations_per_s']:6.2f} {r['iteration_s']:7.3f} "
            f"{r['env_s']:6.3f} {r['policy_s']:8.3f} {r['learn_s']:7.3f} "
            f"{r['paper_run_h']:8.2f} {r['uploads_per_iteration']:10.1f}"
        )
    fits = {r["algo"]: r["paper_run_h"] <= TARGET_H for r in results}
    print(
        f"\n10,000 iterations in <= {TARGET_H:g} h in one process: {fits} "
        f"(torch threads {args.torch_threads}, update threads {args.learn_threads}, "
        f"{args.iterations} timed iterations, medians)"
    )
    out: dict[str, float | int | bool | str] = {
        "n_agents": results[0]["n_agents"],
        "n_ticks": results[0]["n_ticks"],
        "torch_threads": args.torch_threads,
        "learn_threads": args.learn_threads,
        "overrides": " ".join(args.set),
    }
    for r in results:
        key = r["algo"].replace("-", "_")
        out[f"{key}_iterations_per_s"] = round(r["iterations_per_s"], 4)
        out[f"{key}_iteration_ms"] = round(1000 * r["iteration_s"], 1)
        out[f"{key}_env_ms"] = round(1000 * r["env_s"], 1)
        out[f"{key}_policy_ms"] = round(1000 * r["policy_s"], 1)
        out[f"{key}_learn_ms"] = round(1000 * r["learn_s"], 1)
        out[f"{key}_10k_iterations_h"] = round(r["paper_run_h"], 3)
        out[f"{key}_10k_fits_2h"] = fits[r["algo"]]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
