"""Offline training in one process: ``python -m lapg_trainer.train`` (``scripts/train``).

    scripts/train --scenario config/scenarios/ieee33_train.yaml --algo la-dppo|dppo|ppo \\
        --episodes N --seed S [--resume RUN_DIR] [--out-dir runs] [--days D ...] [--warm-only]
        [--checkpoint-every K] [--set KEY=VALUE ...] [--torch-threads 1]

One iteration = one episode = one training day of ``n_ticks`` with every EV acting with θ^k
(stochastic), then the update (``lapg_trainer.algos``). Days are drawn uniformly from the day
list with the trainer's own seeded generator (Algorithm 1; the paper samples its episodes
uniformly from the training set).

The run folder ``<out-dir>/<scenario name>-<algo>-<timestamp>/`` gets ``config.yaml`` (the
resolved scenario, its ``train`` section as trained), ``train.json`` (command, day list),
``metrics.csv`` (one row per iteration), ``tb/`` (TensorBoard event files of
``torch.utils.tensorboard``: ``tensorboard --logdir runs``, docs/learning.md), ``checkpoint.pt``
every K iterations and at the end or on Ctrl-C (policy, optimiser state, LAPG memories, RNG
states; large and never committed: runs/ is git-ignored), ``summary.json`` and the final
``policy.pt`` (``ev_agents.checkpoint.save_policy``; PPO: ``ppo_policies.pt``, one network per
EV, ``save_policy_set``; both load into live EV hosts).

``--resume RUN_DIR`` continues from its checkpoint with the run's own config and day list;
the result is bit-identical to an uninterrupted run (the rows metrics.csv had beyond the
checkpoint are dropped). Ctrl-C or SIGTERM finish the current iteration, write a checkpoint and
exit with status 130; a second Ctrl-C stops at once (the last checkpoint stays).

Day-ahead cache: each training day's TSO schedule is solved once (FC-UC, a few seconds to half
a minute a day at 120 EVs) and cached on disk (``$TSODSO_CACHE_DIR`` or
~/.cache/tsodso/day_ahead). Before training, cold days are solved with a progress bar that
shows the time per day; ``--warm-only`` trains on the days already cached and solves nothing.

``--torch-threads`` (default 1): on a 2-core machine shared with the solvers and other processes,
two threads made the PPO updates about 100 times slower (thread contention).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import datetime as dt
import io
import json
import shlex
import signal
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
import torch
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from dso_node.profiles import days_of_split
from ev_agents.checkpoint import policy_sha256, save_policy, save_policy_set
from tso_node.schedules import DayAheadProvider, DayInfeasibleError
from tsodso_core.runfolder import (
    CsvAppender,
    atomic_write_bytes,
    keep_csv_rows,
    new_run_dir,
    write_json,
)
from tsodso_core.scenario import ScenarioError, dump_scenario, load_scenario, parse_override
from tsodso_env.env import TsoDsoEvEnv, scenario_obs_layout
from tsodso_env.warm import day_state

from .algos import (
    ALGOS,
    IndependentLearner,
    SharedLearner,
    UpdateStats,
    load_init_policy,
    make_learner,
)
from .config import TrainConfig, as_trained
from .rollout import Episode, rollout

CHECKPOINT_FORMAT = "lapg-trainer-checkpoint"
CHECKPOINT_VERSION = 1
INTERRUPTED = 130
METRICS = (
    "iteration",
    "day",
    "reward_total_gbp",
    "reward_mean_per_ev_gbp",
    "actor_loss",
    "critic_loss",
    "entropy",
    "approx_kl",
    "clip_fraction",
    "uploads",
    "skipped",
    "forced",
    "upload_bytes",
    "threshold",
    "sigma2_term",
    "innovation_sq_norm",
    "aggregate_sq_norm",
    "step_sq_norm_over_lr2",
    "actor_grad_norm_p50",
    "actor_grad_norm_max",
    "clipped_share",
    "actor_lr",
    "env_s",
    "policy_s",
    "learn_s",
    "wall_s",
    "elapsed_s",
    "ticks_per_s",
)
TIMING = ("env_s", "policy_s", "learn_s", "wall_s", "elapsed_s", "ticks_per_s")


class TrainError(RuntimeError):
    """Training cannot start or continue; the message says why and what to do."""


# ------------------------------------------------------------------------------------ days
def parse_days(tokens: Sequence[str]) -> list[dt.date]:
    """YYYY-MM-DD days and inclusive ranges YYYY-MM-DD:YYYY-MM-DD, in the order given."""
    out: list[dt.date] = []
    for tok in tokens:
        try:
            if ":" in tok:
                a, b = (dt.date.fromisoformat(x) for x in tok.split(":", 1))
                out += [a + dt.timedelta(days=k) for k in range((b - a).days + 1)]
            else:
                out.append(dt.date.fromisoformat(tok))
        except ValueError:
            raise TrainError(f"day {tok!r} is not YYYY-MM-DD or YYYY-MM-DD:YYYY-MM-DD") from None
    bad = [d for d in out if d.year != 2016 or d.month == 12]
    if bad:
        raise TrainError(f"{bad[0]} is not a training day: use 2016 days of January-November")
    return list(dict.fromkeys(out))


def resolve_days(
    env: TsoDsoEvEnv,
    days: Sequence[dt.date],
    warm_only: bool,
    progress: bool,
    stop: Callable[[], bool] = lambda: False,
) -> list[dt.date]:
    """The days to train on: warm ones, plus cold ones solved now unless ``warm_only``."""
    state = {d: day_state(env, d) for d in days}
    warm = [d for d in days if state[d] == "warm"]
    cold = [d for d in days if state[d] == "cold"]
    if warm_only:
        if not warm:
            raise TrainError(
                f"none of the {len(days)} days has a cached day-ahead schedule: run without "
                "--warm-only to solve them first (a few seconds to ~30 s a day)"
            )
        return warm
    if cold:
        _warm_days(env, cold, progress, stop)
    ok = {d for d in days if day_state(env, d) == "warm"}
    out = [d for d in days if d in ok]
    if not out:
        raise TrainError("every training day is infeasible for the TSO; relax the case")
    return out


def _warm_days(
    env: TsoDsoEvEnv, cold: Sequence[dt.date], progress: bool, stop: Callable[[], bool]
) -> None:
    t0 = time.perf_counter()
    bar = tqdm(cold, desc="day-ahead cache", unit="day", disable=not progress, file=sys.stderr)
    for d in bar:
        if stop():
            raise KeyboardInterrupt
        with contextlib.suppress(DayInfeasibleError):  # remembered; dropped from the list
            env.core.warm_cache([d])
        bar.set_postfix(s_per_day=f"{(time.perf_counter() - t0) / (bar.n + 1):.1f}")
    print(
        f"warmed {len(cold)} day-ahead schedules in {time.perf_counter() - t0:.0f} s "
        f"({(time.perf_counter() - t0) / len(cold):.1f} s a day)",
        file=sys.stderr,
    )


# ------------------------------------------------------------------------------------ trainer
class Trainer:
    """The training loop of one run folder (metrics, events, checkpoints, final policy)."""

    def __init__(
        self,
        scenario: dict[str, Any],
        cfg: TrainConfig,
        run_dir: Path,
        days: Sequence[dt.date],
        env: TsoDsoEvEnv,
        command: str,
        progress: bool = True,
        learn_threads: int | None = None,
    ) -> None:
        self.scenario, self.cfg, self.run_dir = scenario, cfg, Path(run_dir)
        self.learn_threads = learn_threads
        self.days = list(days)
        self.env, self.command, self.progress = env, command, progress
        core = env.core
        groups = np.asarray(core.fleet.station_index)
        self.learner = make_learner(cfg, core.obs_layout, core.agent_ids, groups)
        self.day_rng = np.random.default_rng([cfg.seed, 3])
        self.iteration = 0
        self.elapsed_s = 0.0
        self.stop_requested = False

    # ------------------------------------------------------------------ checkpoints
    @property
    def checkpoint_path(self) -> Path:
        return self.run_dir / "checkpoint.pt"

    def save_checkpoint(self) -> Path:
        """Everything the next iteration depends on, written atomically."""
        blob = {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "iteration": self.iteration,
            "algo": self.cfg.algo,
            "config": self.cfg.to_dict(),
            "learner": self.learner.state_dict(),
            "day_rng": self.day_rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "elapsed_s": self.elapsed_s,
        }
        buf = io.BytesIO()
        torch.save(blob, buf)
        return atomic_write_bytes(self.checkpoint_path, buf.getvalue())

    def load_checkpoint(self) -> None:
        path = self.checkpoint_path
        if not path.is_file():
            raise TrainError(f"{path} does not exist: this run has no checkpoint to resume")
        blob = torch.load(path, map_location="cpu", weights_only=True)
        if blob.get("format") != CHECKPOINT_FORMAT or blob.get("version") != CHECKPOINT_VERSION:
            raise TrainError(f"{path} is not a {CHECKPOINT_FORMAT} v{CHECKPOINT_VERSION} file")
        if blob["algo"] != self.cfg.algo:
            raise TrainError(f"{path} is a {blob['algo']} checkpoint, the run is {self.cfg.algo}")
        self.learner.load_state_dict(blob["learner"])
        self.day_rng.bit_generator.state = blob["day_rng"]
        torch.set_rng_state(blob["torch_rng"])
        self.iteration = int(blob["iteration"])
        self.elapsed_s = float(blob["elapsed_s"])

    # ------------------------------------------------------------------ loop
    def run(self, until: int) -> int:
        """Train up to iteration ``until``; 0 when done, 130 when stopped by a signal."""
        _truncate_metrics(self.run_dir / "metrics.csv", self.iteration)
        metrics = CsvAppender(self.run_dir / "metrics.csv", METRICS)
        events = event_writer(self.run_dir / "tb", self.iteration)
        bar = tqdm(
            total=until,
            initial=self.iteration,
            desc=self.cfg.algo,
            unit="it",
            disable=not self.progress,
            file=sys.stderr,
            dynamic_ncols=True,
        )
        try:
            while self.iteration < until and not self.stop_requested:
                row = self.step()
                metrics.write_rows([[row[c] for c in METRICS]])
                for tag, value in _tb_scalars(row).items():
                    events.add_scalar(tag, value, row["iteration"])
                bar.update(1)
                bar.set_postfix(self._postfix(row), refresh=False)
                if self.iteration % self.cfg.checkpoint_every == 0:
                    self.save_checkpoint()
        finally:
            bar.close()
            metrics.close()
            events.close()
        self.save_checkpoint()
        if self.stop_requested:
            print(
                f"stopped after iteration {self.iteration}; checkpoint written. Resume with: "
                f"scripts/train --resume {self.run_dir}",
                file=sys.stderr,
            )
            return INTERRUPTED
        self.finish()
        return 0

    def step(self) -> dict[str, Any]:
        """One iteration: draw a day, run the episode with θ^k, update; the metrics row."""
        t0 = time.perf_counter()
        day = self.days[int(self.day_rng.integers(len(self.days)))]
        self.learner.begin_iteration(self.iteration)
        episode = rollout(self.env.core, self.learner.act, day)
        t1 = time.perf_counter()
        with _threads(self.learn_threads):
            stats = self.learner.update(episode)
        wall = time.perf_counter() - t0
        self.iteration += 1
        self.elapsed_s += wall
        return self._row(episode, stats, time.perf_counter() - t1, wall)

    def _row(self, ep: Episode, stats: UpdateStats, learn_s: float, wall_s: float) -> dict:
        total = float(ep.rewards_gbp.sum())
        return {
            "iteration": self.iteration,
            "day": ep.day,
            "reward_total_gbp": total,
            "reward_mean_per_ev_gbp": total / ep.n_agents,
            **{k: v for k, v in stats.as_row().items() if k in METRICS},
            "env_s": ep.env_s,
            "policy_s": ep.policy_s,
            "learn_s": learn_s,
            "wall_s": wall_s,
            "elapsed_s": self.elapsed_s,
            "ticks_per_s": ep.n_ticks / wall_s,
        }

    @staticmethod
    def _postfix(row: dict[str, Any]) -> dict[str, str]:
        n = row["uploads"] + row["skipped"]
        return {
            "reward/EV": f"{row['reward_mean_per_ev_gbp']:.3f}",
            "uploads": str(row["uploads"]),
            "skipped": f"{row['skipped'] / max(n, 1):.0%}",
            "ticks/s": f"{row['ticks_per_s']:.0f}",
        }

    # ------------------------------------------------------------------ the end
    def metadata(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario.get("name", ""),
            "training_command": self.command,
            "seed": self.cfg.seed,
            "algo": self.cfg.algo,
            "iterations": self.iteration,
            "hyper_parameters": self.cfg.to_dict(),
            "n_agents": self.env.core.n,
            "n_ticks": self.env.core.n_ticks,
            "n_days": len(self.days),
            "run_dir": str(self.run_dir),
        }

    def finish(self) -> None:
        """The final policy file(s) and summary.json."""
        meta = self.metadata()
        if isinstance(self.learner, SharedLearner):
            save_policy(self.run_dir / "policy.pt", self.learner.export_policy(), meta)
        else:
            _save_ppo(self.run_dir / "ppo_policies.pt", self.learner, meta)
        write_json(self.run_dir / "summary.json", _summary(self.run_dir / "metrics.csv", meta))


@contextlib.contextmanager
def _threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch threads (None: unchanged), then restore the count."""
    if n is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _save_ppo(path: Path, learner: IndependentLearner, meta: dict[str, Any]) -> None:
    """Every EV's own actor-critic in one ``save_policy_set`` file (loads into live hosts)."""
    state = learner.state_dict()
    norm = state["norm"]
    stacked = {
        **state["params"],
        "obs_norm.mean": norm["mean"],
        "obs_norm.var": norm["var"],
        "obs_norm.count": norm["count"],
    }
    model = learner.model
    save_policy_set(
        path,
        learner.agent_ids,
        stacked,
        model.obs_layout,
        model.hidden_sizes,
        meta,
        min_std=model.min_std,
    )


