"""The scalability case study (Sec. V.D): Table revenue_big and Figs. big_sum, big_cs, big_freq.

    python -m tsodso_experiments.scale --policy policies/la-dppo-ieee33-120ev-seed0.pt \
        --evaluations reports/scale/ieee33-120ev reports/scale/ieee69-500ev … \
        [--oracles reports/scale/ieee69-500ev-oracle …] --day 2016-12-07 --out reports/scale

Reads ``scripts/evaluate`` folders (one per feeder and fleet size, each with the policy's rows;
``summary.json`` names the feeder and the number of EVs) and writes:

* ``revenue_big.csv``: per fleet, the policy's FR, active (P), reactive (Q) revenue, the FR
  penalty and the total with and without it, cumulative over the folder's days and as a mean
  per day, beside the paper's Table revenue_big (whose text does not say per what: we set our
  mean per day beside it, the unit of the paper's single-day figures); the price-following rule
  of the same folder where it was evaluated;
* ``revenue_big_days.csv``: the same parts per fleet and day;
* ``revenue_big.md``: the table as Markdown;
* ``summary.json``: the above and the transfer check: on the ``--oracles`` days, the policy's
  total over the oracle's (perfect foresight, an upper bound) per fleet size.

With ``--scenario`` (default: the 69-bus scenario) and ``--n-ev`` (default 500) it runs the
policy and the price-following rule through ``--day`` and draws:

* ``big_sum.png``: the EVs' FR, P and Q summed over all groups, per tick (Fig. big_sum);
* ``big_cs.png``: the same per charging-station group, as heat maps (Fig. big_cs);
* ``big_freq.png``: the frequency after the largest infeed loss in the period where the rule's
  delivered FR leaves the lowest nadir, with the policy (real-time TSO-FR/DSO-VR coordination:
  it is paid λFR and penalised for R̃ not held) and with the rule (no real-time FR coordination),
  and the nadir of every period of the day for both (Fig. big_freq); ``big_day.csv`` and
  ``big_frequency.csv`` hold the numbers behind them.

Units as ``scripts/evaluate``: GBP summed over EVs and ticks (Δt = 15 min), kW/kvar per vehicle
summed over the group's agents (not times the cohort; the frequency uses the cohort).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tso_node.frequency import FrequencyTrace, simulate_schedule_period
from tsodso_core.runfolder import write_json
from tsodso_core.scenario import ScenarioError, load_scenario, parse_override
from tsodso_env.env import TsoDsoEvEnv

from .compare import read_rows
from .day_figures import station_day, write_csv
from .evaluate import (
    EvaluationError,
    day_ahead_result,
    load_method,
    parse_eval_days,
    periods_below_nadir_limit,
)

RULE = "rule:price_following"
# Table revenue_big of the paper (GBP): FR, active, reactive, total per number of EVs
PAPER = {
    120: (728.4, 200.9, 31.6, 960.9),
    500: (2980.8, 841.0, 139.5, 3961.3),
    600: (3442.0, 967.2, 142.8, 4552.0),
    700: (3837.2, 1053.0, 148.4, 5038.6),
}
PAPER_KEYS = ("paper_fr_gbp", "paper_p_gbp", "paper_q_gbp", "paper_total_gbp")
PARTS = (
    "fr_revenue_gbp",
    "p_revenue_gbp",
    "q_revenue_gbp",
    "penalty_gbp",
    "total_gbp",
    "total_without_penalty_gbp",
)


class ScaleError(ValueError):
    """An input folder that cannot take part in the table; the message names the fix."""


def read_folder(folder: Path) -> dict[str, Any]:
    """An evaluation folder: its feeder, number of EVs and rows by method."""
    path = folder / "summary.json"
    if not path.is_file():
        raise ScaleError(f"{folder}: no summary.json; run scripts/evaluate --out {folder} first")
    info = json.loads(path.read_text())
    if "n_ev" not in info or "feeder" not in info:
        raise ScaleError(
            f"{path} names no feeder/n_ev (an older scripts/evaluate): rerun it with --resume"
        )
    by_method: dict[str, list[dict[str, Any]]] = {}
    for r in read_rows(folder):
        by_method.setdefault(r["method"], []).append(r)
    return {
        "folder": folder,
        "feeder": info["feeder"],
        "n_ev": int(info["n_ev"]),
        "rows": by_method,
    }


def _method_rows(data: dict[str, Any], name: str) -> list[dict[str, Any]]:
    rows = [r for m, rs in data["rows"].items() if Path(m).name == Path(name).name for r in rs]
    return sorted(rows, key=lambda r: r["day"])


def fleet_row(data: dict[str, Any], policy: str) -> dict[str, Any]:
    """One line of Table revenue_big: the policy's parts, cumulative and per day."""
    rows = _method_rows(data, policy)
    if not rows:
        raise ScaleError(f"{data['folder']}: no rows of {policy}; evaluate it there")
    n_days = len(rows)
    out: dict[str, Any] = {"feeder": data["feeder"], "n_ev": data["n_ev"], "days": n_days}
    for k in PARTS:
        total = float(sum(r[k] for r in rows))
        out[f"cumulative_{k}"] = total
        out[f"per_day_{k}"] = total / n_days
    out["per_ev_per_day_gbp"] = out["per_day_total_gbp"] / data["n_ev"]
    rule = _method_rows(data, RULE)
    if {r["day"] for r in rule} == {r["day"] for r in rows}:
        out["rule_cumulative_total_gbp"] = float(sum(r["total_gbp"] for r in rule))
    paper = PAPER.get(data["n_ev"])
    if paper is not None:
        out |= dict(zip(PAPER_KEYS, paper, strict=True))
    return out


