"""Every case-study result of the paper from the project's own runs: ``scripts/reproduce``.

    scripts/reproduce [--quick] [--out DIR] [--only learning,evaluation,scale]

Three steps, each resumable (a step cut off goes on with what it lacks when run again; what it
finished is kept):

1. ``learning`` (Fig. reward a/b): LA-DPPO, DPPO and independent PPO, seeds 0–2, then
   ``tsodso_experiments.report`` (reward curves with seed bands, communication rounds, each
   policy on the test days). The full run reuses the committed ``reports/learning/`` where it
   exists and names the command that regenerates it (``reports/learning/train_runs.sh``, about
   2 hours on a 2-core machine).
2. ``evaluation`` (Fig. reward c, Figs. ev_schedule and f_v_profile): the oracle, ADMM and the
   two rules on the test days, one table and figure with the trained policies
   (``tsodso_experiments.compare``), the shipped policy, the oracle and the price-following rule
   again with firm FR (``ev.fr_delivery=firm``, not in ``--quick``), and one day's figures of
   the shipped policy and of the oracle (``tsodso_experiments.day_figures``).
3. ``scale`` (Table revenue_big, Figs. big_sum, big_cs, big_freq): the shipped 120-EV policy on
   the 33-bus feeder and, shared by every EV, on the 69-bus feeder with 500, 600 and 700 EVs,
   the oracle on one day for the transfer, the big_freq day at 500 EVs again with firm FR (not
   in ``--quick``), then ``tsodso_experiments.scale``.

``--quick`` is the same pipeline, small: 3 iterations of each algorithm (seed 0) on three
training days, one test day (2016-12-01, also its figure day), 120 EVs on the 69-bus feeder
without the oracle beside them; it writes to
``runs/reproduce-quick`` unless ``--out`` and is part of the test suite. The full run writes to
``reports/``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path()  # the repository root: scripts/reproduce runs from it, as every path here assumes
SHIPPED = "policies/la-dppo-ieee33-120ev-seed0.pt"
TRAIN_SCENARIO = "config/scenarios/ieee33_train.yaml"
SCALE_SCENARIO = "config/scenarios/ieee69_test_day.yaml"
ALGOS = ("la-dppo", "dppo", "ppo")
STEPS = ("learning", "evaluation", "scale")
# The settings the committed reports/learning, evaluation and scale were made under: the
# defaults before issue 20 made the drivers' declarations and the actor's bound term the default,
# and before the KL-guarded rate (2026-12-24). Every command of the pipeline gets them, so that
# it regenerates those folders as they are.
COMMITTED_SETTINGS = ("ev.forecast=perfect", "train.mean_bound_coef=0", "train.target_kl=0")


class ReproduceError(RuntimeError):
    """A step that failed; the message names the command to rerun by hand."""


@dataclass(frozen=True)
class Plan:
    """What one reproduction runs: the full paper-scale one, or the quick one."""

    out: Path
    quick: bool
    test_days: str  # "december" or comma-separated December days
    figure_day: str
    iterations: int
    seeds: tuple[int, ...]
    train_days: tuple[str, ...]  # empty: the scenario's whole training split
    fleets: tuple[int, ...]  # EVs on the 69-bus feeder
    oracle_fleets: tuple[int, ...]
    policy: str = SHIPPED
    progress: bool = False

    @classmethod
    def full(cls, out: Path, progress: bool) -> Plan:
        return cls(
            out,
            False,
            "december",
            "2016-12-07",
            800,
            (0, 1, 2),
            (),
            (500, 600, 700),
            (500, 700),
            progress=progress,
        )

    @classmethod
    def small(cls, out: Path, progress: bool) -> Plan:
        train = ("2016-03-02", "2016-06-15", "2016-11-16")  # training days (Jan–Nov) only
        # One test day: a second cost CI 3 min (ADMM, the 69-bus TSO). The first of the month,
        # not 2016-12-07, the full run's figure day: SCIP commits 12-07 in 45 s (33-bus fleet, a
        # derated re-commitment) and 80 s (69-bus fleet; 12-08 168 s) and 12-01 at the root
        # node in 2 s and 18 s. No oracle on the 69-bus feeder (its day-long SOCP is 1.5 min
        # of Clarabel); the transfer check's logic is tested in tests/tsodso_experiments.
        return cls(
            out,
            True,
            "2016-12-01",
            "2016-12-01",
            3,
            (0,),
            train,
            (120,),
            (),
            progress=progress,
        )


def _call(name: str, main: Callable[[Sequence[str]], int], argv: list[str]) -> None:
    """Run a module's CLI in this process; a non-zero status stops the reproduction."""
    print(f"reproduce: {name} {' '.join(argv)}", flush=True)
    t0 = time.perf_counter()
    if main(argv) != 0:
        raise ReproduceError(f"{name} {' '.join(argv)} failed (see above); fix it and rerun")
    print(f"reproduce: ({time.perf_counter() - t0:.0f} s)", flush=True)


