"""One table and one figure of every method on the December test days (the paper's Fig. reward c).

    python -m tsodso_experiments.compare --learning reports/learning/december \
        --evaluations reports/evaluation/oracle-and-rules reports/evaluation/admm \
        --out reports/evaluation

Inputs are ``scripts/evaluate`` output folders. Under ``--learning`` each ``<algo>-seed<k>``
folder holds one trained policy's days; its method is the algorithm, and per day the seeds'
mean is taken (their range is the figure's band). Every ``--evaluations`` folder contributes
its methods as named there (``oracle``, ``admm``, ``rule:…``). Only days every method has are
compared (``days`` in the summary), so a baseline still running does not skew the sums.

Writes ``comparison.csv`` (method, day, the revenue parts: the seeds' mean for learned methods),
``summary.json`` (cumulative revenue per method and per seed, the ratios the paper quotes
beside ours, the decision and planning times, the frequency results), ``table.md`` (the same
as markdown tables, the way ``reports/`` quotes them: a row per method, the planners'
iterations, residuals and messages, then the ratios beside the paper's) and
``cumulative_revenue.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tsodso_core.runfolder import write_json

PARTS = ("total_gbp", "fr_revenue_gbp", "p_revenue_gbp", "q_revenue_gbp", "penalty_gbp")
SEED_DIR = re.compile(r"^(?P<algo>[a-z-]+)-seed(?P<seed>\d+)$")
# Sec. V: LA-DPPO's cumulative December revenue over ADMM and over PPO; ≈ DPPO
PAPER_RATIOS = {"la-dppo_over_admm": 1.246, "la-dppo_over_ppo": 1.318}


INT_COLUMNS = (
    "n_voltage_violations",
    "n_periods_nadir_below_limit_delivered",
    "plan_iterations",
    "plan_messages",
)


def typed_row(row: dict[str, str]) -> dict[str, Any]:
    """A row of evaluation.csv with its numbers and flags typed again."""
    out: dict[str, Any] = {}
    for k, v in row.items():
        if k in ("method", "day"):
            out[k] = v
        elif k == "plan_converged":
            out[k] = v == "True"
        elif k in INT_COLUMNS:
            out[k] = int(float(v))
        else:
            out[k] = float(v)
    return out


def read_rows(folder: Path, with_reserve: bool = True) -> list[dict[str, Any]]:
    """evaluation.csv of one ``scripts/evaluate`` folder, typed (:func:`typed_row`), each row
    with its day's EV reserve scheduled and delivered (MW·periods) from frequency.csv where
    the folder has it (``with_reserve``; a caller reading frequency.csv itself skips it)."""
    path = folder / "evaluation.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: run scripts/evaluate --out {folder} first")
    with path.open(newline="") as fh:
        rows = [typed_row(r) for r in csv.DictReader(fh)]
    reserve = reserve_mw_periods(folder / "frequency.csv") if with_reserve else {}
    for r in rows:
        if (r["method"], r["day"]) in reserve:
            r["ev_reserve_scheduled_mw"], r["ev_reserve_delivered_mw"] = reserve[
                (r["method"], r["day"])
            ]
    return rows


def reserve_mw_periods(path: Path) -> dict[tuple[str, str], tuple[float, float]]:
    """{(method, day): (EV reserve scheduled, delivered)}, each summed over the day's periods
    (MW·periods) from a frequency.csv; empty where there is none."""
    out: dict[tuple[str, str], tuple[float, float]] = {}
    if not path.is_file():
        return out
    with path.open(newline="") as fh:
        for r in csv.DictReader(fh):
            key = (r["method"], r["day"])
            sched, deliv = out.get(key, (0.0, 0.0))
            out[key] = (
                sched + float(r["ev_reserve_scheduled_mw"]),
                deliv + float(r["ev_reserve_delivered_mw"]),
            )
    return out


def learning_folders(specs: Sequence[str]) -> list[tuple[str, Path]]:
    """(label, folder) of each ``--learning [LABEL=]FOLDER``; the label prefixes its methods."""
    out = []
    for spec in specs:
        label, sep, folder = spec.rpartition("=")
        out.append((label if sep else "", Path(folder)))
    return out


def collect(learning: Sequence[str], evaluations: Sequence[Path]) -> dict[str, dict[str, Any]]:
    """{method: {"seeds": {seed or name: {day: row}}}} from all input folders.

    ``learning``: folders of ``<algo>-seed<k>`` evaluations, each ``[LABEL=]FOLDER``; a
    labelled folder's methods are named ``<LABEL><algo>`` (e.g. ``e4m4-`` for PPO with 4
    epochs and 4 minibatches beside the one-step ``ppo``)."""
    methods: dict[str, dict[str, Any]] = {}
    for label, folder in learning_folders(learning):
        if not folder.is_dir():
            raise FileNotFoundError(f"{folder} is missing: give a folder of <algo>-seed<k> runs")
        for sub in sorted(p for p in folder.iterdir() if p.is_dir()):
            m = SEED_DIR.match(sub.name)
            if m is None or not (sub / "evaluation.csv").is_file():
                continue
            rows = read_rows(sub)
            name = f"{label}{m['algo']}"
            seeds = methods.setdefault(name, {"seeds": {}, "learned": True})["seeds"]
            seeds[int(m["seed"])] = {r["day"]: r for r in rows}
    for folder in evaluations:
        for r in read_rows(folder):
            entry = methods.setdefault(r["method"], {"seeds": {"": {}}, "learned": False})
            entry["seeds"][""][r["day"]] = r
    return methods


def away_penalties(folder: Path) -> dict[str, float]:
    """{day: penalty_away_gbp} of an evaluation folder whose methods all agree on it (it
    depends on the TSO's schedule and on who was away, not on the method)."""
    out: dict[str, float] = {}
    for r in read_rows(folder):
        if "penalty_away_gbp" not in r:
            raise ValueError(f"{folder}/evaluation.csv has no penalty_away_gbp: re-run it")
        a = r["penalty_away_gbp"]
        if r["day"] in out and abs(out[r["day"]] - a) > 1e-6 * max(1.0, abs(a)):
            raise ValueError(
                f"{folder}: the methods disagree on {r['day']}'s penalty of EVs away "
                f"({out[r['day']]} vs {a}); is one of them firm FR? Give a priced-FR folder"
            )
        out.setdefault(r["day"], a)
    return out


def add_away_penalty(methods: dict[str, dict[str, Any]], away: dict[str, float]) -> int:
    """Charge rows that predate the κ on EVs away (978a240) with it: total −= a, penalty += a.

    Exact for priced FR: that rule changed only the reward of EVs not plugged in, never a
    dispatch, an observation or an action, so the rest of the row is what it would be now.
    Returns the number of rows changed; a day missing from ``away`` raises."""
    n = 0
    for m in methods.values():
        for rows in m["seeds"].values():
            for d, r in rows.items():
                if "penalty_away_gbp" in r:
                    continue
                if d not in away:
                    raise ValueError(f"no penalty of EVs away for {d}: evaluate that day too")
                a = away[d]
                r.update(
                    total_gbp=r["total_gbp"] - a,
                    penalty_gbp=r["penalty_gbp"] + a,
                    penalty_away_gbp=a,
                )
                n += 1
    return n


def common_days(methods: dict[str, dict[str, Any]]) -> list[str]:
    """The days every method (every seed of it) has, in order."""
    sets = [set(d) for m in methods.values() for d in m["seeds"].values()]
    return sorted(set.intersection(*sets)) if sets else []


def summarise(methods: dict[str, dict[str, Any]], days: list[str]) -> dict[str, Any]:
    """Cumulative parts per method (seeds' mean) and per seed; times; frequency."""
    out: dict[str, Any] = {}
    for name, m in methods.items():
        per_seed = {
            str(k): float(sum(rows[d]["total_gbp"] for d in days)) for k, rows in m["seeds"].items()
        }
        all_rows = [rows[d] for rows in m["seeds"].values() for d in days]
        n_seeds = len(m["seeds"])
        out[name] = {
            **{f"cumulative_{k}": float(sum(r[k] for r in all_rows)) / n_seeds for k in PARTS},
            "cumulative_total_gbp_per_seed": per_seed if m["learned"] else None,
            "mean_user_satisfaction": float(np.mean([r["user_satisfaction"] for r in all_rows])),
            "n_voltage_violations": int(sum(r["n_voltage_violations"] for r in all_rows)),
            "nadir_delivered_min_hz": float(min(r["nadir_delivered_min_hz"] for r in all_rows)),
            "n_periods_nadir_below_limit_delivered": int(
                sum(r["n_periods_nadir_below_limit_delivered"] for r in all_rows) / n_seeds
            ),
            "decision_ms_p50": float(np.median([r["decision_ms_p50"] for r in all_rows])),
            "decision_ms_p99": float(np.max([r["decision_ms_p99"] for r in all_rows])),
            "plan_s_mean": float(np.mean([r.get("plan_s", 0.0) for r in all_rows])),
            "plan_parallel_s_mean": float(
                np.mean([r.get("plan_parallel_s", 0.0) for r in all_rows])
            ),
            "plan_iterations_mean": float(
                np.mean([r.get("plan_iterations", 0.0) for r in all_rows])
            ),
            "plan_messages_per_day": float(
                np.mean([r.get("plan_messages", 0.0) for r in all_rows])
            ),
            "plan_converged_days": int(sum(bool(r.get("plan_converged", False)) for r in all_rows))
            / n_seeds,
            "plan_primal_residual_kw_max": float(
                max(r.get("plan_primal_residual_kw", 0.0) for r in all_rows)
            ),
            "plan_dual_residual_gbp_per_kw_max": float(
                max(r.get("plan_dual_residual_gbp_per_kw", 0.0) for r in all_rows)
            ),
            # None where a folder predates the column (an evaluation before 2026-12-23)
            "cumulative_penalty_away_gbp": _mean_sum(all_rows, "penalty_away_gbp", n_seeds),
            "n_departures_short": _mean_sum(all_rows, "n_departures_short", n_seeds),
            "energy_short_kwh": _mean_sum(all_rows, "energy_short_kwh", n_seeds),
            "ev_reserve_scheduled_mw_periods": _mean_sum(
                all_rows, "ev_reserve_scheduled_mw", n_seeds
            ),
            "ev_reserve_delivered_mw_periods": _mean_sum(
                all_rows, "ev_reserve_delivered_mw", n_seeds
            ),
        }
    return out


def _mean_sum(rows: list[dict[str, Any]], key: str, n_seeds: int) -> float | None:
    """The seeds' mean of a column's sum over the days; None where a row lacks it (a folder
    from before the column)."""
    if not all(key in r for r in rows):
        return None
    return float(sum(r[key] for r in rows)) / n_seeds


def ratios(summary: dict[str, Any], without_away: bool = False) -> dict[str, float]:
    """LA-DPPO's cumulative revenue over the others', where both are present; with
    ``without_away`` of the revenue less the penalty of EVs away, which no method can change
    (every method must then have it), so that a common loss does not move the ratios."""
    if without_away:
        if any(v["cumulative_penalty_away_gbp"] is None for v in summary.values()):
            return {}
        total = {
            k: v["cumulative_total_gbp"] + v["cumulative_penalty_away_gbp"]
            for k, v in summary.items()
        }
    else:
        total = {k: v["cumulative_total_gbp"] for k, v in summary.items()}
    out = {}
    if "la-dppo" in total:
        for other in ("admm", "admm-mpc", "ppo", "dppo", "oracle", "rule:price_following"):
            if other in total and total[other] != 0:
                out[f"la-dppo_over_{other.replace('rule:', '')}"] = total["la-dppo"] / total[other]
    return out


TABLE_COLUMNS = (
    ("total GBP", "cumulative_total_gbp", "{:,.1f}"),
    ("FR", "cumulative_fr_revenue_gbp", "{:,.1f}"),
    ("P", "cumulative_p_revenue_gbp", "{:,.1f}"),
    ("Q", "cumulative_q_revenue_gbp", "{:,.1f}"),
    ("penalty", "cumulative_penalty_gbp", "{:,.1f}"),
    ("of which EVs away", "cumulative_penalty_away_gbp", "{:,.1f}"),
    ("satisfaction", "mean_user_satisfaction", "{:.3f}"),
    ("departures short", "n_departures_short", "{:,.0f}"),
    ("kWh short", "energy_short_kwh", "{:,.1f}"),
    ("EV FR delivered / scheduled", None, None),
    ("periods: delivered nadir below limit", "n_periods_nadir_below_limit_delivered", "{:,}"),
    ("lowest delivered nadir (Hz)", "nadir_delivered_min_hz", "{:.3f}"),
    ("decision ms per tick (p50)", "decision_ms_p50", "{:.1f}"),
    ("planning s per day", "plan_s_mean", "{:.1f}"),
)


PLAN_COLUMNS = (
    ("days converged", "plan_converged_days", "{:.0f}"),
    ("iterations per day", "plan_iterations_mean", "{:.1f}"),
    ("messages per day", "plan_messages_per_day", "{:.1f}"),
    ("largest primal residual (kW)", "plan_primal_residual_kw_max", "{:.3g}"),
    ("largest dual residual (GBP/kW)", "plan_dual_residual_gbp_per_kw_max", "{:.3g}"),
    ("planning s per day", "plan_s_mean", "{:.1f}"),
    ("of it in parallel, s", "plan_parallel_s_mean", "{:.1f}"),
    ("decision ms per tick (p50)", "decision_ms_p50", "{:.1f}"),
    ("decision ms per tick (largest p99)", "decision_ms_p99", "{:.1f}"),
)


def _cell(v: dict[str, Any], key: str | None, fmt: str | None) -> str:
    if key is None:  # the FR shortfall as a share of what the TSO scheduled
        s, d = v["ev_reserve_scheduled_mw_periods"], v["ev_reserve_delivered_mw_periods"]
        return "–" if s is None or d is None or s == 0 else f"{100 * d / s:.1f} %"
    x = v[key]
    return "–" if x is None else fmt.format(x).replace("-", "−")


def _number(x: float) -> str:
    return f"{x:.3f}".replace("-", "−")


def markdown(doc: dict[str, Any]) -> str:
    """``table.md``: a row per method (sums over the common days; learned methods the seeds'
    mean), the planners' iterations, residuals, messages and times (ADMM's report), then
    LA-DPPO's ratios on the totals and without the penalty of EVs away beside the
    paper's. The figures are those of ``summary.json``; nothing is typed by hand."""
    days = doc["days"]
    head = [c[0] for c in TABLE_COLUMNS]
    lines = [
        f"{len(days)} days ({days[0]} … {days[-1]}); `{doc['command']}`",
        "",
        "| method | " + " | ".join(head) + " |",
        "|---" * (len(head) + 1) + "|",
    ]
    for name, v in doc["methods"].items():
        seeds = v["cumulative_total_gbp_per_seed"]
        label = f"{name} ({len(seeds)} seeds, mean)" if seeds else name
        cells = [_cell(v, key, fmt) for _, key, fmt in TABLE_COLUMNS]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    planners = {k: v for k, v in doc["methods"].items() if v["plan_iterations_mean"] > 0}
    if planners:
        lines += ["", "| planner | " + " | ".join(c[0] for c in PLAN_COLUMNS) + " |"]
        lines.append("|---" * (len(PLAN_COLUMNS) + 1) + "|")
        for name, v in planners.items():
            cells = [fmt.format(v[key]) for _, key, fmt in PLAN_COLUMNS]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "| ratio | on the totals | without the penalty of EVs away | paper |"]
    lines.append("|---|---|---|---|")
    for k, r in doc["ratios"].items():
        other = doc["ratios_without_penalty_away"].get(k)
        paper = doc["paper_ratios"].get(k)
        cells = [_number(r), "–" if other is None else _number(other), paper or "–"]
        lines.append(f"| {k.replace('_over_', ' / ')} | " + " | ".join(map(str, cells)) + " |")
    return "\n".join(lines) + "\n"


