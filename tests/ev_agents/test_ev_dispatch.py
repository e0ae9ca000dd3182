"""Action mapping, fleet physics, reward and user satisfaction (ev_agents.dispatch)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from ev_reference import map_actions_reference

from ev_agents.dispatch import (
    ActionError,
    FleetDay,
    map_actions,
    reward,
    user_satisfaction,
)
from tsodso_core.clock import TICK_H
from tsodso_core.fleet import EvLimits, Fleet

pytestmark = pytest.mark.fast

TOL = 1e-9


def _random_actions(rng: np.random.Generator, n: int, kind: str) -> np.ndarray:
    if kind == "uniform_wide":  # also outside the boxes, exercises the clipping rule
        return rng.uniform(-1.6, 1.6, size=(n, 3))
    if kind == "discharge":  # adversarial: always discharge with full FR
        return np.tile([1.0, -1.0, 1.0], (n, 1))
    if kind == "extremes":
        return rng.choice([-np.inf, -1.0, 0.0, 1.0, np.inf], size=(n, 3))
    raise AssertionError(kind)


def _run_day(fleet: Fleet, day: int, rng: np.random.Generator, kind: str, check_reference=False):
    """Run a day with random actions; check every tick's bounds; return the FleetDay and logs."""
    lim = fleet.limits
    plan = fleet.day(day)
    sim = FleetDay(lim, plan)
    e_start = sim.energy_kwh.copy()
    charged = np.zeros(fleet.n)
    travel = np.zeros(fleet.n)
    must_bound = False
    discharged = False
    while not sim.done:
        t, conn, e = sim.tick, sim.connected.copy(), sim.energy_kwh.copy()
        r_sched = rng.uniform(0.0, 2.0, fleet.n) * lim.p_max_kw * conn
        if kind == "discharge":  # R̃ > P̄ would force charging; keep the policy adversarial
            r_sched *= 0.0
        a = _random_actions(rng, fleet.n, kind)
        d = sim.dispatch(a, r_sched)
        if check_reference:
            ref = map_actions_reference(
                a, e, r_sched, conn, plan.ticks_to_departure[t], plan.pending_target_kwh[t], lim
            )
            for name in ("p_kw", "q_kvar", "fr_kw", "fr_scheduled_kw", "p_must_kw", "p_charge_kw"):
                np.testing.assert_array_equal(getattr(d, name), getattr(ref, name), err_msg=name)
        p, q, r = d.p_kw, d.q_kvar, d.fr_kw
        # Disconnected: nothing.
        assert np.all(p[~conn] == 0) and np.all(q[~conn] == 0) and np.all(r[~conn] == 0)
        # Paper bounds (eq. action): 0 <= R <= R~, P in [R - P̄, P̄], |Q| <= sqrt(S̄² - P²).
        assert np.all(r >= 0) and np.all(r <= r_sched + TOL)
        assert np.all(p >= r - lim.p_max_kw - TOL) and np.all(p <= lim.p_max_kw + TOL)
        assert np.all(np.abs(q) <= np.sqrt(lim.s_max_kva**2 - p**2) + TOL)
        assert np.all(d.p_charge_kw >= 0) and np.all(d.p_discharge_kw <= 0)
        assert np.array_equal(d.p_charge_kw + d.p_discharge_kw, p)
        must_bound |= bool(np.any(d.p_must_kw > 0))
        discharged |= bool(np.any(p < 0))
        # Energy by eq. ev storage soc, computed here independently, stays in [E̲, Ē].
        eta = lim.efficiency
        gain = (d.p_charge_kw * eta + d.p_discharge_kw / eta) * TICK_H
        e_next = np.where(conn, e + gain, e - plan.travel_energy_kwh[t])
        assert np.all(e_next >= lim.e_min_kwh - TOL) and np.all(e_next <= lim.e_max_kwh + TOL)
        charged += np.where(conn, gain, 0.0)
        travel += np.where(conn, 0.0, plan.travel_energy_kwh[t])
        sim.advance(d)
        np.testing.assert_allclose(sim.energy_kwh, e_next, rtol=0, atol=1e-12)
    # The day's energy balance closes: E_end - E_start = Σ P^c η Δt + Σ P^d/η Δt - travel.
    np.testing.assert_allclose(sim.energy_kwh - e_start, charged - travel, rtol=0, atol=1e-9)
    np.testing.assert_allclose(travel, plan.travel_energy_kwh.sum(axis=0), rtol=0, atol=1e-9)
    assert discharged, "random actions never discharged: the mapping blocks V2G"
    return sim, must_bound


