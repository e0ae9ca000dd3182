"""The day of EVs and feeder as one convex program: the common ground of the oracle and ADMM.

Two blocks, both in cvxpy, vectorised over ticks (no Python loop over EVs, ticks or buses):

* :class:`EvBlock`: the EVs of one day with perfect knowledge of their mobility (``DayPlan``),
  limits, the TSO's day-ahead λ^FR and R̃, and κ. Its constraints are the environment's action
  mapping read as a feasible set (``ev_agents.dispatch``: eqs. action, tran_meesc, tran_meesd,
  ev storage soc, the departure guarantee), with charging P^c and discharging P^d as two
  non-negative variables (the usual convex reading of eq. ev storage soc; simultaneous charge and
  discharge wastes energy, which no optimum does while prices are positive). Its value is the FR
  part of eq. reward dso: Σ (λFR·R − κ(R̃ − R))·Δt.
* :class:`FeederBlock`: the DSO's DistFlow OPF of every tick (``dso_node.distflow``, eqs. dso obj …
  pf_dg; the same statement as ``tests/dso_node/distflow_reference.py``) for one case of the
  feeder's uncertain inputs (demand, PV), with the EVs' per-bus P and Q as expressions. Its value
  is the day's DSO cost Σ_t objective_t·Δt (GBP); its balance duals are the P- and Q-LMPs.

``max FR(EV) − Σ_s p_s cost_s`` over both is the welfare of the day. At its optimum the balance
duals price every EV's P and Q so that each EV's own reward, eq. reward dso at those prices, is
maximal over its feasible set (the KKT conditions of the joint program are those of every EV's
problem at the LMPs and of the DSO's OPF at the EVs' injections): the price-taking equilibrium,
which the DSO's per-tick OPF reproduces when the EVs execute it.

Exactness. The environment re-solves a tick whose SOC relaxation is inexact with the losses
surcharged by w = 2 max(|λ^T|, tb) (``DistFlowModel``, "Exactness re-solve"); that happens when
λ^T < 0 makes burning energy in the wires pay. The feeder block surcharges the losses of exactly
the ticks where some branch's losses would earn money (:func:`loss_surcharge_gbp_per_kwh`) by the
same w, so its optimum stays a power flow.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from dso_node.distflow import DistFlowModel
from ev_agents.day_program import dispatch_constraints
from tsodso_core.clock import TICK_H
from tsodso_core.fleet import DayPlan, EvLimits

from .clarabel_solver import CLARABEL_SOLVER

THROUGHPUT_TIEBREAK_GBP_PER_KWH = 1e-4  # the DSO's loss tie-break: ≪ prices, ≫ solver tolerance


# ------------------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class EvDay:
    """What the EVs of one day are (perfect knowledge): arrays over ticks are (T, n)."""

    limits: EvLimits
    plan: DayPlan
    fr_scheduled_kw: np.ndarray  # R̃ (T, n), kW per vehicle
    fr_price_gbp_per_kw_h: np.ndarray  # λ^FR (T,)
    kappa_gbp_per_kw_h: float
    bus_index: np.ndarray  # (n,) feeder bus index of each EV
    n_ticks: int
    #: R̂ (T, n) of firm FR (``ev_agents.firm_reserve``): the reserve every EV must hold; None
    #: when FR is priced (the paper's reward: any R in [0, R̃])
    fr_firm_kw: np.ndarray | None = None
    #: the program's first tick (a re-plan of the rest of the day: admm-mpc); 0 = the day
    start_tick: int = 0
    #: (n,) energy at ``start_tick`` (None: ``plan.e_init_kwh``, the start of the day)
    energy_kwh: np.ndarray | None = None
    #: price of trip energy a battery cannot give (an EV that left short, ev.forecast:
    #: declared), GBP/kWh; None: no such energy (every trip is driven on the battery)
    stranded_gbp_per_kwh: float | None = None
    #: pooled firm FR (``ev.firm_pool: host``): the pool of each EV (n,) and each pool's award
    #: (T, n_pools), kW, which its EVs hold together (instead of R̂ per EV); None: per EV
    fr_pool_of: np.ndarray | None = None
    fr_pool_award_kw: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.limits.n

    @property
    def horizon(self) -> int:
        """Ticks the program covers: ``start_tick`` .. ``n_ticks`` − 1."""
        return self.n_ticks - self.start_tick

    def select(self, idx: np.ndarray | Sequence[int]) -> EvDay:
        """The same day for a subset of the EVs (one charging-station group)."""
        idx = np.asarray(idx, dtype=int)
        return EvDay(
            self.limits.select(idx),
            self.plan.select(idx),
            self.fr_scheduled_kw[:, idx],
            self.fr_price_gbp_per_kw_h,
            self.kappa_gbp_per_kw_h,
            self.bus_index[idx],
            self.n_ticks,
            None if self.fr_firm_kw is None else self.fr_firm_kw[:, idx],
            self.start_tick,
            None if self.energy_kwh is None else self.energy_kwh[idx],
            self.stranded_gbp_per_kwh,
            None if self.fr_pool_of is None else self.fr_pool_of[idx],
            self.fr_pool_award_kw,
        )


@dataclass(frozen=True)
class GridCase:
    """One case of the feeder's uncertain inputs over the day, with its probability."""

    load_p_kw: np.ndarray  # (T, n_bus), demand +
    load_q_kvar: np.ndarray  # (T, n_bus)
    pv_avail_kw: np.ndarray  # (T, n_pv)
    probability: float = 1.0
    label: str = ""