def event_writer(tb_dir: Path, resumed_at: int) -> SummaryWriter:
    """TensorBoard's writer of a run's ``tb/``, resuming after iteration ``resumed_at``.

    Rows are logged at step = iteration (1, 2, ...). A process stopped after its checkpoint at
    iteration k may have logged steps past k; they are run again, so ``purge_step = k + 1`` hides
    the earlier ones and TensorBoard shows each step once.
    """
    purge = resumed_at + 1 if resumed_at > 0 else None
    return SummaryWriter(str(tb_dir), purge_step=purge)


def _tb_scalars(row: dict[str, Any]) -> dict[str, float]:
    skip = ("iteration", "day")
    return {k: float(v) for k, v in row.items() if k not in skip}


def _read_metrics(path: Path) -> list[dict[str, str]]:
    if not path.is_file() or path.stat().st_size == 0:
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _truncate_metrics(path: Path, iteration: int) -> None:
    """Keep only rows up to ``iteration`` (those a checkpoint covers), in today's layout."""
    keep_csv_rows(path, METRICS, lambda r: int(r["iteration"]) <= iteration)


def _summary(metrics_path: Path, meta: dict[str, Any]) -> dict[str, Any]:
    rows = _read_metrics(metrics_path)
    rewards = np.array([float(r["reward_total_gbp"]) for r in rows])
    return {
        **{k: meta[k] for k in ("scenario", "algo", "seed", "iterations", "n_agents")},
        "uploads": int(sum(int(r["uploads"]) for r in rows)),
        "skipped": int(sum(int(r["skipped"]) for r in rows)),
        "forced": int(sum(int(r["forced"]) for r in rows)),
        "upload_bytes": int(sum(int(r["upload_bytes"]) for r in rows)),
        "final_reward_gbp": float(rewards[-100:].mean()) if rewards.size else None,
        "wall_s": float(sum(float(r["wall_s"]) for r in rows)),
        "training_command": meta["training_command"],
    }


