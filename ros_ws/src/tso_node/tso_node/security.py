"""Frequency security of stage 1: eqs. tso inertia, tso rocof, tso qss and tso nadir.

* ``inertia_mws`` / ``inertia_coefficients``: the one place eq. tso inertia is written,
  H_t = sum_g H_g Pmax_g y_g - H^L P^L (the lost unit's inertia H^L P^L leaves with it).
* ``add_frequency_security``: the rows of eqs. tso rocof, tso qss and tso nadir in a built model.
  Nadir (eq. tso nadir) in the form of the cited source (Badesa et al.), not as printed (printed,
  T^gen appears on both sides):  (H/f0 - R_ev T_ev/(4 Df)) R_gen/T_gen >= (P^L - R_ev)^2/(4 Df),
  a rotated second-order cone x*y >= z^2 with x = H/f0 - R_ev T_ev/(4 Df), y = R_gen/T_gen,
  z = (P^L - R_ev)/(2 sqrt(Df)), written as ||(2z, x - y)|| <= x + y. The MIP may use its inner
  tangent-plane approximation instead (``nadir_cut_grid``).
* ``precheck`` / ``precheck_day``: analytic necessary conditions checked before SCIP, family by
  family, so an infeasible day names its family and first period.
"""

from __future__ import annotations

import datetime as dt
import itertools
import math
from typing import Any

import numpy as np

from tso_node.case import FrequencySecurity, TsoCase
from tso_node.errors import SecurityInfeasibleError
from tso_node.inputs import DayInputs, EvBlock, day_inputs
from tso_node.model import Model
from tsodso_core.ev_forecast import EvFleetForecast

# --------------------------------------------------------------------------- eq. tso inertia


def inertia_coefficients(case: TsoCase) -> tuple[np.ndarray, float]:
    """Eq. tso inertia as H_t = hp . y_t - h_off, for the model rows and ``inertia_mws``.

    hp (n_groups,): H_g Pmax_g, the MW*s one committed unit of each group adds; h_off: H^L P^L,
    the inertia lost with the largest infeed (MW*s).
    """
    hp = np.array([g.inertia_s * g.p_max_mw for g in case.units])
    fr = case.frequency
    return hp, fr.lost_unit_inertia_s * fr.largest_loss_mw


def inertia_mws(case: TsoCase, counts: Any) -> np.ndarray:
    """System inertia after the loss (eq. tso inertia), MW*s, of commitment counts.

    counts (..., n_groups): committed units per group (one commitment or a stack of them);
    returns sum_g H_g Pmax_g counts_g - H^L P^L with the leading shape of counts.
    """
    hp, h_off = inertia_coefficients(case)
    return np.asarray(counts, float) @ hp - h_off


def all_units_inertia_mws(case: TsoCase) -> float:
    """Eq. tso inertia with every unit of every group committed (the most inertia there is)."""
    return float(inertia_mws(case, [g.count for g in case.units]))


# --------------------------------------------------------------------------- model rows


def add_frequency_security(
    m: Model,
    case: TsoCase,
    ev: EvBlock,
    y: np.ndarray,
    r: np.ndarray,
    rev: np.ndarray,
    extra_ev_reserve_mw: np.ndarray | None = None,
    nadir: str = "soc",
) -> tuple[np.ndarray, np.ndarray]:
    """Rows of eqs. tso rocof, tso qss and tso nadir (cited form) for T periods.

    y (T, G) commitment columns, r (T, G) generator reserve, rev (T,) EV reserve R_ev (MW);
    extra_ev_reserve_mw (T,) a free EV reserve e added to R_ev (for dJ*/de, lambda^FR).
    nadir='soc': the exact rotated cone, rows [x+y, 2z, x-y] per period; nadir='cuts': its inner
    polyhedral approximation (nadir_cut_grid) plus x >= 0, for the MIP.
    Returns the qss rows (T,) and the cone rows (T, 3) (zeros for 'cuts').
    """
    T, G = y.shape
    fr = case.frequency
    tk = np.arange(T)
    # H_t = sum H_g Pmax_g y_g - H^L P^L (eq. tso inertia)
    hp, h_off = inertia_coefficients(case)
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
        rho, eps = nadir_cut_grid(case, ev)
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
    return qss, soc


def nadir_cut_grid(case: TsoCase, ev: EvBlock, eps: float = 1e-4) -> tuple[np.ndarray, float]:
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
    h_all = all_units_inertia_mws(case)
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


def precheck(case: TsoCase, inp: DayInputs, fc: EvFleetForecast) -> None:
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
    h_all = all_units_inertia_mws(case)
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
    g_best = best_nadir_margin(fr, h_all, r_gen_max, r_ev_max)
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


def best_nadir_margin(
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
    case: TsoCase, inp: DayInputs, ev_pmax_mw: np.ndarray, r_ev_max: np.ndarray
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
    h = inertia_mws(case, y)
    r_gen = y @ np.array([g.fr_max_mw for g in units])
    p_min = y @ np.array([g.p_min_mw for g in units])
    rocof_ok = h >= fr.min_inertia_mws - 1e-6
    sink = inp.demand_mw.sum(axis=1) + np.minimum(ev_pmax_mw, case.ev_p_max_mw)
    for t in range(inp.T):
        nadir = best_nadir_margin(fr, h, r_gen, r_ev_max[t])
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


def precheck_day(
    case: TsoCase, forecast: EvFleetForecast, day: dt.date, first_period: int = 0
) -> None:
    """The analytic necessary conditions solve_day_ahead checks before SCIP (no solve): raise
    SecurityInfeasibleError naming the family and first period, or return."""
    precheck(case, day_inputs(case, forecast, day, first_period), forecast)


__all__ = [
    "MAX_ENUMERATED_COMMITMENTS",
    "add_frequency_security",
    "all_units_inertia_mws",
    "best_nadir_margin",
    "inertia_coefficients",
    "inertia_mws",
    "nadir_cut_grid",
    "precheck",
    "precheck_day",
]