@dataclass(frozen=True)
class GridDay:
    """The DSO's side of a day: its OPF model, λ^T per tick and the cases to plan against."""

    model: DistFlowModel
    price_gbp_per_kwh: np.ndarray  # λ^T (T,)
    cases: tuple[GridCase, ...]

    def __post_init__(self) -> None:
        p = np.array([c.probability for c in self.cases])
        if not self.cases or (p < 0).any() or abs(p.sum() - 1.0) > 1e-9:
            raise ValueError(f"GridDay needs cases with probabilities >= 0 summing to 1, got {p}")

    def window(self, start_tick: int) -> GridDay:
        """The same day from ``start_tick`` on (a re-plan of the rest of the day)."""
        sl = slice(start_tick, len(self.price_gbp_per_kwh))
        cases = tuple(
            GridCase(c.load_p_kw[sl], c.load_q_kvar[sl], c.pv_avail_kw[sl], c.probability, c.label)
            for c in self.cases
        )
        return GridDay(self.model, self.price_gbp_per_kwh[sl], cases)


@dataclass(frozen=True)
class Schedule:
    """Set-points of every EV and tick, (T, n) kW / kvar per vehicle (eq. action's P, Q, R)."""

    p_kw: np.ndarray  # > 0 charging
    q_kvar: np.ndarray  # > 0 injected
    fr_kw: np.ndarray  # upward reserve held

    def select(self, idx: np.ndarray | Sequence[int]) -> Schedule:
        idx = np.asarray(idx, dtype=int)
        return Schedule(self.p_kw[:, idx], self.q_kvar[:, idx], self.fr_kw[:, idx])

    @staticmethod
    def merge(parts: Sequence[tuple[np.ndarray, Schedule]], n: int) -> Schedule:
        """One schedule of n EVs from (indices, schedule) parts covering them."""
        t = parts[0][1].p_kw.shape[0]
        out = [np.zeros((t, n)) for _ in range(3)]
        for idx, s in parts:
            for arr, part in zip(out, (s.p_kw, s.q_kvar, s.fr_kw), strict=True):
                arr[:, idx] = part
        return Schedule(*out)