# ------------------------------------------------------------------------------------ CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="scripts/train",
        description="Train the EV policy offline: LA-DPPO, DPPO or independent PPO.",
    )
    p.add_argument("--scenario", help="scenario YAML with a train: section")
    p.add_argument("--algo", choices=ALGOS, help="overrides train.algo")
    p.add_argument("--episodes", type=int, help="iterations (= episodes = days) in total")
    p.add_argument("--seed", type=int, help="overrides train.seed (init, sampling, day draws)")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue this run from its checkpoint")
    p.add_argument("--out-dir", default="runs", help="folder of run folders (default runs)")
    p.add_argument(
        "--days",
        nargs="+",
        metavar="DAY",
        help="training days YYYY-MM-DD or ranges A:B (default: train.days or all)",
    )
    p.add_argument(
        "--warm-only",
        action="store_true",
        help="train only on days whose day-ahead schedule is cached; solve none",
    )
    p.add_argument("--checkpoint-every", type=int, metavar="K", help="overrides the section")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario override, e.g. --set n_ticks=16 --set ev.n_ev=8",
    )
    p.add_argument(
        "--torch-threads",
        type=int,
        default=1,
        help="torch threads (default 1: more threads than free cores make the updates far slower)",
    )
    p.add_argument(
        "--learn-threads",
        type=int,
        metavar="N",
        help="torch threads of the update only (default: --torch-threads); 2 made the "
        "120-EV update 1.5x faster on an idle 2-core machine, 4x slower on a busy one",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def _config_from_args(scenario: dict[str, Any], args: argparse.Namespace) -> TrainConfig:
    cfg = TrainConfig.from_section(scenario["train"], int(scenario["seed"]))
    changes: dict[str, Any] = {}
    if args.algo:
        changes["algo"] = args.algo
    if args.episodes is not None:
        changes["iterations"] = args.episodes
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.checkpoint_every is not None:
        changes["checkpoint_every"] = args.checkpoint_every
    if args.days:
        changes["days"] = tuple(d.isoformat() for d in parse_days(args.days))
    cfg = cfg.replace(**changes)
    if cfg.iterations < 1 or cfg.checkpoint_every < 1 or cfg.seed < 0:
        raise TrainError("--episodes and --checkpoint-every must be >= 1, --seed >= 0")
    return cfg


def make_env(
    scenario: dict[str, Any], days: Sequence[dt.date], provider: DayAheadProvider | None = None
) -> TsoDsoEvEnv:
    """The training environment (train split, the given days)."""
    return TsoDsoEvEnv(scenario, provider=provider, split="train", days=days)


def _init_policy_record(cfg: TrainConfig, scenario: Mapping[str, Any]) -> dict[str, str]:
    """train.json's record of the file θ⁰ comes from (none: the seeded init), checked first."""
    try:
        if load_init_policy(cfg, scenario_obs_layout(scenario)) is None:
            return {}
    except ValueError as exc:
        raise TrainError(str(exc)) from exc
    return {"init_policy_sha256": policy_sha256(cfg.init_policy)}


def start_run(
    args: argparse.Namespace,
    command: str,
    provider: DayAheadProvider | None = None,
    stop: Callable[[], bool] = lambda: False,
) -> tuple[Trainer, int]:
    """A new run folder and its trainer (days resolved, cache warmed), and the target."""
    if not args.scenario:
        raise TrainError("pass --scenario FILE (e.g. config/scenarios/ieee33_train.yaml)")
    overrides = dict(parse_override(s) for s in args.set)
    scenario = load_scenario(args.scenario, overrides)
    if "train" not in scenario:
        raise TrainError("the scenario has no train section: is lapg_trainer built?")
    cfg = _config_from_args(scenario, args)
    start = _init_policy_record(cfg, scenario)  # before any day is solved
    wanted = parse_days(cfg.days) if cfg.days else days_of_split("train")
    env = make_env(scenario, wanted, provider)
    days = resolve_days(env, wanted, args.warm_only, not args.no_progress, stop)
    if len(days) != len(wanted):
        env = make_env(scenario, days, provider)
    scenario = {**scenario, "train": cfg.to_dict()}
    run_dir = new_run_dir(args.out_dir, f"{scenario['name']}-{cfg.algo}")
    atomic_write_bytes(run_dir / "config.yaml", dump_scenario(scenario).encode())
    write_json(
        run_dir / "train.json",
        {
            "command": command,
            "scenario_file": str(Path(args.scenario).resolve()),
            "days": [d.isoformat() for d in days],
            "warm_only": bool(args.warm_only),
            "config": cfg.to_dict(),
            **start,
        },
    )
    print(f"run folder {run_dir} ({len(days)} training days)", file=sys.stderr)
    trainer = Trainer(
        scenario, cfg, run_dir, days, env, command, not args.no_progress, args.learn_threads
    )
    return trainer, cfg.iterations


def resume_run(
    args: argparse.Namespace, provider: DayAheadProvider | None = None
) -> tuple[Trainer, int]:
    """The trainer of an existing run folder, at its checkpoint."""
    run_dir = Path(args.resume)
    info_path = run_dir / "train.json"
    if not info_path.is_file():
        raise TrainError(f"{run_dir} is not a training run folder (no train.json)")
    info = json.loads(info_path.read_text())
    scenario = load_scenario(run_dir / "config.yaml")
    cfg = TrainConfig.from_section(scenario["train"], int(scenario["seed"]))
    cfg = as_trained(cfg, info.get("config", {}))
    _init_policy_record(cfg, scenario)  # the learner is built from it before the checkpoint
    until = args.episodes if args.episodes is not None else cfg.iterations
    days = [dt.date.fromisoformat(d) for d in info["days"]]
    env = make_env(scenario, days, provider)
    trainer = Trainer(
        scenario, cfg, run_dir, days, env, info["command"], not args.no_progress, args.learn_threads
    )
    trainer.load_checkpoint()
    print(f"resuming {run_dir} at iteration {trainer.iteration} of {until}", file=sys.stderr)
    return trainer, until


def main(argv: Sequence[str] | None = None, provider: DayAheadProvider | None = None) -> int:
    """The CLI; returns the exit status (0 done, 130 stopped by a signal, 2 bad input)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    torch.set_num_threads(max(1, args.torch_threads))
    command = "scripts/train " + shlex.join(argv)
    state = {"stop": False}

    def on_signal(signum: int, frame: FrameType | None) -> None:
        if state["stop"]:
            raise KeyboardInterrupt
        state["stop"] = True
        if trainer_ref:
            trainer_ref[0].stop_requested = True
        print(
            f"\n{signal.Signals(signum).name}: stopping after this iteration (again: now)",
            file=sys.stderr,
        )

    trainer_ref: list[Trainer] = []
    previous = _install(on_signal)
    try:
        if args.resume:
            trainer, until = resume_run(args, provider)
        else:
            trainer, until = start_run(args, command, provider, lambda: state["stop"])
        trainer_ref.append(trainer)
        trainer.stop_requested = state["stop"]
        return trainer.run(until)
    except (TrainError, ScenarioError) as exc:
        print(f"scripts/train: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nstopped; the last checkpoint is kept", file=sys.stderr)
        return INTERRUPTED
    finally:
        _restore(previous)


def _install(handler: Callable[[int, FrameType | None], None]) -> dict[int, Any]:
    previous: dict[int, Any] = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, handler)
    except ValueError:  # not the main thread (e.g. called from a test worker): no handlers
        pass
    return previous


def _restore(previous: dict[int, Any]) -> None:
    for sig, h in previous.items():
        signal.signal(sig, h)


if __name__ == "__main__":
    sys.exit(main())
