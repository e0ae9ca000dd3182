"""Stage 1: day-ahead frequency-constrained unit commitment (FC-UC) and its pricing.

Paper Sec. III.A: minimise generation cost (eq. tso obj) subject to nodal balance (eq. energy bal),
unit limits (eq. gen energy range), ramps (eq. gen ramp range), the EV aggregator's capacity
(eq. cs power), line and angle limits (eqs. power flow range, voltage range), the EV models
(eqs. ev model charge .. ev storage soc) and the frequency-security constraints (eqs. tso inertia,
tso rocof, tso qss, tso nadir, fr_dg_limit, ev pfr_limit_2). Two solves:

1. the mixed-integer SOCP with SCIP through cvxpy, which fixes the commitment;
2. the convex SOCP with the commitment fixed, solved with Clarabel directly, whose duals give the
   LMPs (eq. energy bal) and the FR price lambda^FR (eq. dual_fr).

Modelling decisions (each documented where it is implemented):

* Nadir (eq. tso nadir) in the form of the cited source (Badesa et al.), not as printed (printed,
  T^gen appears on both sides):  (H/f0 - R_ev T_ev/(4 Df)) R_gen/T_gen >= (P^L - R_ev)^2/(4 Df),
  a rotated second-order cone x*y >= z^2 with x = H/f0 - R_ev T_ev/(4 Df), y = R_gen/T_gen,
  z = (P^L - R_ev)/(2 sqrt(Df)), written as ||(2z, x - y)|| <= x + y.
* No-load and start-up costs, FR capability per unit (fr_max_mw) and start-up/shut-down ramps are
  documented additions beyond eq. tso obj / eq. gen ramp range (standard UC practice).
* Identical units at a site are one integer commitment (clustered UC).
* The binary u^ev of eqs. ev model charge/discharge is dropped; we use their convex hull
  P^c - P^d <= A P bar (P^d <= 0). Simultaneous charge and discharge loses energy (eta < 1) and is
  not optimal at positive prices; it is checked post hoc (``ev_max_simultaneous_kw``).
* Eq. ev pfr_limit_2 as printed lets a disconnected EV hold reserve (P bar + 0 + 0); we use
  R~ <= A P bar + P^c + P^d.
* In the MIP the EVs of each charging-station group are aggregated into one virtual battery
  (summed power limits, summed per-agent energy bounds); the pricing SOCP has every agent exactly,
  so the published per-agent R~ is feasible for every agent under the fixed commitment. Both use
  the compact EV block of _add_ev_block (the same feasible set as the printed model with a third
  fewer columns: measured 0.99 s -> 0.56 s for the pricing SOCP of 120 agents).
"""

from __future__ import annotations

import datetime as dt
import itertools
import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import clarabel
import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from tso_node.case import PERIOD_H, PERIODS_PER_DAY, FrequencySecurity, TsoCase
from tsodso_core.ev_forecast import EvFleetForecast

# --------------------------------------------------------------------------- errors


class SecurityInfeasibleError(ValueError):
    """The day cannot be made frequency-secure / balanced: names the family and first period."""

    def __init__(self, family: str, period: int | None, detail: str) -> None:
        self.family = family
        self.period = period
        where = f" in period {period}" if period is not None else ""
        super().__init__(f"FC-UC infeasible: {family} cannot be met{where}: {detail}")


class EvForecastError(ValueError):
    """The EV forecast is inconsistent (an agent cannot meet its own energy needs)."""


class CommitmentTimeoutError(RuntimeError):
    """SCIP hit its time limit before finding any feasible commitment."""


class SolverError(RuntimeError):
    """A solver failed (numerical trouble); the message carries its status."""


# --------------------------------------------------------------------------- model builder


class _Model:
    """A sparse model: bounds, integrality, linear rows (= and <=) and 3-dim SOC blocks."""

    def __init__(self) -> None:
        self.n = 0
        self._lb: list[np.ndarray] = []
        self._ub: list[np.ndarray] = []
        self._int: list[np.ndarray] = []
        self.c = None  # set by finalize()
        self._c_terms: list[tuple[np.ndarray, np.ndarray]] = []
        self._rows: dict[str, list] = {"eq": [], "le": [], "soc": []}
        self._rhs: dict[str, list] = {"eq": [], "le": [], "soc": []}
        self.m = {"eq": 0, "le": 0, "soc": 0}

    def var(
        self, shape: tuple[int, ...] | int, lb: Any = 0.0, ub: Any = np.inf, integer: bool = False
    ) -> np.ndarray:
        size = int(np.prod(shape))
        idx = np.arange(self.n, self.n + size).reshape(shape)
        self.n += size
        self._lb.append(np.broadcast_to(np.asarray(lb, float), shape).ravel())
        self._ub.append(np.broadcast_to(np.asarray(ub, float), shape).ravel())
        self._int.append(np.full(size, integer))
        return idx

    def cost(self, idx: np.ndarray, coef: Any) -> None:
        idx = np.asarray(idx)
        coef = np.broadcast_to(np.asarray(coef, float), idx.shape)
        self._c_terms.append((idx.ravel(), coef.ravel()))

    def rows(
        self, kind: str, m: int, r: np.ndarray, cols: np.ndarray, vals: np.ndarray, rhs: np.ndarray
    ) -> np.ndarray:
        """Add m rows: sum_k vals*x[cols] (kind 'eq': ==, 'le': <=) rhs; r = local row of each.

        For kind 'soc' the rows are affine s = vals*x + rhs, grouped three by three per cone.
        """
        r, cols = np.asarray(r).ravel(), np.asarray(cols).ravel()
        vals = np.broadcast_to(np.asarray(vals, float), r.shape).ravel()
        start = self.m[kind]
        self._rows[kind].append((r + start, cols, vals))
        self._rhs[kind].append(np.broadcast_to(np.asarray(rhs, float), (m,)).ravel())
        self.m[kind] += m
        return np.arange(start, start + m)

    def finalize(self) -> None:
        self.lb = np.concatenate(self._lb)
        self.ub = np.concatenate(self._ub)
        self.integer = np.concatenate(self._int)
        self.c = np.zeros(self.n)
        for idx, coef in self._c_terms:
            np.add.at(self.c, idx, coef)
        self.A: dict[str, sp.csr_matrix] = {}
        self.b: dict[str, np.ndarray] = {}
        for kind in ("eq", "le", "soc"):
            if self._rows[kind]:
                r = np.concatenate([t[0] for t in self._rows[kind]])
                cc = np.concatenate([t[1] for t in self._rows[kind]])
                v = np.concatenate([t[2] for t in self._rows[kind]])
                self.A[kind] = sp.csr_matrix((v, (r, cc)), shape=(self.m[kind], self.n))
                self.b[kind] = np.concatenate(self._rhs[kind])
            else:
                self.A[kind] = sp.csr_matrix((0, self.n))
                self.b[kind] = np.zeros(0)


# --------------------------------------------------------------------------- EV blocks


@dataclass(frozen=True)
class _EvBlock:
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