def transfer(oracles: Sequence[dict[str, Any]], fleets: Sequence[dict[str, Any]], policy: str):
    """Per oracle folder: the policy's total over the oracle's on the same days and fleet."""
    out = []
    for o in oracles:
        same = [f for f in fleets if f["n_ev"] == o["n_ev"] and f["feeder"] == o["feeder"]]
        if not same:
            raise ScaleError(
                f"{o['folder']}: no evaluation folder of {o['n_ev']} EVs on {o['feeder']}"
            )
        oracle = {r["day"]: r["total_gbp"] for r in _method_rows(o, "oracle")}
        mine = {
            r["day"]: r["total_gbp"] for r in _method_rows(same[0], policy) if r["day"] in oracle
        }
        if not mine:
            raise ScaleError(f"{o['folder']}: its days are not among the policy's evaluated days")
        days = sorted(mine)
        pol, orc = sum(mine[d] for d in days), sum(oracle[d] for d in days)
        out.append(
            {
                "feeder": o["feeder"],
                "n_ev": o["n_ev"],
                "days": days,
                "policy_total_gbp": pol,
                "oracle_total_gbp": orc,
                "share_of_oracle": pol / orc,
            }
        )
    return out


def write_table(
    rows: Sequence[dict[str, Any]], days_rows: Sequence[dict[str, Any]], out: Path
) -> None:
    """revenue_big.csv, revenue_big_days.csv and revenue_big.md."""
    cols = list(dict.fromkeys(k for r in rows for k in r))
    write_csv(out / "revenue_big.csv", cols, rows)
    write_csv(out / "revenue_big_days.csv", list(days_rows[0]), days_rows)
    lines = [
        "| feeder | EVs | days | FR | active (P) | reactive (Q) | penalty | total | "
        "paper FR | paper P | paper Q | paper total |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        paper = [f"{r[k]:,.1f}" if k in r else "" for k in PAPER_KEYS]
        ours = [
            f"{r[f'per_day_{k}']:,.1f}"
            for k in ("fr_revenue_gbp", "p_revenue_gbp", "q_revenue_gbp")
        ]
        ours += [f"−{r['per_day_penalty_gbp']:,.1f}", f"**{r['per_day_total_gbp']:,.1f}**"]
        lines.append(
            f"| {r['feeder']} | {r['n_ev']} | {r['days']} | " + " | ".join(ours + paper) + " |"
        )
    lines.append("")
    lines.append("GBP per day (mean over the days); cumulative totals in revenue_big.csv.")
    (out / "revenue_big.md").write_text("\n".join(lines) + "\n")


def critical_traces(
    core, day, fr: dict[str, np.ndarray], freq: dict[str, list[dict]], worst_of: str
):
    """The period where ``worst_of`` leaves the lowest delivered nadir, and each method's trace."""
    period = int(np.argmin([f["nadir_delivered_hz"] for f in freq[worst_of]]))
    result = day_ahead_result(core, day)
    cohort = core.fleet.config.cohort_size
    traces = {"as scheduled": simulate_schedule_period(result, period)}
    for name, kw in fr.items():
        traces[name] = simulate_schedule_period(
            result, period, ev_delivered_kw=kw[period], cohort_size=cohort
        )
    gen_mw = float(result.gen_reserve_mw[period].sum())
    return period, traces, gen_mw


def plot_day(rows: dict[str, list[dict]], policy: str, out: Path, title: str) -> None:
    """big_sum.png (groups summed, every method of ``rows``) and big_cs.png (per group heat maps
    of ``rows[policy]``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policy_rows = rows[policy]
    stations = list(dict.fromkeys(r["station"] for r in policy_rows))
    ticks = sorted({r["tick"] for r in policy_rows})
    h = np.array(ticks) * 0.25
    keys = (
        ("fr_kw", "FR reserve (kW)"),
        ("p_kw", "P (kW, + charging)"),
        ("q_kvar", "Q (kvar, + injected)"),
    )

    def grid(rs: list[dict], key: str) -> np.ndarray:
        m = {(r["station"], r["tick"]): r[key] for r in rs}
        return np.array([[m[(s, t)] for t in ticks] for s in stations])

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for ax, (key, label) in zip(axes, keys, strict=True):
        for name, rs in rows.items():
            ax.step(h, grid(rs, key).sum(axis=0), where="post", label=name)
        if key == "fr_kw":
            ax.step(
                h,
                grid(policy_rows, "fr_scheduled_kw").sum(axis=0),
                where="post",
                ls=":",
                color="grey",
                label="scheduled R̃",
            )
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"{title}: all charging-station groups", fontsize=9)
    axes[-1].set_xlabel("hour of the day")
    fig.tight_layout()
    fig.savefig(out / "big_sum.png", dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for ax, (key, label) in zip(axes, keys, strict=True):
        g = grid(policy_rows, key)
        lim = float(np.abs(g).max()) or 1.0
        cmap = "viridis" if key == "fr_kw" else "RdBu_r"
        vmin = 0.0 if key == "fr_kw" else -lim
        im = ax.imshow(
            g,
            aspect="auto",
            cmap=cmap,
            vmin=vmin,
            vmax=lim,
            extent=(0, h[-1] + 0.25, len(stations) - 0.5, -0.5),
            interpolation="nearest",
        )
        ax.set_yticks(range(len(stations)), stations, fontsize=7)
        fig.colorbar(im, ax=ax, label=label, pad=0.01)
    axes[0].set_title(f"{title}: per group", fontsize=9)
    axes[-1].set_xlabel("hour of the day")
    fig.tight_layout()
    fig.savefig(out / "big_cs.png", dpi=120)
    plt.close(fig)


def plot_freq(
    traces: dict[str, FrequencyTrace],
    freq: dict[str, list[dict]],
    period: int,
    ev_mw: dict[str, float],
    gen_mw: float,
    out: Path,
    title: str,
) -> None:
    """big_freq.png: traces at the critical period, and the nadir of every period."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 7))
    limit = next(iter(traces.values())).nadir_limit_hz
    for name, tr in traces.items():
        mw = ev_mw.get(name)
        lab = f"{name}: nadir {tr.nadir_hz:.3f} Hz" + (
            f", EV FR {mw:.1f} MW" if mw is not None else ""
        )
        axes[0].plot(
            tr.time_s, tr.frequency_hz, ls=":" if name == "as scheduled" else "-", label=lab
        )
    axes[0].axhline(limit, color="red", ls="--", lw=1, label=f"nadir limit {limit:.2f} Hz")
    # up to twice the latest nadir: the model has no damping, so after it the frequency only
    # recovers (the response stays at the full reserve)
    t_max = min(float(tr.time_s[-1]), 2.0 * max(t.nadir_time_s for t in traces.values()))
    shown = [t.frequency_hz[t.time_s <= t_max] for t in traces.values()]
    low, high = min(map(np.min, shown)), max(map(np.max, shown))
    axes[0].set_xlim(0.0, t_max)
    axes[0].set_ylim(min(low, limit) - 0.05, high + 0.05)
    axes[0].set_xlabel("seconds after the infeed loss")
    axes[0].set_ylabel("frequency (Hz)")
    hhmm = f"{period // 4:02d}:{15 * (period % 4):02d}"
    axes[0].set_title(f"{title}, period {hhmm} (generator FR {gen_mw:.0f} MW)", fontsize=9)
    axes[0].legend(fontsize=8)
    for name, rows in freq.items():
        axes[1].step(
            np.array([r["period"] for r in rows]) * 0.25,
            [r["nadir_delivered_hz"] for r in rows],
            where="post",
            label=name,
        )
    axes[1].axhline(limit, color="red", ls="--", lw=1)
    axes[1].set_xlabel("hour of the day")
    axes[1].set_ylabel("post-fault nadir, FR as delivered (Hz)")
    axes[1].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "big_freq.png", dpi=120)
    plt.close(fig)


