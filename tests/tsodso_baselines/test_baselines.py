"""The model-based baselines: the oracle's program, its execution in the environment, ADMM
against the centralised optimum of the same problem, and scenario reduction.

Small real cases (8 EVs on ieee33, real SimBench demand/PV, the TSO's real day-ahead schedule,
Clarabel); the full days are in ``scripts/evaluate``.
"""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest
from small_scenario import OVERRIDES, SCENARIO

from tsodso_baselines.admm import AdmmConfig, solve_admm, station_groups
from tsodso_baselines.day_problem import GridDay
from tsodso_baselines.oracle import ev_day_of, grid_day_of, solve_centralised
from tsodso_baselines.scenarios import candidate_days, fast_forward_selection, reduced_cases
from tsodso_core.scenario import load_scenario
from tsodso_env.env import TsoDsoEvEnv
from tsodso_experiments.evaluate import evaluate_day, load_method

pytestmark = pytest.mark.fast

DAY = dt.date(2016, 12, 3)
DAY_2 = dt.date(2016, 12, 14)
FULL = {**OVERRIDES, "n_ticks": 96}  # the oracle's value is a whole day's
# the shipped policy (trained under the defaults), the ones before the KL guard and before the
# presence filter, and the one trained under perfect beside them
POLICIES = (
    "la-dppo-ieee33-120ev-guarded-seed1.pt",
    "la-dppo-ieee33-120ev-presence-seed1.pt",
    "la-dppo-ieee33-120ev-declared-seed0.pt",
    "la-dppo-ieee33-120ev-seed0.pt",
)


@pytest.fixture(scope="module")
def core_16(provider):
    env = TsoDsoEvEnv(
        load_scenario(SCENARIO, OVERRIDES), provider=provider, split="test", days=[DAY]
    )
    env.core.reset_arrays(day=DAY)
    return env.core


@pytest.fixture(scope="module")
def core_96(provider):
    """A whole day: the 16 night ticks have λ^T ≈ 0 and nothing to coordinate."""
    days = [DAY, DAY_2]
    env = TsoDsoEvEnv(load_scenario(SCENARIO, FULL), provider=provider, split="test", days=days)
    env.core.reset_arrays(day=DAY)
    return env.core


def test_following_the_oracle_reproduces_its_schedule_and_prices(core_16) -> None:
    """The EVs execute the program's set-points exactly, and the DSO's per-tick OPF settles at
    the program's own LMPs: the joint optimum is the equilibrium the environment reproduces."""
    core = core_16
    core.reset_arrays(day=DAY)
    plan = solve_centralised(ev_day_of(core), grid_day_of(core))
    method = load_method("oracle", core)
    core.reset_arrays(day=DAY)
    method.begin_day(core)
    s = plan.schedule
    for t in range(core.n_ticks):
        _, _, _, info = core.step_arrays(method.act(None))
        d = info["dispatch"]
        np.testing.assert_allclose(d["p_kw"], s.p_kw[t], atol=1e-4)
        np.testing.assert_allclose(d["q_kvar"], s.q_kvar[t], atol=1e-4)
        np.testing.assert_allclose(d["fr_kw"], s.fr_kw[t], atol=1e-4)
        np.testing.assert_allclose(
            info["lmp_p_gbp_per_kwh"], plan.p_lmp_gbp_per_kwh[t, core.bus_index], atol=1e-5
        )


@pytest.mark.full
def test_the_oracle_bounds_every_method_on_sample_days(core_96, provider) -> None:
    """On whole December days the perfect-foresight optimum earns at least what the rules, the
    trained policies and ADMM earn, each executed in the same environment (ev.forecast:
    declared, the default); under ``perfect`` its execution is its program."""
    core = core_96
    shipped = [str(SCENARIO.parents[2] / f"policies/{f}") for f in POLICIES]
    for day, specs in (
        (DAY, ["rule:uncoordinated", "rule:price_following", *shipped, "admm"]),
        (DAY_2, ["rule:uncoordinated", "rule:price_following", *shipped]),
    ):
        oracle, _ = evaluate_day(core, load_method("oracle", core), day)
        for spec in specs:
            row, _ = evaluate_day(core, load_method(spec, core), day)
            assert row["total_gbp"] <= oracle["total_gbp"] + 1e-6, (day, spec, row["total_gbp"])
        assert oracle["n_voltage_violations"] == 0
    # Under perfect the declared departures are the real ones: the oracle meets every target,
    # and the κ penalty it pays is the program's own choice (R̃ where holding it all would cost
    # more, or cannot be held), so executed FR revenue less penalty is the program's FR value.
    scenario = load_scenario(SCENARIO, {**FULL, "ev.forecast": "perfect"})
    core = TsoDsoEvEnv(scenario, provider=provider, split="test", days=[DAY, DAY_2]).core
    for day in (DAY, DAY_2):
        oracle, _ = evaluate_day(core, load_method("oracle", core), day)
        assert oracle["user_satisfaction"] == 1.0 and oracle["n_voltage_violations"] == 0
        core.reset_arrays(day=day)
        plan = solve_centralised(ev_day_of(core), grid_day_of(core))
        executed_fr_gbp = oracle["fr_revenue_gbp"] - oracle["penalty_gbp"]
        assert executed_fr_gbp == pytest.approx(plan.fr_value_gbp, abs=1e-3), day