def _agent_energy_bounds(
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


def _ev_blocks(
    fc: EvFleetForecast, T: int, aggregate: bool, end_at_least_initial: bool
) -> tuple[_EvBlock, list[list[int]]]:
    pmax, travel, lo, hi = _agent_energy_bounds(fc, T, end_at_least_initial)
    s = fc.cohort_size / 1000.0
    if not aggregate:
        groups = [[i] for i in range(fc.n_agents)]
        return _EvBlock(
            pmax, travel, lo, hi, fc.e_init_kwh.astype(float), fc.efficiency.astype(float), s
        ), groups
    names = sorted(set(fc.station))
    groups = [[i for i, st in enumerate(fc.station) if st == name] for name in names]

    def agg(a: np.ndarray) -> np.ndarray:
        return np.stack([a[..., g].sum(axis=-1) for g in groups], axis=-1)

    eta = np.array([fc.efficiency[g].max() for g in groups])
    return _EvBlock(agg(pmax), agg(travel), agg(lo), agg(hi), agg(fc.e_init_kwh), eta, s), groups


# --------------------------------------------------------------------------- inputs


@dataclass(frozen=True)
class _DayInputs:
    T: int
    demand_mw: np.ndarray  # (T, nb)
    res_mw: np.ndarray  # (T, nr) available
    first_period: int


def _day_inputs(case: TsoCase, fc: EvFleetForecast, day: dt.date, first_period: int) -> _DayInputs:
    if abs(fc.period_h - PERIOD_H) > 1e-12:
        raise ValueError(
            f"EvFleetForecast.period_h is {fc.period_h} h but the transmission profiles are "
            f"{PERIOD_H} h (15 min); build the forecast on 15-min periods"
        )
    T = fc.n_periods
    if not first_period >= 0 or first_period + T > PERIODS_PER_DAY or T < 1:
        raise ValueError(
            f"first_period={first_period} with a {T}-period forecast does not fit in one day of "
            f"{PERIODS_PER_DAY} periods; shorten the forecast or lower first_period"
        )
    sl = slice(first_period, first_period + T)
    return _DayInputs(
        T, case.demand_mw(day)[sl], case.renewable_available_mw(day)[sl], first_period
    )


# --------------------------------------------------------------------------- formulation


@dataclass
class _EvVars:
    """Where the EV block lives in a built model (see _add_ev_block).

    ev_t/ev_j: period and unit of each (t, j) pair with power (A P bar > 0); pc, pd, e: one
    column per pair; rr: one per pair in the 'full' form, empty in the 'compact' form (there R~
    is disaggregated afterwards, see reserve_per_unit_kw).
    """

    form: str
    ev_t: np.ndarray  # (K,)
    ev_j: np.ndarray  # (K,)
    pmax_kw: np.ndarray  # (K,) A P bar of each pair
    pc: np.ndarray  # (K,) P^c, kW per vehicle
    pd: np.ndarray  # (K,) P^d <= 0
    rr: np.ndarray  # (K,) or (0,) R~
    e: np.ndarray  # energy at the end of each period: (K,) compact, (T, J) full
    pev: np.ndarray  # (T,) P^eva, MW (+ = consumption)
    rev: np.ndarray  # (T,) R_ev, MW
    kw_to_mw: float  # kW per vehicle -> MW at TSO scale (cohort_size / 1000)

    def reserve_per_unit_kw(self, x: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """R~ (T, J) per vehicle. Compact form: R_ev,t shared in proportion to each unit's
        headroom A P bar + P^c + P^d (eq. ev pfr_limit_2), so every unit's R~ respects its own
        limit and the units sum to R_ev,t exactly; the optimum does not pin the split down."""
        out = np.zeros(shape)
        if self.form == "full":
            out[self.ev_t, self.ev_j] = np.maximum(x[self.rr], 0.0)
            return out
        head = np.maximum(self.pmax_kw + x[self.pc] + x[self.pd], 0.0)
        out[self.ev_t, self.ev_j] = head
        total = out.sum(axis=1)
        r_ev_mw = np.maximum(x[self.rev], 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(total > 0, r_ev_mw / (total * self.kw_to_mw), 0.0)
        return out * np.minimum(frac, 1.0)[:, None]


@dataclass
class _Index:
    """Where each quantity lives in a built model."""

    y: np.ndarray  # (T, G) commitment counts
    v: np.ndarray  # (T-1, G) start-ups (t >= 1)
    p: np.ndarray  # (T, G)
    r: np.ndarray  # (T, G)
    pres: np.ndarray  # (T, NR)
    theta: np.ndarray  # (T, NB)
    ev: _EvVars
    bal_rows: np.ndarray  # (T, NB) eq rows
    qss_rows: np.ndarray  # (T,) le rows
    soc_rows: np.ndarray  # (T, 3) soc rows
    const_cost_gbp: float = 0.0


def _add_ev_block(m: _Model, ev: _EvBlock, form: str = "compact") -> _EvVars:
    """EV units: eqs. ev model charge/discharge (convex hull), ev pfr_limit_2, ev storage soc.

    Variables exist only for (t, j) pairs with power. Per pair: P^c >= 0, P^d <= 0 with the hull
    P^c - P^d <= A P bar (the binary u^ev dropped), and the energy at the end of the period.
    form='full' is the model as printed, one R~ per pair with R~ <= A P bar + P^c + P^d and the
    energy of every period. form='compact' is the same feasible set in (P^c, P^d, R_ev) with
    fewer columns and rows, for the pricing SOCP's speed:

    * R~ appears only summed in R_ev,t, so its per-pair rows collapse into one row per period,
      R_ev,t <= s sum_j (A P bar + P^c + P^d) = s sum_j A P bar + P^eva_t; every split of R_ev,t
      within the headroom is feasible (reserve_per_unit_kw picks the proportional one);
    * energy is kept only after powered periods: over idle periods it only falls by the
      travel energy, so consecutive powered periods are linked directly;
    * energy bounds implied by the tightened bounds of _agent_energy_bounds are dropped: an
      upper bound that the previous upper bound plus the most charging cannot exceed, and a
      lower bound that the next lower bound minus the most charging already enforces.
    """
    if form not in ("compact", "full"):
        raise ValueError("form must be 'compact' or 'full'")
    T, J = ev.pmax_kw.shape
    dth, s = PERIOD_H, ev.kw_to_mw
    ev_t, ev_j = np.nonzero(ev.pmax_kw > 0)
    if form == "compact":  # per unit in time order: the energy chain is consecutive
        order = np.lexsort((ev_t, ev_j))
        ev_t, ev_j = ev_t[order], ev_j[order]
    K = ev_t.size
    pk = ev.pmax_kw[ev_t, ev_j]
    kk, tk = np.arange(K), np.arange(T)
    # pc <= pk and pd >= -pk are implied by the hull row pc - pd <= pk
    pc = m.var(K, 0.0, np.inf)
    pd = m.var(K, -np.inf, 0.0)
    # fleet totals at TSO scale (MW): P^eva_t and R_ev,t. Linking the units to the system rows
    # through these two variables per period keeps the KKT factorisation sparse.
    pev = m.var(T, -np.inf, np.inf)
    rev = m.var(T, 0.0, np.inf)
    m.rows(
        "eq",
        T,
        np.concatenate([tk, ev_t, ev_t]),
        np.concatenate([pev, pc, pd]),
        np.concatenate([np.ones(T), np.full(2 * K, -s)]),
        0.0,
    )
    m.rows("le", K, np.r_[kk, kk], np.r_[pc, pd], np.r_[np.ones(K), -np.ones(K)], pk)
    eta = ev.eta[ev_j]
    if form == "full":
        rr = m.var(K, 0.0, np.inf)  # rr <= 2 pk is implied by the pfr row
        m.rows("eq", T, np.r_[tk, ev_t], np.r_[rev, rr], np.r_[np.ones(T), np.full(K, -s)], 0.0)
        m.rows(
            "le", K, np.r_[kk, kk, kk], np.r_[rr, pc, pd], np.r_[np.ones(K), -np.ones(2 * K)], pk
        )
        # Energy bounds after a period without power are implied by the bounds before it and
        # the travel (the tightened bounds shift by exactly the travel energy there).
        idle = ev.pmax_kw <= 0
        e = m.var(
            (T, J),
            np.where(idle, -np.inf, ev.e_lo_kwh[1:]),
            np.where(idle, np.inf, ev.e_hi_kwh[1:]),
        )
        # eq. ev storage soc: E_{t+1} = E_t + (eta pc + pd/eta) dt - travel_t
        rows_e = np.arange(T * J).reshape(T, J)
        er, ec, ev_ = [rows_e.ravel()], [e.ravel()], [np.ones(T * J)]
        if T > 1:
            er.append(rows_e[1:].ravel())
            ec.append(e[:-1].ravel())
            ev_.append(-np.ones((T - 1) * J))
        er += [rows_e[ev_t, ev_j], rows_e[ev_t, ev_j]]
        ec += [pc, pd]
        ev_ += [-eta * dth, -dth / eta]
        rhs_e = -ev.travel_kwh.copy()
        rhs_e[0] += ev.e_init_kwh
        m.rows(
            "eq", T * J, np.concatenate(er), np.concatenate(ec), np.concatenate(ev_), rhs_e.ravel()
        )
        return _EvVars(form, ev_t, ev_j, pk, pc, pd, rr, e, pev, rev, s)

    # eq. ev pfr_limit_2 summed over the units, with s sum_j (pc + pd) = P^eva_t:
    # R_ev,t - P^eva_t <= s sum_j A P bar (one short row per period keeps the KKT factor sparse)
    m.rows(
        "le",
        T,
        np.r_[tk, tk],
        np.r_[rev, pev],
        np.r_[np.ones(T), -np.ones(T)],
        s * np.bincount(ev_t, weights=pk, minlength=T),
    )
    # energy chain over powered pairs: E_k - E_prev(k) - (eta pc + pd/eta) dt = -travel since
    # the end of prev(k) (the unit's first pair starts from E_init)
    first = np.ones(K, bool)  # the unit's first powered pair
    first[1:] = ev_j[1:] != ev_j[:-1]
    cum = np.vstack([np.zeros((1, J)), np.cumsum(ev.travel_kwh, axis=0)])  # (T+1, J)
    prev_t = np.where(first, -1, np.roll(ev_t, 1))
    travel = cum[ev_t + 1, ev_j] - cum[prev_t + 1, ev_j]
    lo, hi = ev.e_lo_kwh[ev_t + 1, ev_j], ev.e_hi_kwh[ev_t + 1, ev_j]
    gain = eta * pk * dth - travel  # the most the energy can rise from prev(k) to k
    hi_prev = np.where(first, ev.e_init_kwh[ev_j], np.roll(hi, 1))
    tol = 1e-9 * np.maximum(1.0, np.abs(hi))
    keep_hi = ~(hi_prev + gain <= hi + tol)  # by forward induction from E_init
    last = np.roll(first, -1)  # the unit's last powered pair (next one starts another unit)
    # np.roll wraps at the ends; those values only meet 'first' / 'last' pairs, which ignore them
    keep_lo = last | ~(lo <= np.roll(lo, -1) - np.roll(gain, -1) + tol)  # backward induction
    e = m.var(K, np.where(keep_lo, lo, -np.inf), np.where(keep_hi, hi, np.inf))
    prev_k = np.flatnonzero(~first)
    m.rows(
        "eq",
        K,
        np.r_[kk, prev_k, kk, kk],
        np.r_[e, e[prev_k - 1], pc, pd],
        np.r_[np.ones(K), -np.ones(prev_k.size), -eta * dth, -dth / eta],
        np.where(first, ev.e_init_kwh[ev_j], 0.0) - travel,
    )
    return _EvVars(form, ev_t, ev_j, pk, pc, pd, np.zeros(0, int), e, pev, rev, s)


def _build(
    case: TsoCase,
    inp: _DayInputs,
    ev: _EvBlock,
    commitment: np.ndarray | None = None,
    extra_demand_mw: np.ndarray | None = None,
    extra_ev_reserve_mw: np.ndarray | None = None,
    nadir: str = "soc",
    commitment_block: int = 1,
    ev_form: str = "compact",
) -> tuple[_Model, _Index]:
    """Formulate eqs. tso obj .. ev pfr_limit_2 for T periods (see module docstring).

    nadir='soc': the exact rotated cone; nadir='cuts': its inner polyhedral approximation
    (_nadir_cut_grid) for the MIP. commitment_block: periods per commitment decision (4 = units
    start and stop on the hour of the day; dispatch and reserve stay per 15 min). ev_form: see
    _add_ev_block ('full' is the reference the tests compare 'compact' with).
    """
    T, dth = inp.T, PERIOD_H
    units, fr = case.units, case.frequency
    G, NB, NR = len(units), len(case.bus_numbers), len(case.renewables)
    m = _Model()
    cnt = np.array([g.count for g in units], float)
    pmax = np.array([g.p_max_mw for g in units])
    pmin = np.array([g.p_min_mw for g in units])
    if commitment is None:
        blk = (inp.first_period + np.arange(T)) // commitment_block
        nblk = blk[-1] - blk[0] + 1
        y = m.var((nblk, G), 0.0, cnt[None, :], integer=True)[blk - blk[0]]
    else:
        y = m.var((T, G), commitment, commitment)
    v = m.var((max(T - 1, 0), G), 0.0, cnt[None, :])
    w = m.var((max(T - 1, 0), G), 0.0, cnt[None, :])
    p = m.var((T, G), 0.0, (cnt * pmax)[None, :])
    r = m.var((T, G), 0.0, (cnt * np.array([g.fr_max_mw for g in units]))[None, :])
    pres = m.var((T, NR), 0.0, inp.res_mw)
    slack = case.bus_index(case.slack_bus)
    th_lb = np.full((T, NB), -np.inf)
    th_ub = np.full((T, NB), np.inf)
    th_lb[:, slack] = th_ub[:, slack] = 0.0
    theta = m.var((T, NB), th_lb, th_ub)
    tk = np.arange(T)
    evx = _add_ev_block(m, ev, ev_form)
    pev, rev = evx.pev, evx.rev

    # objective (eq. tso obj + no-load and start-up costs), GBP
    mc = np.array([g.marginal_cost_gbp_per_mwh for g in units])
    m.cost(p, np.broadcast_to(mc * dth, (T, G)))
    m.cost(y, np.broadcast_to(np.array([g.no_load_cost_gbp_per_h for g in units]) * dth, (T, G)))
    if T > 1:
        m.cost(v, np.broadcast_to(np.array([g.start_up_cost_gbp for g in units]), (T - 1, G)))

    # eq. gen energy range and eq. fr_dg_limit: Pmin y <= p, p + r <= Pmax y, r <= fr_max y
    tt = np.arange(T * G)
    frmax = np.array([g.fr_max_mw for g in units])
    ones = np.ones(T * G)
    m.rows(
        "le",
        T * G,
        np.concatenate([tt, tt]),
        np.concatenate([p.ravel(), y.ravel()]),
        np.concatenate([-ones, np.tile(pmin, T)]),
        0.0,
    )
    m.rows(
        "le",
        T * G,
        np.concatenate([tt, tt, tt]),
        np.concatenate([p.ravel(), r.ravel(), y.ravel()]),
        np.concatenate([ones, ones, -np.tile(pmax, T)]),
        0.0,
    )
    m.rows(
        "le",
        T * G,
        np.concatenate([tt, tt]),
        np.concatenate([r.ravel(), y.ravel()]),
        np.concatenate([ones, -np.tile(frmax, T)]),
        0.0,
    )

    # eq. gen ramp range (clustered, with start-up/shut-down ramps SU = SD = max(Pmin, ramp)):
    #   p_t - p_{t-1} <= RU y_{t-1} + SU v_t ;  p_{t-1} - p_t <= RD y_t + SD w_t ;
    #   v_t - w_t = y_t - y_{t-1}. The first period's state is free (no initial condition).
    if T > 1:
        ru = np.array([g.ramp_mw_per_period for g in units])
        su = np.array([g.start_up_ramp_mw for g in units])
        n = (T - 1) * G
        k = np.arange(n)
        rows3 = np.concatenate([k, k, k, k])
        m.rows(
            "le",
            n,
            rows3,
            np.concatenate([p[1:].ravel(), p[:-1].ravel(), y[:-1].ravel(), v.ravel()]),
            np.concatenate([np.ones(n), -np.ones(n), -np.tile(ru, T - 1), -np.tile(su, T - 1)]),
            0.0,
        )
        m.rows(
            "le",
            n,
            rows3,
            np.concatenate([p[:-1].ravel(), p[1:].ravel(), y[1:].ravel(), w.ravel()]),
            np.concatenate([np.ones(n), -np.ones(n), -np.tile(ru, T - 1), -np.tile(su, T - 1)]),
            0.0,
        )
        m.rows(
            "eq",
            n,
            np.concatenate([k, k, k, k]),
            np.concatenate([v.ravel(), w.ravel(), y[1:].ravel(), y[:-1].ravel()]),
            np.concatenate([np.ones(n), -np.ones(n), -np.ones(n), np.ones(n)]),
            0.0,
        )

    # eq. energy bal (nodal, DC): gen + RES - EV aggregator - injections(theta) = demand
    base = case.base_mva
    bi = np.array([case.bus_index(b.from_bus) for b in case.branches])
    bj = np.array([case.bus_index(b.to_bus) for b in case.branches])
    bsus = np.array([base / b.x_pu for b in case.branches])  # MW per rad
    L = len(case.branches)
    dem = inp.demand_mw.copy()
    if extra_demand_mw is not None:
        dem = dem + extra_demand_mw
    ev_bus = case.bus_index(case.ev_bus)
    gbus = np.array([case.bus_index(g.bus) for g in units], int)
    rbus = np.array([case.bus_index(q.bus) for q in case.renewables], int)
    tgen = np.repeat(np.arange(T), G)
    tres = np.repeat(np.arange(T), NR)
    r_ = np.concatenate([tgen * NB + np.tile(gbus, T), tres * NB + np.tile(rbus, T)])
    c_ = np.concatenate([p.ravel(), pres.ravel()])
    v_ = np.ones(r_.size)
    # flows: line l leaves bi (−flow) and enters bj (+flow): inj_bi = sum bsus (th_i - th_j)
    tl = np.repeat(np.arange(T), L)
    li = np.tile(np.arange(L), T)
    fr_rows = np.concatenate(
        [tl * NB + bi[li], tl * NB + bi[li], tl * NB + bj[li], tl * NB + bj[li]]
    )
    fr_cols = np.concatenate(
        [theta[tl, bi[li]], theta[tl, bj[li]], theta[tl, bj[li]], theta[tl, bi[li]]]
    )
    fr_vals = np.concatenate([-bsus[li], bsus[li], -bsus[li], bsus[li]])
    bal = m.rows(
        "eq",
        T * NB,
        np.concatenate([r_, fr_rows, tk * NB + ev_bus]),
        np.concatenate([c_, fr_cols, pev]),
        np.concatenate([v_, fr_vals, -np.ones(T)]),
        dem.ravel(),
    ).reshape(T, NB)

    # eq. power flow range and eq. voltage range (angle difference across each line)
    rating = np.array([b.rating_mw for b in case.branches])
    n = T * L
    k = np.arange(n)
    for sign in (1.0, -1.0):
        m.rows(
            "le",
            n,
            np.concatenate([k, k]),
            np.concatenate([theta[tl, bi[li]], theta[tl, bj[li]]]),
            np.concatenate([sign * bsus[li], -sign * bsus[li]]),
            rating[li],
        )
        m.rows(
            "le",
            n,
            np.concatenate([k, k]),
            np.concatenate([theta[tl, bi[li]], theta[tl, bj[li]]]),
            np.concatenate([np.full(n, sign), np.full(n, -sign)]),
            case.angle_limit_rad,
        )

    # eq. cs power: -P bar^eva <= P^eva_t <= P bar^eva
    for sign in (1.0, -1.0):
        m.rows("le", T, tk, pev, sign, case.ev_p_max_mw)

    # frequency security. H_t = sum H_g Pmax_g y_g - H^L P^L (eq. tso inertia)
    hp = np.array([g.inertia_s * g.p_max_mw for g in units])
    h_off = fr.lost_unit_inertia_s * fr.largest_loss_mw
    tg = np.repeat(np.arange(T), G)
    gg = np.tile(np.arange(G), T)
    # eq. tso rocof: P^L f0 / (2 H_t) <= RoCoF bar  <=>  H_t >= P^L f0 / (2 RoCoF bar)
    m.rows("le", T, tg, y[tg, gg], -hp[gg], -(fr.min_inertia_mws + h_off))
    e_mw = np.zeros(T) if extra_ev_reserve_mw is None else np.asarray(extra_ev_reserve_mw, float)
    # eq. tso qss: sum R_gen + R_ev + e >= P^L
    qss = m.rows(
        "le",
        T,
        np.concatenate([tg, tk]),
        np.concatenate([r[tg, gg], rev]),
        np.concatenate([-np.ones(T * G), -np.ones(T)]),
        -fr.largest_loss_mw + e_mw,
    )
    # eq. tso nadir (cited form) as ||(2z, x - y)|| <= x + y, rows [x+y, 2z, x-y] per period
    cev = fr.t_ev_s / (4.0 * fr.max_deviation_hz)
    sq = math.sqrt(fr.max_deviation_hz)
    x_const = -h_off / fr.f0_hz - cev * e_mw
    z2_const = (fr.largest_loss_mw - e_mw) / sq  # 2z = (P^L - R_ev - e)/sqrt(Df)
    soc_r, soc_c, soc_v = [], [], []
    for row, sy in ((0, 1.0), (2, -1.0)):  # x + y and x - y
        soc_r += [3 * tg + row, 3 * tg + row, 3 * tk + row]
        soc_c += [y[tg, gg], r[tg, gg], rev]
        soc_v += [hp[gg] / fr.f0_hz, np.full(T * G, sy / fr.t_gen_s), np.full(T, -cev)]
    soc_r.append(3 * tk + 1)
    soc_c.append(rev)
    soc_v.append(np.full(T, -1.0 / sq))
    consts = np.stack([x_const, z2_const, x_const], axis=1).ravel()
    if nadir == "soc":
        soc = m.rows(
            "soc",
            3 * T,
            np.concatenate(soc_r),
            np.concatenate(soc_c),
            np.concatenate(soc_v),
            consts,
        ).reshape(T, 3)
    else:
        soc = np.zeros((T, 3), int)
        rho, eps = _nadir_cut_grid(case, ev)
        # x/rho + rho*y >= 2 (1 + eps) z  with  x = hp.y/f0 - cev rev + x0, y = sum r / T_gen,
        # 2z = (P^L - rev - e)/sqrt(Df); as rows: -(x/rho + rho y) + (1+eps) 2z <= 0
        nk = rho.size
        tkk = np.repeat(tk, nk)
        kr = np.tile(np.arange(nk), T)
        rows_x = np.arange(T * nk).reshape(T, nk)
        tg_r = np.repeat(np.arange(T * G), nk)  # (t, g) pairs repeated per cut
        kg = np.tile(np.arange(nk), T * G)
        rg_rows = rows_x[tg_r // G, kg]
        gix = tg_r % G
        tix = tg_r // G
        m.rows(
            "le",
            T * nk,
            np.concatenate([rg_rows, rg_rows, rows_x.ravel()]),
            np.concatenate([y[tix, gix], r[tix, gix], rev[tkk]]),
            np.concatenate(
                [
                    -hp[gix] / fr.f0_hz / rho[kg],
                    -rho[kg] / fr.t_gen_s,
                    cev / rho[kr] - (1.0 + eps) / sq,
                ]
            ),
            (x_const[tkk] / rho[kr] - (1.0 + eps) * z2_const[tkk]),
        )
        # x >= 0 (the cone's x, implied by the RoCoF floor in practice)
        m.rows(
            "le",
            T,
            np.concatenate([tg, tk]),
            np.concatenate([y[tg, gg], rev]),
            np.concatenate([-hp[gg] / fr.f0_hz, np.full(T, cev)]),
            x_const,
        )
    m.finalize()
    return m, _Index(y, v, p, r, pres, theta, evx, bal, qss, soc)


def _nadir_cut_grid(case: TsoCase, ev: _EvBlock, eps: float = 1e-4) -> tuple[np.ndarray, float]:
    """Tangent-plane slopes rho_k of the rotated cone x*y >= z^2 and the tightening eps.

    For x, y >= 0: x*y >= z^2 <=> x/rho + rho*y >= 2z for every rho > 0 (the minimum over rho,
    at rho = sqrt(x/y), is 2 sqrt(xy)). With rho_k on a geometric grid of ratio q and
    (sqrt(q) + 1/sqrt(q))/2 = 1 + eps, the cuts x/rho_k + rho_k y >= 2 (1+eps) z imply
    sqrt(xy) >= z wherever sqrt(x/y) lies inside the grid, so they are an INNER approximation
    of eq. tso nadir: a commitment feasible for them is feasible for the exact cone. The grid
    covers every reachable sqrt(x/y): x from the RoCoF floor to all units on, y from the qss
    floor (P^L minus the most EV reserve) to every unit's FR capability.
    """
    fr = case.frequency
    c = fr.t_ev_s / (4.0 * fr.max_deviation_hz)
    rev_max = float(2.0 * ev.pmax_kw.sum(axis=1).max() * ev.kw_to_mw) if ev.pmax_kw.size else 0.0
    h_all = sum(g.count * g.inertia_s * g.p_max_mw for g in case.units) - (
        fr.lost_unit_inertia_s * fr.largest_loss_mw
    )
    x_lo = max(fr.min_inertia_mws / fr.f0_hz - c * rev_max, 1e-3)
    x_hi = max(h_all / fr.f0_hz, x_lo)
    y_hi = max(sum(g.count * g.fr_max_mw for g in case.units) / fr.t_gen_s, 1e-3)
    y_lo = max(fr.largest_loss_mw - rev_max, 0.01 * fr.largest_loss_mw) / fr.t_gen_s
    rho_lo, rho_hi = math.sqrt(x_lo / y_hi), math.sqrt(x_hi / min(y_lo, y_hi))
    # (sqrt(q) + 1/sqrt(q))/2 = 1 + eps  <=>  sqrt(q) = 1 + eps + sqrt(eps^2 + 2 eps)
    sq = 1.0 + eps + math.sqrt(eps * eps + 2.0 * eps)
    q = sq * sq
    n = max(1, math.ceil(math.log(rho_hi / rho_lo) / math.log(q)) + 1)
    return rho_lo * q ** np.arange(n), eps


# --------------------------------------------------------------------------- pre-checks


def _precheck(case: TsoCase, inp: _DayInputs, fc: EvFleetForecast) -> None:
    """Analytic necessary conditions, family by family, with every unit committed."""
    fr = case.frequency
    T = inp.T
    units = case.units
    cap = sum(g.count * g.p_max_mw for g in units)
    s = fc.cohort_size / 1000.0
    A = np.asarray(fc.connected[:T], bool)
    ev_pmax_mw = s * (A * fc.p_max_kw[None, :]).sum(axis=1)
    ev_dis_mw = np.minimum(ev_pmax_mw, case.ev_p_max_mw)
    net = inp.demand_mw.sum(axis=1) - inp.res_mw.sum(axis=1)
    short = net - ev_dis_mw - cap
    if (short > 1e-6).any():
        t = int(np.argmax(short > 1e-6))
        raise SecurityInfeasibleError(
            "energy balance (eq. energy bal)",
            t + inp.first_period,
            f"demand net of renewables {net[t]:.0f} MW exceeds the thermal capacity {cap:.0f} MW "
            "plus EV discharge; add generation or lower demand.peak_mw",
        )
    h_all = sum(g.count * g.inertia_s * g.p_max_mw for g in units) - (
        fr.lost_unit_inertia_s * fr.largest_loss_mw
    )
    if h_all < fr.min_inertia_mws - 1e-6:
        raise SecurityInfeasibleError(
            "RoCoF (eq. tso rocof)",
            inp.first_period,
            f"inertia with every unit on is {h_all:.0f} MW*s < P^L f0/(2 RoCoF bar) = "
            f"{fr.min_inertia_mws:.0f} MW*s; relax frequency.rocof_limit_hz_per_s or add "
            "synchronous units",
        )
    fr_cap = sum(g.count * g.fr_max_mw for g in units)
    r_gen_max = np.minimum(fr_cap, np.maximum(0.0, cap - np.maximum(net - ev_dis_mw, 0.0)))
    r_ev_max = 2.0 * ev_pmax_mw
    miss = fr.largest_loss_mw - r_gen_max - r_ev_max
    if (miss > 1e-6).any():
        t = int(np.argmax(miss > 1e-6))
        raise SecurityInfeasibleError(
            "quasi-steady-state reserve (eq. tso qss)",
            t + inp.first_period,
            f"at most {r_gen_max[t]:.0f} MW generator + {r_ev_max[t]:.0f} MW EV reserve < P^L = "
            f"{fr.largest_loss_mw:.0f} MW; add FR capability or lower largest_loss_mw",
        )
    g_best = _best_nadir_margin(fr, h_all, r_gen_max, r_ev_max)
    if (g_best < -1e-6).any():
        t = int(np.argmax(g_best < -1e-6))
        raise SecurityInfeasibleError(
            "frequency nadir (eq. tso nadir)",
            t + inp.first_period,
            f"with every unit on (H = {h_all:.0f} MW*s) and the most reserve the balance allows "
            f"({r_gen_max[t]:.0f} MW generator, {r_ev_max[t]:.0f} MW EV) the nadir would fall "
            f"below f0 - {fr.max_deviation_hz} Hz; relax max_deviation_hz or add inertia/FR",
        )

    _precheck_min_generation(case, inp, ev_pmax_mw, r_ev_max)


def _best_nadir_margin(
    fr: FrequencySecurity, h_mws: Any, r_gen_mw: Any, r_ev_max_mw: Any
) -> np.ndarray:
    """x*y - z^2 of eq. tso nadir (cited form) at the EV reserve that maximises it.

    The margin is concave in R_ev; its maximiser P^L - 2 Df c R_gen/T_gen (c = T_ev/(4 Df)) is
    clipped to [0, min(R_ev max, P^L)]. >= 0 iff some EV reserve up to R_ev max meets the nadir
    with inertia H and generator reserve R_gen (arrays broadcast).
    """
    c = fr.t_ev_s / (4.0 * fr.max_deviation_hz)
    y = np.asarray(r_gen_mw, float) / fr.t_gen_s
    r_ev = np.clip(
        fr.largest_loss_mw - 2.0 * fr.max_deviation_hz * c * y,
        0.0,
        np.minimum(r_ev_max_mw, fr.largest_loss_mw),
    )
    return (np.asarray(h_mws, float) / fr.f0_hz - c * r_ev) * y - (
        fr.largest_loss_mw - r_ev
    ) ** 2 / (4.0 * fr.max_deviation_hz)


MAX_ENUMERATED_COMMITMENTS = 250_000


def _precheck_min_generation(
    case: TsoCase, inp: _DayInputs, ev_pmax_mw: np.ndarray, r_ev_max: np.ndarray
) -> None:
    """Per period: some commitment must be frequency-secure and fit under the demand.

    A secure commitment needs enough inertia (eq. tso rocof), FR capability (eq. tso qss) and
    both for the nadir (eq. tso nadir, at the best EV reserve), yet its units cannot run below
    their minimum stable generation (eq. gen energy range), which must then fit within the
    demand plus the most the EVs can charge (renewables can be curtailed to zero). Every
    commitment of the clustered units is enumerated (skipped above MAX_ENUMERATED_COMMITMENTS;
    the MIP still proves infeasibility there, without naming a period).
    """
    units, fr = case.units, case.frequency
    n = math.prod(g.count + 1 for g in units)
    if n > MAX_ENUMERATED_COMMITMENTS:
        return
    y = np.array(list(itertools.product(*[range(g.count + 1) for g in units])), float)
    h = y @ np.array([g.inertia_s * g.p_max_mw for g in units]) - (
        fr.lost_unit_inertia_s * fr.largest_loss_mw
    )
    r_gen = y @ np.array([g.fr_max_mw for g in units])
    p_min = y @ np.array([g.p_min_mw for g in units])
    rocof_ok = h >= fr.min_inertia_mws - 1e-6
    sink = inp.demand_mw.sum(axis=1) + np.minimum(ev_pmax_mw, case.ev_p_max_mw)
    for t in range(inp.T):
        nadir = _best_nadir_margin(fr, h, r_gen, r_ev_max[t])
        secure = rocof_ok & (r_gen + r_ev_max[t] >= fr.largest_loss_mw - 1e-6) & (nadir >= -1e-6)
        period = t + inp.first_period
        if not secure.any():
            raise SecurityInfeasibleError(
                "frequency security (eqs. tso rocof, tso qss, tso nadir together)",
                period,
                "no commitment of the units meets the RoCoF, reserve and nadir limits at once; "
                "relax the frequency limits or add inertia/FR",
            )
        floor = float(p_min[secure].min())
        if floor > sink[t] + 1e-6:
            raise SecurityInfeasibleError(
                "minimum stable generation under frequency security (eqs. gen energy range, "
                "tso rocof, tso nadir)",
                period,
                f"every frequency-secure commitment runs at least {floor:.0f} MW of minimum "
                f"stable generation, but demand plus the most EV charging is {sink[t]:.0f} MW "
                "(renewables curtailed to zero); lower the units' p_min_mw, raise "
                "demand.peak_mw or relax the frequency limits",
            )


# --------------------------------------------------------------------------- solvers


def _solve_mip(m: _Model, time_limit_s: float, mip_gap: float) -> dict[str, Any]:
    """MISOCP with SCIP through cvxpy; returns x, status, gap, time-limit flag, bounds."""
    x = cp.Variable(m.n)
    cons = []
    ints = np.flatnonzero(m.integer)
    yi = cp.Variable(ints.size, integer=True)
    cons.append(x[ints] == yi)
    fin_lb = np.flatnonzero(np.isfinite(m.lb))
    fin_ub = np.flatnonzero(np.isfinite(m.ub))
    cons += [x[fin_lb] >= m.lb[fin_lb], x[fin_ub] <= m.ub[fin_ub]]
    if m.m["eq"]:
        cons.append(m.A["eq"] @ x == m.b["eq"])
    if m.m["le"]:
        cons.append(m.A["le"] @ x <= m.b["le"])
    if m.m["soc"]:
        aff = m.A["soc"] @ x + m.b["soc"]
        cons.append(cp.SOC(aff[0::3], cp.vstack([aff[1::3], aff[2::3]]), axis=0))
    prob = cp.Problem(cp.Minimize(m.c @ x), cons)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():  # a time/gap limit is reported through our own fields
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            prob.solve(
                solver=cp.SCIP,
                scip_params={"limits/time": float(time_limit_s), "limits/gap": float(mip_gap)},
            )
    except cp.error.SolverError as exc:
        # cvxpy reports SCIP's "time limit without any solution" as a solver failure.
        if time.perf_counter() - t0 >= 0.95 * float(time_limit_s):
            raise CommitmentTimeoutError(
                f"SCIP found no feasible commitment within time_limit_s={time_limit_s}; "
                "raise time_limit_s (tso.time_limit_s in the scenario)"
            ) from exc
        raise SolverError(f"SCIP failed on the FC-UC: {exc}") from exc
    wall = time.perf_counter() - t0
    stats = prob.solver_stats.extra_stats or {}
    model = stats.get("model")
    scip_status = stats.get("scip_status", prob.status)
    if prob.status in ("infeasible", "infeasible_inaccurate"):
        raise SecurityInfeasibleError(
            "combination of constraints (ramps, line limits, EV energy and frequency security)",
            None,
            "each family alone passed the analytic pre-checks, but SCIP proved the "
            "commitment problem infeasible; relax the frequency limits or line ratings",
        )
    if x.value is None:
        if scip_status == "timelimit":
            raise CommitmentTimeoutError(
                f"SCIP found no feasible commitment within time_limit_s={time_limit_s}; "
                "raise time_limit_s"
            )
        raise SolverError(f"SCIP returned status {scip_status!r} without a solution")
    gap = float(model.getGap()) if model is not None else float("nan")
    return {
        "x": np.asarray(x.value),
        "status": "time_limit" if scip_status == "timelimit" else str(scip_status),
        "gap": gap,
        "time_limit_reached": scip_status == "timelimit",
        "objective": float(m.c @ x.value),
        "dual_bound": float(model.getDualbound()) if model is not None else float("nan"),
        "solve_s": wall,
        "scip_solve_s": float(model.getSolvingTime()) if model is not None else wall,
    }


def _solve_socp(m: _Model, tol: float = 1e-9) -> dict[str, Any]:
    """The continuous SOCP with Clarabel directly: returns x, duals z per block, status."""
    fixed = np.flatnonzero(m.lb == m.ub)
    lbi = np.flatnonzero(np.isfinite(m.lb) & (m.lb != m.ub))
    ubi = np.flatnonzero(np.isfinite(m.ub) & (m.lb != m.ub))
    n = m.n
    eye = sp.identity(n, format="csr")
    A = sp.vstack(
        [m.A["eq"], eye[fixed], m.A["le"], -eye[lbi], eye[ubi], -m.A["soc"]], format="csc"
    )
    b = np.concatenate([m.b["eq"], m.lb[fixed], m.b["le"], -m.lb[lbi], m.ub[ubi], m.b["soc"]])
    n_zero = m.m["eq"] + fixed.size
    n_nn = m.m["le"] + lbi.size + ubi.size
    cones = [clarabel.ZeroConeT(n_zero), clarabel.NonnegativeConeT(n_nn)]
    cones += [clarabel.SecondOrderConeT(3)] * (m.m["soc"] // 3)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = tol
    settings.tol_gap_rel = tol
    settings.tol_feas = tol
    settings.max_iter = 400
    settings.direct_solve_method = "qdldl"  # measured ~6x faster than faer on this KKT
    settings.max_threads = 1  # measured faster on the shared 2-core machine
    t0 = time.perf_counter()
    solver = clarabel.DefaultSolver(sp.csc_matrix((n, n)), m.c, A, b, cones, settings)
    sol = solver.solve()
    wall = time.perf_counter() - t0
    status = str(sol.status).split(".")[-1]
    z = np.asarray(sol.z)
    return {
        "x": np.asarray(sol.x),
        "status": status,
        "objective": float(sol.obj_val),
        "z_eq": z[: m.m["eq"]],
        "z_le": z[n_zero : n_zero + m.m["le"]],
        "z_soc": z[n_zero + n_nn :],
        "solve_s": wall,
    }


# --------------------------------------------------------------------------- result


@dataclass
class DayAheadResult:
    """Stage-1 outcome; fields mirror tsodso_msgs/DayAheadSchedule.msg (arrays not flattened)."""

    day: str  # ISO date
    period_s: float
    n_periods: int
    first_period: int  # period of the day the schedule starts at (0 for a full day)
    bus_names: tuple[str, ...]
    lmp_gbp_per_mwh: np.ndarray  # (T, n_buses)
    dso_bus_index: int
    fr_price_gbp_per_mw_h: np.ndarray  # (T,)
    inertia_mws: np.ndarray  # (T,)
    unit_names: tuple[str, ...]
    commitment: np.ndarray  # (T, n_units) uint8
    gen_mw: np.ndarray  # (T, n_units)
    gen_reserve_mw: np.ndarray  # (T, n_units)
    ev_reserve_mw: np.ndarray  # (T,)
    ev_agent_ids: tuple[str, ...]
    ev_reserve_kw: np.ndarray  # (T, n_agents) R~ of one vehicle of each agent
    largest_loss_mw: float
    f0_hz: float
    max_deviation_hz: float
    rocof_limit_hz_per_s: float
    t_gen_s: float
    t_ev_s: float
    commitment_status: str
    mip_gap: float
    time_limit_reached: bool
    pricing_status: str
    commitment_solve_s: float
    pricing_solve_s: float
    # beyond the message
    ev_power_kw: np.ndarray = field(repr=False)  # (T, n_agents) net charging (+) per vehicle
    ev_aggregator_mw: np.ndarray = field(repr=False)  # (T,) P^eva (+ = consumption)
    demand_mw: np.ndarray = field(repr=False)  # (T, n_buses)
    renewable_mw: np.ndarray = field(repr=False)  # (T, n_renewables) dispatched
    renewable_available_mw: np.ndarray = field(repr=False)
    renewable_names: tuple[str, ...] = ()
    nadir_binding: np.ndarray = field(default_factory=lambda: np.zeros(0, bool), repr=False)
    commitment_objective_gbp: float = float("nan")  # MIP objective (EV groups aggregated)
    commitment_dual_bound_gbp: float = float("nan")
    pricing_objective_gbp: float = float("nan")  # fixed-commitment cost, every agent exact
    ev_max_simultaneous_kw: float = 0.0  # largest min(P^c, -P^d): check of the dropped u^ev
    # the same where the EV bus LMP is > 0 (at a zero LMP, curtailed energy is free and the
    # overlap only burns it; it is not an error of the relaxation there)
    ev_max_simultaneous_priced_kw: float = 0.0
    ev_model_in_commitment: str = "aggregate"

    @property
    def fr_price_gbp_per_kw_h(self) -> np.ndarray:
        """lambda^FR per kW of reserve per hour (the EV side's unit)."""
        return self.fr_price_gbp_per_mw_h / 1000.0

    @property
    def gen_reserve_total_mw(self) -> np.ndarray:
        return self.gen_reserve_mw.sum(axis=1)

    def to_json_dict(self) -> dict[str, Any]:
        """The content of day_ahead.json: per period and once, units in every key."""
        periods = []
        for t in range(self.n_periods):
            periods.append(
                {
                    "period": self.first_period + t,
                    "time_s": (self.first_period + t) * self.period_s,
                    "lmp_gbp_per_mwh": dict(
                        zip(self.bus_names, map(float, self.lmp_gbp_per_mwh[t]), strict=True)
                    ),
                    "fr_price_gbp_per_mw_h": float(self.fr_price_gbp_per_mw_h[t]),
                    "fr_price_gbp_per_kw_h": float(self.fr_price_gbp_per_kw_h[t]),
                    "inertia_mws": float(self.inertia_mws[t]),
                    "units_on": [
                        u for u, c in zip(self.unit_names, self.commitment[t], strict=True) if c
                    ],
                    "gen_mw": dict(zip(self.unit_names, map(float, self.gen_mw[t]), strict=True)),
                    "gen_reserve_mw": dict(
                        zip(self.unit_names, map(float, self.gen_reserve_mw[t]), strict=True)
                    ),
                    "ev_reserve_mw": float(self.ev_reserve_mw[t]),
                    "ev_aggregator_mw": float(self.ev_aggregator_mw[t]),
                    "ev_reserve_kw": dict(
                        zip(self.ev_agent_ids, map(float, self.ev_reserve_kw[t]), strict=True)
                    ),
                    "nadir_binding": bool(self.nadir_binding[t])
                    if self.nadir_binding.size
                    else None,
                }
            )
        return {
            "day": self.day,
            "period_s": self.period_s,
            "n_periods": self.n_periods,
            "first_period": self.first_period,
            "bus_names": list(self.bus_names),
            "dso_bus_index": self.dso_bus_index,
            "unit_names": list(self.unit_names),
            "ev_agent_ids": list(self.ev_agent_ids),
            "largest_loss_mw": self.largest_loss_mw,
            "f0_hz": self.f0_hz,
            "max_deviation_hz": self.max_deviation_hz,
            "rocof_limit_hz_per_s": self.rocof_limit_hz_per_s,
            "t_gen_s": self.t_gen_s,
            "t_ev_s": self.t_ev_s,
            "commitment_status": self.commitment_status,
            "mip_gap": self.mip_gap,
            "time_limit_reached": self.time_limit_reached,
            "pricing_status": self.pricing_status,
            "commitment_solve_s": self.commitment_solve_s,
            "pricing_solve_s": self.pricing_solve_s,
            "commitment_objective_gbp": self.commitment_objective_gbp,
            "commitment_dual_bound_gbp": self.commitment_dual_bound_gbp,
            "pricing_objective_gbp": self.pricing_objective_gbp,
            "ev_max_simultaneous_kw": self.ev_max_simultaneous_kw,
            "ev_max_simultaneous_priced_kw": self.ev_max_simultaneous_priced_kw,
            "ev_model_in_commitment": self.ev_model_in_commitment,
            "periods": periods,
        }


# --------------------------------------------------------------------------- public API


@dataclass(frozen=True)
class PricingProblem:
    """The fixed-commitment SOCP of one day, ready to re-solve with perturbations.

    ``solve(extra_demand_mw, extra_ev_reserve_mw)`` returns the Clarabel solution dict with the
    prices read from it; used by solve_day_ahead and by tests for finite differences of the value
    function.
    """

    case: TsoCase
    inputs: _DayInputs
    ev: _EvBlock
    commitment_counts: np.ndarray  # (T, n_groups)
    ev_form: str = "compact"  # 'full': the reference formulation (see _add_ev_block)

    def build(
        self,
        extra_demand_mw: np.ndarray | None = None,
        extra_ev_reserve_mw: np.ndarray | None = None,
    ) -> tuple[_Model, _Index]:
        return _build(
            self.case,
            self.inputs,
            self.ev,
            self.commitment_counts,
            extra_demand_mw,
            extra_ev_reserve_mw,
            ev_form=self.ev_form,
        )

    def solve(
        self,
        extra_demand_mw: np.ndarray | None = None,
        extra_ev_reserve_mw: np.ndarray | None = None,
    ) -> dict[str, Any]:
        m, idx = self.build(extra_demand_mw, extra_ev_reserve_mw)
        out = _solve_socp(m)
        out["model"], out["index"] = m, idx
        out["lmp_gbp_per_mwh"], out["fr_price_gbp_per_mw_h"] = _prices(self.case, idx, out)
        return out


def _prices(case: TsoCase, idx: _Index, sol: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """LMPs (GBP/MWh) and lambda^FR (GBP/MW/h) from Clarabel's duals.

    Clarabel solves min c'x s.t. Ax + s = b, s in K, so dJ*/db = -z. The LMP is dJ*/d(demand):
    demand is the b of the balance rows, so LMP = -z_bal / dt. An extra free EV reserve e enters
    b as +e in the qss row and (-c, -1/sqrt(Df), -c) in the cone rows (x+y, 2z, x-y), with
    c = T_ev/(4 Df); lambda^FR = -dJ*/de = z_qss - c (z0 + z2) - z1/sqrt(Df). This is eq. dual_fr
    with lambda^na,1 = -z2, lambda^na,2 = -z1, mu^na = z0 (eq. dual fea holds as z in SOC).
    """
    fr = case.frequency
    lmp = -sol["z_eq"][idx.bal_rows] / PERIOD_H
    zq = sol["z_le"][idx.qss_rows]
    zs = sol["z_soc"][idx.soc_rows]
    c = fr.t_ev_s / (4.0 * fr.max_deviation_hz)
    lam = zq - c * (zs[:, 0] + zs[:, 2]) - zs[:, 1] / math.sqrt(fr.max_deviation_hz)
    return lmp, lam / PERIOD_H


def pricing_problem(
    case: TsoCase,
    forecast: EvFleetForecast,
    day: dt.date,
    commitment_counts: np.ndarray,
    first_period: int = 0,
    ev_end_at_least_initial: bool = True,
    ev_form: str = "compact",
) -> PricingProblem:
    """The fixed-commitment SOCP (every EV agent exact) for a given commitment (T, n_groups)."""
    inp = _day_inputs(case, forecast, day, first_period)
    ev, _ = _ev_blocks(
        forecast, inp.T, aggregate=False, end_at_least_initial=ev_end_at_least_initial
    )
    counts = np.asarray(commitment_counts, float)
    if counts.shape != (inp.T, len(case.units)):
        raise ValueError(f"commitment_counts must have shape {(inp.T, len(case.units))}")
    return PricingProblem(case, inp, ev, counts, ev_form)


def precheck_day(
    case: TsoCase, forecast: EvFleetForecast, day: dt.date, first_period: int = 0
) -> None:
    """The analytic necessary conditions solve_day_ahead checks before SCIP (no solve): raise
    SecurityInfeasibleError naming the family and first period, or return."""
    _precheck(case, _day_inputs(case, forecast, day, first_period), forecast)


def solve_day_ahead(
    case: TsoCase,
    forecast: EvFleetForecast,
    day: dt.date,
    time_limit_s: float = 30.0,
    mip_gap: float = 0.01,
    first_period: int = 0,
    ev_model_in_commitment: str = "aggregate",
    ev_end_at_least_initial: bool = True,
    nadir_in_commitment: str = "cuts",
    commitment_block_periods: int = 4,
) -> DayAheadResult:
    """Solve the FC-UC for ``forecast.n_periods`` periods of ``day`` and price it.

    time_limit_s / mip_gap: SCIP limits (a time-out returns the incumbent, flagged).
    first_period: period of the day the forecast's period 0 corresponds to (0 = midnight).
    ev_model_in_commitment: 'aggregate' (one virtual battery per charging-station group in the
    MIP) or 'per_agent' (every agent in the MIP too; exact but slower).
    ev_end_at_least_initial: every agent ends the horizon with at least its initial energy, so
    the day does not borrow energy from the next (a documented addition to eq. ev storage soc).
    nadir_in_commitment: 'cuts' (default; MILP with the inner tangent-plane approximation of
    eq. tso nadir, relative error 1e-4, see _nadir_cut_grid) or 'soc' (the exact MISOCP; SCIP
    found no incumbent for a 96-period day within 60 s, so only for short horizons).
    commitment_block_periods: periods per commitment decision; 4 (default) = hourly commitment
    with 15-min dispatch, as in most day-ahead markets (measured: with 1 the 96-period MIP is
    still ~1 % from optimal after 40 s).
    Raises SecurityInfeasibleError (family + first period), EvForecastError,
    CommitmentTimeoutError or SolverError.
    """
    if time_limit_s <= 0 or not 0 <= mip_gap < 1:
        raise ValueError("need time_limit_s > 0 and 0 <= mip_gap < 1")
    if commitment_block_periods < 1:
        raise ValueError("commitment_block_periods must be >= 1")
    if nadir_in_commitment not in ("cuts", "soc"):
        raise ValueError("nadir_in_commitment must be 'cuts' or 'soc'")
    if ev_model_in_commitment not in ("aggregate", "per_agent"):
        raise ValueError("ev_model_in_commitment must be 'aggregate' or 'per_agent'")
    inp = _day_inputs(case, forecast, day, first_period)
    ev_exact, _ = _ev_blocks(forecast, inp.T, False, ev_end_at_least_initial)
    _precheck(case, inp, forecast)
    ev_mip = (
        ev_exact
        if ev_model_in_commitment == "per_agent"
        else _ev_blocks(forecast, inp.T, True, ev_end_at_least_initial)[0]
    )
    m_mip, idx_mip = _build(
        case, inp, ev_mip, nadir=nadir_in_commitment, commitment_block=commitment_block_periods
    )
    mip = _solve_mip(m_mip, time_limit_s, mip_gap)
    counts = np.rint(mip["x"][idx_mip.y]).clip(0, None)

    t0 = time.perf_counter()
    pp = PricingProblem(case, inp, ev_exact, counts)
    sol = pp.solve()
    if sol["status"] not in ("Solved", "AlmostSolved"):
        raise SecurityInfeasibleError(
            "EV reserve with every agent modelled (fixed commitment)",
            None,
            f"Clarabel status {sol['status']}: the commitment found with EV groups aggregated "
            "relies on reserve the individual agents cannot give; rerun with "
            "ev_model_in_commitment='per_agent'",
        )
    pricing_wall = time.perf_counter() - t0
    idx: _Index = sol["index"]
    x = sol["x"]
    lmp, lam = sol["lmp_gbp_per_mwh"], sol["fr_price_gbp_per_mw_h"]
    fr = case.frequency
    T, _G = inp.T, len(case.units)
    hp = np.array([g.inertia_s * g.p_max_mw for g in case.units])
    inertia = counts @ hp - fr.lost_unit_inertia_s * fr.largest_loss_mw

    # expand groups to units: the first y of each group are on and share equally
    commit, gen, res = [], [], []
    pg, rg = x[idx.p], x[idx.r]
    for gi, g in enumerate(case.units):
        on = counts[:, gi][:, None] > np.arange(g.count)[None, :]
        share = np.where(counts[:, gi] > 0, 1.0 / np.maximum(counts[:, gi], 1), 0.0)[:, None]
        commit.append(on.astype(np.uint8))
        gen.append(on * (pg[:, gi : gi + 1] * share))
        res.append(on * (rg[:, gi : gi + 1] * share))
    n_agents = forecast.n_agents
    evx = idx.ev
    rr = evx.reserve_per_unit_kw(x, (T, n_agents))
    pc = np.zeros((T, n_agents))
    pdis = np.zeros((T, n_agents))
    pc[evx.ev_t, evx.ev_j] = x[evx.pc]
    pdis[evx.ev_t, evx.ev_j] = x[evx.pd]
    s = forecast.cohort_size / 1000.0
    zs = sol["z_soc"][idx.soc_rows]
    scale = max(1.0, float(np.abs(zs).max()))
    return DayAheadResult(
        day=day.isoformat(),
        period_s=PERIOD_H * 3600.0,
        n_periods=T,
        first_period=first_period,
        bus_names=case.bus_names,
        lmp_gbp_per_mwh=lmp,
        dso_bus_index=case.bus_index(case.ev_bus),
        fr_price_gbp_per_mw_h=lam,
        inertia_mws=inertia,
        unit_names=case.unit_names,
        commitment=np.concatenate(commit, axis=1),
        gen_mw=np.concatenate(gen, axis=1),
        gen_reserve_mw=np.concatenate(res, axis=1),
        ev_reserve_mw=s * rr.sum(axis=1),
        ev_agent_ids=tuple(forecast.agent_ids),
        ev_reserve_kw=rr,
        largest_loss_mw=fr.largest_loss_mw,
        f0_hz=fr.f0_hz,
        max_deviation_hz=fr.max_deviation_hz,
        rocof_limit_hz_per_s=fr.rocof_limit_hz_per_s,
        t_gen_s=fr.t_gen_s,
        t_ev_s=fr.t_ev_s,
        commitment_status=mip["status"],
        mip_gap=mip["gap"],
        time_limit_reached=mip["time_limit_reached"],
        pricing_status=sol["status"],
        commitment_solve_s=mip["solve_s"],
        pricing_solve_s=pricing_wall,
        ev_power_kw=pc + pdis,
        ev_aggregator_mw=s * (pc + pdis).sum(axis=1),
        demand_mw=inp.demand_mw,
        renewable_mw=x[idx.pres],
        renewable_available_mw=inp.res_mw,
        renewable_names=tuple(r.name for r in case.renewables),
        nadir_binding=zs[:, 0] > 1e-6 * scale,
        commitment_objective_gbp=mip["objective"],
        commitment_dual_bound_gbp=mip["dual_bound"],
        pricing_objective_gbp=sol["objective"],
        ev_max_simultaneous_kw=float(np.minimum(pc, -pdis).max(initial=0.0)),
        ev_max_simultaneous_priced_kw=float(
            np.minimum(pc, -pdis)[lmp[:, case.bus_index(case.ev_bus)] > 1e-3].max(initial=0.0)
        ),
        ev_model_in_commitment=ev_model_in_commitment,
    )


__all__ = [
    "CommitmentTimeoutError",
    "DayAheadResult",
    "EvForecastError",
    "PricingProblem",
    "SecurityInfeasibleError",
    "SolverError",
    "precheck_day",
    "pricing_problem",
    "solve_day_ahead",
]
