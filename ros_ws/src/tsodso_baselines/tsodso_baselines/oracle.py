"""The perfect-foresight oracle: the day's EVs and feeder as one convex program, then executed.

The oracle knows the real day entirely: every EV's mobility and targets, the TSO's day-ahead
λ^T, λ^FR and R̃, and the feeder's real demand and PV of every tick. It solves
``min Σ_t cost_t − FR`` over all EVs and all ticks at once (``day_problem``: the welfare of the
day, whose optimum is the price-taking equilibrium in which every EV's eq. reward dso is maximal
at the settled LMPs), and the EVs then follow that schedule in the environment
(:func:`follow_actions`), where the DSO settles each tick at its own prices, as for every other
method.

It is an upper bound on what the EVs can earn as price takers: no schedule earns more at the
prices it faces. A fleet large enough to move the LMPs could in principle earn more by
exploiting its own price impact, which no method here attempts; the evaluation's test checks
the bound on sample days instead of assuming it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ev_agents.dispatch import ACTION_HIGH, ACTION_LOW
from tsodso_core.fleet import EvLimits
from tsodso_env.env import VectorEnvCore

from .day_problem import EvBlock, EvDay, FeederBlock, GridCase, GridDay, Schedule, solve

#: what a program pays per kWh of trip energy an EV's battery does not give (ev.forecast:
#: declared): far above any energy price, so a plan strands a driver only where it cannot help
STRANDED_GBP_PER_KWH = 1.0


def ev_day_of(core: VectorEnvCore, declared: bool = False) -> EvDay:
    """The EVs' day of an environment just reset to that day: the realised day (perfect
    knowledge, the oracle's) or, with ``declared``, the drivers' declarations (what a day-ahead
    planner knows; the same day under ev.forecast: perfect)."""
    if core.fleet_day is None or core.schedule is None:
        raise RuntimeError("reset the environment to the day first")
    pooled = core.fleet_day.pooled_award()
    firm = core.fleet_day.firm
    return EvDay(
        limits=core.fleet.limits,
        plan=core.fleet_day.declared if declared else core.fleet_day.plan,
        fr_scheduled_kw=np.asarray(core.schedule.fr_scheduled_kw, dtype=float),
        fr_price_gbp_per_kw_h=np.asarray(core.schedule.fr_price_gbp_per_kw_h, dtype=float),
        kappa_gbp_per_kw_h=core.kappa_gbp_per_kw_h,
        bus_index=core.bus_index,
        n_ticks=core.n_ticks,
        fr_firm_kw=None if firm is None or pooled is not None else firm.reserve_kw,
        stranded_gbp_per_kwh=None if core.fleet.uncertainty is None else STRANDED_GBP_PER_KWH,
        fr_pool_of=None if pooled is None else pooled[0],
        fr_pool_award_kw=None if pooled is None else pooled[1],
    )


def real_case(core: VectorEnvCore) -> GridCase:
    """The feeder's real demand and PV of the environment's day."""
    if core.dso is None:
        raise RuntimeError("reset the environment to the day first")
    prof = core.dso.profiles
    return GridCase(prof.load_p_kw, prof.load_q_kvar, prof.pv_avail_kw, 1.0, str(core.day))


def grid_day_of(core: VectorEnvCore, cases: tuple[GridCase, ...] | None = None) -> GridDay:
    """The DSO's day: its OPF, λ^T, and ``cases`` (default: the real day, perfect foresight)."""
    if core.dso is None:
        raise RuntimeError("reset the environment to the day first")
    price = np.asarray(core.substation_price_gbp_per_kwh, dtype=float)[: core.n_ticks]
    return GridDay(core.dso.opf, price, cases or (real_case(core),))


@dataclass(frozen=True)
class DayPlanResult:
    """A solved day: the schedule, the program's value and the LMPs it expects."""

    schedule: Schedule
    welfare_gbp: float  # FR value − expected DSO cost (the program's optimum, negated cost)
    fr_value_gbp: float
    expected_dso_cost_gbp: float
    p_lmp_gbp_per_kwh: np.ndarray  # (T, n_bus), expected over the cases
    q_lmp_gbp_per_kvarh: np.ndarray
    solve_s: float


