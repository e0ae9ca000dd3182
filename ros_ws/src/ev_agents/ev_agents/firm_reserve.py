"""Firm FR: the EVs hold the TSO's R̃ in real time wherever their energies allow it.

With the paper's reward (eq. reward dso) an FR shortfall is priced, not forbidden: the term
−κ(R̃ − R) lets an EV give up reserve when energy arbitrage pays more, and an EV that filled or
emptied its battery earlier cannot hold R̃ later (``dispatch`` step 3: R ≤ P_ceil − P_floor).
The TSO's frequency security (eq. tso nadir) is planned with the whole R̃, so every such
shortfall takes the post-fault nadir below its limit. Real-time TSO-FR coordination makes the
reserve an obligation instead (``ev.fr_delivery: firm``), as a balancing-service contract does:

1. ``deliverable_reserve_kw``: at the start of the day (or when R̃ arrives), the largest reserve
   schedule R̂ ≤ R̃ the EVs can hold over the rest of the day, from their real energies and
   plans, with every departure target met: max Σ R̂ under the dispatch physics (``dispatch``
   steps 2–6), one LP, and a small MILP for any EV whose LP optimum needs simultaneous charge
   and discharge. R̂ = R̃ except where R̃ itself cannot be held: the TSO's EV model has no
   energy-backed reserve row and relaxes the charge/discharge binary (``tso_node.fcuc``).
2. ``energy_corridor``: the energies [E_lo(t), E_hi(t)] from which R̂ can still be held for the
   rest of the day with every target met (a backward recursion of intervals: the system is one
   battery per EV and the reachable next energies are an interval whose ends grow with E).
3. ``dispatch.map_actions`` then holds R = R̂(t) whatever a_fr is, and clips P so that the next
   energy stays in the corridor; the policy's a_p and a_q act inside what is left.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ev_agents.day_program import ENERGY_TOL_KWH, dispatch_constraints, need_next_kwh
from tsodso_core.clock import TICK_H
from tsodso_core.fleet import DayPlan, EvLimits

#: R̂ is lowered by this (kW) below the LP's optimum, so that solver tolerance never leaves an
#: EV's start outside its corridor
SLACK_KW = 1e-4
#: a tiny price on charging (per kW and tick, against 1 per kW of reserve and tick), so that no
#: power is drawn for nothing
THROUGHPUT_PRICE = 1e-6
#: the price on discharging, per kW and tick. Discharging only helps the reserve by making room
#: for charging later (at most 1/η² ≈ 1.2 kW of reserve per kW discharged), while "burning"
#: energy by charging and discharging at once, which the LP allows and no net power P can do,
#: takes about 1/(1 − η²) ≈ 7 kW of discharge per kW of reserve it fakes: at 0.5 the first
#: pays and the second does not, so the LP's optimum is nearly always one a dispatch can follow
#: (the exact check and the MILP catch the rest)
DISCHARGE_PRICE = 0.5

#: per-EV MILP limits (SCIP): relative gap and seconds; an incumbent stopped by them is still
#: a schedule the EV can hold, only possibly a little less than the most it could
MILP_GAP = 1e-3
MILP_TIME_LIMIT_S = 2.0

FR_DELIVERY_MODES = ("priced", "firm")

#: the price of a kWh of trip the battery cannot give in a scenario day (per kWh, against 1 per
#: kW of reserve and tick): far above any reserve it could buy, so no trip is stranded for it
STRANDED_PRICE = 1e3


@dataclass(frozen=True)
class FirmReserve:
    """The firm plan of a set of EVs from ``start_tick``: R̂ (T, n) and the corridor (T + 1, n)."""

    start_tick: int
    reserve_kw: np.ndarray  # R̂ per tick and EV (rows before start_tick are 0)
    e_lo_kwh: np.ndarray  # lowest energy at the start of each tick that keeps R̂ deliverable
    e_hi_kwh: np.ndarray  # highest such energy

    def next_bounds(self, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(R̂ at t, E_lo at t + 1, E_hi at t + 1): what ``map_actions`` holds at tick t."""
        return self.reserve_kw[t], self.e_lo_kwh[t + 1], self.e_hi_kwh[t + 1]

    def offer_kw(self, fr_scheduled_kw: np.ndarray) -> np.ndarray:
        """What the EVs offer the TSO for its re-plan: R̂ + SLACK_KW (the LP's optimum, before
        the margin kept for solver tolerance), at most R̃, from ``start_tick`` on (0 before).

        Offering R̂ itself would report a shortfall of SLACK_KW wherever an EV can hold all of
        R̃, and the TSO would start units for it (seen on the training day 2016-02-11, in three
        evening hours with shortfalls under 1 kW for the whole fleet).
        """
        r_sched = np.asarray(fr_scheduled_kw, float)[: self.reserve_kw.shape[0]]
        offer = np.minimum(r_sched, self.reserve_kw + SLACK_KW)
        offer[: self.start_tick] = 0.0
        return np.maximum(offer, 0.0)


