"""One simulated day of the DSO: scenario → feeder, profiles, OPF; per tick → result, rows, summary.

Pure (no rclpy): the DSO node, the training environment and the tests run the same code.
"""

from __future__ import annotations

import csv
import datetime as dt
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dso_node.devices import DsoSetup
from dso_node.distflow import DistFlowModel, TickResult
from dso_node.feeder import Feeder, load_feeder
from dso_node.profiles import DayProfiles, day_profiles
from tsodso_core.clock import TICK_S, tick_time

TICK_COLUMNS = (
    "tick",
    "time",
    "bus",
    "p_lmp_gbp_per_kwh",
    "q_lmp_gbp_per_kvarh",
    "voltage_pu",
    "p_inj_kw",
    "q_inj_kvar",
    "load_p_kw",
    "load_q_kvar",
    "ev_p_kw",
    "ev_q_kvar",
)
# timing.csv: one row per tick, each stamp time.monotonic() seconds (CLOCK_MONOTONIC, shared by
# every process of the machine, so hosts' stamps compare): /clock published, every expected
# dispatch in (or the deadline), the OPF solved, /dso/grid_state published
TIMING_COLUMNS = ("tick", "clock_s", "gathered_s", "solved_s", "published_s", "n_ev_missing")
# dispatch_timing.csv: when each host's dispatch of the tick reached the DSO's callback
DISPATCH_TIMING_COLUMNS = ("tick", "host", "received_s")


class PriceError(ValueError):
    """The substation price source of a scenario cannot be used; the message says why and how."""


def substation_prices(scenario: dict[str, Any], n_ticks: int) -> np.ndarray | None:
    """λ^T per tick in GBP/kWh for the constant and csv sources; None when it comes from the TSO."""
    spec = scenario["dso"]["substation_price"]
    if spec["source"] == "constant":
        return np.full(n_ticks, float(spec["gbp_per_kwh"]))
    if spec["source"] == "tso":
        return None
    path = Path(spec["csv_path"])
    if not spec["csv_path"] or not path.is_file():
        raise PriceError(
            f"dso.substation_price.csv_path '{spec['csv_path']}' is not a file: give "
            "a CSV with columns tick,price_gbp_per_kwh (relative to the scenario)"
        )
    prices = np.full(n_ticks, np.nan)
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or not {"tick", "price_gbp_per_kwh"} <= set(reader.fieldnames):
            raise PriceError(f"{path}: needs the header 'tick,price_gbp_per_kwh'")
        for line, row in enumerate(reader, start=2):
            try:
                tick, price = int(row["tick"]), float(row["price_gbp_per_kwh"])
            except ValueError:
                raise PriceError(
                    f"{path}, line {line}: tick must be an integer and price_gbp_per_kwh a number"
                ) from None
            if 0 <= tick < n_ticks:
                prices[tick] = price
    missing = np.flatnonzero(~np.isfinite(prices))
    if missing.size:
        raise PriceError(
            f"{path}: no price for tick {int(missing[0])} (and {missing.size - 1} "
            f"more): give one row per tick 0..{n_ticks - 1}"
        )
    return prices


def tso_price_gbp_per_kwh(
    lmp_gbp_per_mwh: np.ndarray, n_buses: int, bus_index: int, n_ticks: int
) -> np.ndarray:
    """The DSO's substation price per tick from the TSO's LMP matrix [periods × buses] (GBP/MWh)."""
    lmp = np.asarray(lmp_gbp_per_mwh, dtype=float).reshape(-1, n_buses)
    if lmp.shape[0] < n_ticks:
        raise PriceError(f"the TSO schedule has {lmp.shape[0]} periods, the run needs {n_ticks}")
    if not 0 <= bus_index < n_buses:
        raise PriceError(f"the TSO schedule names DSO bus index {bus_index} of {n_buses} buses")
    return lmp[:n_ticks, bus_index] / 1000.0


