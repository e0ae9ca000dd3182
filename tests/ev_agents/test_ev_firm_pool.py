"""Pooled firm FR (``ev.firm_pool: host``): a host's EVs plugged in hold its award together.

Real solvers (Clarabel, SCIP for the exact check) on fleets of the default configuration. A
day that departs from its declarations (an EV that does not come) is made by hand from the
declared day, so each test knows exactly what the host could not know.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ev_agents.dispatch import FleetDay
from ev_agents.firm_reserve import SLACK_KW, pooled_offer_kw, pooled_reserve_kw
from tsodso_core.fleet import HOME, Fleet

pytestmark = pytest.mark.fast

N_EV = 24


def _day(stations, seed: int):
    """(fleet, declared day, R̃ = P̄/2 while declared plugged in, home mask)."""
    fleet = Fleet.from_config({}, stations, N_EV, seed=seed)
    declared = fleet.day(seed)
    r_tilde = 0.5 * fleet.limits.p_max_kw[None, :] * declared.connected
    return fleet, declared, r_tilde, fleet.station_type == HOME


def _without(plan, k: int):
    """The day with EV k away all day (it never plugs in; its battery stays as it was)."""
    conn = plan.connected.copy()
    conn[:, k] = False
    travel = plan.travel_energy_kwh.copy()
    travel[:, k] = 0.0
    return dataclasses.replace(plan, connected=conn, travel_energy_kwh=travel)


def _run(limits, real, declared, r_tilde, pools, home, seed: int):
    """A day under random actions; (FleetDay, R held per tick summed over the EVs)."""
    rng = np.random.default_rng(seed)
    sim = FleetDay(limits, real, declared=declared)
    sim.hold_firm(r_tilde, real.n_ticks, pools, home)
    held = np.zeros(real.n_ticks)
    for t in range(real.n_ticks):
        d = sim.dispatch(rng.uniform(-1.5, 1.5, size=(limits.n, 3)), r_tilde[t])
        if pools is not None:  # in the corridor of the pool's current plan
            lo, hi = sim.firm.e_lo_kwh[t], sim.firm.e_hi_kwh[t]
            on = d.connected
            assert (sim.energy_kwh[on] >= lo[on] - 1e-6).all()
            assert (sim.energy_kwh[on] <= hi[on] + 1e-6).all()
        held[t] = d.fr_kw.sum()
        sim.advance(d)
    return sim, held


@pytest.mark.parametrize("seed", range(2))
def test_a_pool_covers_an_ev_that_does_not_come(stations, seed):
    """One home EV declared plugged in never comes. Held per EV, its R̃ is missing all the
    while; held by the host's pool, the others cover it (every tick's total within the solver
    margin of the award), the pool re-plans when it learns of the absence, and the EVs that
    came still meet their targets."""
    fleet, declared, r_tilde, home = _day(stations, seed)
    k = int(np.flatnonzero(home & declared.connected[0])[0])
    real = _without(declared, k)
    award = r_tilde.sum(axis=1)
    _, per_ev = _run(fleet.limits, real, declared, r_tilde, None, home, seed)
    due_k = r_tilde[:, k] > 0
    assert (per_ev[due_k] < award[due_k] - 1e-3).all()  # EV k's share is missing
    pool = [np.arange(N_EV)]
    sim, pooled = _run(fleet.limits, real, declared, r_tilde, pool, home, seed)
    np.testing.assert_allclose(pooled, award, rtol=0, atol=N_EV * SLACK_KW + 1e-6)
    assert sim.firm_replans > 1
    came = np.arange(N_EV) != k
    departed = sim.departed() & came
    short = sim.departure_shortfall_kwh()[departed]
    assert (short == 0).all()


def test_a_day_as_declared_is_planned_once_and_held(stations):
    """When the day goes as declared nothing new is learnt: one plan at the first tick holds the
    whole award to the end."""
    fleet, declared, r_tilde, home = _day(stations, 3)
    sim, pooled = _run(fleet.limits, declared, declared, r_tilde, [np.arange(N_EV)], home, 3)
    assert sim.firm_replans == 1
    np.testing.assert_allclose(pooled, r_tilde.sum(axis=1), rtol=0, atol=N_EV * SLACK_KW + 1e-6)


def test_a_pooled_offer_holds_in_every_day_it_was_made_on(stations):
    """The offer is the least total the pool can hold over its days (the declared one and the
    ones it could have): each of them holds it, it is at most R̃ per EV, and a day without one
    of the EVs lowers it by at most what that EV could hold."""
    fleet, declared, r_tilde, _ = _day(stations, 4)
    lim, T = fleet.limits, declared.n_ticks
    k = int(np.flatnonzero(r_tilde.sum(axis=0) > 0)[0])
    days = [declared, _without(declared, k)]
    e0 = declared.e_init_kwh
    offer = pooled_offer_kw(lim, days, r_tilde, 0, e0, T)
    assert (offer <= r_tilde + 1e-12).all() and offer.sum() > 0
    total = offer.sum(axis=1)
    for day in days:
        held = pooled_reserve_kw(lim, day, total, 0, e0, T, strand_trips=True, slack_kw=0.0)
        np.testing.assert_allclose(held.sum(axis=1), total, rtol=0, atol=1e-5)
    alone = pooled_offer_kw(lim, days[:1], r_tilde, 0, e0, T)
    assert (total <= alone.sum(axis=1) + 1e-6).all()
    assert (alone.sum(axis=1) - total <= 2.0 * lim.p_max_kw[k] + 1e-6).all()


def test_pools_must_partition_the_fleet(stations):
    fleet, declared, r_tilde, home = _day(stations, 0)
    sim = FleetDay(fleet.limits, declared)
    with pytest.raises(ValueError, match="partition"):
        sim.hold_firm(r_tilde, declared.n_ticks, [np.arange(N_EV - 1)], home)
    with pytest.raises(ValueError, match="home"):
        sim.hold_firm(r_tilde, declared.n_ticks, [np.arange(N_EV)], None)


def test_a_margin_plans_for_more_yet_holds_the_award(stations):
    """ev.firm_pool_margin: the pool plans its EVs' energies for (1 + margin) times the award at
    every later tick but holds the award itself: each tick's total within the solver margin of
    the award, never above it, and the energies inside the (tighter) corridors."""
    fleet, declared, r_tilde, home = _day(stations, 5)
    award = r_tilde.sum(axis=1)
    rng = np.random.default_rng(5)
    sim = FleetDay(fleet.limits, declared, declared=declared)
    sim.hold_firm(r_tilde, declared.n_ticks, [np.arange(N_EV)], home, margin=0.5)
    for t in range(declared.n_ticks):
        d = sim.dispatch(rng.uniform(-1.5, 1.5, size=(N_EV, 3)), r_tilde[t])
        lo, hi = sim.firm.e_lo_kwh[t], sim.firm.e_hi_kwh[t]
        on = d.connected
        assert (sim.energy_kwh[on] >= lo[on] - 1e-6).all()
        assert (sim.energy_kwh[on] <= hi[on] + 1e-6).all()
        assert award[t] - N_EV * SLACK_KW - 1e-6 <= d.fr_kw.sum() <= award[t] + 1e-9
        sim.advance(d)
    assert sim.firm_replans == 1
    with pytest.raises(ValueError, match="margin"):
        sim = FleetDay(fleet.limits, declared, declared=declared)
        sim.hold_firm(r_tilde, declared.n_ticks, [np.arange(N_EV)], home, margin=-0.1)