def _max_reserve(
    limits: EvLimits,
    plan: DayPlan,
    r_cap_kw: np.ndarray,
    start_tick: int,
    energy_kwh: np.ndarray,
    period_h: float,
    exact: bool,
    discharge_price: float | None = None,
    strand_trips: bool = False,
    pool_cap_kw: np.ndarray | None = None,
    slack_kw: float = SLACK_KW,
) -> np.ndarray:
    """max Σ R ≤ ``r_cap_kw`` (T, n) over the ticks from ``start_tick``, under the dispatch bounds;
    less ``slack_kw`` per EV and tick.

    ``exact``: a binary per tick forbids simultaneous charge and discharge (SCIP); without it
    (Clarabel LP) the optimum may "burn" energy that way, which no net power P can do, and so
    overstate the reserve a full battery can hold. ``strand_trips``: trip energy the battery
    cannot give is driven on another source at STRANDED_PRICE per kWh (a day the EVs could have,
    not their declared one, may hold such trips). ``pool_cap_kw`` (T,): the EVs together hold
    at most this per tick (a pooled award, :func:`pooled_reserve_kw`).
    """
    import cvxpy as cp  # here, so that mapping actions does not load the solver

    n = limits.n
    T = r_cap_kw.shape[0]
    pmax = limits.p_max_kw[None, :]
    pc = cp.Variable((T, n), nonneg=True)
    pd = cp.Variable((T, n), nonneg=True)
    r = cp.Variable((T, n), nonneg=True)
    e = cp.Variable((T + 1, n))
    stranded = cp.Variable((T, n), nonneg=True) if strand_trips else None
    cons, departures = dispatch_constraints(
        pc, pd, r, e, limits, plan, r_cap_kw, start_tick, energy_kwh, period_h, stranded
    )
    if exact:
        z = cp.Variable((T, n), boolean=True)  # 1: charging
        cons += [pc <= cp.multiply(pmax, z), pd <= cp.multiply(pmax, 1 - z)]
    cons += departures
    if pool_cap_kw is not None:
        cons.append(cp.sum(r, axis=1) <= np.asarray(pool_cap_kw, dtype=float))
    price_d = DISCHARGE_PRICE if discharge_price is None else discharge_price
    objective = cp.sum(r) - THROUGHPUT_PRICE * cp.sum(pc) - price_d * cp.sum(pd)
    if stranded is not None:
        objective = objective - STRANDED_PRICE * cp.sum(stranded)
    prob = cp.Problem(cp.Maximize(objective), cons)
    if exact:  # any incumbent is exact (so held); the limits bound the search, not the physics
        prob.solve(
            solver=cp.SCIP,
            scip_params={"limits/time": MILP_TIME_LIMIT_S, "limits/gap": MILP_GAP},
        )
    else:
        prob.solve(solver=cp.CLARABEL)
    if r.value is None:
        raise RuntimeError(
            f"the deliverable-reserve program ended {prob.status}: the day plan cannot meet "
            "its departure targets from these energies (it should by construction; check the "
            "state)"
        )
    return np.clip(r.value - slack_kw, 0.0, r_cap_kw)


def _outside_corridor(
    limits: EvLimits,
    plan: DayPlan,
    reserve_kw: np.ndarray,
    start_tick: int,
    energy_kwh: np.ndarray,
    n_ticks: int,
    period_h: float,
) -> np.ndarray:
    """Bool (n,): EVs that cannot hold ``reserve_kw`` from their energy (an empty corridor)."""
    lo, hi = energy_corridor(limits, plan, reserve_kw, start_tick, n_ticks, period_h)
    return _corridor_misses(lo, hi, energy_kwh, start_tick)


