"""The learning report of issue 8: ``summary.json`` and the figures of the paper's Fig. reward a/b.

    python -m tsodso_experiments.report --runs runs/learning --out reports/learning [--evaluate]

Reads every finished run folder under ``--runs`` (``train.json``, ``metrics.csv`` and the final
``policy.pt`` or ``ppo_policies.pt``), groups them by algorithm and writes:

* ``summary.json``: per algorithm ``iterations``, ``seeds``, ``uploads`` (total over the
  iterations, the mean over the seeds, and each seed's), ``final_reward_gbp`` (the mean over the
  last 100 iterations and the seeds of the day's reward summed over EVs) and, with
  ``--evaluate``, ``test_revenue_gbp`` (the 31 December days, the trained policy acting
  deterministically, cumulative over the days; the mean over the seeds and each seed's);
* ``reward_curves.png``: the day's reward summed over EVs (running mean over 100 iterations),
  the mean over seeds with a min–max band over seeds;
* ``communication_rounds.png``: the uploads (agent → trainer rounds) of each algorithm;
* ``training/<algo>-seed<k>/``: each run's ``metrics.csv`` and ``train.json`` (small; the
  checkpoints and policies stay in the run folders), so the report can be rebuilt from it.

A run kept under ``--out``'s ``training/`` whose algorithm and seed no folder of ``--runs``
has (its run folder made in another checkout, its policy not committed) stays in the report:
its curves from the kept files, its December row from ``december/<algo>-seed<k>/``. So seeds
trained in different sessions add up instead of the last session's seeds replacing the others.
Only runs that reached the same number of iterations are compared; a run still going is left
out and named.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lapg_trainer.algos import ALGOS

FINAL_WINDOW = 100
SMOOTH = 100


def read_run(run_dir: Path, require_policy: bool = True) -> dict[str, Any] | None:
    """A finished run's algorithm, seed, metrics and policy file; None if it is not finished.

    ``require_policy=False`` reads a run kept under ``training/`` (its policy None)."""
    info_path, metrics_path = run_dir / "train.json", run_dir / "metrics.csv"
    policy = next(
        (run_dir / f for f in ("policy.pt", "ppo_policies.pt") if (run_dir / f).is_file()), None
    )
    if not info_path.is_file() or not metrics_path.is_file():
        return None
    if policy is None and require_policy:
        return None
    info = json.loads(info_path.read_text())
    with metrics_path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    cfg = info["config"]
    if len(rows) != int(cfg["iterations"]):
        return None
    return {
        "dir": run_dir,
        "algo": cfg["algo"],
        "seed": int(cfg["seed"]),
        "iterations": len(rows),
        "command": info["command"],
        "policy": policy,
        "reward_total_gbp": np.array([float(r["reward_total_gbp"]) for r in rows]),
        "uploads": np.array([int(r["uploads"]) for r in rows]),
        "upload_bytes": np.array([int(r["upload_bytes"]) for r in rows]),
        "wall_s": float(sum(float(r["wall_s"]) for r in rows)),
    }


def kept_runs(out: Path, runs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The finished runs kept under ``out/training/`` that ``runs`` lacks (by algorithm, seed)."""
    have = {(r["algo"], r["seed"]) for r in runs}
    kept_dir = out / "training"
    dirs = sorted(d for d in kept_dir.iterdir() if d.is_dir()) if kept_dir.is_dir() else []
    kept = [r for r in (read_run(d, require_policy=False) for d in dirs) if r is not None]
    return [r for r in kept if (r["algo"], r["seed"]) not in have]


def running_mean(x: np.ndarray, w: int) -> np.ndarray:
    """Trailing mean over up to ``w`` values (the first values average what exists)."""
    c = np.cumsum(np.insert(np.asarray(x, dtype=float), 0, 0.0))
    i = np.arange(1, len(x) + 1)
    lo = np.maximum(i - w, 0)
    return (c[i] - c[lo]) / (i - lo)