def _bar(plan: Plan) -> list[str]:
    return [] if plan.progress else ["--no-progress"]


def _sets() -> list[str]:
    return [arg for kv in COMMITTED_SETTINGS for arg in ("--set", kv)]


def _evaluate(plan: Plan, out: Path, policy: str, days: str, *extra: str) -> None:
    from .evaluate import main as evaluate

    argv = ["--policy", policy, "--days", days, "--out", str(out), "--resume", *_sets(), *extra]
    argv += _bar(plan)
    _call("scripts/evaluate", evaluate, argv)


def learning(plan: Plan) -> Path:
    """Train (or reuse) every algorithm and seed; the report folder."""
    from .report import main as report

    out = plan.out / "learning"
    if not plan.quick:
        if (out / "summary.json").is_file():
            it = plan.iterations
            again = f"reports/learning/train_runs.sh {it} runs/learning-{it} {out}"
            print(f"reproduce: learning: reusing the committed {out} (regenerate: {again})")
            return out
        script = ROOT / "reports" / "learning" / "train_runs.sh"
        cmd = [
            str(script),
            str(plan.iterations),
            str(ROOT / "runs" / f"learning-{plan.iterations}"),
            str(out),
            *COMMITTED_SETTINGS,
        ]
        print(f"reproduce: {' '.join(cmd)}", flush=True)
        if subprocess.run(cmd, cwd=ROOT).returncode != 0:
            raise ReproduceError(f"{' '.join(cmd)} failed; rerun it (finished runs are kept)")
        return out
    runs = plan.out / "runs"
    for algo in ALGOS:
        for seed in plan.seeds:
            _train(plan, runs, algo, seed)
    _call(
        "python -m tsodso_experiments.report",
        report,
        [
            "--runs",
            str(runs),
            "--out",
            str(out),
            "--evaluate",
            "--days",
            plan.test_days,
            *_sets(),
            *_bar(plan),
        ],
    )
    return out


def _train(plan: Plan, runs: Path, algo: str, seed: int) -> None:
    """One training run: skipped when finished, resumed when cut off."""
    import json

    from lapg_trainer.train import main as train

    for info in sorted(runs.glob("*/train.json")) if runs.is_dir() else []:
        cfg = json.loads(info.read_text())["config"]
        if cfg["algo"] == algo and int(cfg["seed"]) == seed:
            d = info.parent
            if (d / "policy.pt").is_file() or (d / "ppo_policies.pt").is_file():
                return
            if (d / "checkpoint.pt").is_file():
                _call("scripts/train", train, ["--resume", str(d), *_bar(plan)])
                return
    argv = [
        "--scenario",
        TRAIN_SCENARIO,
        "--algo",
        algo,
        "--episodes",
        str(plan.iterations),
        "--seed",
        str(seed),
        "--out-dir",
        str(runs),
    ]
    if plan.train_days:
        argv += ["--days", *plan.train_days]
    _call("scripts/train", train, [*argv, *_sets(), *_bar(plan)])


