"""Stage 1, second round: the TSO re-plans with the EVs' firm reserve offer (firm FR).

The first round (``fcuc.solve_day_ahead``) schedules R̃ from the TSO's EV model, which relaxes the
charge/discharge binary of eqs. ev model charge/discharge to its convex hull and has no
energy-backed reserve row: some of R̃ counts on charging and discharging at once, which no EV
can do, so the EVs holding what they can (R̂ ≤ R̃, ``ev_agents.firm_reserve``) leave the nadir
a few mHz below its limit in some periods. In the second round the EVs offer R̂ and the TSO
re-plans with it:

1. the fixed-commitment SOCP of the first round (``pricing.PricingProblem``, every agent exact)
   with the fleet's reserve capped, R_ev,t ≤ s Σ_i R̂_i,t (MW; s = cohort_size / 1000), so the
   units cover the rest and eqs. tso rocof, tso qss and tso nadir hold with R̂ alone. The cap is
   set only in the periods the offer leaves short (and in any the solve then takes above the
   offer): where the offer is all of R̃ the cap would bind exactly at the first round's optimum,
   a degenerate point whose duals are not unique (2016-12-03 under firm FR: λ^FR 1,568 GBP/MW/h
   in a period without shortfall, 54.4 with the cap 0.05 MW looser, at the same cost). An offer
   of all of R̃ in every period leaves the first round as it is (no re-solve);
2. wherever the offer leaves a shortfall: the commitment MIP again (``formulation.build`` with
   the EV groups aggregated, nadir cuts, as ``commitment.solve_commitment`` builds it) with the
   same cap, keeping every unit the first round committed (it may only start more), then step 1
   with that commitment. The TSO keeps the cheaper of the two (pricing objective): covering a
   shortfall by re-dispatching the committed units alone may cost more than starting one
   (on 2016-12-03 under firm FR it did not: 6,465,205 against 6,472,431 GBP), and where the
   committed units cannot cover it at all (step 1 infeasible) only the re-commitment is left.
   Fixing the commitment outside the hours with a shortfall is infeasible (units started for a
   shortfall must respect their minimum up times and ramps; seen on the training day
   2016-02-11).

**Backup** (``backup_mw`` B, ``tso.firm_backup_mw``): the EVs' offer is the least they can hold
over the declared day and a finite number of scenario days, so the realised day falls short of
it in some pool and period (about 1/(N + 1) of them for N draws: benchmarks/README.md,
``firm_offer_draws.py``), and a MW short lowers the nadir by about 3 mHz. With B > 0 the re-plan
holds units' reserve against that: eqs. tso qss and tso nadir must hold with the fleet's reserve
less b_t = min(B, s Σ_i R̂_i,t) (the free EV reserve e of ``security.add_frequency_security`` at
−b_t), in steps 1 and 2 alike; the re-plan is then made even where the offer is all of R̃.
λ^FR stays −dJ*/de, taken at e = −b_t.

The LMPs and λ^FR are the duals of the re-planned SOCP (eqs. energy bal, dual_fr). Each agent's
R̃' is its offer scaled by the share of the offer the TSO took, R̃'_i,t = R̂_i,t · R_ev,t /
(s Σ_i R̂_i,t) ≤ R̂_i,t: less than an EV can hold at every tick, so it can hold all of it.

This module is outside the first round's cache key (``schedules.NOT_MODEL_CODE``): the second
round's key is the first round's key with this module's bytes and the offer
(``schedules.DayAheadProvider.replanned_result``).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import time

import numpy as np

from tso_node.case import TsoCase
from tso_node.commitment import solve_mip
from tso_node.errors import CommitmentTimeoutError, SecurityInfeasibleError, SolverError
from tso_node.formulation import build
from tso_node.inputs import day_inputs, ev_blocks
from tso_node.pricing import PricingProblem, prices, solve_socp
from tso_node.result import DayAheadResult, assemble_result
from tsodso_core.ev_forecast import EvFleetForecast

OFFER_RESOLUTION_KW = 1e-6  # offers are floored to this (a stable cache key, never above R̂)


def floor_offer_kw(offer_kw: np.ndarray) -> np.ndarray:
    """R̂ floored to ``OFFER_RESOLUTION_KW``: what the TSO is offered (and keys its cache by)."""
    a = np.asarray(offer_kw, float)
    return np.floor(np.maximum(a, 0.0) / OFFER_RESOLUTION_KW) * OFFER_RESOLUTION_KW


def replan_day_ahead(
    case: TsoCase,
    forecast: EvFleetForecast,
    day: dt.date,
    first: DayAheadResult,
    offer_kw: np.ndarray,
    time_limit_s: float = 600.0,
    mip_gap: float = 0.01,
    ev_end_at_least_initial: bool = True,
    nadir_in_commitment: str = "cuts",
    commitment_block_periods: int = 4,
    node_limit: int | None = 1000,
    backup_mw: float = 0.0,
) -> tuple[DayAheadResult, dict]:
    """The day-ahead result re-planned with the EVs' offer R̂ (T, n_agents), kW per vehicle,
    and a report (re-committed or not, the fleet's offer and the shortfall it left, MW).

    ``first``: the first round's result for the same case, forecast and window; the solver
    options are ``fcuc.solve_day_ahead``'s (step 2's MIP aggregates the EV groups);
    ``backup_mw``: B of the module docstring (MW, 0: none). Raises ValueError on an offer of the
    wrong shape or above the first round's R̃ or a negative B, SecurityInfeasibleError when no
    commitment covers the shortfall.
    """
    if not (np.isfinite(backup_mw) and backup_mw >= 0):
        raise ValueError(f"backup_mw = {backup_mw} must be finite and >= 0 (MW; 0: no backup)")
    T, n = first.n_periods, forecast.n_agents
    offer = np.asarray(offer_kw, float)
    if offer.shape != (T, n) or not np.isfinite(offer).all() or (offer < 0).any():
        raise ValueError(
            f"the reserve offer must be finite, >= 0 and of shape (n_periods, n_agents) = "
            f"{(T, n)}, got shape {offer.shape}"
        )
    if (offer > first.ev_reserve_kw + 1e-6).any():
        raise ValueError("the reserve offer exceeds the first round's R̃; offer R̂ <= R̃")
    # An offer within two resolutions of R̃ is all of it: offers come floored to the resolution,
    # and the float error of R̃ − floor(R̃) can exceed one (2016-12-03 under declared: one agent
    # 1e-6 kW short, 5e-8 MW over the fleet, re-planned the day and priced FR off a degenerate
    # optimum); the rest of such a shortfall would make the TSO start units for a few W.
    snap_kw = 2.0 * OFFER_RESOLUTION_KW
    offer = np.where(offer >= first.ev_reserve_kw - snap_kw, first.ev_reserve_kw, offer)
    ev_exact, _ = ev_blocks(forecast, T, False, ev_end_at_least_initial)
    cap_mw = ev_exact.kw_to_mw * offer.sum(axis=1)
    short = cap_mw < first.ev_reserve_mw - 1e-9  # the periods the offer leaves short
    backup = np.minimum(float(backup_mw), cap_mw)  # b_t, MW the units hold against a shortfall
    if not short.any() and not (backup > 0).any():
        return _first_round_stands(first, offer, cap_mw)
    inp = day_inputs(case, forecast, day, first.first_period)
    counts = group_counts(case, first.commitment)
    mip = first_round_report(first)
    t0 = time.perf_counter()
    sol = _pricing_capped_where_needed(case, inp, ev_exact, counts, cap_mw, short, backup)
    fixed_ok = _solved(sol)
    costs = {"fixed_commitment_cost_gbp": sol["objective"] if fixed_ok else None}
    recommitted = False
    if not fixed_ok or short.any():
        ev_mip, _ = ev_blocks(forecast, T, True, ev_end_at_least_initial)
        m, idx = build(
            case,
            inp,
            ev_mip,
            extra_ev_reserve_mw=-backup,
            nadir=nadir_in_commitment,
            commitment_block=commitment_block_periods,
        )
        # capped where the offer is short, and wherever a backup is held (there the MIP would
        # otherwise count on more EV reserve than offered to carry the backup)
        at = short | (backup > 0)
        m.ub[idx.ev.rev] = np.where(at, np.minimum(m.ub[idx.ev.rev], cap_mw), m.ub[idx.ev.rev])
        m.lb[idx.y] = np.maximum(m.lb[idx.y], counts)  # keep the first round's units
        try:
            mip2 = solve_mip(m, time_limit_s, mip_gap, node_limit)
        except (CommitmentTimeoutError, SolverError):
            if not fixed_ok:
                raise
            mip2 = None  # no better commitment found: the one it had stands
        if mip2 is not None:
            counts2 = np.rint(mip2["x"][idx.y]).clip(0, None)
            sol2 = _pricing_capped_where_needed(case, inp, ev_exact, counts2, cap_mw, short, backup)
        else:
            sol2 = {"status": "no re-commitment (SCIP found none)", "objective": None}
        costs["recommitted_cost_gbp"] = sol2["objective"] if _solved(sol2) else None
        if not fixed_ok and not _solved(sol2):
            raise SecurityInfeasibleError(
                "EV reserve capped at the EVs' firm offer (re-committed)",
                None,
                f"Clarabel status {sol2['status']}: no commitment covers the reserve the EVs "
                "cannot hold; relax the frequency limits or use ev.fr_delivery=priced",
            )
        if _solved(sol2) and (not fixed_ok or sol2["objective"] < sol["objective"]):
            recommitted, counts, mip, sol = True, counts2, mip2, sol2
    wall = time.perf_counter() - t0
    res = assemble_result(
        case, forecast, day, inp, counts, mip, sol, wall, first.ev_model_in_commitment
    )
    split_kw = _split_by_offer(offer, res.ev_reserve_mw, cap_mw)
    res = dataclasses.replace(
        res, ev_reserve_kw=split_kw, ev_reserve_mw=ev_exact.kw_to_mw * split_kw.sum(axis=1)
    )
    report = {
        "recommitted": bool(recommitted),
        **costs,
        "offer_mw": cap_mw.tolist(),
        "shortfall_mw": (first.ev_reserve_mw - cap_mw).tolist(),
        "ev_reserve_mw": res.ev_reserve_mw.tolist(),
        "backup_mw": backup.tolist(),
        "replan_s": wall,
    }
    return res, report


def _first_round_stands(
    first: DayAheadResult, offer_kw: np.ndarray, cap_mw: np.ndarray
) -> tuple[DayAheadResult, dict]:
    """An offer of all of R̃ (to its resolution): the first round as it is, each agent's R̃'
    its offer. Re-solving reaches the same cost, but the optimum is degenerate. The solve may
    return another of its solutions. The over-the-cap loop then caps R_ev exactly at the first
    round's value, and FR is priced by a dual that is not unique: on 2016-12-03 under
    ev.forecast: declared, 1,436–1,559 GBP/MW/h in 7 periods against 7–54 in the first round,
    with a shortfall of 5e-8 MW (one agent's offer floored just past the resolution)."""
    report = {
        "recommitted": False,
        "fixed_commitment_cost_gbp": first.pricing_objective_gbp,
        "offer_mw": cap_mw.tolist(),
        "shortfall_mw": (first.ev_reserve_mw - cap_mw).tolist(),
        "ev_reserve_mw": first.ev_reserve_mw.tolist(),
        "backup_mw": np.zeros_like(cap_mw).tolist(),
        "replan_s": 0.0,
    }
    return dataclasses.replace(first, ev_reserve_kw=offer_kw), report


def _solved(sol: dict) -> bool:
    return sol["status"] in ("Solved", "AlmostSolved")


def _pricing_capped_where_needed(
    case, inp, ev, counts, cap_mw, short: np.ndarray, backup_mw: np.ndarray
) -> dict:
    """``_capped_pricing`` with the cap in the ``short`` periods, then also in any period whose
    R_ev the solve took above its cap (energy couples the periods), until none is."""
    capped = np.asarray(short, bool).copy()
    while True:
        sol = _capped_pricing(case, inp, ev, counts, np.where(capped, cap_mw, np.inf), backup_mw)
        if not _solved(sol):
            return sol
        over = ~capped & (sol["x"][sol["index"].ev.rev] > cap_mw + 1e-6)
        if not over.any():
            return sol
        capped |= over


def _capped_pricing(case, inp, ev, counts, cap_mw: np.ndarray, backup_mw: np.ndarray) -> dict:
    """``PricingProblem.solve`` with R_ev,t ≤ cap_mw[t] (inf: no cap in that period), the
    security rows holding with R_ev,t − backup_mw[t]."""
    m, idx = PricingProblem(case, inp, ev, counts).build(extra_ev_reserve_mw=-backup_mw)
    m.ub[idx.ev.rev] = np.minimum(m.ub[idx.ev.rev], cap_mw)
    out = solve_socp(m)
    out["model"], out["index"] = m, idx
    out["lmp_gbp_per_mwh"], out["fr_price_gbp_per_mw_h"] = prices(case, idx, out)
    return out


def _split_by_offer(offer_kw: np.ndarray, ev_reserve_mw: np.ndarray, cap_mw: np.ndarray):
    """R̃'_i,t = R̂_i,t · R_ev,t / cap_t (at most 1): the TSO's fleet reserve, split as offered."""
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(cap_mw > 0, np.clip(ev_reserve_mw / cap_mw, 0.0, 1.0), 0.0)
    return offer_kw * share[:, None]


def group_counts(case: TsoCase, commitment: np.ndarray) -> np.ndarray:
    """Commitment counts (T, n_groups) of a per-unit commitment (T, n_units)."""
    sizes = [g.count for g in case.units]
    starts = np.cumsum([0, *sizes[:-1]])
    return np.stack(
        [commitment[:, s : s + k].sum(axis=1) for s, k in zip(starts, sizes, strict=True)], 1
    ).astype(float)


def first_round_report(first: DayAheadResult) -> dict:
    """The commitment report of the first round, as ``commitment.solve_mip`` returns it."""
    return {
        "status": first.commitment_status,
        "gap": first.mip_gap,
        "time_limit_reached": first.time_limit_reached,
        "nodes": first.commitment_nodes,
        "objective": first.commitment_objective_gbp,
        "dual_bound": first.commitment_dual_bound_gbp,
        "solve_s": first.commitment_solve_s,
    }


__all__ = ["OFFER_RESOLUTION_KW", "floor_offer_kw", "group_counts", "replan_day_ahead"]
