"""The communication-reward front of LA-DPPO from training runs (issue 21 §1).

    python -m tsodso_experiments.front --points reports/learning-front/* \
        --anchors reports/learning-bound --out reports/learning-front

Each ``--points`` folder is one setting (a ``tsodso_experiments.report`` output: its
``training/<algo>-seed<k>/metrics.csv``); each ``--anchors`` folder contributes its DPPO and PPO
runs as reference points. Per run: uploads and upload bytes per iteration (the mean over all
iterations), the share of uploads the staleness clock forced (``forced``) and the share
Condition 1 selected (the rest), and the converged training reward, the mean of the last
``--last`` iterations' ``reward_total_gbp`` (training days only), and how steady it is after
iteration 200 (the lowest mean of 20 iterations, and how many such blocks lose money). Per
setting: the seeds' mean and range, and both relative to the anchors' DPPO (uploads over
DPPO's, reward over DPPO's).
A run with seed k trains on the same sequence of days as DPPO's seed k, so the day-to-day spread
of the reward, which is larger than most settings' effect, cancels in the paired ratio: per seed
the setting's reward over DPPO's of that seed (``reward_over_dppo_paired``, mean and range over
the seeds both have).

Writes ``front.csv`` (one row per setting), ``front.json`` (with the per-seed values, the
settings on the non-dominated front and the command) and ``front.png`` (reward against uploads,
seed ranges as bars, the front as a line).
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tsodso_core.runfolder import write_json

RUN_DIR = re.compile(r"^(?P<algo>[a-z-]+)-seed(?P<seed>\d+)$")
ANCHOR_ALGOS = ("dppo", "ppo")
SETTLED = 200  # iterations after which a run counts as trained (stability figures)
BLOCK = 20  # iterations a block of the stability figures


def run_figures(metrics: Path, last: int) -> dict[str, float]:
    """One run's communication and converged reward from its metrics.csv."""
    with metrics.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{metrics} has no iterations: the run did not start")
    col = {k: np.array([float(r[k]) for r in rows]) for k in ("uploads", "forced")}
    col["bytes"] = np.array([float(r["upload_bytes"]) for r in rows])
    reward = np.array([float(r["reward_total_gbp"]) for r in rows])
    uploads = float(col["uploads"].sum())
    forced = float(np.minimum(col["forced"], col["uploads"]).sum())
    return {
        "iterations": len(rows),
        "uploads_per_iteration": float(col["uploads"].mean()),
        "upload_bytes_per_iteration": float(col["bytes"].mean()),
        "forced_share": forced / uploads if uploads else 0.0,
        "selected_share": 1.0 - forced / uploads if uploads else 0.0,
        "reward_gbp": float(reward[-min(last, len(reward)) :].mean()),
        **stability(reward),
    }


def stability(reward: np.ndarray) -> dict[str, float]:
    """How steady training is once past its start: the means of blocks of BLOCK iterations from
    iteration SETTLED on, their lowest (``worst_block_gbp``) and how many are below 0 GBP a day
    (``losing_blocks``: the fleet paying more than it earns, which no trained policy should)."""
    tail = reward[SETTLED:]
    n = len(tail) // BLOCK
    if n == 0:
        return {"worst_block_gbp": float("nan"), "losing_blocks": 0.0}
    blocks = tail[: n * BLOCK].reshape(n, BLOCK).mean(axis=1)
    return {"worst_block_gbp": float(blocks.min()), "losing_blocks": float((blocks < 0).sum())}


def folder_runs(folder: Path, last: int, algos: Sequence[str] | None = None) -> dict[str, dict]:
    """{algo: {seed: figures}} of a report folder's training/ runs (only ``algos`` if given)."""
    out: dict[str, dict] = {}
    training = folder / "training"
    if not training.is_dir():
        raise FileNotFoundError(f"{training} is missing: run the report step for {folder} first")
    for sub in sorted(training.iterdir()):
        m = RUN_DIR.match(sub.name)
        if m is None or not (sub / "metrics.csv").is_file():
            continue
        if algos is not None and m["algo"] not in algos:
            continue
        out.setdefault(m["algo"], {})[int(m["seed"])] = run_figures(sub / "metrics.csv", last)
    return out


def aggregate(name: str, seeds: dict[int, dict[str, float]]) -> dict[str, Any]:
    """The seeds' mean and range of each figure."""
    keys = list(next(iter(seeds.values())))
    row: dict[str, Any] = {"setting": name, "seeds": len(seeds)}
    for k in keys:
        vals = np.array([s[k] for s in seeds.values()], dtype=float)
        row[k] = float(vals.mean())
        row[f"{k}_min"], row[f"{k}_max"] = float(vals.min()), float(vals.max())
    row["per_seed"] = {str(s): v for s, v in sorted(seeds.items())}
    return row


