"""Sweep: exactness of the DSO's SOC relaxation over the training days, before and after re-solve.

For every training day (2016-01-01 .. 2016-11-30) of the default scenario's feeder (ieee33, the
``dso`` section of ``config/scenarios/default.yaml``) it solves all 96 ticks through the
production path (``DsoDay.solve_tick``, i.e. ``DistFlowModel.solve_tick``) twice: without EVs, and
with seeded random EV injections at the charging-station buses (P ~ U(−150, 300) kW charging,
Q ~ U(−80, 80) kvar injected, per station, per tick). Each result carries the gap of the first
solve (``relaxation_gap_first_pu``, what the model gave before the exactness re-solve existed) and
of the returned one (``relaxation_gap_pu``), and how many re-solves it took.

Substation price λ^T per tick: the TSO's day-ahead LMP at the DSO's transmission bus from the
day-ahead cache of ``tso_node.schedules.DayAheadProvider`` (``$TSODSO_CACHE_DIR``, else
``$XDG_CACHE_HOME/tsodso/day_ahead``, else ``~/.cache/tsodso/day_ahead``; file
``<day>-<key>.json``, ``day_ahead.periods[t].lmp_gbp_per_mwh[bus_names[dso_bus_index]]`` / 1000)
when a file for that day exists; otherwise a stand-in that goes negative at PV-surplus hours:
λ^T_t = 0.05 × (Σ load_t − Σ PV available_t) / max_t Σ load_t − 0.03 GBP/kWh.
Each day's line says which ("tso-cache" or "stand-in"); ``--prices stand-in`` uses the stand-in on
every day (a sweep that does not depend on what the cache holds).

Output: one line per day (max gap of the first solves and of the returned results, over both
variants, and the number of re-solved ticks), then one JSON line with ``max_gap_before_pu``,
``max_gap_after_pu``, ``worst_day`` (the day of the largest gap after the re-solve, i.e. the
hardest day for it), ``worst_day_first_solve`` (largest gap before), ``ticks_resolved`` and more.

Rerun: ``.venv/bin/python benchmarks/dso_relaxation_year.py`` (full sweep, ~5 min on 2 cores);
``--stride N`` takes every N-th day, ``--first/--last`` limit the range.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import time
from pathlib import Path
from typing import Any

import _paths
import numpy as np
import yaml

from dso_node.day import DsoDay
from dso_node.devices import RELAXATION_GAP_TOL_PU

FIRST_DAY, LAST_DAY = dt.date(2016, 1, 1), dt.date(2016, 11, 30)  # the training days
SCENARIO = _paths.ROOT / "config" / "scenarios" / "default.yaml"


def cache_dir() -> Path:
    """Where ``tso_node.schedules.DayAheadProvider`` keeps its day-ahead schedules."""
    env = os.environ.get("TSODSO_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tsodso" / "day_ahead"


def cached_prices(day: dt.date, n_ticks: int) -> tuple[np.ndarray, str] | None:
    """λ^T per tick (GBP/kWh) from the first usable cached day-ahead schedule of ``day``."""
    for path in sorted(cache_dir().glob(f"{day.isoformat()}-*.json")):
        try:
            da = json.loads(path.read_text())["day_ahead"]
            bus = da["bus_names"][int(da["dso_bus_index"])]
            lmp = [float(p["lmp_gbp_per_mwh"][bus]) for p in da["periods"]]
        except (OSError, ValueError, KeyError, TypeError, IndexError):
            continue
        if len(lmp) >= n_ticks and np.all(np.isfinite(lmp)):
            return np.asarray(lmp[:n_ticks]) / 1000.0, path.name
    return None


def stand_in_prices(dso: DsoDay) -> np.ndarray:
    """λ^T = 0.05 × net demand / the day's peak demand − 0.03 GBP/kWh (negative at PV surplus)."""
    load = dso.profiles.load_p_kw.sum(axis=1)
    net = load - dso.profiles.pv_avail_kw.sum(axis=1)
    return 0.05 * net / load.max() - 0.03