# ------------------------------------------------------------------------------- EVs
class EvBlock:
    """The EVs' variables, constraints and FR value over one day (module docstring).

    The bounds of ``map_actions`` (``ev_agents.day_program.dispatch_constraints``: power,
    energy-backed reserve, eq. ev storage soc, the departure guarantee) with R ≤ R̃·A, plus
    ‖(P^c − P^d, Q)‖ ≤ S̄·A (A = plugged in); with firm FR (``EvDay.fr_firm_kw``) also R ≤ R̂;
    with pooled firm FR (``EvDay.fr_pool_award_kw``) R ≤ 2P̄·A per EV and Σ R ≤ the award per
    pool and tick instead of R ≤ R̃·A (a pool's EVs may hold one another's share). A block
    must hold whole pools (an ADMM group of a station is one).

    ``supported`` (default): P^c, P^d, Q are variables only where the EV is plugged in, R only
    where its cap is positive, the stranded energy only on trip ticks (:func:`supported_variable`),
    and the bounds and cone are stated there only: the same program with an interior.
    ``supported=False`` puts a variable on every tick and EV (the statement before 2026-12-25,
    kept as the reference of ``tests/tsodso_baselines/test_supported_program.py`` and
    ``benchmarks/oracle_day.py``).
    """

    def __init__(self, ev: EvDay, supported: bool = True) -> None:
        T, n, t0 = ev.horizon, ev.n, ev.start_tick
        window = slice(t0, ev.n_ticks)
        lim, plan = ev.limits, ev.plan
        a = plan.connected[window].astype(float)
        smax = lim.s_max_kva
        dt = TICK_H
        self.ev = ev
        plugged = plan.connected[window].astype(bool)
        r_sched = ev.fr_scheduled_kw[window] * a
        pooled = ev.fr_pool_award_kw is not None and ev.fr_pool_of is not None
        r_cap = 2.0 * lim.p_max_kw[None, :] * a if pooled else r_sched
        if ev.fr_firm_kw is not None:  # firm FR: hold up to R̂; R's price makes it all it can
            # Not R = R̂: R̂ is planned on the declared session, and an EV that arrives later or
            # stays longer than declared may not hold all of it (2016-12-04 under declared: one
            # EV made the oracle's day infeasible). The environment's mapping holds
            # min(R̂, P_ceil − P_floor) too.
            r_cap = np.minimum(r_cap, np.minimum(ev.fr_firm_kw[window] * a, r_sched))
        var = supported_variable if supported else _dense_variable
        self.pc = var(plugged, nonneg=True)
        self.pd = var(plugged, nonneg=True)
        self.q = var(plugged)
        self.r = var(r_cap > 0, nonneg=True)
        self.e = cp.Variable((T + 1, n))
        p = self.pc - self.pd
        energy = plan.e_init_kwh if ev.energy_kwh is None else ev.energy_kwh
        trips = plan.travel_energy_kwh[window] > 0
        self.stranded = None if ev.stranded_gbp_per_kwh is None else var(trips, nonneg=True)
        cons, departures = dispatch_constraints(
            self.pc,
            self.pd,
            self.r,
            self.e,
            lim,
            plan,
            r_cap,
            t0,
            energy,
            dt,
            self.stranded,
            supported=supported,
        )
        if pooled:
            award = np.asarray(ev.fr_pool_award_kw, dtype=float)[window]
            for k in np.unique(ev.fr_pool_of):
                cols = np.flatnonzero(ev.fr_pool_of == k)
                ticks = np.flatnonzero((r_cap[:, cols] > 0).any(axis=1))
                if ticks.size:
                    cons.append(cp.sum(self.r[ticks][:, cols], axis=1) <= award[ticks, k])
        on = np.flatnonzero(plugged.ravel()) if supported else np.arange(T * n)
        if on.size:
            cons.append(
                cp.SOC(
                    (smax[None, :] * a).ravel()[on],
                    cp.vstack([cp.vec(p, order="C")[on], cp.vec(self.q, order="C")[on]]),
                    axis=0,
                )
            )
        cons += departures
        self.constraints = cons
        lfr = ev.fr_price_gbp_per_kw_h[window, None]
        kappa = ev.kappa_gbp_per_kw_h
        #: Σ (λFR·R − κ(R̃ − R))·Δt, GBP over EVs and ticks (eq. reward dso, its FR part); R̃
        #: scheduled while an EV is away is due too (``ev_agents.dispatch``), a constant here
        self.fr_value_gbp = dt * cp.sum(cp.multiply(lfr + kappa, self.r)) - dt * kappa * float(
            ev.fr_scheduled_kw[window].sum()
        )
        #: what the EVs maximise: the FR value less a tiny price on throughput, so that a net P
        #: is never split into simultaneous charge and discharge (which wastes energy, costs
        #: nothing when λ^T = 0, and would leave the program's E below what the EVs then have)
        self.value_gbp = self.fr_value_gbp - THROUGHPUT_TIEBREAK_GBP_PER_KWH * dt * cp.sum(
            self.pc + self.pd
        )
        if self.stranded is not None:
            self.value_gbp = self.value_gbp - ev.stranded_gbp_per_kwh * cp.sum(self.stranded)
        self.p_kw = p

    def bus_injections(self, n_bus: int) -> tuple[Any, Any]:
        """(P per bus (T, n_bus) kW charging, Q per bus kvar injected) as expressions."""
        c = incidence(self.ev.bus_index, n_bus).T
        return self.p_kw @ c, self.q @ c

    def station_injections(self, groups: Sequence[np.ndarray]) -> tuple[Any, Any]:
        """(P, Q) summed per group of EV indices: (T, G) expressions."""
        c = np.zeros((self.ev.n, len(groups)))
        for g, idx in enumerate(groups):
            c[np.asarray(idx, dtype=int), g] = 1.0
        return self.p_kw @ c, self.q @ c

    def schedule(self) -> Schedule:
        """The solved set-points from ``start_tick`` (call after the problem is solved)."""
        a = self.ev.plan.connected[self.ev.start_tick : self.ev.n_ticks]
        p = np.where(a, self.pc.value - self.pd.value, 0.0)
        q = np.where(a, self.q.value, 0.0)
        r = np.where(a, np.maximum(self.r.value, 0.0), 0.0)
        return Schedule(p, q, r)