def paired_ratio(row: dict[str, Any], anchor: dict[str, Any]) -> dict[str, float | None]:
    """Per seed both have, the row's reward over the anchor's reward of that seed (same days):
    the mean, min and max of those ratios (None where no seed is shared)."""
    seeds = sorted(set(row["per_seed"]) & set(anchor["per_seed"]))
    ratios = np.array(
        [row["per_seed"][s]["reward_gbp"] / anchor["per_seed"][s]["reward_gbp"] for s in seeds]
    )
    if not len(ratios):
        return {k: None for k in ("paired", "paired_min", "paired_max")}
    return {
        "paired": float(ratios.mean()),
        "paired_min": float(ratios.min()),
        "paired_max": float(ratios.max()),
    }


def non_dominated(rows: Sequence[dict[str, Any]]) -> list[str]:
    """Settings no other beats on both fewer uploads and more reward (the front), by uploads."""
    front = []
    for r in rows:
        beaten = any(
            o["uploads_per_iteration"] <= r["uploads_per_iteration"]
            and o["reward_gbp"] >= r["reward_gbp"]
            and (
                o["uploads_per_iteration"] < r["uploads_per_iteration"]
                or o["reward_gbp"] > r["reward_gbp"]
            )
            for o in rows
        )
        if not beaten:
            front.append(r)
    return [r["setting"] for r in sorted(front, key=lambda r: r["uploads_per_iteration"])]


def plot(rows: Sequence[dict[str, Any]], front: Sequence[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5))
    for r in rows:
        anchor = r["setting"] in ANCHOR_ALGOS
        x, y = r["uploads_per_iteration"], r["reward_gbp"]
        ax.errorbar(
            x,
            y,
            xerr=[[x - r["uploads_per_iteration_min"]], [r["uploads_per_iteration_max"] - x]],
            yerr=[[y - r["reward_gbp_min"]], [r["reward_gbp_max"] - y]],
            fmt="s" if anchor else "o",
            color="black" if anchor else "C0",
            capsize=3,
        )
        ax.annotate(r["setting"], (x, y), textcoords="offset points", xytext=(5, 4), fontsize=8)
    by = {r["setting"]: r for r in rows}
    pts = [by[s] for s in front if s not in ANCHOR_ALGOS]
    if len(pts) > 1:
        ax.plot(
            [p["uploads_per_iteration"] for p in pts],
            [p["reward_gbp"] for p in pts],
            "C0--",
            lw=1,
            label="non-dominated LA-DPPO settings",
        )
        ax.legend(fontsize=8)
    # log: independent PPO's several exchanges count 16 × 120 a round, the laziest setting 5
    ax.set_xscale("log")
    ax.set_xlabel("uploads per iteration (mean over the run, log scale)")
    ax.set_ylabel("training reward, mean of the last iterations (GBP, all EVs)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tsodso_experiments.front", description=__doc__)
    p.add_argument("--points", type=Path, nargs="+", required=True, help="one folder a setting")
    p.add_argument("--anchors", type=Path, nargs="*", default=[], help="DPPO / PPO report folders")
    p.add_argument("--algo", default="la-dppo", help="the algorithm of the --points runs")
    p.add_argument("--last", type=int, default=100, help="iterations of the converged reward")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    if args.last < 1:
        print("front: --last must be at least 1 iteration", file=sys.stderr)
        return 2
    rows = []
    try:
        for folder in args.points:
            runs = folder_runs(folder, args.last, (args.algo,)).get(args.algo)
            if runs:
                rows.append(aggregate(folder.name, runs))
        for folder in args.anchors:
            for algo, runs in folder_runs(folder, args.last, ANCHOR_ALGOS).items():
                rows.append(aggregate(algo, runs))
    except (FileNotFoundError, ValueError, KeyError) as exc:
        print(f"front: {exc}", file=sys.stderr)
        return 2
    if not rows:
        print(f"front: no {args.algo} run in {[str(f) for f in args.points]}", file=sys.stderr)
        return 2
    dppo = next((r for r in rows if r["setting"] == "dppo"), None)
    for r in rows:
        if dppo is not None:
            r["uploads_over_dppo"] = r["uploads_per_iteration"] / dppo["uploads_per_iteration"]
            r["reward_over_dppo"] = r["reward_gbp"] / dppo["reward_gbp"]
            for k, v in paired_ratio(r, dppo).items():
                r[f"reward_over_dppo_{k}"] = v
    front = non_dominated(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    flat = [{k: v for k, v in r.items() if k != "per_seed"} for r in rows]
    with (args.out / "front.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, list(flat[0]), lineterminator="\n", extrasaction="ignore")
        w.writeheader()
        w.writerows(flat)
    write_json(
        args.out / "front.json",
        {
            "command": "python -m tsodso_experiments.front "
            + shlex.join(sys.argv[1:] if argv is None else argv),
            "last_iterations": args.last,
            "settings": rows,
            "non_dominated": front,
        },
    )
    plot(rows, front, args.out / "front.png")
    print(json.dumps({r["setting"]: round(r["uploads_per_iteration"], 1) for r in rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
