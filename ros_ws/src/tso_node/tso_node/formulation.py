"""The FC-UC of one day as a sparse model: eqs. tso obj .. ev pfr_limit_2 (paper Sec. III.A).

``build`` writes generation cost (eq. tso obj, plus no-load and start-up costs), unit limits
(eqs. gen energy range, fr_dg_limit), ramps (eq. gen ramp range), the nodal DC balance
(eq. energy bal), line and angle limits (eqs. power flow range, voltage range), the EV
aggregator's limit (eq. cs power), the EV block (``add_ev_block``: eqs. ev model charge ..
ev storage soc, ev pfr_limit_2) and the frequency-security rows (``security``). With a free
commitment it is the MIP of ``commitment``; with the commitment fixed, the SOCP of ``pricing``.
``Index`` says where each quantity lives in the built model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tso_node.case import TsoCase
from tso_node.inputs import DayInputs, EvBlock
from tso_node.model import Model
from tso_node.security import add_frequency_security
from tsodso_core.clock import TICK_H


@dataclass
class EvVars:
    """Where the EV block lives in a built model (see add_ev_block).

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
class Index:
    """Where each quantity lives in a built model."""

    y: np.ndarray  # (T, G) commitment counts
    v: np.ndarray  # (T-1, G) start-ups (t >= 1)
    p: np.ndarray  # (T, G)
    r: np.ndarray  # (T, G)
    pres: np.ndarray  # (T, NR)
    theta: np.ndarray  # (T, NB)
    ev: EvVars
    bal_rows: np.ndarray  # (T, NB) eq rows
    qss_rows: np.ndarray  # (T,) le rows
    soc_rows: np.ndarray  # (T, 3) soc rows
    const_cost_gbp: float = 0.0


def add_ev_block(m: Model, ev: EvBlock, form: str = "compact") -> EvVars:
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
    * energy bounds implied by the tightened bounds of agent_energy_bounds are dropped: an
      upper bound that the previous upper bound plus the most charging cannot exceed, and a
      lower bound that the next lower bound minus the most charging already enforces.
    """
    if form not in ("compact", "full"):
        raise ValueError("form must be 'compact' or 'full'")
    T, J = ev.pmax_kw.shape
    dth, s = TICK_H, ev.kw_to_mw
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
        return EvVars(form, ev_t, ev_j, pk, pc, pd, rr, e, pev, rev, s)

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
    return EvVars(form, ev_t, ev_j, pk, pc, pd, np.zeros(0, int), e, pev, rev, s)


def build(
    case: TsoCase,
    inp: DayInputs,
    ev: EvBlock,
    commitment: np.ndarray | None = None,
    extra_demand_mw: np.ndarray | None = None,
    extra_ev_reserve_mw: np.ndarray | None = None,
    nadir: str = "soc",
    commitment_block: int = 1,
    ev_form: str = "compact",
) -> tuple[Model, Index]:
    """Formulate eqs. tso obj .. ev pfr_limit_2 for T periods (see module docstring).

    nadir='soc': the exact rotated cone; nadir='cuts': its inner polyhedral approximation
    (nadir_cut_grid) for the MIP. commitment_block: periods per commitment decision (4 = units
    start and stop on the hour of the day; dispatch and reserve stay per 15 min). ev_form: see
    add_ev_block ('full' is the reference the tests compare 'compact' with).
    """
    T, dth = inp.T, TICK_H
    units = case.units
    G, NB, NR = len(units), len(case.bus_numbers), len(case.renewables)
    m = Model()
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
    evx = add_ev_block(m, ev, ev_form)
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

    qss, soc = add_frequency_security(m, case, ev, y, r, rev, extra_ev_reserve_mw, nadir)
    m.finalize()
    return m, Index(y, v, p, r, pres, theta, evx, bal, qss, soc)


__all__ = ["EvVars", "Index", "add_ev_block", "build"]