def group_runs(runs: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Runs per algorithm, in ``ALGOS`` order, each sorted by seed."""
    out: dict[str, list[dict[str, Any]]] = {}
    for algo in ALGOS:
        mine = sorted((r for r in runs if r["algo"] == algo), key=lambda r: r["seed"])
        if mine:
            out[algo] = mine
    return out


def algo_summary(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The summary.json entry of one algorithm's runs (same iteration count)."""
    uploads = [int(r["uploads"].sum()) for r in runs]
    finals = [float(r["reward_total_gbp"][-FINAL_WINDOW:].mean()) for r in runs]
    return {
        "iterations": runs[0]["iterations"],
        "seeds": [r["seed"] for r in runs],
        "uploads": float(np.mean(uploads)),
        "uploads_per_seed": uploads,
        "upload_bytes": float(np.mean([r["upload_bytes"].sum() for r in runs])),
        "final_reward_gbp": float(np.mean(finals)),
        "final_reward_gbp_per_seed": finals,
        "train_wall_s_per_seed": [round(r["wall_s"], 1) for r in runs],
        "commands": [r["command"] for r in runs],
        "run_dirs": [str(r["dir"]) for r in runs],
    }


def plot_curves(groups: dict[str, list[dict[str, Any]]], path: Path) -> None:
    """Reward curves with seed bands (Fig. reward a)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for algo, runs in groups.items():
        curves = np.stack([running_mean(r["reward_total_gbp"], SMOOTH) for r in runs])
        it = np.arange(1, curves.shape[1] + 1)
        ax.plot(it, curves.mean(0), label=f"{algo} ({len(runs)} seeds)")
        ax.fill_between(it, curves.min(0), curves.max(0), alpha=0.25)
    ax.set_xlabel("iteration (one training day)")
    ax.set_ylabel(f"day reward, all EVs (GBP, mean of {SMOOTH})")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_rounds(summary: dict[str, Any], path: Path) -> None:
    """Communication rounds per algorithm (Fig. reward b)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4))
    names = list(summary)
    vals = [summary[a]["uploads"] / 1e3 for a in names]
    bars = ax.bar(names, vals, color=["C0", "C1", "C2"][: len(names)])
    ax.bar_label(bars, fmt="%.1fk")
    ax.set_ylabel("communication rounds (thousands, mean over seeds)")
    it = {summary[a]["iterations"] for a in names}
    ax.set_title(f"{'/'.join(str(i) for i in sorted(it))} iterations")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def december_revenue(
    runs: Sequence[dict[str, Any]],
    scenario: str,
    out: Path,
    progress: bool,
    days: str,
    sets: Sequence[str] = (),
) -> list[float]:
    """Each run's cumulative revenue over the test ``days`` (``evaluate``; ``december``: all 31),
    its rows kept under ``out``; ``sets``: scenario overrides (e.g. ev.forecast=declared)."""
    from .evaluate import main as evaluate

    totals = []
    for r in runs:
        dest = out / f"{r['algo']}-seed{r['seed']}"
        summ_path = dest / "summary.json"
        if not summ_path.is_file() and r["policy"] is None:
            raise SystemExit(
                f"report: {r['dir']} is a kept run without its policy and {dest} has no "
                f"summary.json: evaluate the run's policy into {dest}, or remove {r['dir']}"
            )
        if not summ_path.is_file():
            argv = ["--scenario", scenario, "--policy", str(r["policy"]), "--out", str(dest)]
            argv += ["--days", days, "--resume"] + ([] if progress else ["--no-progress"])
            argv += [arg for kv in sets for arg in ("--set", kv)]
            if evaluate(argv) != 0:
                raise SystemExit(f"report: evaluating {r['policy']} failed")
        summ = json.loads(summ_path.read_text())
        totals.append(float(next(iter(summ["methods"].values()))["cumulative_total_gbp"]))
    return totals


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tsodso_experiments.report", description=__doc__)
    p.add_argument("--runs", default="runs/learning", help="folder of training run folders")
    p.add_argument("--out", default="reports/learning")
    p.add_argument("--scenario", default="config/scenarios/ieee33_train.yaml")
    p.add_argument("--evaluate", action="store_true", help="also the December test revenue")
    p.add_argument("--days", default="december", help="test days of --evaluate (default december)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario override of --evaluate, as the runs trained (e.g. ev.forecast=declared)",
    )
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    dirs = sorted(d for d in Path(args.runs).iterdir() if d.is_dir())
    runs = [r for r in (read_run(d) for d in dirs) if r is not None]
    skipped = [str(d) for d in dirs if d not in {r["dir"] for r in runs}]
    out = Path(args.out)
    runs += kept_runs(out, runs)
    if not runs:
        print(f"no finished run under {args.runs}", file=sys.stderr)
        return 2
    groups = group_runs(runs)
    n_it = {r["iterations"] for r in runs}
    if len(n_it) > 1:
        print(f"runs differ in length {sorted(n_it)}: compare equal runs only", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    summary = {algo: algo_summary(rs) for algo, rs in groups.items()}
    for r in runs:
        keep = out / "training" / f"{r['algo']}-seed{r['seed']}"
        if r["policy"] is None:  # kept already
            continue
        keep.mkdir(parents=True, exist_ok=True)
        for name in ("metrics.csv", "train.json"):
            shutil.copyfile(r["dir"] / name, keep / name)
    if args.evaluate:
        for algo, rs in groups.items():
            per_seed = december_revenue(
                rs, args.scenario, out / "december", not args.no_progress, args.days, args.set
            )
            summary[algo]["test_revenue_gbp"] = float(np.mean(per_seed))
            summary[algo]["test_revenue_gbp_per_seed"] = per_seed
    doc = {"algorithms": summary, "not_finished": skipped}
    (out / "summary.json").write_text(json.dumps(doc, indent=2) + "\n")
    plot_curves(groups, out / "reward_curves.png")
    plot_rounds(summary, out / "communication_rounds.png")
    print(
        json.dumps(
            {a: {k: v for k, v in s.items() if not isinstance(v, list)} for a, s in summary.items()}
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
