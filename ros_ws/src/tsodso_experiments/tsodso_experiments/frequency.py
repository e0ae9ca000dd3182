"""The frequency table: the post-fault nadir as delivered, method by method, under each way of
delivering FR (priced, firm per EV, firm pooled by host), from ``scripts/evaluate`` folders.

    python -m tsodso_experiments.frequency \
        --folder "priced=reports/evaluation-declared/node-limit/reference" \
        --folder "firm, per EV=reports/evaluation-declared/node-limit/firm" \
        --methods oracle,rule:price_following --out reports/evaluation-declared/node-limit

Only the days every (folder, method) has are counted (``days`` in the summary), so a folder
still running does not skew the sums. Per row: the periods whose delivered nadir falls more
than the evaluation's tolerance below its limit (``n_periods_nadir_below_limit_delivered`` of
evaluation.csv, after the largest infeed loss), the lowest nadir delivered and scheduled, the EV
reserve the TSO scheduled and the EVs delivered (MW·periods, frequency.csv) and the revenue;
and, of the periods below the limit, how short the EVs' reserve was (MW and share of the
scheduled, median and 90th percentile) and how much a MW short lowered the nadir (Hz per MW,
median over the periods with a shortfall). Writes ``frequency.md`` and
``frequency_summary.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tsodso_core.runfolder import write_json
from tsodso_experiments.compare import learning_folders, read_rows

#: as ``tsodso_experiments.evaluate.NADIR_TOL_HZ``: a period is below its limit by more than this
NADIR_TOL_HZ = 1e-3


def labelled_folders(specs: Sequence[str]) -> list[tuple[str, Path]]:
    """(label, folder) of each ``--folder LABEL=FOLDER`` (``compare.learning_folders``), every
    one with its label."""
    out = learning_folders(specs)
    for spec, (label, _) in zip(specs, out, strict=True):
        if not label:
            raise ValueError(f"--folder {spec!r}: write it as LABEL=FOLDER, e.g. priced=reports/…")
    return out


def collect(
    folders: Sequence[tuple[str, Path]], methods: Sequence[str]
) -> dict[tuple[str, str], dict[str, dict[str, Any]]]:
    """{(label, method): {day: typed evaluation row}}; a method missing from a folder raises."""
    out: dict[tuple[str, str], dict[str, dict[str, Any]]] = {}
    for label, folder in folders:
        rows = read_rows(folder, with_reserve=False)  # read_periods reads frequency.csv once
        for m in methods:
            days = {r["day"]: r for r in rows if r["method"] == m}
            if not days:
                have = sorted({r["method"] for r in rows})
                raise ValueError(f"{folder} has no rows of {m!r}; it has {have}")
            out[(label, m)] = days
    return out


def read_periods(
    folder: Path, methods: Sequence[str], days: Sequence[str]
) -> dict[str, np.ndarray]:
    """{method: (periods, 4)}: EV reserve scheduled and delivered (MW), nadir scheduled and
    delivered minus the limit (Hz), of the ``days`` in a folder's frequency.csv, read once."""
    keep, out = set(days), {m: [] for m in methods}
    with (folder / "frequency.csv").open(newline="") as fh:
        for r in csv.DictReader(fh):
            if r["method"] in out and r["day"] in keep:
                limit = float(r["nadir_limit_hz"])
                out[r["method"]].append(
                    (
                        float(r["ev_reserve_scheduled_mw"]),
                        float(r["ev_reserve_delivered_mw"]),
                        float(r["nadir_scheduled_hz"]) - limit,
                        float(r["nadir_delivered_hz"]) - limit,
                    )
                )
    return {m: np.array(v, dtype=float).reshape(-1, 4) for m, v in out.items()}


def shortfall_stats(periods: np.ndarray) -> dict[str, float | None]:
    """Of the periods whose delivered nadir is below the limit: the EVs' reserve shortfall
    (MW, and share of the scheduled), median and 90th percentile; and the nadir lost per MW
    short (Hz/MW, median over every period with a shortfall above 1 kW)."""
    sched, deliv, n_sched, n_deliv = periods.T
    short = sched - deliv
    below = n_deliv < -NADIR_TOL_HZ
    some = short > 1e-3
    share = np.divide(short, sched, out=np.zeros_like(short), where=sched > 0)
    out: dict[str, float | None] = dict.fromkeys(
        (
            "shortfall_mw_median_below",
            "shortfall_mw_p90_below",
            "shortfall_share_median_below",
            "shortfall_share_p90_below",
        )
    )
    if below.any():
        out["shortfall_mw_median_below"] = float(np.median(short[below]))
        out["shortfall_mw_p90_below"] = float(np.quantile(short[below], 0.9))
        out["shortfall_share_median_below"] = float(np.median(share[below]))
        out["shortfall_share_p90_below"] = float(np.quantile(share[below], 0.9))
    out["nadir_hz_lost_per_mw_short"] = (
        float(np.median((n_sched[some] - n_deliv[some]) / short[some])) if some.any() else None
    )
    out["n_periods_with_shortfall"] = int(some.sum())
    return out