def plot(methods: dict[str, dict[str, Any]], days: list[str], path: Path) -> None:
    """Cumulative revenue per method; learned methods as the seeds' mean with their range (a
    method that ends below zero is named in the legend only)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    x = np.arange(1, len(days) + 1)
    styles = {"oracle": dict(color="black", ls="--"), "admm": dict(color="grey", ls=":")}
    shown: list[float] = []
    for name, m in methods.items():
        curves = np.array(
            [np.cumsum([rows[d]["total_gbp"] for d in days]) for rows in m["seeds"].values()]
        )
        mean = curves.mean(0)
        if mean[-1] < 0:  # a losing rule would squash every other curve: named, not drawn
            ax.plot([], [], label=f"{name} ({mean[-1]:,.0f} GBP, off the scale)", color="C5")
            continue
        shown += [float(curves.min()), float(curves.max())]
        (line,) = ax.plot(x, mean, label=name, **styles.get(name, {}))
        if curves.shape[0] > 1:
            ax.fill_between(x, curves.min(0), curves.max(0), color=line.get_color(), alpha=0.2)
    if shown:
        ax.set_ylim(min(0.0, min(shown)), 1.05 * max(shown))
    ax.set_xlabel("December test day")
    ax.set_ylabel("cumulative revenue (GBP, all EVs)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tsodso_experiments.compare", description=__doc__)
    p.add_argument(
        "--learning",
        action="append",
        default=[],
        metavar="[LABEL=]FOLDER",
        help="folder of <algo>-seed<k> evaluation folders (repeatable; LABEL prefixes its methods)",
    )
    p.add_argument("--evaluations", type=Path, nargs="*", default=[], help="evaluation folders")
    p.add_argument(
        "--away-from",
        type=Path,
        help="a priced-FR evaluation folder with penalty_away_gbp: rows made before EVs away "
        "paid κ on their R̃ (978a240) are charged it from there (add_away_penalty)",
    )
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    try:
        methods = collect(args.learning, args.evaluations)
        n_added = add_away_penalty(methods, away_penalties(args.away_from)) if args.away_from else 0
    except (FileNotFoundError, ValueError) as exc:
        print(f"compare: {exc}", file=sys.stderr)
        return 2
    days = common_days(methods)
    if not days:
        print("compare: the inputs have no test day in common", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "comparison.csv").open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["method", "day", *PARTS])
        for name, m in methods.items():
            for d in days:
                rows = [r[d] for r in m["seeds"].values()]
                w.writerow([name, d, *(float(np.mean([r[k] for r in rows])) for k in PARTS)])
    summary = summarise(methods, days)
    doc = {
        "command": "python -m tsodso_experiments.compare "
        + " ".join(sys.argv[1:] if argv is None else argv),
        "days": days,
        "rows_charged_away_penalty": n_added,
        "methods": summary,
        "ratios": ratios(summary),
        "ratios_without_penalty_away": ratios(summary, without_away=True),
        "paper_ratios": PAPER_RATIOS,
    }
    write_json(args.out / "summary.json", doc)
    (args.out / "table.md").write_text(markdown(doc))
    plot(methods, days, args.out / "cumulative_revenue.png")
    print(json.dumps({k: round(v["cumulative_total_gbp"], 1) for k, v in summary.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