def supported_variable(support: np.ndarray, nonneg: bool = False) -> Any:
    """A (T, n) expression that is a variable on the True entries of ``support`` and 0 elsewhere.

    The EVs' P^c, P^d, Q and R are zero by the dispatch physics wherever an EV is away (and R
    where R̃ is 0): a variable there, held by 0 ≤ x ≤ 0 or a cone ‖(P, Q)‖ ≤ 0, gives the
    program no interior. Clarabel then creeps to the optimum in short steps: the 69-bus oracle
    day at 500 EVs took 93 iterations and 435 s, the same program over the supported entries 75
    iterations and 27 s (``benchmarks/oracle_day.py``, quiet cores).
    """
    t, n = support.shape
    on = np.flatnonzero(support.ravel())
    if not on.size:
        return cp.Constant(np.zeros((t, n)))
    v = cp.Variable(on.size, nonneg=nonneg)
    scatter = sp.csc_matrix((np.ones(on.size), (on, np.arange(on.size))), shape=(t * n, on.size))
    return cp.reshape(scatter @ v, (t, n), order="C")


def _dense_variable(support: np.ndarray, nonneg: bool = False) -> cp.Variable:
    """A variable on every entry of ``support``'s shape (``EvBlock(supported=False)``)."""
    return cp.Variable(support.shape, nonneg=nonneg)


# ------------------------------------------------------------------------------- feeder
def loss_surcharge_gbp_per_kwh(
    price_gbp_per_kwh: np.ndarray, tiebreak: float, r_pu: np.ndarray, x_pu: np.ndarray, eps: float
) -> np.ndarray:
    """w per tick: 2 max(|λ^T|, tb) on the ticks where some branch's losses earn money, i.e.
    (λ^T + tb) r + λ^T ε^gd x < 0 (the objective then falls with l and the relaxation burns
    energy; the environment's first re-solve uses this w), else 0."""
    lam = np.asarray(price_gbp_per_kwh, dtype=float)
    pays = ((lam[:, None] + tiebreak) * r_pu[None, :] + lam[:, None] * eps * x_pu[None, :]) < 0
    return np.where(pays.any(axis=1), 2.0 * np.maximum(np.abs(lam), tiebreak), 0.0)


