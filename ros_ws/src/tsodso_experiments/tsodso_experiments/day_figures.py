"""One test day of one method in figures: the paper's Figs. ev_schedule and f_v_profile.

    python -m tsodso_experiments.day_figures --policy policies/la-dppo-ieee33-120ev-seed0.pt \
        --day 2016-12-07 --out reports/evaluation/day-2016-12-07

Runs the day through the evaluation environment (``evaluate.evaluate_day``'s path: the same
method loading and the same settlement) and writes, per tick and charging-station group,
``day.csv``: the P-LMP, Q-LMP and voltage at the group's bus and the group's P, Q and FR (kW,
kvar, summed over its EVs); ``frequency.csv`` (per period, as ``scripts/evaluate``);
``ev_schedule.png`` (P, Q, FR per group over the day) and ``f_v_profile.png`` (the post-fault
nadir per period with the EVs' FR as scheduled and as delivered, the voltage and the LMPs at the
groups' buses).
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tsodso_core.clock import tick_time
from tsodso_core.scenario import ScenarioError, load_scenario, parse_override
from tsodso_env.env import TsoDsoEvEnv, VectorEnvCore

from .evaluate import (
    EvaluationError,
    Method,
    begin_method_day,
    day_frequency,
    load_method,
    parse_eval_days,
)

DAY_COLUMNS = (
    "tick",
    "time",
    "station",
    "bus",
    "p_lmp_gbp_per_kwh",
    "q_lmp_gbp_per_kvarh",
    "voltage_pu",
    "p_kw",
    "q_kvar",
    "fr_kw",
    "fr_scheduled_kw",
)


def station_day(
    core: VectorEnvCore, method: Method, day: Any
) -> tuple[list[dict], list[dict], np.ndarray]:
    """Per tick and station group: prices and voltage at its bus, its summed P, Q, FR; the
    day's frequency rows; and every EV's delivered FR per tick ((T, n) kW per vehicle)."""
    obs = begin_method_day(core, method, day)
    st = core.fleet.station_index
    names = [s.name for s in core.fleet.stations]
    groups = [int(g) for g in np.unique(st)]
    rows, fr = [], []
    done = False
    while not done:
        t = core.tick
        obs, _, done, info = core.step_arrays(method.act(obs))
        d = info["dispatch"]
        fr.append(np.asarray(d["fr_kw"], dtype=float))
        for g in groups:
            idx = np.flatnonzero(st == g)
            i = int(idx[0])
            rows.append(
                {
                    "tick": t,
                    "time": tick_time(day, t).isoformat(),
                    "station": names[g],
                    "bus": int(core.fleet.bus[i]),
                    "p_lmp_gbp_per_kwh": float(info["lmp_p_gbp_per_kwh"][i]),
                    "q_lmp_gbp_per_kvarh": float(info["lmp_q_gbp_per_kvarh"][i]),
                    "voltage_pu": float(info["ev_voltage_pu"][i]),
                    "p_kw": float(np.sum(d["p_kw"][idx])),
                    "q_kvar": float(np.sum(d["q_kvar"][idx])),
                    "fr_kw": float(np.sum(d["fr_kw"][idx])),
                    "fr_scheduled_kw": float(np.sum(d["fr_scheduled_kw"][idx])),
                }
            )
    return rows, day_frequency(core, day, fr), np.stack(fr)


def plot(rows: list[dict], freq: list[dict], out: Path, title: str) -> None:
    """ev_schedule.png and f_v_profile.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stations = list(dict.fromkeys(r["station"] for r in rows))
    hours = sorted({r["tick"] for r in rows})
    h = np.array(hours) * 0.25

    def series(name: str, key: str) -> np.ndarray:
        return np.array([r[key] for r in rows if r["station"] == name])

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    labels = ("P (kW, + charging)", "Q (kvar, + injected)", "FR (kW)")
    for ax, key, label in zip(axes, ("p_kw", "q_kvar", "fr_kw"), labels, strict=True):
        for name in stations:
            ax.step(h, series(name, key), where="post", label=name)
        if key == "fr_kw":
            for name in stations:
                ax.step(h, series(name, "fr_scheduled_kw"), where="post", ls=":", color="grey")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title(title, fontsize=9)
    axes[-1].set_xlabel("hour of the day")
    fig.tight_layout()
    fig.savefig(out / "ev_schedule.png", dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    fh = np.array([f["period"] for f in freq]) * 0.25
    axes[0].step(fh, [f["nadir_scheduled_hz"] for f in freq], where="post", label="FR as scheduled")
    axes[0].step(fh, [f["nadir_delivered_hz"] for f in freq], where="post", label="FR as delivered")
    axes[0].axhline(freq[0]["nadir_limit_hz"], color="red", ls="--", lw=1, label="limit")
    axes[0].set_ylabel("post-fault nadir (Hz)")
    axes[0].legend(fontsize=8)
    for name in stations:
        axes[1].step(h, series(name, "voltage_pu"), where="post", label=name)
        axes[2].step(h, series(name, "p_lmp_gbp_per_kwh"), where="post", label=f"{name} P-LMP")
        axes[2].step(
            h, series(name, "q_lmp_gbp_per_kvarh"), where="post", ls="--", label=f"{name} Q-LMP"
        )
    axes[1].set_ylabel("voltage at the bus (p.u.)")
    axes[2].set_ylabel("GBP/kWh, GBP/kvarh")
    axes[2].legend(fontsize=7)
    axes[0].set_title(title, fontsize=9)
    axes[-1].set_xlabel("hour of the day")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "f_v_profile.png", dpi=120)
    plt.close(fig)


def write_csv(path: Path, columns: Sequence[str], rows: Sequence[dict]) -> None:
    """rows as a CSV with these columns (keys beyond them ignored)."""
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, columns, lineterminator="\n", extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m tsodso_experiments.day_figures", description=__doc__
    )
    p.add_argument("--scenario", default="config/scenarios/ieee33_train.yaml")
    p.add_argument("--policy", required=True, help="one method, as for scripts/evaluate")
    p.add_argument("--day", required=True, help="a December day YYYY-MM-DD")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)
    try:
        (day,) = parse_eval_days(args.day)
        scenario = load_scenario(args.scenario, dict(parse_override(s) for s in args.set))
        env = TsoDsoEvEnv(scenario, split="test", days=[day])
        method = load_method(args.policy, env.core)
    except (EvaluationError, ScenarioError, ValueError) as exc:
        print(f"day_figures: {exc}", file=sys.stderr)
        return 2
    rows, freq, _ = station_day(env.core, method, day)
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(args.out / "day.csv", DAY_COLUMNS, rows)
    write_csv(args.out / "frequency.csv", list(freq[0]), freq)
    plot(rows, freq, args.out, f"{Path(method.name).name} on {day}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