def _reserve_caps(
    limits: EvLimits, plan: DayPlan, fr_scheduled_kw: np.ndarray, start_tick: int, n_ticks: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R̃ (n_ticks, n), zeros of that shape, R̃·A from ``start_tick``): a reserve program's
    inputs; the caps are empty when no tick is left."""
    n = limits.n
    r_sched = np.asarray(fr_scheduled_kw, dtype=float)[:n_ticks]
    if r_sched.shape != (n_ticks, n):
        raise ValueError(f"fr_scheduled_kw must have shape ({n_ticks}, {n}), got {r_sched.shape}")
    sl = slice(start_tick, n_ticks)
    cap = np.maximum(r_sched[sl], 0.0) * plan.connected[sl] if n else np.zeros((0, 0))
    return r_sched, np.zeros((n_ticks, n)), cap


def deliverable_reserve_kw(
    limits: EvLimits,
    plan: DayPlan,
    fr_scheduled_kw: np.ndarray,
    start_tick: int,
    energy_kwh: np.ndarray,
    n_ticks: int,
    period_h: float = TICK_H,
) -> np.ndarray:
    """R̂ (n_ticks, n): the most reserve ≤ R̃ the EVs can hold from ``start_tick`` on (step 1).

    Per EV (they are independent), max Σ R under the bounds of ``map_actions``: P^c, P^d ≤
    P̄·A; R ≤ R̃·A; P − R ≥ −P̄; P − R ≥ (E̲ − E)η/Δt; P ≤ (Ē − E)/(ηΔt);
    E_{t+1} = E + (ηP^c − P^d/η)Δt − E^rd; E̲ ≤ E ≤ Ē; the departure guarantee. First one LP
    over all EVs; the EVs whose LP optimum cannot be held with one net power per tick (the
    exact check of ``energy_corridor``) are solved again with charge and discharge exclusive
    (a small MILP each). Rows before ``start_tick`` are 0.
    """
    _, out, cap = _reserve_caps(limits, plan, fr_scheduled_kw, start_tick, n_ticks)
    if not cap.any():
        return out
    sl = slice(start_tick, n_ticks)
    e = np.asarray(energy_kwh, dtype=float)
    out[sl] = _max_reserve(limits, plan, cap, start_tick, e, period_h, exact=False)
    for i in np.flatnonzero(_outside_corridor(limits, plan, out, start_tick, e, n_ticks, period_h)):
        lim_i, plan_i = limits.select([i]), plan.select([i])
        out[sl, i] = _max_reserve(
            lim_i, plan_i, cap[:, [i]], start_tick, e[[i]], period_h, exact=True
        )[:, 0]
    return out


def scenario_offer_kw(
    limits: EvLimits,
    plan: DayPlan,
    fr_scheduled_kw: np.ndarray,
    start_tick: int,
    energy_kwh: np.ndarray,
    n_ticks: int,
    period_h: float = TICK_H,
) -> np.ndarray:
    """What the EVs could hold of R̃ (n_ticks, n) on ``plan``, a day they could have
    (``Fleet.scenario_days``), as an offer: min(R̃, R̂ + SLACK_KW), 0 before ``start_tick``.

    R̂ is the LP of :func:`deliverable_reserve_kw` with stranded trips allowed (such a day
    holds trips its battery may not cover, which the declared day never does), without the
    exact per-EV check: it bounds an offer that the declared day's exact R̂ bounds too.
    """
    r_sched, out, cap = _reserve_caps(limits, plan, fr_scheduled_kw, start_tick, n_ticks)
    if not cap.any():
        return out
    sl = slice(start_tick, n_ticks)
    e = np.asarray(energy_kwh, dtype=float)
    r_hat = _max_reserve(limits, plan, cap, start_tick, e, period_h, False, strand_trips=True)
    out[sl] = np.minimum(r_sched[sl], r_hat + SLACK_KW) * plan.connected[sl]
    return np.maximum(out, 0.0)


def _h_kwh(p_kw: np.ndarray, eta: np.ndarray, dt: float) -> np.ndarray:
    """Energy gained in a tick at net power P (concave: η when charging, 1/η when discharging)."""
    return np.where(p_kw >= 0.0, eta * p_kw * dt, p_kw * dt / eta)


def _corridor_step(
    g_lo: np.ndarray,
    g_hi: np.ndarray,
    r: np.ndarray,
    conn: np.ndarray,
    travel: np.ndarray,
    limits: EvLimits,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The energies at t from which some P holds R = r and lands E_{t+1} in [g_lo, g_hi].

    Plugged in, P must lie in [max(r − P̄, r + (E̲ − E)η/Δt), min(P̄, (Ē − E)/(ηΔt))]; the next
    energy E + h(P) then spans [lo_next(E), hi_next(E)], both nondecreasing in E:
    hi_next = min(E + ηP̄Δt, Ē); lo_next = max(E + h(r − P̄), next_b(E)) with next_b = E_k :=
    E̲ + rΔt/η for E ≥ E_k and E(1 − η²) + ηrΔt + η²E̲ below it. Away: E_{t+1} = E − E^rd.
    """
    pmax, eta = limits.p_max_kw, limits.efficiency
    emin, emax = limits.e_min_kwh, limits.e_max_kwh
    inf = np.inf
    # away: the trip's energy only
    lo_away, hi_away = g_lo + travel, g_hi + travel
    # plugged in: a P range exists ...
    lo = np.maximum(emin, emin + (r - pmax) * dt / eta)
    hi = np.minimum(emax, emax - (r - pmax) * eta * dt)
    one_minus = 1.0 - eta * eta
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = np.where(one_minus > 0, (emax - r * eta * dt - emin * eta * eta) / one_minus, inf)
    hi = np.minimum(hi, cross)
    hi = np.where(r - pmax > pmax, -inf, hi)  # R > 2P̄ cannot be held at all
    # ... and reaches g_lo with full charging ...
    lo = np.maximum(lo, g_lo - eta * pmax * dt)
    hi = np.where(emax >= g_lo - ENERGY_TOL_KWH, hi, -inf)
    # ... and stays below g_hi with the least power allowed
    hi = np.minimum(hi, g_hi - _h_kwh(r - pmax, eta, dt))
    e_k = emin + r * dt / eta
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(one_minus > 0, (g_hi - eta * r * dt - eta * eta * emin) / one_minus, -inf)
    hi = np.where(e_k <= g_hi, hi, np.minimum(hi, x))
    lo = np.where(conn, lo, np.maximum(emin, lo_away))
    hi = np.where(conn, hi, np.minimum(emax, hi_away))
    return lo, hi