class FeederBlock:
    """The DistFlow OPF of every tick of one :class:`GridCase` (eqs. dso obj … pf_dg).

    ``ev_p_kw`` and ``ev_q_kvar`` are (T, n_bus) expressions or arrays of the EVs' per-bus
    charging P and injected Q. All grid quantities are in p.u. of S_base as in
    ``DistFlowModel``; ``cost_gbp`` is Σ_t objective_t·Δt (purchase at λ^T, DG, slack
    penalties, loss tie-break and surcharge).
    """

    def __init__(
        self,
        model: DistFlowModel,
        price_gbp_per_kwh: np.ndarray,
        case: GridCase,
        ev_p_kw: Any,
        ev_q_kvar: Any,
    ) -> None:
        f, s = model.feeder, model.settings
        T = len(price_gbp_per_kwh)
        n, m = f.n_bus, f.n_branch
        g, k = len(model.dg_units), len(model.pv_units)
        sb = f.base_kva
        r, x = f.r_pu, f.x_pu
        fr, to = f.branch_from, f.branch_to
        a_out = incidence(fr, n)  # (n, m): 1 where the branch leaves the bus
        a_in = incidence(to, n)
        root = np.zeros(n)
        root[f.root] = 1.0
        c_dg = incidence(model.dg_bus_idx, n) if g else np.zeros((n, 0))
        c_pv = incidence(model.pv_bus_idx, n) if k else np.zeros((n, 0))
        self.pg, self.qg = cp.Variable(T), cp.Variable(T)
        P, Q = cp.Variable((T, m)), cp.Variable((T, m))
        ell = cp.Variable((T, m), nonneg=True)
        nu = cp.Variable((T, n))
        sv, sa = cp.Variable((T, n), nonneg=True), cp.Variable((T, m), nonneg=True)
        self.P, self.Q, self.l, self.nu = P, Q, ell, nu
        demand_p = case.load_p_kw[:T] / sb + ev_p_kw / sb
        demand_q = case.load_q_kvar[:T] / sb - ev_q_kvar / sb
        supply_p = cp.reshape(self.pg, (T, 1), order="C") @ root[None, :]
        supply_q = cp.reshape(self.qg, (T, 1), order="C") @ root[None, :]
        supply_p = supply_p + (P - cp.multiply(ell, r[None, :])) @ a_in.T - P @ a_out.T
        supply_q = supply_q + (Q - cp.multiply(ell, x[None, :])) @ a_in.T - Q @ a_out.T
        cons: list[Any] = []
        dg_cost: Any = 0.0
        if g:
            pdg, qdg, tdg = cp.Variable((T, g)), cp.Variable((T, g)), cp.Variable((T, g))
            supply_p = supply_p + pdg @ c_dg.T
            supply_q = supply_q + qdg @ c_dg.T
            pmin = np.array([u.p_min_kw for u in model.dg_units]) / sb
            pmax = np.array([u.p_max_kw for u in model.dg_units]) / sb
            smax = np.array([u.s_max_kva for u in model.dg_units]) / sb
            tan = np.array([u.tan_phi for u in model.dg_units])
            cp_ = np.array([u.cost_p_gbp_per_kwh for u in model.dg_units])
            cq_ = np.array([u.cost_q_gbp_per_kvarh for u in model.dg_units])
            cons += [
                pdg >= pmin[None, :],
                pdg <= pmax[None, :],
                tdg >= qdg,
                tdg >= -qdg,
                tdg <= cp.multiply(pdg, tan[None, :]),
                cp.SOC(
                    cp.vec(np.broadcast_to(smax, (T, g)), order="C"),
                    cp.vstack([cp.vec(pdg, order="C"), cp.vec(qdg, order="C")]),
                    axis=0,
                ),
            ]
            dg_cost = sb * (cp.sum(pdg @ cp_) + cp.sum(tdg @ cq_))
        if k:
            ppv, qpv = cp.Variable((T, k), nonneg=True), cp.Variable((T, k))
            supply_p = supply_p + ppv @ c_pv.T
            supply_q = supply_q + qpv @ c_pv.T
            kva = np.array([u.inverter_kva for u in model.pv_units]) / sb
            cons += [
                ppv <= case.pv_avail_kw[:T] / sb,
                cp.SOC(
                    cp.vec(np.broadcast_to(kva, (T, k)), order="C"),
                    cp.vstack([cp.vec(ppv, order="C"), cp.vec(qpv, order="C")]),
                    axis=0,
                ),
            ]
        self.pbal = supply_p == demand_p
        self.qbal = supply_q == demand_q
        nu_fr = nu[:, fr]
        cons += [
            self.pbal,
            self.qbal,
            nu[:, to]
            == nu_fr
            - 2 * (cp.multiply(P, r[None, :]) + cp.multiply(Q, x[None, :]))
            + cp.multiply(ell, (r**2 + x**2)[None, :]),
            nu[:, f.root] == s.v_root_pu**2,
            nu <= s.v_max_pu**2 + sv,
            nu >= s.v_min_pu**2 - sv,
            ell <= cp.multiply(1 + sa, (f.ampacity_pu**2)[None, :]),
            cp.SOC(
                cp.vec(ell + nu_fr, order="C"),
                cp.vstack(
                    [
                        cp.vec(2 * P, order="C"),
                        cp.vec(2 * Q, order="C"),
                        cp.vec(ell - nu_fr, order="C"),
                    ]
                ),
                axis=0,
            ),
        ]
        self.constraints = cons
        lam = np.asarray(price_gbp_per_kwh, dtype=float)
        w = loss_surcharge_gbp_per_kwh(lam, s.loss_tiebreak_gbp_per_kwh, r, x, s.epsilon_gd)
        per_h = (
            dg_cost
            + sb * (lam @ self.pg + s.epsilon_gd * (lam @ self.qg))
            + s.voltage_slack_cost_gbp_per_h * cp.sum(sv)
            + s.ampacity_slack_cost_gbp_per_h * cp.sum(sa)
            + s.loss_tiebreak_gbp_per_kwh * sb * cp.sum(ell @ r)
            + sb * (w @ (ell @ (r + s.epsilon_gd * x)))
        )
        #: the day's DSO objective in GBP (its objective per hour times Δt, summed over ticks)
        self.cost_gbp = TICK_H * per_h
        self.sb_kw = sb

    def lmps(self, probability: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """(P-LMP GBP/kWh, Q-LMP GBP/kvarh), (T, n_bus), from the balance duals of a solve in
        which this case's cost carried weight ``probability`` and the day's cost is in GBP (Δt
        per tick): −y/(S_base Δt p), the sign of ``tests/dso_node/distflow_reference.py``."""
        scale = self.sb_kw * TICK_H * probability
        return -self.pbal.dual_value / scale, -self.qbal.dual_value / scale


def incidence(bus_of: np.ndarray, n_bus: int) -> np.ndarray:
    """(n_bus, len(bus_of)) 0/1 matrix with a 1 at (bus_of[j], j)."""
    c = np.zeros((n_bus, len(bus_of)))
    c[np.asarray(bus_of, dtype=int), np.arange(len(bus_of))] = 1.0
    return c


def solve(problem: cp.Problem, tol: float = 1e-7) -> float:
    """Solve with Clarabel; the wall seconds. Raises when no optimum was reached.

    Clarabel is cvxpy's interface with a cheaper first compilation of parametrised programs
    (``clarabel_solver.CLARABEL_SOLVER``: the same data to the bit). A Clarabel failure at the
    tight tolerance (seen on ADMM's proximal programs at large ρ) is retried once at Clarabel's
    default tolerances (1e-8 gap, 1e-8 feasibility, with its own reduced-accuracy fallback), and
    should that stall too, once more with ten times Clarabel's static regularisation (1e-7):
    the oracle's program of 2016-11-01 under ``ev.declarations.presence_min_share`` 0.7 stopped
    on InsufficientProgress at a relative gap of 3e-4 both times, and solves with it. A result
    that needed neither retry is what it was before they existed.
    """
    t0 = time.perf_counter()
    try:
        problem.solve(solver=CLARABEL_SOLVER, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol)
    except cp.error.SolverError:
        try:
            problem.solve(solver=CLARABEL_SOLVER)
        except cp.error.SolverError:
            problem.solve(solver=CLARABEL_SOLVER, static_regularization_constant=1e-7)
    if problem.status not in ("optimal", "optimal_inaccurate"):
        raise RuntimeError(f"the day's program ended {problem.status!r} (Clarabel)")
    return time.perf_counter() - t0