def day_figures(
    scenario_path: str, n_ev: int, policy: str, day_text: str, out: Path, sets: list[str]
) -> dict[str, Any]:
    """Run the policy and the rule through the day at n_ev EVs; write the three figures.

    ``sets`` are scenario overrides (KEY=VALUE), as scripts/evaluate's ``--set``."""
    (day,) = parse_eval_days(day_text)
    scenario = load_scenario(
        scenario_path, {**dict(parse_override(s) for s in sets), "ev.n_ev": n_ev}
    )
    env = TsoDsoEvEnv(scenario, split="test", days=[day])
    runs = {"with": policy, "without": RULE}
    rows, freq, fr = {}, {}, {}
    for label, spec in runs.items():
        rows[label], freq[label], fr[label] = station_day(
            env.core, load_method(spec, env.core), day
        )
    period, traces, gen_mw = critical_traces(env.core, day, fr, freq, "without")
    names = {
        "with": f"with real-time coordination ({Path(policy).name})",
        "without": f"without ({RULE})",
    }
    traces = {names.get(k, k): v for k, v in traces.items()}
    ev_mw = {names[k]: freq[k][period]["ev_reserve_delivered_mw"] for k in runs}
    ev_mw["as scheduled"] = freq["with"][period]["ev_reserve_scheduled_mw"]
    title = f"{scenario['dso']['feeder']}, {n_ev} EVs, {day}"
    plot_day({names[k]: v for k, v in rows.items()}, names["with"], out, title)
    plot_freq(traces, {names[k]: v for k, v in freq.items()}, period, ev_mw, gen_mw, out, title)
    write_csv(
        out / "big_day.csv",
        ["method", *rows["with"][0]],
        [{"method": k, **r} for k, rs in rows.items() for r in rs],
    )
    write_csv(
        out / "big_frequency.csv",
        ["method", *freq["with"][0]],
        [{"method": k, **r} for k, rs in freq.items() for r in rs],
    )
    return {
        "day": day.isoformat(),
        "n_ev": n_ev,
        "feeder": scenario["dso"]["feeder"],
        "critical_period": period,
        "generator_reserve_mw": gen_mw,
        "nadir_hz": {k: float(t.nadir_hz) for k, t in traces.items()},
        "ev_reserve_mw": ev_mw,
        "min_delivered_nadir_hz": {
            names[k]: min(r["nadir_delivered_hz"] for r in v) for k, v in freq.items()
        },
        "periods_below_limit": {names[k]: periods_below_nadir_limit(v) for k, v in freq.items()},
    }


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m tsodso_experiments.scale", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--policy", required=True, help="the policy file whose rows make the table")
    p.add_argument(
        "--evaluations",
        nargs="+",
        type=Path,
        required=True,
        help="scripts/evaluate folders, one per fleet",
    )
    p.add_argument(
        "--oracles",
        nargs="*",
        type=Path,
        default=[],
        help="scripts/evaluate --policy oracle folders",
    )
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--day", default="2016-12-07", help="the day of the figures")
    p.add_argument(
        "--scenario",
        default="config/scenarios/ieee69_test_day.yaml",
        help="scenario of the figures",
    )
    p.add_argument("--n-ev", type=int, default=500, help="EVs of the figures")
    p.add_argument("--no-figures", action="store_true", help="the table only")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario override of the figures",
    )
    args = p.parse_args(argv)
    try:
        fleets = [read_folder(f) for f in args.evaluations]
        oracles = [read_folder(f) for f in args.oracles]
        rows = sorted(
            (fleet_row(f, args.policy) for f in fleets), key=lambda r: (r["n_ev"], r["feeder"])
        )
        days_rows = [
            {"feeder": f["feeder"], "n_ev": f["n_ev"], "day": r["day"], **{k: r[k] for k in PARTS}}
            for f in fleets
            for r in _method_rows(f, args.policy)
        ]
        summary: dict[str, Any] = {
            "policy": args.policy,
            "command": "python -m tsodso_experiments.scale "
            + shlex.join(sys.argv[1:] if argv is None else argv),
            "table": rows,
            "transfer": transfer(oracles, fleets, args.policy),
        }
        args.out.mkdir(parents=True, exist_ok=True)
        write_table(rows, days_rows, args.out)
        if not args.no_figures:
            summary["figures"] = day_figures(
                args.scenario, args.n_ev, args.policy, args.day, args.out, args.set
            )
    except (ScaleError, EvaluationError, ScenarioError) as exc:
        print(f"scale: {exc}", file=sys.stderr)
        return 2
    write_json(args.out / "summary.json", summary)
    print(
        json.dumps({f"{r['feeder']}:{r['n_ev']}": round(r["per_day_total_gbp"], 1) for r in rows})
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