def evaluation(plan: Plan) -> Path:
    """The baselines on the test days, the comparison with the learned policies, one day."""
    from .compare import main as compare
    from .day_figures import main as day_figures

    out = plan.out / "evaluation"
    _evaluate(
        plan,
        out / "oracle-and-rules",
        "oracle,rule:price_following,rule:uncoordinated",
        plan.test_days,
    )
    _evaluate(plan, out / "admm", "admm", plan.test_days)
    learned = plan.out / "learning" / "december"
    if not learned.is_dir():
        raise ReproduceError(f"{learned} is missing: run the learning step first (--only learning)")
    _call(
        "python -m tsodso_experiments.compare",
        compare,
        [
            "--learning",
            str(learned),
            "--evaluations",
            str(out / "oracle-and-rules"),
            str(out / "admm"),
            "--out",
            str(out),
        ],
    )
    if not plan.quick:  # firm FR (ev_agents.firm_reserve): the frequency with R̃ an obligation
        _evaluate(
            plan,
            out / "firm",
            f"{plan.policy},oracle,rule:price_following",
            plan.test_days,
            "--set",
            "ev.fr_delivery=firm",
        )
    for policy in (plan.policy, "oracle"):
        dest = out / f"day-{plan.figure_day}-{Path(policy).stem}"
        if not (dest / "f_v_profile.png").is_file():
            _call(
                "python -m tsodso_experiments.day_figures",
                day_figures,
                ["--policy", policy, "--day", plan.figure_day, "--out", str(dest), *_sets()],
            )
    return out


def scale(plan: Plan) -> Path:
    """The shipped policy at 120 EVs (33-bus) and on the 69-bus feeder; the table and figures."""
    from .scale import main as scale_main

    out = plan.out / "scale"
    folders = [out / "ieee33-120ev"]
    _evaluate(plan, folders[0], plan.policy, plan.test_days, "--scenario", TRAIN_SCENARIO)
    for n in plan.fleets:
        folders.append(out / f"ieee69-{n}ev")
        _evaluate(
            plan,
            folders[-1],
            f"{plan.policy},rule:price_following",
            plan.test_days,
            "--scenario",
            SCALE_SCENARIO,
            "--set",
            f"ev.n_ev={n}",
        )
    if not plan.quick:  # the big_freq day again with firm FR (ev_agents.firm_reserve)
        _evaluate(
            plan,
            out / f"ieee69-{plan.fleets[0]}ev-firm",
            plan.policy,
            plan.figure_day,
            "--scenario",
            SCALE_SCENARIO,
            "--set",
            f"ev.n_ev={plan.fleets[0]}",
            "--set",
            "ev.fr_delivery=firm",
        )
    oracles = []
    for n in plan.oracle_fleets:
        oracles.append(out / f"ieee69-{n}ev-oracle")
        _evaluate(
            plan,
            oracles[-1],
            "oracle",
            plan.figure_day,
            "--scenario",
            SCALE_SCENARIO,
            "--set",
            f"ev.n_ev={n}",
        )
    argv = [
        "--policy",
        plan.policy,
        "--out",
        str(out),
        "--day",
        plan.figure_day,
        "--scenario",
        SCALE_SCENARIO,
        "--n-ev",
        str(plan.fleets[0]),
    ]
    _call(
        "python -m tsodso_experiments.scale",
        scale_main,
        [*argv, *_sets(), "--evaluations", *map(str, folders), "--oracles", *map(str, oracles)],
    )
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="scripts/reproduce", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--quick", action="store_true", help="the small version (minutes; in the test suite)"
    )
    p.add_argument(
        "--out",
        type=Path,
        help="output root (default: reports/, or runs/reproduce-quick with --quick)",
    )
    p.add_argument(
        "--only", default=",".join(STEPS), help=f"comma-separated steps of {', '.join(STEPS)}"
    )
    p.add_argument(
        "--progress", action="store_true", help="progress bars (default: when stderr is a terminal)"
    )
    args = p.parse_args(argv)
    steps = [s.strip() for s in args.only.split(",") if s.strip()]
    if bad := [s for s in steps if s not in STEPS]:
        print(
            f"reproduce: unknown step(s) {', '.join(bad)}; choose from {', '.join(STEPS)}",
            file=sys.stderr,
        )
        return 2
    out = args.out or (ROOT / ("runs/reproduce-quick" if args.quick else "reports"))
    progress = args.progress or sys.stderr.isatty()
    plan = (Plan.small if args.quick else Plan.full)(out, progress)
    t0 = time.perf_counter()
    try:
        for step in STEPS:
            if step in steps:
                t = time.perf_counter()
                where = {"learning": learning, "evaluation": evaluation, "scale": scale}[step](plan)
                print(
                    f"reproduce: {step} done in {time.perf_counter() - t:.0f} s: {where}",
                    flush=True,
                )
    except ReproduceError as exc:
        print(f"reproduce: {exc}", file=sys.stderr)
        return 1
    print(
        f"reproduce: finished in {time.perf_counter() - t0:.0f} s; outputs under {out}", flush=True
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