@pytest.mark.parametrize("cfg_name", ["default", "stress"])
@pytest.mark.parametrize("kind", ["uniform_wide", "discharge", "extremes"])
@pytest.mark.parametrize("seed", range(4))
def test_physics_over_random_actions(stations, fleet_cfgs, cfg_name, kind, seed):
    fleet = Fleet.from_config(fleet_cfgs[cfg_name], stations, 48, seed=seed)
    sim, must_bound = _run_day(fleet, seed, np.random.default_rng(100 + seed), kind)
    # No stranded EV: every departure met its target.
    assert np.all(sim.departed())
    assert np.all(sim.energy_at_departure_kwh >= sim.plan.departure_target_kwh - TOL)
    assert sim.user_satisfaction() == 1.0
    home_ev = np.isfinite(sim.plan.end_target_kwh)
    assert home_ev.any() and np.array_equal(sim.end_target_met(), home_ev)
    if kind == "discharge":
        assert must_bound, "an always-discharging policy must hit the departure guarantee"


@pytest.mark.parametrize("seed", range(6))
def test_vectorised_equals_reference(stations, fleet_cfgs, seed):
    cfg = fleet_cfgs["stress" if seed % 2 else "default"]
    fleet = Fleet.from_config(cfg, stations, 40, seed=seed)
    _run_day(fleet, seed, np.random.default_rng(seed), "uniform_wide", check_reference=True)


def _one_ev(p_max=7.0, s_max=8.0, eta=0.9, e_min=5.0, e_max=45.0) -> EvLimits:
    return EvLimits(*(np.array([v]) for v in (p_max, s_max, eta, e_min, e_max)))


def _map1(a, e=25.0, r_sched=0.0, connected=True, ticks=np.inf, target=0.0, lim=None):
    lim = lim or _one_ev()
    return map_actions(
        np.array([a], dtype=float),
        np.array([e]),
        np.array([r_sched]),
        np.array([connected]),
        np.array([ticks]),
        np.array([target]),
        lim,
    )


def test_mapping_matches_paper_formulas():
    # a_p >= 0: P = a_p P̄; Q = a_q sqrt(S̄² - P²); R = a_fr R̃.
    d = _map1([0.5, 0.5, -0.5], r_sched=4.0)
    assert d.p_kw[0] == pytest.approx(3.5) and d.fr_kw[0] == pytest.approx(2.0)
    assert d.q_kvar[0] == pytest.approx(-0.5 * np.sqrt(64 - 3.5**2))
    # a_p < 0 scales the discharge range P̄ - R: a_p = -1 gives R - P̄.
    d = _map1([1.0, -1.0, 0.0], r_sched=3.0)
    assert d.p_kw[0] == pytest.approx(3.0 - 7.0) and d.fr_kw[0] == pytest.approx(3.0)
    d = _map1([1.0, -0.5, 0.0], r_sched=3.0)
    assert d.p_kw[0] == pytest.approx(-0.5 * 4.0)
    # R > P̄ forces charging: P >= R - P̄.
    d = _map1([1.0, -1.0, 0.0], r_sched=10.0)
    assert d.p_kw[0] == pytest.approx(3.0)
    # eq. tran_meesc: near Ē the charge stops at (Ē - E)/(η Δt).
    d = _map1([0.0, 1.0, 0.0], e=44.0)
    assert d.p_kw[0] == pytest.approx(1.0 / (0.9 * 0.25))
    # eq. tran_meesd: near E̲ the discharge stops at (E̲ - E) η / Δt.
    d = _map1([0.0, -1.0, 0.0], e=5.5)
    assert d.p_kw[0] == pytest.approx(-0.5 * 0.9 / 0.25)
    # ... and the reserve near E̲ must be energy-backed: P - R >= (E̲ - E) η / Δt.
    d = _map1([1.0, -1.0, 0.0], e=5.5, r_sched=5.0)
    assert d.p_kw[0] - d.fr_kw[0] == pytest.approx(-0.5 * 0.9 / 0.25)
    # Clipping rule: out-of-box actions behave like the box edge.
    hi = _map1([3.0, 9.0, 2.0], r_sched=2.0)
    edge = _map1([1.0, 1.0, 1.0], r_sched=2.0)
    assert hi.p_kw[0] == edge.p_kw[0] and hi.fr_kw[0] == edge.fr_kw[0]
    assert hi.q_kvar[0] == edge.q_kvar[0]
    lo = _map1([-5.0, 0.0, 0.0], r_sched=2.0)
    assert lo.fr_kw[0] == 0.0
    # Disconnected: nothing held, but the scheduled reserve stays due (κ on all of it).
    d = _map1([1.0, 1.0, 1.0], r_sched=2.0, connected=False)
    assert d.p_kw[0] == d.q_kvar[0] == d.fr_kw[0] == 0.0 and d.fr_scheduled_kw[0] == 2.0
    rw = reward(d, 0.1, 0.01, 0.05, 0.07, 0.25)
    assert rw.total_gbp[0] == pytest.approx(-0.07 * 2.0 * 0.25)


