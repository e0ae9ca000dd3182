"""The EVs' day as convex constraints: the dispatch physics of ``ev_agents.dispatch`` as a set.

One statement of the bounds ``map_actions`` enforces, for every program over a day of EVs: the
oracle's and ADMM's EV block (``tsodso_baselines.day_problem``) and the firm-FR reserve program
(``ev_agents.firm_reserve``). The caller makes the variables (so each program keeps its own
variables and their order) and adds what is its own (reactive power, binaries, an objective).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tsodso_core.fleet import DayPlan, EvLimits

ENERGY_TOL_KWH = 1e-6  # accepted rounding outside [E̲, Ē] in an energy (mapping and programs)


def need_next_kwh(plan: DayPlan, limits: EvLimits, t: int, dt: float) -> np.ndarray:
    """E_{t+1} ≥ E* − (k − 1)P̄ηΔt, the departure guarantee of ``map_actions``; −inf if none."""
    ttd = plan.ticks_to_departure[t]
    due = np.isfinite(ttd) & plan.connected[t]
    need = plan.pending_target_kwh[t] - (ttd - 1.0) * limits.p_max_kw * limits.efficiency * dt
    return np.where(due, need, -np.inf)


def dispatch_constraints(
    pc: Any,
    pd: Any,
    r: Any,
    e: Any,
    limits: EvLimits,
    plan: DayPlan,
    r_cap_kw: np.ndarray,
    start_tick: int,
    energy_kwh: np.ndarray,
    period_h: float,
    travel_slack_kwh: Any | None = None,
    supported: bool = False,
) -> tuple[list[Any], list[Any]]:
    """(bounds and energy balance, departure guarantee) over the ticks from ``start_tick``.

    pc, pd, r: cvxpy variables (T, n) of charging, discharging (both ≥ 0) and reserve; e: the
    energies (T + 1, n) from ``energy_kwh`` at ``start_tick``. Per EV i and tick t (A = plugged
    in): P^c, P^d ≤ P̄·A; R ≤ ``r_cap_kw``; P − R ≥ −P̄; P − R ≥ (E̲ − E_t)η/Δt (energy-backed
    reserve, eq. action step 3); P ≤ (Ē − E_t)/(ηΔt); E_{t+1} = E_t + (ηP^c − P^d/η)Δt − E^rd_t
    (eq. ev storage soc); E̲ ≤ E ≤ Ē; and E_{t+1} ≥ E* − (k − 1)P̄ηΔt with k the ticks to the
    next deadline (exactly the schedules that meet every target). The second list is empty when
    no deadline falls in the window.

    A deadline that even full charging from ``energy_kwh`` cannot meet (an EV that arrived later
    or leaves earlier than declared, ev.forecast: declared) is lowered to what full charging
    reaches, as the mapping then charges at full power. ``travel_slack_kwh`` (a (T, n) variable,
    ≥ 0, or None): trip energy the battery does not give (an EV that left short drives on
    another source and stops at E̲, as ``next_energy`` does); the caller prices it.

    ``supported``: the caller's P^c, P^d are zero by construction where the EV is away, R where
    ``r_cap_kw`` is 0 and the travel slack off the trip ticks (``EvBlock``'s variables exist
    only where they can be non-zero). The bounds are then stated on those entries only: a bound
    0 ≤ x ≤ 0 leaves an interior-point method no interior, and the oracle's day program at 500
    EVs stalled on them (``tsodso_baselines.day_problem``). Off them every dropped bound holds
    by the energy bounds (P = R = 0 there), so the feasible set is the same.
    """
    import cvxpy as cp  # here, so that mapping actions does not load the solver

    T, n = r_cap_kw.shape
    sl = slice(start_tick, start_tick + T)
    a = plan.connected[sl].astype(float)
    pmax, eta, dt = limits.p_max_kw[None, :], limits.efficiency[None, :], period_h
    p, e_now = pc - pd, e[:-1]
    driven: Any = plan.travel_energy_kwh[sl]  # the trip energy the battery gives
    if travel_slack_kwh is not None:
        driven = driven - travel_slack_kwh
    if supported:
        bounds = _supported_bounds(pc, pd, r, e_now, limits, a > 0, r_cap_kw, dt)
    else:
        bounds = [
            pc <= pmax * a,
            pd <= pmax * a,
            r <= r_cap_kw,
            p - r >= -pmax,
            p - r >= cp.multiply(limits.e_min_kwh[None, :] - e_now, eta / dt),
            p <= cp.multiply(limits.e_max_kwh[None, :] - e_now, 1.0 / (eta * dt)),
        ]
    bounds += [
        e[0] == np.asarray(energy_kwh, dtype=float),
        e[1:] == e_now + dt * (cp.multiply(pc, eta) - cp.multiply(pd, 1.0 / eta)) - driven,
        e >= np.broadcast_to(limits.e_min_kwh, (T + 1, n)),
        e <= np.broadcast_to(limits.e_max_kwh, (T + 1, n)),
    ]
    if travel_slack_kwh is not None:
        travel = plan.travel_energy_kwh[sl]
        if supported:
            trip = np.flatnonzero(travel.ravel() > 0)
            if trip.size:
                bounds.append(cp.vec(travel_slack_kwh, order="C")[trip] <= travel.ravel()[trip])
        else:
            bounds.append(travel_slack_kwh <= travel)
    need = np.stack([need_next_kwh(plan, limits, t, dt) for t in range(sl.start, sl.stop)])
    need = np.minimum(need, full_charging_kwh(plan, limits, start_tick, energy_kwh, T, dt))
    tt, ii = np.nonzero(np.isfinite(need))
    departures = [cp.vec(e[1:], order="C")[tt * n + ii] >= need[tt, ii]] if tt.size else []
    return bounds, departures


def _supported_bounds(
    pc: Any,
    pd: Any,
    r: Any,
    e_now: Any,
    limits: EvLimits,
    plugged: np.ndarray,
    r_cap_kw: np.ndarray,
    dt: float,
) -> list[Any]:
    """:func:`dispatch_constraints`' power bounds on the plugged-in entries (R's cap where it is
    positive), for variables that are zero elsewhere by construction (``supported``)."""
    import cvxpy as cp

    n = plugged.shape[1]
    on = np.flatnonzero(plugged.ravel())  # (t, i) in C order: t * n + i
    if not on.size:
        return []
    ev = on % n
    pmax, eta = limits.p_max_kw[ev], limits.efficiency[ev]

    def at(x: Any, rows: np.ndarray) -> Any:
        return cp.vec(x, order="C")[rows]

    pc_on, pd_on, r_on, e_on = at(pc, on), at(pd, on), at(r, on), at(e_now, on)
    p_on = pc_on - pd_on
    cap = np.flatnonzero(r_cap_kw.ravel() > 0)
    out = [
        pc_on <= pmax,
        pd_on <= pmax,
        p_on - r_on >= -pmax,
        p_on - r_on >= cp.multiply(limits.e_min_kwh[ev] - e_on, eta / dt),
        p_on <= cp.multiply(limits.e_max_kwh[ev] - e_on, 1.0 / (eta * dt)),
    ]
    if cap.size:
        out.append(at(r, cap) <= r_cap_kw.ravel()[cap])
    return out


def full_charging_kwh(
    plan: DayPlan, limits: EvLimits, start_tick: int, energy_kwh: np.ndarray, n: int, dt: float
) -> np.ndarray:
    """E_{t+1} (n, n_ev) when every EV charges at full power whenever plugged in from
    ``energy_kwh`` at ``start_tick``: the most any schedule reaches (trips stop at E̲)."""
    e = np.asarray(energy_kwh, dtype=float).copy()
    out = np.empty((n, e.size))
    gain = limits.p_max_kw * limits.efficiency * dt
    for k in range(n):
        t = start_tick + k
        e = np.where(
            plan.connected[t],
            np.minimum(e + gain, limits.e_max_kwh),
            np.maximum(e - plan.travel_energy_kwh[t], np.minimum(limits.e_min_kwh, e)),
        )
        out[k] = e
    return out