@dataclass
class DaySummary:
    """Ranges, violations and timings over the ticks solved so far (for summary.json)."""

    feeder: str
    day: str
    n_ticks: int = 0
    p_lmp_range: list[float] = field(default_factory=lambda: [np.inf, -np.inf])
    q_lmp_range: list[float] = field(default_factory=lambda: [np.inf, -np.inf])
    voltage_range: list[float] = field(default_factory=lambda: [np.inf, -np.inf])
    infeasible_ticks: list[int] = field(default_factory=list)
    n_voltage_violations: int = 0
    n_ampacity_violations: int = 0
    max_relaxation_gap_pu: float = 0.0
    max_relaxation_gap_first_pu: float = 0.0
    resolved_ticks: list[int] = field(default_factory=list)
    inexact_ticks: list[int] = field(default_factory=list)
    solve_ms: list[float] = field(default_factory=list)
    cost_gbp: float = 0.0
    losses_kwh: float = 0.0
    n_ev_missing: int = 0

    def add(self, tick: int, r: TickResult, n_ev_missing: int = 0) -> None:
        self.n_ticks += 1
        for rng, values in (
            (self.p_lmp_range, r.p_lmp_gbp_per_kwh),
            (self.q_lmp_range, r.q_lmp_gbp_per_kvarh),
            (self.voltage_range, r.voltage_pu),
        ):
            rng[0] = min(rng[0], float(np.min(values)))
            rng[1] = max(rng[1], float(np.max(values)))
        if not r.feasible:
            self.infeasible_ticks.append(tick)
        self.n_voltage_violations += int(r.n_voltage_violations)
        self.n_ampacity_violations += int(r.n_ampacity_violations)
        self.max_relaxation_gap_pu = max(self.max_relaxation_gap_pu, float(r.relaxation_gap_pu))
        self.max_relaxation_gap_first_pu = max(
            self.max_relaxation_gap_first_pu, float(r.relaxation_gap_first_pu)
        )
        if r.exactness_resolves:
            self.resolved_ticks.append(tick)
        if not r.relaxation_exact:
            self.inexact_ticks.append(tick)
        self.solve_ms.append(float(r.solve_time_ms))
        self.cost_gbp += float(r.cost_gbp_per_h) * TICK_S / 3600.0
        self.losses_kwh += float(r.losses_kw) * TICK_S / 3600.0
        self.n_ev_missing += int(n_ev_missing)

    def to_dict(self) -> dict[str, Any]:
        solve = np.asarray(self.solve_ms) if self.solve_ms else np.zeros(1)
        return {
            "feeder": self.feeder,
            "day": self.day,
            "n_ticks": self.n_ticks,
            "p_lmp_gbp_per_kwh_min": self.p_lmp_range[0],
            "p_lmp_gbp_per_kwh_max": self.p_lmp_range[1],
            "q_lmp_gbp_per_kvarh_min": self.q_lmp_range[0],
            "q_lmp_gbp_per_kvarh_max": self.q_lmp_range[1],
            "voltage_pu_min": self.voltage_range[0],
            "voltage_pu_max": self.voltage_range[1],
            "infeasible_ticks": self.infeasible_ticks,
            "n_voltage_violations": self.n_voltage_violations,
            "n_ampacity_violations": self.n_ampacity_violations,
            "max_relaxation_gap_pu": self.max_relaxation_gap_pu,
            "max_relaxation_gap_first_solve_pu": self.max_relaxation_gap_first_pu,
            "exactness_resolved_ticks": self.resolved_ticks,
            "inexact_ticks": self.inexact_ticks,
            "solve_median_ms": float(np.median(solve)),
            "solve_max_ms": float(np.max(solve)),
            "dso_cost_gbp": self.cost_gbp,
            "losses_kwh": self.losses_kwh,
            "n_ev_missing": self.n_ev_missing,
        }

    def text(self) -> list[str]:
        d = self.to_dict()
        return [
            f"DSO {d['feeder']} on {d['day']}: {d['n_ticks']} ticks",
            f"  P-LMP   {d['p_lmp_gbp_per_kwh_min']:.4f} .. {d['p_lmp_gbp_per_kwh_max']:.4f} "
            "GBP/kWh",
            f"  Q-LMP   {d['q_lmp_gbp_per_kvarh_min']:.4f} .. {d['q_lmp_gbp_per_kvarh_max']:.4f} "
            "GBP/kvarh",
            f"  voltage {d['voltage_pu_min']:.4f} .. {d['voltage_pu_max']:.4f} p.u.",
            f"  violations: {len(d['infeasible_ticks'])} infeasible ticks, "
            f"{d['n_voltage_violations']} voltage, {d['n_ampacity_violations']} ampacity",
            f"  cost {d['dso_cost_gbp']:.2f} GBP, losses {d['losses_kwh']:.1f} kWh, "
            f"max relaxation gap {d['max_relaxation_gap_pu']:.2e} p.u.",
            f"  relaxation: {len(d['exactness_resolved_ticks'])} ticks re-solved to be exact "
            f"(first-solve gap up to {d['max_relaxation_gap_first_solve_pu']:.2e} p.u.), "
            f"{len(d['inexact_ticks'])} still inexact",
            f"  solve time median {d['solve_median_ms']:.2f} ms, max {d['solve_max_ms']:.2f} ms",
        ]