def energy_corridor(
    limits: EvLimits,
    plan: DayPlan,
    reserve_kw: np.ndarray,
    start_tick: int,
    n_ticks: int,
    period_h: float = TICK_H,
) -> tuple[np.ndarray, np.ndarray]:
    """(E_lo, E_hi), (n_ticks + 1, n) kWh: energies that keep ``reserve_kw`` deliverable (step 2).

    Row t bounds the energy at the start of tick t; row n_ticks is [E̲, Ē]. The departure
    guarantee of every tick is part of it. Rows before ``start_tick`` are [E̲, Ē]. An empty row
    (lo > hi) means R̂ cannot be held from any energy at that tick.
    """
    n = limits.n
    lo = np.tile(limits.e_min_kwh.astype(float), (n_ticks + 1, 1))
    hi = np.tile(limits.e_max_kwh.astype(float), (n_ticks + 1, 1))
    r_all = np.asarray(reserve_kw, dtype=float)
    if r_all.shape != (n_ticks, n):
        raise ValueError(f"reserve_kw must have shape ({n_ticks}, {n}), got {r_all.shape}")
    for t in range(n_ticks - 1, start_tick - 1, -1):
        conn = plan.connected[t]
        g_lo = np.maximum(lo[t + 1], need_next_kwh(plan, limits, t, period_h))
        r = np.where(conn, r_all[t], 0.0)
        lo[t], hi[t] = _corridor_step(
            g_lo, hi[t + 1], r, conn, plan.travel_energy_kwh[t], limits, period_h
        )
    return lo, hi


def firm_reserve(
    limits: EvLimits,
    plan: DayPlan,
    fr_scheduled_kw: np.ndarray,
    start_tick: int,
    energy_kwh: np.ndarray,
    n_ticks: int,
    period_h: float = TICK_H,
) -> FirmReserve:
    """R̂ and its corridor for the EVs of ``plan`` from ``start_tick`` at energies ``energy_kwh``."""
    r_hat = deliverable_reserve_kw(
        limits, plan, fr_scheduled_kw, start_tick, energy_kwh, n_ticks, period_h
    )
    lo, hi = energy_corridor(limits, plan, r_hat, start_tick, n_ticks, period_h)
    return FirmReserve(start_tick, r_hat, lo, hi)