def summarise(
    rows: dict[str, dict[str, Any]], periods: np.ndarray, days: Sequence[str]
) -> dict[str, Any]:
    """One (folder, method)'s sums over ``days``: its evaluation rows and its periods
    (:func:`read_periods`)."""
    r = [rows[d] for d in days]
    return {
        "n_periods_nadir_below_limit_delivered": int(
            sum(x["n_periods_nadir_below_limit_delivered"] for x in r)
        ),
        "nadir_delivered_min_hz": float(min(x["nadir_delivered_min_hz"] for x in r)),
        "nadir_scheduled_min_hz": float(min(x["nadir_scheduled_min_hz"] for x in r)),
        "ev_reserve_scheduled_mw_periods": float(periods[:, 0].sum()),
        "ev_reserve_delivered_mw_periods": float(periods[:, 1].sum()),
        "total_gbp": float(sum(x["total_gbp"] for x in r)),
        "fr_revenue_gbp": float(sum(x["fr_revenue_gbp"] for x in r)),
        "penalty_gbp": float(sum(x["penalty_gbp"] for x in r)),
    }


def markdown(doc: dict[str, Any]) -> str:
    """``frequency.md``: a row per (FR delivery, method), the figures of the summary."""
    days = doc["days"]
    n_periods = doc["periods_per_day"] * len(days)
    lines = [
        f"{len(days)} days ({days[0]} … {days[-1]}); `{doc['command']}`",
        "",
        f"| FR delivery | method | periods with delivered nadir below the limit (of "
        f"{n_periods:,}) | lowest nadir delivered (Hz) | lowest nadir scheduled (Hz) | EV FR "
        "delivered / scheduled (MW·periods) | periods below: EV FR short, MW (median, p90) | "
        "share short (median, p90) | nadir lost per MW short (mHz) | FR revenue GBP | "
        "penalty GBP | total GBP |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in doc["rows"]:
        s, d = row["ev_reserve_scheduled_mw_periods"], row["ev_reserve_delivered_mw_periods"]
        share = "–" if not s else f"{d:,.0f} / {s:,.0f} ({100 * d / s:.1f} %)"
        cells = [
            row["fr_delivery"],
            row["method"],
            f"{row['n_periods_nadir_below_limit_delivered']:,}",
            f"{row['nadir_delivered_min_hz']:.3f}",
            f"{row['nadir_scheduled_min_hz']:.3f}",
            share,
            _pair(row["shortfall_mw_median_below"], row["shortfall_mw_p90_below"], "{:.2f}"),
            _pair(row["shortfall_share_median_below"], row["shortfall_share_p90_below"], "{:.1%}"),
            "–"
            if row["nadir_hz_lost_per_mw_short"] is None
            else f"{1000 * row['nadir_hz_lost_per_mw_short']:.2f}",
            f"{row['fr_revenue_gbp']:,.1f}",
            f"{row['penalty_gbp']:,.1f}",
            f"{row['total_gbp']:,.1f}".replace("-", "−"),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _pair(a: float | None, b: float | None, fmt: str) -> str:
    return "–" if a is None or b is None else f"{fmt.format(a)}, {fmt.format(b)}"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tsodso_experiments.frequency", description=__doc__)
    p.add_argument(
        "--folder",
        action="append",
        required=True,
        metavar="LABEL=FOLDER",
        help="an evaluation folder and how its FR was delivered (repeatable)",
    )
    p.add_argument("--methods", required=True, help="comma-separated methods, as evaluated")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    methods = [m for m in args.methods.split(",") if m]
    try:
        folders = labelled_folders(args.folder)
        data = collect(folders, methods)
    except (FileNotFoundError, ValueError) as exc:
        print(f"frequency: {exc}", file=sys.stderr)
        return 2
    days = sorted(set.intersection(*(set(v) for v in data.values())))
    if not days:
        print("frequency: the folders have no day in common for these methods", file=sys.stderr)
        return 2
    periods = {label: read_periods(folder, methods, days) for label, folder in folders}
    rows = [
        {
            "fr_delivery": label,
            "method": m,
            **summarise(data[(label, m)], periods[label][m], days),
            **shortfall_stats(periods[label][m]),
        }
        for label, _ in folders
        for m in methods
    ]
    doc = {
        "command": "python -m tsodso_experiments.frequency "
        + shlex.join(sys.argv[1:] if argv is None else argv),
        "days": days,
        # the TSO's settlement periods of a day (every day has as many)
        "periods_per_day": len(periods[folders[0][0]][methods[0]]) // len(days),
        "rows": rows,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "frequency_summary.json", doc)
    (args.out / "frequency.md").write_text(markdown(doc))
    print(
        json.dumps(
            {
                f"{r['fr_delivery']}|{r['method']}": r["n_periods_nadir_below_limit_delivered"]
                for r in rows
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
