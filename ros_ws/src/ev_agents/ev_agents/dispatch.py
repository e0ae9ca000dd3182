"""Stage-2 EV dispatch: action mapping, energy transition and reward (paper Sec. III.B).

Everything is vectorised over EVs (numpy arrays of shape (n,)); ``tests/ev_reference.py`` holds
a per-EV loop of the same rules that the tests use to check the vectorised path.

Action mapping (eq. action), per connected EV with energy E at the start of the tick:

1. Clip the action into its box: a_fr to [0, 1], a_p and a_q to [-1, 1] (±inf go to the bounds);
   NaN is rejected with ``ActionError``.
2. Per-tick limits from the power and energy bounds (eqs. tran_meesc, tran_meesd; the paper writes
   (Ē − E)/η, i.e. energy per step, we divide by Δt to get kW):
   P_ceil = min(P̄, (Ē − E)/(η Δt)) ≥ 0,  P_floor = max(−P̄, (E̲ − E) η / Δt) ≤ 0.
3. FR reserve: R = min(a_fr·R̃, P_ceil − P_floor). R is *upward* reserve: after an infeed loss the
   EV can raise its output by R, i.e. lower P to P − R. The EV must keep that headroom, so
   P ≥ R + P_floor — this is the paper's P ∈ [R − P̄, P̄] whenever the battery holds more than one
   tick of full discharge above E̲, and is tighter (energy-backed) near E̲. The energy a call would
   use (seconds to minutes of delivery after a rare event) is not reserved. A disconnected EV
   holds no reserve (eq. ev pfr_limit_2 allows none without A_{i,t} = 1), but the R̃ the TSO
   scheduled for it stays due: under ``ev.forecast: declared`` the TSO schedules R̃ on the
   declared session, and an EV that is not there pays κ·R̃ (eq. reward dso's shortfall term).
4. Active power: a_p ≥ 0 → P_raw = a_p·P̄ (charging); a_p < 0 → P_raw = a_p·(P̄ − R)
   (discharging), so a_p = −1, 0, +1 give R − P̄, 0, P̄: the paper's interval [R − P̄, P̄] with 0
   ↔ idle; P_raw is clipped to that interval (matters only when R > P̄).
5. Departure guarantee ("must charge"): with k ticks left before departure and target E*, the
   energy after this tick must be E_req = E* − (k − 1)·P̄ η Δt or more, so that full power in the
   remaining ticks still reaches E*. That is the signed bound P ≥ P_dep with
   P_dep = (E_req − E)/(η Δt) if E_req > E (must charge) else (E_req − E)·η/Δt (may discharge
   that far). The DayPlan makes the target reachable at arrival, so P_dep ≤ P_ceil by induction
   and no EV is stranded. ``Dispatch.p_must_kw`` reports [P_dep]^+.
6. P = clip(P_raw, max(R + P_floor, P_dep), P_ceil); P^c = [P]^+, P^d = [P]^- (eqs. tran_meesc,
   tran_meesd). Sign: P > 0 charging (drawn from the grid).
7. Reactive power: Q = a_q·sqrt(S̄² − P²) (positive = injected into the grid).
Disconnected EVs: P = Q = R = 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ev_agents.day_program import ENERGY_TOL_KWH
from ev_agents.firm_reserve import (
    SLACK_KW,
    FirmReserve,
    firm_reserve,
    held_firm,
    pooled_firm,
    pooled_offer_kw,
    power_bounds_kw,
    scenario_offer_kw,
)
from tsodso_core.clock import TICK_H
from tsodso_core.fleet import DayPlan, EvLimits, plan_known_at

ACTION_DIM = 3  # [a_fr, a_p, a_q] (eq. action)
ACTION_LOW = np.array([0.0, -1.0, -1.0])
ACTION_HIGH = np.array([1.0, 1.0, 1.0])
TARGET_TOL_KWH = 1e-9  # a departure meets its target if E >= target - this


class ActionError(ValueError):
    """An action array is malformed (wrong shape or NaN)."""


@dataclass(frozen=True)
class Dispatch:
    """The mapped, feasible set-points of one tick, arrays of shape (n,)."""

    p_kw: np.ndarray  # P^ev = P^c + P^d, > 0 charging
    p_charge_kw: np.ndarray  # P^c >= 0
    p_discharge_kw: np.ndarray  # P^d <= 0
    q_kvar: np.ndarray  # > 0 injected into the grid
    fr_kw: np.ndarray  # R, upward FR reserve held
    fr_scheduled_kw: np.ndarray  # R̃ as scheduled (due also while the EV is away: κ applies)
    p_must_kw: np.ndarray  # must-charge power [P_dep]^+ of the departure guarantee (0 if none)
    connected: np.ndarray  # bool


@dataclass(frozen=True)
class RewardBreakdown:
    """Reward of one tick (eq. reward dso) in GBP per EV, and its parts (revenue table)."""

    total_gbp: np.ndarray
    fr_revenue_gbp: np.ndarray  # λFR·R·Δt
    penalty_gbp: np.ndarray  # κ·(R̃ − R)·Δt (subtracted)
    p_cost_gbp: np.ndarray  # λP·P·Δt (subtracted; negative when discharging at a positive price)
    q_revenue_gbp: np.ndarray  # λQ·Q·Δt


def _as_vector(x: np.ndarray | float, n: int, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {arr.shape}")
    return arr


def clip_actions(actions: np.ndarray, n: int) -> np.ndarray:
    """Check shape (n, 3), reject NaN, clip into [0,1]×[-1,1]×[-1,1]."""
    a = np.asarray(actions, dtype=float)
    if a.shape != (n, ACTION_DIM):
        raise ActionError(
            f"actions must have shape ({n}, {ACTION_DIM}) = (EVs, [a_fr, a_p, a_q]), got {a.shape}"
        )
    if np.isnan(a).any():
        bad = np.unique(np.argwhere(np.isnan(a))[:, 0])[:5].tolist()
        raise ActionError(f"actions contain NaN (EV rows {bad}...); fix the policy output")
    return np.clip(a, ACTION_LOW, ACTION_HIGH)


def power_limits_kw(
    energy_kwh: np.ndarray,
    ticks_to_departure: np.ndarray,
    departure_target_kwh: np.ndarray,
    limits: EvLimits,
    period_h: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P_floor, P_ceil, P_dep) kW of each EV this tick: the energy bounds E̲, Ē reached in one
    tick, and the departure bound (−inf when no deadline is pending, at most P_ceil)."""
    pmax, eta, dt = limits.p_max_kw, limits.efficiency, period_h
    e = energy_kwh
    p_ceil = np.maximum(np.minimum(pmax, (limits.e_max_kwh - e) / (eta * dt)), 0.0)
    p_floor = np.minimum(np.maximum(-pmax, (limits.e_min_kwh - e) * eta / dt), 0.0)
    # Departure bound: E_{t+1} >= E_req = E* - (k - 1) P̄ η Δt (charging adds P η Δt, discharging
    # removes |P| Δt / η), i.e. a signed lower bound on P; -inf when no departure is pending.
    e_req = departure_target_kwh - (ticks_to_departure - 1.0) * pmax * eta * dt
    gap = e_req - e
    p_dep = np.where(gap > 0.0, gap / (eta * dt), gap * eta / dt)
    return p_floor, p_ceil, np.minimum(p_dep, p_ceil)