def power_bounds_kw(
    energy_kwh: np.ndarray,
    e_next_lo_kwh: np.ndarray,
    e_next_hi_kwh: np.ndarray,
    limits: EvLimits,
    period_h: float = TICK_H,
) -> tuple[np.ndarray, np.ndarray]:
    """The net powers P (kW) that take E into [e_next_lo, e_next_hi] in one plugged-in tick."""
    eta = limits.efficiency

    def inverse(gain_kwh: np.ndarray) -> np.ndarray:  # h^-1
        return np.where(gain_kwh >= 0.0, gain_kwh / (eta * period_h), gain_kwh * eta / period_h)

    return inverse(e_next_lo_kwh - energy_kwh), inverse(e_next_hi_kwh - energy_kwh)


# ---------------------------------------------------------------- pooled firm FR (ev.firm_pool)
# An EV host answers to the TSO for its EVs together: what matters to eq. tso nadir is the
# fleet's reserve, not which EV holds it. So a host offers the least total its EVs can hold over
# the day as declared and as it could go (``pooled_offer_kw``), and in real time its EVs
# plugged in hold the host's award between them (``pooled_firm``), re-dispatched whenever the
# day departs from what was known (``dispatch.FleetDay``): an EV that does not come, or leaves
# early, is covered by the headroom of the others.


def _physical_cap_kw(limits: EvLimits, plan: DayPlan, start_tick: int, n_ticks: int) -> np.ndarray:
    """2P̄·A from ``start_tick`` (T, n): the most reserve an EV can hold (R ≤ P_ceil − P_floor)."""
    return 2.0 * limits.p_max_kw[None, :] * plan.connected[start_tick:n_ticks]


def _corridor_misses(
    lo: np.ndarray, hi: np.ndarray, energy_kwh: np.ndarray, start_tick: int
) -> np.ndarray:
    """Bool (n,): EVs whose corridor is empty from ``start_tick`` or who start outside it."""
    e = np.asarray(energy_kwh, dtype=float)
    empty = (lo[start_tick:] > hi[start_tick:] + ENERGY_TOL_KWH).any(axis=0)
    return empty | (e < lo[start_tick] - ENERGY_TOL_KWH) | (e > hi[start_tick] + ENERGY_TOL_KWH)


def pooled_reserve_kw(
    limits: EvLimits,
    plan: DayPlan,
    pool_cap_kw: np.ndarray,
    start_tick: int,
    energy_kwh: np.ndarray,
    n_ticks: int,
    period_h: float = TICK_H,
    strand_trips: bool = False,
    exact: bool = True,
    slack_kw: float = SLACK_KW,
) -> np.ndarray:
    """R (n_ticks, n): the most reserve the EVs of one pool hold together on ``plan``, with
    Σ_i R_i,t ≤ ``pool_cap_kw[t]`` (n_ticks,), from ``start_tick`` on (rows before are 0).

    One LP over the pool under the bounds of ``map_actions`` (any EV may hold up to 2P̄); with
    ``exact``, an EV whose share needs simultaneous charge and discharge is solved again alone
    with charge and discharge exclusive (a small MILP) and its share as its cap, as
    :func:`deliverable_reserve_kw` does. ``slack_kw`` is taken off every share (SLACK_KW).
    """
    n = limits.n
    out = np.zeros((n_ticks, n))
    cap = np.maximum(np.asarray(pool_cap_kw, dtype=float)[start_tick:n_ticks], 0.0)
    if n == 0 or start_tick >= n_ticks or not (cap > 0).any():
        return out
    sl = slice(start_tick, n_ticks)
    e = np.asarray(energy_kwh, dtype=float)
    phys = _physical_cap_kw(limits, plan, start_tick, n_ticks)
    raw = _max_reserve(
        limits, plan, phys, start_tick, e, period_h, False, None, strand_trips, cap, 0.0
    )
    out[sl] = np.maximum(raw - slack_kw, 0.0)
    if exact:
        lo, hi = energy_corridor(limits, plan, out, start_tick, n_ticks, period_h)
        for i in np.flatnonzero(_corridor_misses(lo, hi, e, start_tick)):
            out[sl, i] = _max_reserve(
                limits.select([i]),
                plan.select([i]),
                raw[:, [i]],
                start_tick,
                e[[i]],
                period_h,
                True,
                None,
                strand_trips,
                None,
                slack_kw,
            )[:, 0]
    return out


