"""The data of one stage-1 day: the case's demand and renewables, and the EV fleet's bounds.

``day_inputs`` cuts the transmission case's SimBench profiles to the forecast's window;
``ev_blocks`` turns the EV fleet forecast into per-period power and tightened energy bounds
(implied by eq. ev storage soc), either per agent (the pricing SOCP) or aggregated into one
virtual battery per charging-station group (the MIP). No model is built here.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

import numpy as np

from tso_node.case import TsoCase
from tso_node.errors import EvForecastError
from tsodso_core.clock import TICK_H, TICKS_PER_DAY
from tsodso_core.ev_forecast import EvFleetForecast


@dataclass(frozen=True)
class DayInputs:
    """The case's data for the forecast's window of one day (periods first_period ..)."""

    T: int
    demand_mw: np.ndarray  # (T, nb)
    res_mw: np.ndarray  # (T, nr) available
    first_period: int


def day_inputs(case: TsoCase, fc: EvFleetForecast, day: dt.date, first_period: int) -> DayInputs:
    if abs(fc.period_h - TICK_H) > 1e-12:
        raise ValueError(
            f"EvFleetForecast.period_h is {fc.period_h} h but the transmission profiles are "
            f"{TICK_H} h (15 min); build the forecast on 15-min periods"
        )
    T = fc.n_periods
    if not first_period >= 0 or first_period + T > TICKS_PER_DAY or T < 1:
        raise ValueError(
            f"first_period={first_period} with a {T}-period forecast does not fit in one day of "
            f"{TICKS_PER_DAY} periods; shorten the forecast or lower first_period"
        )
    sl = slice(first_period, first_period + T)
    return DayInputs(T, case.demand_mw(day)[sl], case.renewable_available_mw(day)[sl], first_period)


@dataclass(frozen=True)
class EvBlock:
    """EV 'units' (agents or aggregated groups) with per-period power and energy bounds (kW, kWh).

    pmax_kw (T, J) is A*P bar; travel_kwh (T, J) energy used while away; e_lo/e_hi (T+1, J) bounds
    on the energy at the start of each period (index 0 = start of day, T = end of day).
    """

    pmax_kw: np.ndarray
    travel_kwh: np.ndarray
    e_lo_kwh: np.ndarray
    e_hi_kwh: np.ndarray
    e_init_kwh: np.ndarray
    eta: np.ndarray
    kw_to_mw: float  # cohort_size / 1000


def agent_energy_bounds(
    fc: EvFleetForecast, T: int, end_at_least_initial: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-agent pmax, travel and tightened energy bounds; raise EvForecastError if infeasible.

    Backward 'need' (energy required to meet later departures / end of day with full charging)
    and forward 'reach' (energy reachable with full charging) are implied by eq. ev storage soc;
    the forecast is infeasible for an agent where need > reach.
    """
    A = np.asarray(fc.connected[:T], bool)
    pmax = A * fc.p_max_kw[None, :]
    travel = np.where(A, 0.0, np.asarray(fc.travel_energy_kwh[:T], float))
    dep = np.asarray(fc.departure_energy_kwh[:T], float)
    e_min, e_max, e0, eta = fc.e_min_kwh, fc.e_max_kwh, fc.e_init_kwh, fc.efficiency
    bad = np.flatnonzero((e0 < e_min - 1e-9) | (e0 > e_max + 1e-9) | (eta <= 0) | (eta > 1))
    if bad.size:
        i = bad[0]
        raise EvForecastError(
            f"EV agent {fc.agent_ids[i]}: need e_min <= e_init <= e_max and 0 < efficiency <= 1 "
            f"(got {e_min[i]}, {e0[i]}, {e_max[i]}, {eta[i]}); fix the fleet forecast"
        )
    gain = eta[None, :] * pmax * fc.period_h - travel  # max energy change in period t
    lo = np.empty((T + 1, fc.n_agents))
    hi = np.empty((T + 1, fc.n_agents))
    lo[T] = np.maximum(e_min, e0 if end_at_least_initial else e_min)
    for t in range(T - 1, -1, -1):
        floor = np.maximum(e_min, dep[t]) if t > 0 else e0
        lo[t] = np.maximum(floor, lo[t + 1] - gain[t])
    hi[0] = e0
    for t in range(T):
        hi[t + 1] = np.minimum(e_max, hi[t] + gain[t])
    viol = lo > hi + 1e-6
    if viol.any():
        t, i = np.argwhere(viol)[0]
        raise EvForecastError(
            f"EV agent {fc.agent_ids[i]} cannot hold the energy its trips need at period {t} "
            f"(needs {lo[t, i]:.2f} kWh, can reach at most {hi[t, i]:.2f} kWh even charging at "
            "full power whenever plugged in); fix the fleet forecast (travel, departure energy "
            "or plug-in pattern)"
        )
    lo[0] = hi[0] = e0
    return pmax, travel, lo, hi


def ev_blocks(
    fc: EvFleetForecast, T: int, aggregate: bool, end_at_least_initial: bool
) -> tuple[EvBlock, list[list[int]]]:
    pmax, travel, lo, hi = agent_energy_bounds(fc, T, end_at_least_initial)
    s = fc.cohort_size / 1000.0
    if not aggregate:
        groups = [[i] for i in range(fc.n_agents)]
        return EvBlock(
            pmax, travel, lo, hi, fc.e_init_kwh.astype(float), fc.efficiency.astype(float), s
        ), groups
    names = sorted(set(fc.station))
    groups = [[i for i, st in enumerate(fc.station) if st == name] for name in names]

    def agg(a: np.ndarray) -> np.ndarray:
        return np.stack([a[..., g].sum(axis=-1) for g in groups], axis=-1)

    eta = np.array([fc.efficiency[g].max() for g in groups])
    return EvBlock(agg(pmax), agg(travel), agg(lo), agg(hi), agg(fc.e_init_kwh), eta, s), groups


__all__ = ["DayInputs", "EvBlock", "agent_energy_bounds", "day_inputs", "ev_blocks"]