@pytest.mark.full
def test_admm_converges_to_the_centralised_optimum(core_96) -> None:
    """The same two-scenario problem, solved by ADMM between the station groups and the DSO and
    in one program, reaches the same value, with residuals that fall."""
    core = core_96
    core.reset_arrays(day=DAY)
    ev = ev_day_of(core)
    grid = grid_day_of(core, reduced_cases(core.dso, DAY, 2))
    central = solve_centralised(ev, grid)
    res = solve_admm(ev, grid, station_groups(core.fleet.station_index), AdmmConfig())
    assert res.converged and res.iterations < AdmmConfig().max_iterations
    assert res.welfare_gbp == pytest.approx(central.welfare_gbp, rel=1e-3)
    r = np.array(res.primal_residual_kw)
    assert (
        r[-1] < 0.01 * r[0] and res.dual_residual_gbp_per_kw[-1] < res.dual_residual_gbp_per_kw[0]
    )
    g = len(station_groups(core.fleet.station_index))
    assert res.messages == 2 * g * res.iterations
    np.testing.assert_allclose(res.schedule.fr_kw.sum(), central.schedule.fr_kw.sum(), rtol=1e-2)


def test_fast_forward_selection_by_hand() -> None:
    """Four scenarios on a line at 0, 1, 10, 11 (equally likely): keeping two keeps one of each
    pair, and each kept one takes its neighbour's probability."""
    x = np.array([0.0, 1.0, 10.0, 11.0])
    dist = np.abs(x[:, None] - x[None, :])
    kept, prob = fast_forward_selection(dist, np.full(4, 0.25), 2)
    assert sorted(kept.tolist()) in ([0, 2], [0, 3], [1, 2], [1, 3])
    np.testing.assert_allclose(prob, [0.5, 0.5])
    kept1, prob1 = fast_forward_selection(dist, np.array([0.1, 0.2, 0.3, 0.4]), 1)
    assert kept1.tolist() == [2] and prob1.tolist() == [1.0]  # the weighted median


def test_scenarios_come_from_training_days_of_the_same_kind(core_16) -> None:
    days = candidate_days(DAY)  # a Saturday
    assert days and all(d.month in (1, 11) and d.weekday() >= 5 for d in days)
    cases = reduced_cases(core_16.dso, DAY, 3)
    assert len(cases) == 3 and sum(c.probability for c in cases) == pytest.approx(1.0)
    assert all(dt.date.fromisoformat(c.label) in days for c in cases)
    GridDay(core_16.dso.opf, np.zeros(16), cases)  # the probabilities pass GridDay's check
    june = candidate_days(dt.date(2016, 6, 1))  # a Wednesday: its neighbours' weekdays
    assert {d.month for d in june} == {5, 7} and all(d.weekday() < 5 for d in june)