@dataclass(frozen=True)
class CentralisedProgram:
    """The day's one program (not solved): the EV block, a feeder block per case, the expected
    DSO cost (GBP) and ``min cost − FR value`` over them."""

    problem: cp.Problem
    ev_block: EvBlock
    feeders: list[FeederBlock]
    cost_gbp: cp.Expression


def centralised_program(ev: EvDay, grid: GridDay, supported: bool = True) -> CentralisedProgram:
    """All EVs and the feeder (every case weighted by its probability) in one program;
    ``supported``: ``EvBlock``'s (False: its dense reference statement)."""
    evb = EvBlock(ev, supported=supported)
    p_bus, q_bus = evb.bus_injections(grid.model.feeder.n_bus)
    feeders = [FeederBlock(grid.model, grid.price_gbp_per_kwh, c, p_bus, q_bus) for c in grid.cases]
    cost = sum(c.probability * f.cost_gbp for c, f in zip(grid.cases, feeders, strict=True))
    cons = list(evb.constraints)
    for f in feeders:
        cons += f.constraints
    return CentralisedProgram(
        cp.Problem(cp.Minimize(cost - evb.value_gbp), cons), evb, feeders, cost
    )


def solve_centralised(ev: EvDay, grid: GridDay, tol: float = 1e-7) -> DayPlanResult:
    """:func:`centralised_program`, solved: the schedule, its value and the LMPs it expects."""
    day = centralised_program(ev, grid)
    prob, evb, feeders, cost = day.problem, day.ev_block, day.feeders, day.cost_gbp
    t0 = time.perf_counter()
    solve(prob, tol)
    lmps = [f.lmps(c.probability) for c, f in zip(grid.cases, feeders, strict=True)]
    lp = sum(c.probability * lm[0] for c, lm in zip(grid.cases, lmps, strict=True))
    lq = sum(c.probability * lm[1] for c, lm in zip(grid.cases, lmps, strict=True))
    return DayPlanResult(
        schedule=evb.schedule(),
        welfare_gbp=-float(prob.value),
        fr_value_gbp=float(evb.fr_value_gbp.value),
        expected_dso_cost_gbp=float(cost.value),
        p_lmp_gbp_per_kwh=np.asarray(lp),
        q_lmp_gbp_per_kvarh=np.asarray(lq),
        solve_s=time.perf_counter() - t0,
    )


def follow_actions(
    p_kw: np.ndarray,
    q_kvar: np.ndarray,
    fr_kw: np.ndarray,
    fr_scheduled_kw: np.ndarray,
    limits: EvLimits,
) -> np.ndarray:
    """Actions (n, 3) that make ``ev_agents.dispatch.map_actions`` return these set-points.

    The inverse of eq. action's mapping: a_fr = R/R̃; a_p = P/P̄ when charging, P/(P̄ − R) when
    discharging; a_q = Q/√(S̄² − P²). A feasible set-point (an :class:`EvBlock` solution) is
    reproduced up to the solver's tolerance; the mapping's own clipping keeps the rest feasible.
    """
    pmax, smax = limits.p_max_kw, limits.s_max_kva
    with np.errstate(divide="ignore", invalid="ignore"):
        a_fr = np.where(fr_scheduled_kw > 0, fr_kw / fr_scheduled_kw, 0.0)
        r = np.minimum(fr_kw, fr_scheduled_kw)
        span = np.maximum(pmax - r, 1e-12)
        a_p = np.where(p_kw >= 0, p_kw / pmax, p_kw / span)
        room = np.sqrt(np.maximum(smax**2 - p_kw**2, 0.0))
        a_q = np.where(room > 1e-9, q_kvar / np.maximum(room, 1e-12), 0.0)
    a = np.stack([a_fr, a_p, a_q], axis=1)
    return np.clip(np.nan_to_num(a), ACTION_LOW, ACTION_HIGH)