def test_must_charge_guarantee():
    # 2 ticks left, target 10 kWh above E: full charge adds 7*0.9*0.25 = 1.575 kWh per tick.
    d = _map1([0.0, -1.0, 0.0], e=20.0, ticks=2, target=20.0 + 2 * 1.575 - 0.5)
    need = (2 * 1.575 - 0.5) / (0.9 * 0.25) - 7.0
    assert d.p_must_kw[0] == pytest.approx(need) and d.p_kw[0] == pytest.approx(need)
    # A little slack: discharging is allowed, but only as far as the slack (0.5 kWh after η).
    d = _map1([0.0, -1.0, 0.0], e=20.0, ticks=2, target=20.0 - 0.5 + 1.575)
    assert d.p_must_kw[0] == 0.0 and d.p_kw[0] == pytest.approx(-0.5 * 0.9 / 0.25)
    # Plenty of time: the agent may discharge.
    d = _map1([0.0, -1.0, 0.0], e=20.0, ticks=20, target=25.0)
    assert d.p_must_kw[0] == 0.0 and d.p_kw[0] == pytest.approx(-7.0)


def test_nan_and_bad_shapes_rejected():
    with pytest.raises(ActionError, match="NaN"):
        _map1([0.0, np.nan, 0.0])
    lim = _one_ev()
    with pytest.raises(ActionError, match="shape"):
        map_actions(np.zeros((1, 2)), [25.0], [0.0], [True], [np.inf], [0.0], lim)
    with pytest.raises(ValueError, match="outside"):
        _map1([0.0, 0.0, 0.0], e=50.0)
    with pytest.raises(ValueError, match="fr_scheduled_kw"):
        _map1([0.0, 0.0, 0.0], r_sched=-1.0)