def test_with_firm_fr_the_oracle_holds_up_to_r_hat_where_it_cannot_hold_all(core_16) -> None:
    """R̂ is planned on the declared session; an EV may not be able to hold all of it in the
    realised one (2016-12-04 under declared made the day infeasible with R = R̂). The oracle
    holds R̂ wherever it can and what it can elsewhere, as the environment's mapping does."""
    import dataclasses

    import cvxpy as cp

    from tsodso_baselines.day_problem import EvBlock

    ev = ev_day_of(core_16)
    on = ev.plan.connected[: ev.n_ticks]
    i = int(np.flatnonzero(on.any(0))[0])  # an EV plugged in somewhere in the window
    too_much = np.where(on, 4.0 * ev.limits.p_max_kw[None, :], 0.0)  # > P_ceil − P_floor ≤ 2 P̄
    firm = dataclasses.replace(ev, fr_firm_kw=too_much, fr_scheduled_kw=too_much).select([i])
    block = EvBlock(firm)
    prob = cp.Problem(cp.Maximize(block.value_gbp), block.constraints)
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == "optimal"
    held = block.r.value[on[:, i], 0]
    assert (held <= 2.0 * ev.limits.p_max_kw[i] + 1e-6).all() and held.max() > 0
    # A holdable R̂ is held in full: R's price makes the oracle take all of it.
    small = np.where(on, 0.1 * ev.limits.p_max_kw[None, :], 0.0)
    firm = dataclasses.replace(ev, fr_firm_kw=small, fr_scheduled_kw=small).select([i])
    block = EvBlock(firm)
    cp.Problem(cp.Maximize(block.value_gbp), block.constraints).solve(solver=cp.CLARABEL)
    np.testing.assert_allclose(block.r.value[on[:, i], 0], small[on[:, i], i], atol=1e-5)


def test_with_pooled_firm_fr_the_oracle_holds_the_pools_award_between_its_evs(core_16) -> None:
    """ev.firm_pool: host: a pool's EVs hold its award together. The EV whose R̃ it is stays
    away; held per EV, nobody holds it, pooled, the other EV of the pool holds all of it (the
    per-EV cap R ≤ R̃·A is gone, the pool's Σ R ≤ award binds instead)."""
    import dataclasses

    import cvxpy as cp

    from tsodso_baselines.day_problem import EvBlock

    ev = ev_day_of(core_16)
    on = ev.plan.connected[: ev.n_ticks]
    both = np.flatnonzero(on.all(axis=0))[:2]  # two EVs plugged in all window
    assert both.size == 2
    r = np.zeros_like(ev.fr_scheduled_kw)
    r[: ev.n_ticks, both[0]] = 0.2 * ev.limits.p_max_kw[both[0]]
    conn = ev.plan.connected.copy()
    conn[:, both[0]] = False  # the EV with the R̃ does not come
    away = dataclasses.replace(ev, plan=dataclasses.replace(ev.plan, connected=conn))
    award = r[:, both].sum(axis=1, keepdims=True)
    pooled = dataclasses.replace(
        away, fr_scheduled_kw=r, fr_pool_of=np.zeros(ev.n, dtype=int), fr_pool_award_kw=award
    ).select(both)
    block = EvBlock(pooled)
    cp.Problem(cp.Maximize(block.value_gbp), block.constraints).solve(solver=cp.CLARABEL)
    np.testing.assert_allclose(block.r.value[:, 0], 0.0, atol=1e-6)
    np.testing.assert_allclose(block.r.value[:, 1], award[: ev.n_ticks, 0], atol=1e-5)
    per_ev = EvBlock(dataclasses.replace(away, fr_scheduled_kw=r).select(both))
    cp.Problem(cp.Maximize(per_ev.value_gbp), per_ev.constraints).solve(solver=cp.CLARABEL)
    np.testing.assert_allclose(per_ev.r.value, 0.0, atol=1e-6)


def test_under_pooled_firm_fr_the_oracle_holds_its_own_share_of_each_award(provider) -> None:
    """ev.firm_pool: host (declared, the default forecast): the oracle's program shares each
    pool's award between its EVs, and the EVs then hold exactly that share (less the solver
    margin), not the pools' own re-plans: the FR it delivers is the FR it planned."""
    from ev_agents.firm_reserve import SLACK_KW

    over = {**OVERRIDES, "ev.fr_delivery": "firm", "ev.firm_pool": "host"}
    core = TsoDsoEvEnv(
        load_scenario(SCENARIO, over), provider=provider, split="test", days=[DAY]
    ).core
    method = load_method("oracle", core)
    core.reset_arrays(day=DAY)
    pool_of, award = core.fleet_day.pooled_award()
    method.begin_day(core)
    plan = solve_centralised(ev_day_of(core), grid_day_of(core))
    assert core.fleet_day.firm_replans == 0
    for t in range(core.n_ticks):
        _, _, _, info = core.step_arrays(method.act(None))
        fr = info["dispatch"]["fr_kw"]
        want = np.maximum(plan.schedule.fr_kw[t] - SLACK_KW, 0.0)
        np.testing.assert_allclose(fr, want, atol=1e-4)
        for k in range(award.shape[1]):
            assert fr[pool_of == k].sum() <= award[t, k] + 1e-6
    assert core.fleet_day.firm_replans == 0