def ev_injections(dso: DsoDay, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random EV P (kW, + charging) and Q (kvar, + injecting) per bus at the station buses."""
    f = dso.feeder
    p, q = np.zeros(f.n_bus), np.zeros(f.n_bus)
    for s in dso.setup.stations:
        i = f.bus_index(s.bus)
        p[i] += rng.uniform(-150.0, 300.0)
        q[i] += rng.uniform(-80.0, 80.0)
    return p, q


def scenario_for(day: dt.date, scenario_path: Path) -> dict[str, Any]:
    """The scenario mapping DsoDay needs, from the ``dso`` section of the scenario file."""
    sc = yaml.safe_load(scenario_path.read_text())
    return {"dso": sc["dso"], "day": day, "n_ticks": int(sc.get("n_ticks", 96))}


def sweep_day(day: dt.date, scenario_path: Path, seed: int, prices: str = "auto") -> dict[str, Any]:
    dso = DsoDay(scenario_for(day, scenario_path))
    cached = cached_prices(day, dso.n_ticks) if prices == "auto" else None
    price, source = (cached[0], "tso-cache") if cached else (stand_in_prices(dso), "stand-in")
    rng = np.random.default_rng(seed + day.toordinal())
    out: dict[str, Any] = {
        "day": day.isoformat(),
        "n_ticks": dso.n_ticks,
        "price_source": source,
        "price_min": float(price.min()),
        "price_max": float(price.max()),
    }
    for variant in ("no_ev", "ev"):
        before = after = 0.0
        resolved = inexact = most = 0
        worst_tick = -1
        for t in range(dso.n_ticks):
            ev = ev_injections(dso, rng) if variant == "ev" else (None, None)
            r = dso.solve_tick(t, float(price[t]), *ev)
            before = max(before, r.relaxation_gap_first_pu)
            if r.relaxation_gap_pu > after:
                after, worst_tick = r.relaxation_gap_pu, t
            resolved += r.exactness_resolves > 0
            most = max(most, r.exactness_resolves)
            inexact += not r.relaxation_exact
        out[variant] = {
            "max_gap_before_pu": before,
            "max_gap_after_pu": after,
            "worst_tick_after": worst_tick,
            "ticks_resolved": resolved,
            "ticks_inexact": inexact,
            "max_resolves_per_tick": most,
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--first", default=FIRST_DAY.isoformat(), help="first day (ISO)")
    ap.add_argument("--last", default=LAST_DAY.isoformat(), help="last day (ISO, included)")
    ap.add_argument("--stride", type=int, default=1, help="every N-th day (default: all)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the EV injections")
    ap.add_argument("--scenario", default=str(SCENARIO), help="scenario file (its dso section)")
    ap.add_argument(
        "--prices",
        choices=("auto", "stand-in"),
        default="auto",
        help="auto: TSO cached LMPs where a day has them, else the stand-in; stand-in: every day",
    )
    a = ap.parse_args()
    first, last = dt.date.fromisoformat(a.first), dt.date.fromisoformat(a.last)
    days = [first + dt.timedelta(days=i) for i in range(0, (last - first).days + 1, a.stride)]
    t0 = time.perf_counter()
    print(
        f"SOC relaxation gap per day (tolerance {RELAXATION_GAP_TOL_PU:g} p.u.), "
        f"{len(days)} days, cache {cache_dir()}"
    )
    print(
        f"{'day':10} {'price':9} {'λmin':>7} {'noEV before':>11} {'after':>9} {'res':>3} "
        f"{'EV before':>11} {'after':>9} {'res':>3}"
    )
    rows = []
    for day in days:
        d = sweep_day(day, Path(a.scenario), a.seed, a.prices)
        rows.append(d)
        n, e = d["no_ev"], d["ev"]
        print(
            f"{d['day']:10} {d['price_source']:9} {d['price_min']:7.4f} "
            f"{n['max_gap_before_pu']:11.2e} {n['max_gap_after_pu']:9.2e} {n['ticks_resolved']:3d} "
            f"{e['max_gap_before_pu']:11.2e} {e['max_gap_after_pu']:9.2e} {e['ticks_resolved']:3d}",
            flush=True,
        )
    cells = [(d, v, d[v]) for d in rows for v in ("no_ev", "ev")]
    worst_after = max(cells, key=lambda c: c[2]["max_gap_after_pu"])
    worst_before = max(cells, key=lambda c: c[2]["max_gap_before_pu"])
    sources = [d["price_source"] for d in rows]
    summary = {
        "feeder": scenario_for(first, Path(a.scenario))["dso"]["feeder"],
        "n_days": len(rows),
        "n_ticks_solved": sum(c[0]["n_ticks"] for c in cells),
        "max_gap_before_pu": worst_before[2]["max_gap_before_pu"],
        "max_gap_after_pu": worst_after[2]["max_gap_after_pu"],
        "worst_day": worst_after[0]["day"],
        "worst_day_variant": worst_after[1],
        "worst_day_tick": worst_after[2]["worst_tick_after"],
        "worst_day_first_solve": worst_before[0]["day"],
        "ticks_resolved": sum(c[2]["ticks_resolved"] for c in cells),
        "ticks_inexact_after": sum(c[2]["ticks_inexact"] for c in cells),
        "max_resolves_per_tick": max(c[2]["max_resolves_per_tick"] for c in cells),
        "days_with_resolves": sum(
            d["no_ev"]["ticks_resolved"] + d["ev"]["ticks_resolved"] > 0 for d in rows
        ),
        "price_source_counts": {s: sources.count(s) for s in sorted(set(sources))},
        "gap_tol_pu": RELAXATION_GAP_TOL_PU,
        "elapsed_s": time.perf_counter() - t0,
    }
    print(
        "rerun: .venv/bin/python benchmarks/dso_relaxation_year.py [--stride N] "
        "[--first 2016-01-01 --last 2016-11-30]"
    )
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