class DsoDay:
    """The DSO's model of one day: built once from a resolved scenario, then solved tick by tick."""

    def __init__(self, scenario: dict[str, Any]) -> None:
        dso = scenario["dso"]
        self.scenario = scenario
        self.day: dt.date = scenario["day"]
        self.n_ticks: int = scenario["n_ticks"]
        self.feeder: Feeder = load_feeder(dso["feeder"])
        self.setup = DsoSetup.from_dict({k: v for k, v in dso.items() if k != "substation_price"})
        self.profiles: DayProfiles = day_profiles(
            self.feeder,
            self.day,
            self.setup.pv_units,
            bus_types=self.setup.bus_types,
            load_scale=self.setup.load_scale,
        )
        self.opf = DistFlowModel.from_setup(self.setup)
        self.summary = DaySummary(dso["feeder"], self.day.isoformat())

    def solve_tick(
        self,
        tick: int,
        price_gbp_per_kwh: float,
        ev_p_kw: np.ndarray | None = None,
        ev_q_kvar: np.ndarray | None = None,
    ) -> TickResult:
        """Solve tick ``tick`` with the EVs' per-bus P (+ = charging) and Q (+ = injecting).

        The SOC relaxation of the result is exact (``relaxation_gap_pu`` ≤
        ``GridSettings.relaxation_gap_tol_pu``): a tick that is not at first (negative λ^T) is
        re-solved with its losses surcharged (``DistFlowModel.solve_tick``; ``exactness_resolves``
        > 0 says so). Should the re-solves be spent first, ``relaxation_exact`` is False and the
        summary lists the tick under ``inexact_ticks`` (not seen on any 2016 training day).
        """
        if not 0 <= tick < self.n_ticks:
            raise ValueError(f"tick {tick} is outside 0..{self.n_ticks - 1}")
        zeros = np.zeros(self.feeder.n_bus)
        return self.opf.solve_tick(
            load_p_kw=self.profiles.load_p_kw[tick],
            load_q_kvar=self.profiles.load_q_kvar[tick],
            pv_avail_kw=self.profiles.pv_avail_kw[tick],
            ev_p_kw=zeros if ev_p_kw is None else ev_p_kw,
            ev_q_kvar=zeros if ev_q_kvar is None else ev_q_kvar,
            price_gbp_per_kwh=price_gbp_per_kwh,
        )

    def tick_rows(
        self,
        tick: int,
        r: TickResult,
        ev_p_kw: np.ndarray | None = None,
        ev_q_kvar: np.ndarray | None = None,
    ) -> list[list[Any]]:
        """Rows of ticks.csv for one tick (one per bus, IEEE numbering)."""
        when = tick_time(self.day, tick).isoformat()
        n = self.feeder.n_bus
        ev_p = np.zeros(n) if ev_p_kw is None else ev_p_kw
        ev_q = np.zeros(n) if ev_q_kvar is None else ev_q_kvar
        lp, lq = self.profiles.load_p_kw[tick], self.profiles.load_q_kvar[tick]
        return [
            [
                tick,
                when,
                self.feeder.bus_numbers[i],
                float(r.p_lmp_gbp_per_kwh[i]),
                float(r.q_lmp_gbp_per_kvarh[i]),
                float(r.voltage_pu[i]),
                float(r.p_inj_kw[i]),
                float(r.q_inj_kvar[i]),
                float(lp[i]),
                float(lq[i]),
                float(ev_p[i]),
                float(ev_q[i]),
            ]
            for i in range(n)
        ]