def pooled_firm(
    limits: EvLimits,
    plan: DayPlan,
    pool_cap_kw: np.ndarray,
    start_tick: int,
    energy_kwh: np.ndarray,
    n_ticks: int,
    period_h: float = TICK_H,
    margin: float = 0.0,
) -> FirmReserve:
    """The firm plan of one pool holding ``pool_cap_kw`` (n_ticks,) together from ``start_tick``
    on ``plan``, the day as known now (``tsodso_core.fleet.plan_known_at``): each EV's share
    (:func:`pooled_reserve_kw`, stranded trips allowed, since what is known of a day that
    deviates may hold a trip its battery cannot give) and its corridor. An EV that cannot hold
    its share from where it is holds none, and has no corridor.

    ``margin`` (``ev.firm_pool_margin``): the shares of every later tick are planned for
    (1 + margin) times the award, and the corridors keep the energies where that much can be
    held, so that EVs that leave earlier than declared (which ``plan`` cannot know) leave the
    others able to cover them; each tick's shares are then scaled down to the award itself
    (holding less reserve keeps every bound, and so the corridor, valid).
    """
    e = np.asarray(energy_kwh, dtype=float)
    award = np.maximum(np.asarray(pool_cap_kw, dtype=float)[:n_ticks], 0.0)
    cap = award.copy()
    cap[start_tick + 1 :] *= 1.0 + margin
    r = pooled_reserve_kw(limits, plan, cap, start_tick, e, n_ticks, period_h, True)
    firm = held_firm(limits, plan, r, start_tick, e, n_ticks, period_h)
    if margin <= 0.0:
        return firm
    total = firm.reserve_kw.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(total > award, award / total, 1.0)
    held = firm.reserve_kw * scale[:, None]
    return FirmReserve(start_tick, held, firm.e_lo_kwh, firm.e_hi_kwh)


def held_firm(
    limits: EvLimits,
    plan: DayPlan,
    reserve_kw: np.ndarray,
    start_tick: int,
    energy_kwh: np.ndarray,
    n_ticks: int,
    period_h: float = TICK_H,
) -> FirmReserve:
    """A reserve schedule (n_ticks, n) made firm on ``plan`` from ``start_tick``: with its
    corridor; an EV that cannot hold its row from where it is holds none, with no corridor."""
    r = np.array(reserve_kw, dtype=float)
    lo, hi = energy_corridor(limits, plan, r, start_tick, n_ticks, period_h)
    bad = _corridor_misses(lo, hi, energy_kwh, start_tick)
    if bad.any():
        r[:, bad] = 0.0
        lo[:, bad] = limits.e_min_kwh[bad]
        hi[:, bad] = limits.e_max_kwh[bad]
    return FirmReserve(start_tick, r, lo, hi)


def pooled_offer_kw(
    limits: EvLimits,
    plans: Sequence[DayPlan],
    fr_first_kw: np.ndarray,
    start_tick: int,
    energy_kwh: np.ndarray,
    n_ticks: int,
    period_h: float = TICK_H,
) -> np.ndarray:
    """One pool's offer (n_ticks, n) for a first round R̃ (n_ticks, n): the least total it can
    hold of Σ_i R̃_i,t over ``plans`` (the declared day first, held exactly; then the days it
    could have, ``Fleet.scenario_days``, stranded trips allowed), split among its EVs in
    proportion to R̃ (so each EV's offer is at most its R̃; the TSO caps only the fleet's
    total, ``tso_node.firm_replan``); 0 before ``start_tick``."""
    r_sched = np.asarray(fr_first_kw, dtype=float)[:n_ticks]
    if r_sched.shape != (n_ticks, limits.n):
        raise ValueError(
            f"fr_first_kw must have shape ({n_ticks}, {limits.n}), got {r_sched.shape}"
        )
    r_sched = np.maximum(r_sched, 0.0)
    cap = r_sched.sum(axis=1)
    cap[:start_tick] = 0.0
    total = cap.copy()
    e = np.asarray(energy_kwh, dtype=float)
    for k, plan in enumerate(plans):
        if plan.n != limits.n:
            raise ValueError(f"a scenario has {plan.n} EVs, the pool {limits.n}")
        held = pooled_reserve_kw(
            limits,
            plan,
            cap,
            start_tick,
            e,
            min(n_ticks, plan.n_ticks),
            period_h,
            strand_trips=k > 0,
            exact=k == 0,
            slack_kw=0.0,
        )
        total[: held.shape[0]] = np.minimum(total[: held.shape[0]], held.sum(axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(cap > 0, np.minimum(total / cap, 1.0), 0.0)
    return r_sched * share[:, None]