def map_actions(
    actions: np.ndarray,
    energy_kwh: np.ndarray,
    fr_scheduled_kw: np.ndarray | float,
    connected: np.ndarray,
    ticks_to_departure: np.ndarray,
    departure_target_kwh: np.ndarray,
    limits: EvLimits,
    period_h: float = TICK_H,
    firm: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> Dispatch:
    """Map raw actions (n, 3) to feasible P, Q, R (module docstring; eqs. action, tran_meesc/d).

    ``ticks_to_departure`` is k (plugged-in ticks left before the next deadline — a departure
    or, for home EVs, the end of the day — inf if none) and ``departure_target_kwh`` the energy
    due then (``DayPlan.pending_target_kwh[t]``).
    ``firm`` = (R̂, E_lo, E_hi) of ``FirmReserve.next_bounds`` (firm FR, ``firm_reserve``):
    R = min(R̂, P_ceil − P_floor) whatever a_fr is, and P is also clipped so that the next
    energy stays in [E_lo, E_hi] (the energy bounds and the departure guarantee come first).
    """
    n = limits.n
    a = clip_actions(actions, n)
    e = _as_vector(energy_kwh, n, "energy_kwh")
    r_sched = _as_vector(fr_scheduled_kw, n, "fr_scheduled_kw")
    ticks = _as_vector(ticks_to_departure, n, "ticks_to_departure")
    target = _as_vector(departure_target_kwh, n, "departure_target_kwh")
    conn = np.asarray(connected, dtype=bool)
    if conn.shape != (n,):
        raise ValueError(f"connected must have shape ({n},), got {conn.shape}")
    if np.isnan(r_sched).any() or (r_sched < 0).any():
        raise ValueError("fr_scheduled_kw must be >= 0 and not NaN (R̃ is upward reserve)")
    pmax, smax = limits.p_max_kw, limits.s_max_kva
    emin, emax = limits.e_min_kwh, limits.e_max_kwh
    if np.isnan(ticks).any() or np.isnan(target).any():
        raise ValueError("ticks_to_departure/departure_target_kwh contain NaN (use inf for none)")
    out_of_range = (e < emin - ENERGY_TOL_KWH) | (e > emax + ENERGY_TOL_KWH) | np.isnan(e)
    if out_of_range.any():
        bad = np.flatnonzero(out_of_range)[:5]
        raise ValueError(f"energy_kwh outside [E̲, Ē] for EVs {bad.tolist()}; check the state")

    a_fr, a_p, a_q = a[:, 0], a[:, 1], a[:, 2]
    dt = period_h
    p_floor, p_ceil, p_dep = power_limits_kw(e, ticks, target, limits, dt)
    r_used = np.where(conn, r_sched, 0.0)
    p_hi = p_ceil
    if firm is None:
        r = np.minimum(a_fr * r_used, p_ceil - p_floor)
    else:
        r_firm = _as_vector(firm[0], n, "firm reserve")
        r = np.minimum(np.where(conn, r_firm, 0.0), p_ceil - p_floor)
    p_raw = np.where(a_p >= 0.0, a_p * pmax, a_p * (pmax - r))
    p_raw = np.minimum(np.maximum(p_raw, r - pmax), pmax)
    p_lo = np.maximum(r + p_floor, p_dep)
    if firm is not None:
        corr_lo, corr_hi = power_bounds_kw(
            e,
            _as_vector(firm[1], n, "corridor low"),
            _as_vector(firm[2], n, "corridor high"),
            limits,
            dt,
        )
        p_lo = np.minimum(np.maximum(p_lo, corr_lo), p_ceil)
        p_hi = np.maximum(np.minimum(p_ceil, corr_hi), p_lo)
    p = np.minimum(np.maximum(p_raw, p_lo), p_hi)
    q = a_q * np.sqrt(np.maximum(smax * smax - p * p, 0.0))

    p = np.where(conn, p, 0.0)
    q = np.where(conn, q, 0.0)
    r = np.where(conn, r, 0.0)
    return Dispatch(
        p_kw=p,
        p_charge_kw=np.maximum(p, 0.0),
        p_discharge_kw=np.minimum(p, 0.0),
        q_kvar=q,
        fr_kw=r,
        fr_scheduled_kw=r_sched.copy(),
        p_must_kw=np.where(conn, np.maximum(p_dep, 0.0), 0.0),
        connected=conn,
    )


def next_energy(
    energy_kwh: np.ndarray,
    dispatch: Dispatch,
    travel_energy_kwh: np.ndarray,
    limits: EvLimits,
    period_h: float = TICK_H,
) -> np.ndarray:
    """E_{t+1} by eq. ev storage soc: (P^c η + P^d/η)Δt if plugged in, −E^rd while away.

    The mapping keeps E inside [E̲, Ē]; only float rounding (< ENERGY_TOL_KWH) is clipped away,
    and a larger excursion of a plugged-in EV means a broken invariant and raises. An EV on the
    road stops at E̲: one that left short of its real need (it left before its declared
    departure, ev.forecast: declared) drives the rest on another source (``FleetDay`` counts it).
    """
    eta = limits.efficiency
    gain = (dispatch.p_charge_kw * eta + dispatch.p_discharge_kw / eta) * period_h
    lo, hi = limits.e_min_kwh, limits.e_max_kwh
    on_road = np.maximum(energy_kwh - travel_energy_kwh, np.minimum(lo, energy_kwh))
    e_next = np.where(dispatch.connected, energy_kwh + gain, on_road)
    bad = (e_next < lo - ENERGY_TOL_KWH) | (e_next > hi + ENERGY_TOL_KWH)
    if bad.any():
        idx = np.flatnonzero(bad)[:5].tolist()
        raise RuntimeError(
            f"energy of EVs {idx} would leave [E̲, Ē] (travel larger than the energy left?); "
            "the day plan or the state passed in is inconsistent"
        )
    return np.clip(e_next, lo, hi)


def reward(
    dispatch: Dispatch,
    lmp_p_gbp_per_kwh: np.ndarray | float,
    lmp_q_gbp_per_kvarh: np.ndarray | float,
    fr_price_gbp_per_kw_h: np.ndarray | float,
    kappa_gbp_per_kw_h: float,
    period_h: float = TICK_H,
) -> RewardBreakdown:
    """Eq. reward dso over one tick: r = (λFR·R − κ(R̃ − R) − λP·P + λQ·Q)·Δt, in GBP.

    Units: λP GBP/kWh, λQ GBP/kvarh, λFR and κ GBP per kW of reserve per hour (the TSO's
    GBP/MW/h divided by 1000); P kW, Q kvar, R kW, Δt h. Prices are the ones at each EV's bus.
    """
    n = dispatch.p_kw.shape[0]
    lp = _as_vector(lmp_p_gbp_per_kwh, n, "lmp_p_gbp_per_kwh")
    lq = _as_vector(lmp_q_gbp_per_kvarh, n, "lmp_q_gbp_per_kvarh")
    lfr = _as_vector(fr_price_gbp_per_kw_h, n, "fr_price_gbp_per_kw_h")
    if not np.isfinite(kappa_gbp_per_kw_h) or kappa_gbp_per_kw_h < 0:
        raise ValueError("kappa_gbp_per_kw_h must be a finite number >= 0 (shortfall penalty)")
    r, rs, p, q = dispatch.fr_kw, dispatch.fr_scheduled_kw, dispatch.p_kw, dispatch.q_kvar
    total = (lfr * r - kappa_gbp_per_kw_h * (rs - r) - lp * p + lq * q) * period_h
    return RewardBreakdown(
        total_gbp=total,
        fr_revenue_gbp=lfr * r * period_h,
        penalty_gbp=kappa_gbp_per_kw_h * (rs - r) * period_h,
        p_cost_gbp=lp * p * period_h,
        q_revenue_gbp=lq * q * period_h,
    )


def user_satisfaction(energy_at_departure_kwh: np.ndarray, target_kwh: np.ndarray) -> float:
    """Fraction of departures whose energy met the target (1.0 when there were none)."""
    e = np.asarray(energy_at_departure_kwh, dtype=float)
    t = np.asarray(target_kwh, dtype=float)
    if e.shape != t.shape:
        raise ValueError(f"energies {e.shape} and targets {t.shape} must have the same shape")
    if e.size == 0:
        return 1.0
    return float(np.mean(e >= t - TARGET_TOL_KWH))


class FleetDay:
    """Steps one DayPlan of a set of EVs tick by tick: map actions, then advance the energy.

    Usage per tick: ``d = day.dispatch(actions, fr_scheduled_kw)`` (send P, Q, R to the DSO),
    then ``day.advance(d)``. The energy before departure is logged for user satisfaction.
    """

    def __init__(
        self,
        limits: EvLimits,
        plan: DayPlan,
        period_h: float = TICK_H,
        declared: DayPlan | None = None,
    ) -> None:
        if limits.n != plan.n:
            raise ValueError(f"limits are for {limits.n} EVs but the plan for {plan.n}")
        if declared is not None and declared.n != plan.n:
            raise ValueError(f"the declared plan has {declared.n} EVs, the day {plan.n}")
        self.limits = limits
        self.plan = plan  # what really happens (the physics; its deadlines are the declared ones)
        #: the drivers' declarations: all a plan for the rest of the day may use (None: the day)
        self.declared = plan if declared is None else declared
        self.travel_unserved_kwh = np.zeros(plan.n)  # trips driven below E̲ (left short)
        self.period_h = period_h
        self.firm: FirmReserve | None = None  # set by hold_firm (firm FR, ``firm_reserve``)
        self._pooled: _PooledHold | None = None  # hold_firm with pools (ev.firm_pool: host)
        self.tick = 0
        self.energy_kwh = plan.e_init_kwh.astype(float).copy()
        self.energy_at_departure_kwh = np.full(plan.n, np.nan)
        self._log_departures()

    @property
    def done(self) -> bool:
        return self.tick >= self.plan.n_ticks

    @property
    def connected(self) -> np.ndarray:
        return self.plan.connected[self.tick]

    def _check_running(self) -> None:
        if self.done:
            raise RuntimeError(f"the day is over (tick {self.tick}); start a new FleetDay")

    def features(self) -> dict[str, np.ndarray]:
        """The EV-side observation features at the current tick (see policy.OBS_LAYOUT)."""
        self._check_running()
        ttd = self.plan.ticks_to_departure[self.tick]
        pending = np.isfinite(ttd)
        hours = np.where(pending, ttd * self.period_h, 0.0)
        target = self.plan.pending_target_kwh[self.tick]
        needed = np.where(pending, np.maximum(target - self.energy_kwh, 0.0), 0.0)
        return {
            "energy_kwh": self.energy_kwh.copy(),
            "connected": self.connected.astype(float),
            "hours_to_departure": hours,
            "energy_needed_kwh": needed,
        }

    def firm_plan(self, fr_scheduled_kw: np.ndarray, n_ticks: int) -> FirmReserve:
        """R̂ of R̃ (n_ticks, n) from the current tick on, and its corridor (nothing held yet):
        with firm FR, what the EVs offer the TSO for its first round."""
        self._check_running()
        return firm_reserve(
            self.limits,
            self.declared,
            fr_scheduled_kw,
            self.tick,
            self.energy_kwh,
            min(n_ticks, self.plan.n_ticks),
            self.period_h,
        )

    def firm_offer_kw(
        self,
        fr_first_kw: np.ndarray,
        n_ticks: int,
        scenarios: Sequence[DayPlan] = (),
        pools: Sequence[np.ndarray] | None = None,
    ) -> np.ndarray:
        """Firm FR: what the EVs offer the TSO for a first round R̃ (n_ticks, n), from the
        current tick: ``FirmReserve.offer_kw`` of their declared day, or (``scenarios``, other
        days the EVs could have: ``Fleet.scenario_days``) the least of it over the declared day
        and every scenario, so that the offer holds however the day goes among them.

        ``pools`` (index arrays partitioning the EVs; ``ev.firm_pool: host``): each pool offers
        the least total it can hold over those days instead (``firm_reserve.pooled_offer_kw``).
        """
        self._check_running()
        if pools is not None:
            return self._pooled_offer_kw(fr_first_kw, n_ticks, scenarios, pools)
        offer = self.firm_plan(fr_first_kw, n_ticks).offer_kw(fr_first_kw)
        for plan in scenarios:
            if plan.n != self.limits.n:
                raise ValueError(f"a scenario has {plan.n} EVs, the day {self.limits.n}")
            could = scenario_offer_kw(
                self.limits,
                plan,
                fr_first_kw,
                self.tick,
                self.energy_kwh,
                min(n_ticks, plan.n_ticks),
                self.period_h,
            )
            offer = np.minimum(offer, could)
        return offer

    def _pooled_offer_kw(
        self,
        fr_first_kw: np.ndarray,
        n_ticks: int,
        scenarios: Sequence[DayPlan],
        pools: Sequence[np.ndarray],
    ) -> np.ndarray:
        n_ticks = min(n_ticks, self.plan.n_ticks)
        r_first = np.asarray(fr_first_kw, dtype=float)[:n_ticks]
        offer = np.zeros((n_ticks, self.limits.n))
        for idx in _check_pools(pools, self.limits.n):
            plans = [d.select(idx) for d in (self.declared, *scenarios)]
            offer[:, idx] = pooled_offer_kw(
                self.limits.select(idx),
                plans,
                r_first[:, idx],
                self.tick,
                self.energy_kwh[idx],
                n_ticks,
                self.period_h,
            )
        return offer

    def hold_firm(
        self,
        fr_scheduled_kw: np.ndarray,
        n_ticks: int,
        pools: Sequence[np.ndarray] | None = None,
        home: np.ndarray | None = None,
        margin: float = 0.0,
    ) -> FirmReserve | None:
        """Firm FR from the current tick on: :meth:`firm_plan` of R̃, then held.

        With ``pools`` (``ev.firm_pool: host``; ``home``: bool (n,), the EVs of home stations)
        each pool holds the total R̃ of its EVs instead: the EVs plugged in share it
        (``firm_reserve.pooled_firm`` on the day as known, ``plan_known_at``), planned at the
        first dispatch and again whenever what is known of the day changes or an EV's energy
        leaves its corridor; ``margin``: ``firm_reserve.pooled_firm``'s. Returns the per-EV plan
        (None with pools: it is made per tick).
        """
        if pools is None:
            self._pooled = None
            self.firm = self.firm_plan(fr_scheduled_kw, n_ticks)
            return self.firm
        self._check_running()
        if home is None or np.asarray(home).shape != (self.limits.n,):
            raise ValueError(f"pooled firm FR needs home, a bool mask of the {self.limits.n} EVs")
        if not (np.isfinite(margin) and margin >= 0.0):
            raise ValueError(f"the pooled firm FR margin must be a number >= 0, got {margin}")
        n_ticks = min(n_ticks, self.plan.n_ticks)
        r = np.maximum(np.asarray(fr_scheduled_kw, dtype=float)[:n_ticks], 0.0)
        pools = _check_pools(pools, self.limits.n)
        award = np.stack([r[:, idx].sum(axis=1) for idx in pools], axis=1)
        self._pooled = _PooledHold(pools, award, np.asarray(home, dtype=bool), n_ticks, margin)
        self.firm = None
        return None

    def hold_planned(self, reserve_kw: np.ndarray) -> FirmReserve:
        """Pooled firm FR shared as a planner that knows the realised day (the oracle) shares
        each pool's award: its schedule R (n_ticks, n) less SLACK_KW, with its corridor on the
        real day, from the current tick, and no re-plans (nothing new can be learnt)."""
        hold = self._pooled
        if hold is None:
            raise RuntimeError("hold_planned is for pooled firm FR: call hold_firm with pools")
        n_ticks = hold.n_ticks
        r = np.maximum(np.asarray(reserve_kw, dtype=float)[:n_ticks] - SLACK_KW, 0.0)
        r = r * self.plan.connected[:n_ticks]
        r[: self.tick] = 0.0
        self.firm = held_firm(
            self.limits, self.plan, r, self.tick, self.energy_kwh, n_ticks, self.period_h
        )
        hold.planned = True
        return self.firm

    def pooled_award(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Pooled firm FR: (pool of each EV (n,), each pool's award (n_ticks, n_pools) kW);
        None when FR is held per EV or priced."""
        hold = self._pooled
        if hold is None:
            return None
        pool_of = np.zeros(self.limits.n, dtype=int)
        for k, idx in enumerate(hold.pools):
            pool_of[idx] = k
        return pool_of, hold.award_kw.copy()

    @property
    def firm_replans(self) -> int:
        """How many times pooled firm FR re-dispatched a pool's award today (0 without pools)."""
        return 0 if self._pooled is None else self._pooled.replans

    def _refresh_pooled(self) -> None:
        """Re-plan every pool whose known day changed or whose EVs left their corridors."""
        hold = self._pooled
        assert hold is not None
        t = self.tick
        if hold.planned:
            return
        if t >= hold.n_ticks:
            self.firm = None
            return
        changed = False
        for k, idx in enumerate(hold.pools):
            known = plan_known_at(
                self.plan.select(idx), self.declared.select(idx), t, hold.home[idx]
            )
            plan = hold.plans[k]
            firm = hold.firms[k]
            if plan is not None and firm is not None and _same_from(plan, known, t):
                conn = self.plan.connected[t, idx]
                lo, hi = firm.e_lo_kwh[t], firm.e_hi_kwh[t]
                e = self.energy_kwh[idx]
                out = conn & ((e < lo - ENERGY_TOL_KWH) | (e > hi + ENERGY_TOL_KWH))
                if not out.any():
                    continue
            hold.firms[k] = pooled_firm(
                self.limits.select(idx),
                known,
                hold.award_kw[:, k],
                t,
                self.energy_kwh[idx],
                hold.n_ticks,
                self.period_h,
                hold.margin,
            )
            hold.plans[k] = known
            hold.replans += 1
            changed = True
        if changed or self.firm is None:
            n = self.limits.n
            r = np.zeros((hold.n_ticks, n))
            lo = np.tile(self.limits.e_min_kwh.astype(float), (hold.n_ticks + 1, 1))
            hi = np.tile(self.limits.e_max_kwh.astype(float), (hold.n_ticks + 1, 1))
            for idx, firm in zip(hold.pools, hold.firms, strict=True):
                r[:, idx], lo[:, idx], hi[:, idx] = firm.reserve_kw, firm.e_lo_kwh, firm.e_hi_kwh
            self.firm = FirmReserve(t, r, lo, hi)

    def dispatch(self, actions: np.ndarray, fr_scheduled_kw: np.ndarray | float) -> Dispatch:
        """Map the actions of the current tick (no state change but, with pooled firm FR, the
        re-plan of a pool the tick's news calls for: mapping again gives the same dispatch)."""
        self._check_running()
        t = self.tick
        if self._pooled is not None:
            self._refresh_pooled()
        firm = None
        if self.firm is not None and t < self.firm.reserve_kw.shape[0]:
            firm = self.firm.next_bounds(t)
        return map_actions(
            actions,
            self.energy_kwh,
            fr_scheduled_kw,
            self.plan.connected[t],
            self.plan.ticks_to_departure[t],
            self.plan.pending_target_kwh[t],
            self.limits,
            self.period_h,
            firm,
        )

    def advance(self, dispatch: Dispatch) -> np.ndarray:
        """Apply a dispatch of the current tick (eq. ev storage soc); returns E at the next tick."""
        self._check_running()
        if not np.array_equal(dispatch.connected, self.connected):
            raise ValueError("dispatch was not mapped for the current tick of this FleetDay")
        travel = self.plan.travel_energy_kwh[self.tick]
        away = ~dispatch.connected
        self.travel_unserved_kwh += np.where(
            away, np.maximum(self.limits.e_min_kwh - (self.energy_kwh - travel), 0.0), 0.0
        )
        self.energy_kwh = next_energy(self.energy_kwh, dispatch, travel, self.limits, self.period_h)
        self.tick += 1
        self._log_departures()
        return self.energy_kwh.copy()

    def _log_departures(self) -> None:
        leaving = self.plan.departure_tick == self.tick
        self.energy_at_departure_kwh[leaving] = self.energy_kwh[leaving]

    def departed(self) -> np.ndarray:
        """Bool (n,): EVs whose departure has happened so far today."""
        return self.plan.departure_tick <= self.tick

    def end_target_met(self) -> np.ndarray:
        """Bool (n,): EVs with an end-of-day target that met it (call when ``done``)."""
        m = np.isfinite(self.plan.end_target_kwh)
        return m & (self.energy_kwh >= np.where(m, self.plan.end_target_kwh, 0.0) - TARGET_TOL_KWH)

    def departure_shortfall_kwh(self) -> np.ndarray:
        """Per EV (n,): kWh below its real target at its departure so far today (0 if met or
        not departed; ev.forecast: declared lets an early leaver leave short)."""
        m = self.departed()
        short = self.plan.departure_target_kwh - np.nan_to_num(self.energy_at_departure_kwh)
        return np.where(m & (short > TARGET_TOL_KWH), short, 0.0)

    def user_satisfaction(self) -> float:
        """Fraction of today's departures so far that met their energy target."""
        m = self.departed()
        return user_satisfaction(self.energy_at_departure_kwh[m], self.plan.departure_target_kwh[m])


@dataclass
class _PooledHold:
    """Pooled firm FR of a FleetDay: the pools, their awards and each pool's current plan."""

    pools: list[np.ndarray]
    award_kw: np.ndarray  # (n_ticks, n_pools): each pool's total R̃'
    home: np.ndarray  # bool (n,)
    n_ticks: int
    margin: float  # firm_reserve.pooled_firm's
    firms: list[FirmReserve | None] = field(default_factory=list)  # each pool's plan
    plans: list[DayPlan | None] = field(default_factory=list)  # the known day it was made on
    replans: int = 0
    planned: bool = False  # shared by a planner that knows the day (``hold_planned``)

    def __post_init__(self) -> None:
        self.firms = [None] * len(self.pools)
        self.plans = [None] * len(self.pools)


def _check_pools(pools: Sequence[np.ndarray], n: int) -> list[np.ndarray]:
    """The pools as sorted int arrays; they must partition the n EVs."""
    out = [np.sort(np.asarray(p, dtype=int)) for p in pools]
    flat = np.concatenate(out) if out else np.zeros(0, dtype=int)
    if flat.size != n or not np.array_equal(np.sort(flat), np.arange(n)):
        raise ValueError(f"firm FR pools must partition the {n} EVs (each in exactly one pool)")
    return out


def _same_from(a: DayPlan, b: DayPlan, t: int) -> bool:
    """Do two plans of the same EVs agree on everything from tick ``t`` on?"""
    return (
        np.array_equal(a.connected[t:], b.connected[t:])
        and np.array_equal(a.travel_energy_kwh[t:], b.travel_energy_kwh[t:])
        and np.array_equal(a.ticks_to_departure[t:], b.ticks_to_departure[t:])
        and np.array_equal(a.pending_target_kwh[t:], b.pending_target_kwh[t:])
    )