def test_reward_components_and_signs():
    d = _map1([1.0, 1.0, 1.0], r_sched=4.0)  # charge 7 kW, R = 4 kW? capped by headroom
    lp, lq, lfr, kappa = 0.2, 0.03, 0.05, 0.1
    rw = reward(d, lp, lq, lfr, kappa)
    p, q, r = d.p_kw[0], d.q_kvar[0], d.fr_kw[0]
    assert p == pytest.approx(7.0) and r == pytest.approx(4.0)
    assert rw.p_cost_gbp[0] == pytest.approx(0.2 * 7.0 * 0.25)  # 0.35 GBP
    assert rw.fr_revenue_gbp[0] == pytest.approx(0.05 * 4.0 * 0.25)
    assert rw.q_revenue_gbp[0] == pytest.approx(0.03 * q * 0.25)
    assert rw.penalty_gbp[0] == 0.0
    parts = rw.fr_revenue_gbp - rw.penalty_gbp - rw.p_cost_gbp + rw.q_revenue_gbp
    np.testing.assert_allclose(rw.total_gbp, parts, rtol=0, atol=1e-15)
    # Charging at a positive price costs money; discharging earns it.
    only_p = reward(_map1([0.0, 1.0, 0.0]), 0.2, 0.0, 0.0, 0.0)
    assert only_p.total_gbp[0] < 0 and only_p.p_cost_gbp[0] > 0
    dis = reward(_map1([0.0, -1.0, 0.0]), 0.2, 0.0, 0.0, 0.0)
    assert dis.total_gbp[0] > 0
    # Shortfall against R̃ is penalised by κ per kW per hour.
    short = reward(_map1([0.25, 0.0, 0.0], r_sched=4.0), 0.0, 0.0, 0.05, 0.1)
    assert short.penalty_gbp[0] == pytest.approx(0.1 * 3.0 * 0.25)
    assert short.total_gbp[0] == pytest.approx(0.05 * 1.0 * 0.25 - 0.1 * 3.0 * 0.25)
    with pytest.raises(ValueError, match="kappa"):
        reward(d, lp, lq, lfr, -1.0)


def test_reward_sums_over_random_fleet(stations):
    rng = np.random.default_rng(5)
    fleet = Fleet.from_config({}, stations, 64, seed=5)
    sim = FleetDay(fleet.limits, fleet.day(0))
    for _ in range(30):
        d = sim.dispatch(rng.uniform(-1, 1, (64, 3)), rng.uniform(0, 5, 64))
        rw = reward(d, rng.normal(0.1, 0.1, 64), rng.normal(0, 0.02, 64), 0.03, 0.08)
        parts = rw.fr_revenue_gbp - rw.penalty_gbp - rw.p_cost_gbp + rw.q_revenue_gbp
        np.testing.assert_allclose(rw.total_gbp, parts, rtol=0, atol=1e-12)
        assert np.all(rw.penalty_gbp >= 0)
        sim.advance(d)


def test_user_satisfaction():
    assert user_satisfaction(np.array([10.0, 9.0, 12.0, 8.0]), np.array([10.0, 10, 10, 8])) == 0.75
    assert user_satisfaction(np.array([]), np.array([])) == 1.0
    with pytest.raises(ValueError, match="same shape"):
        user_satisfaction(np.zeros(2), np.zeros(3))


def test_fleet_day_guards(stations):
    fleet = Fleet.from_config({}, stations, 6, seed=0)
    sim = FleetDay(fleet.limits, fleet.day(0))
    d = sim.dispatch(np.zeros((6, 3)), 0.0)
    sim.advance(d)
    with pytest.raises(ValueError, match="current tick"):
        # A dispatch mapped for another connection pattern is refused.
        sim.advance(
            map_actions(
                np.zeros((6, 3)),
                sim.energy_kwh,
                0.0,
                ~sim.connected,
                np.full(6, np.inf),
                np.zeros(6),
                fleet.limits,
            )
        )
    while not sim.done:
        sim.advance(sim.dispatch(np.zeros((6, 3)), 0.0))
    with pytest.raises(RuntimeError, match="day is over"):
        sim.dispatch(np.zeros((6, 3)), 0.0)


def test_step_is_fast(stations):
    fleet = Fleet.from_config({}, stations, 700, seed=0)
    sim = FleetDay(fleet.limits, fleet.day(0))
    a = np.random.default_rng(0).uniform(-1, 1, (700, 3))
    n = 200
    t0 = time.perf_counter()
    for _ in range(n):
        d = sim.dispatch(a, 2.0)
        reward(d, 0.1, 0.01, 0.02, 0.05)
    per_step_ms = (time.perf_counter() - t0) / n * 1e3
    # Target ~0.1 ms per EV is 70 ms; the vectorised step is ~0.2 ms. Allow noisy CI.
    assert per_step_ms < 5.0, f"one step for 700 EVs took {per_step_ms:.2f} ms"
