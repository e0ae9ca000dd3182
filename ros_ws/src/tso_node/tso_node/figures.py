"""Figures of a day-ahead schedule, drawn from its ``day_ahead.json`` content (no solver needed).

Prices (LMP per bus and λ^FR), unit commitment, inertia against the RoCoF floor, and FR reserve
(generators vs EVs against P^L): what a user checks first after a stage-1 solve.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def _hours(day: dict[str, Any]) -> np.ndarray:
    return np.array([p["time_s"] for p in day["periods"]]) / 3600.0


def _per_period(day: dict[str, Any], key: str, names: list[str]) -> np.ndarray:
    return np.array([[p[key][n] for n in names] for p in day["periods"]])


def plot_day_ahead(day: dict[str, Any], out_dir: str | Path) -> list[Path]:
    """Write prices, commitment, inertia and reserve figures as PNGs; return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    hours = _hours(day)
    buses, units = day["bus_names"], day["unit_names"]
    paths = []

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    lmp = _per_period(day, "lmp_gbp_per_mwh", buses)
    for j, bus in enumerate(buses):
        style = "-" if j == day["dso_bus_index"] else ":"
        ax1.step(
            hours,
            lmp[:, j],
            where="post",
            ls=style,
            label=f"bus {bus}" + (" (DSO)" if j == day["dso_bus_index"] else ""),
        )
    ax1.set_ylabel("LMP (GBP/MWh)")
    ax1.legend(ncol=3, fontsize=8)
    ax1.set_title(f"Day-ahead prices, {day['day']}")
    ax2.step(
        hours, [p["fr_price_gbp_per_mw_h"] for p in day["periods"]], where="post", color="tab:red"
    )
    ax2.set_ylabel("λ^FR (GBP/MW/h)")
    ax2.set_xlabel("hour of day")
    paths.append(_save(fig, out / "tso_prices.png"))

    fig, ax = plt.subplots(figsize=(9, 0.4 * len(units) + 1.5))
    on = np.array([[u in p["units_on"] for u in units] for p in day["periods"]], dtype=float)
    ax.imshow(
        on.T,
        aspect="auto",
        cmap="Greens",
        interpolation="nearest",
        extent=(hours[0], hours[-1] + 0.25, len(units) - 0.5, -0.5),
    )
    ax.set_yticks(range(len(units)), units)
    ax.set_xlabel("hour of day")
    ax.set_title("Unit commitment (green = on)")
    paths.append(_save(fig, out / "tso_commitment.png"))

    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.step(
        hours,
        np.array([p["inertia_mws"] for p in day["periods"]]) / 1000.0,
        where="post",
        label="H_t",
    )
    floor = day["largest_loss_mw"] * day["f0_hz"] / (2 * day["rocof_limit_hz_per_s"]) / 1000.0
    ax.axhline(floor, color="k", ls="--", label="RoCoF floor P^L f0 / (2 RoCoF)")
    ax.set_ylabel("inertia (GW·s)")
    ax.set_xlabel("hour of day")
    ax.legend(fontsize=8)
    paths.append(_save(fig, out / "tso_inertia.png"))

    fig, ax = plt.subplots(figsize=(9, 3.5))
    gen_r = _per_period(day, "gen_reserve_mw", units).sum(axis=1)
    ev_r = np.array([p["ev_reserve_mw"] for p in day["periods"]])
    ax.stackplot(hours, gen_r, ev_r, labels=["generators", "EVs"], step="post", alpha=0.8)
    ax.axhline(day["largest_loss_mw"], color="k", ls="--", label="P^L")
    ax.set_ylabel("FR reserve (MW)")
    ax.set_xlabel("hour of day")
    ax.legend(fontsize=8)
    paths.append(_save(fig, out / "tso_reserves.png"))
    return paths


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
