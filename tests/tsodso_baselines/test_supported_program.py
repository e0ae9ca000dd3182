"""The EV block's variables exist only where they can be non-zero (``supported_variable``): the
same program as the statement with a variable on every EV and tick, whose 0 ≤ x ≤ 0 bounds and
zero-radius cones leave an interior-point method no interior.

The dense statement (``EvBlock(supported=False)``, the block as it was before) is the
reference: both are solved on the first 16 ticks of a real day of 8 EVs (the TSO's schedule,
SimBench demand/PV, Clarabel; the home EVs plugged in, the office ones away) under priced,
per-EV firm and pooled firm FR, and must reach the same optimum; the supported one has fewer
variables and no cone of radius 0.
"""

from __future__ import annotations

import dataclasses
import datetime as dt

import cvxpy as cp
import numpy as np
import pytest
from small_scenario import OVERRIDES, SCENARIO

from tsodso_baselines.day_problem import EvDay, solve, supported_variable
from tsodso_baselines.oracle import CentralisedProgram, centralised_program, ev_day_of, grid_day_of
from tsodso_core.scenario import load_scenario
from tsodso_env.env import TsoDsoEvEnv

pytestmark = pytest.mark.fast

DAY = dt.date(2016, 12, 3)


def _solved(ev: EvDay, grid, supported: bool) -> CentralisedProgram:
    """The oracle's program of the day in one formulation, solved."""
    day = centralised_program(ev, grid, supported)
    solve(day.problem)
    return day


@pytest.fixture(scope="module")
def day(provider):
    env = TsoDsoEvEnv(
        load_scenario(SCENARIO, OVERRIDES), provider=provider, split="test", days=[DAY]
    )
    env.core.reset_arrays(day=DAY)
    return ev_day_of(env.core), grid_day_of(env.core)


def _variants(ev: EvDay) -> dict[str, EvDay]:
    """Priced FR as the day is, per-EV firm FR at half of R̃, and one pool holding 60 % of it."""
    pool = np.zeros(ev.n, dtype=int)
    award = 0.6 * ev.fr_scheduled_kw.sum(axis=1, keepdims=True)
    return {
        "priced": ev,
        "firm": dataclasses.replace(ev, fr_firm_kw=0.5 * ev.fr_scheduled_kw),
        "pooled": dataclasses.replace(ev, fr_pool_of=pool, fr_pool_award_kw=award),
    }


@pytest.mark.parametrize("variant", ["priced", "firm", "pooled"])
def test_the_supported_program_has_the_dense_programs_optimum(day, variant) -> None:
    ev0, grid = day
    ev = _variants(ev0)[variant]
    plugged_share = ev.plan.connected[: ev.n_ticks].mean()
    assert 0.1 < plugged_share < 0.9, "the horizon should have EVs away and plugged in"
    day_s = _solved(ev, grid, supported=True)
    block, prob = day_s.ev_block, day_s.problem
    supported_welfare = -float(prob.value)
    dense_day = _solved(ev, grid, supported=False)  # read before its variables are reassigned
    dense_welfare = -float(dense_day.problem.value)
    dense_vars = sum(v.size for v in dense_day.problem.variables())
    dense = dense_day.ev_block
    # the supported optimum is a point of the dense program (no bound was lost) ...
    for name in ("pc", "pd", "q", "r", "e", "stranded"):
        if getattr(dense, name) is not None:
            getattr(dense, name).value = getattr(block, name).value
    worst = max(float(np.max(c.violation())) for c in dense.constraints)
    assert worst < 1e-6, f"the supported optimum violates the dense program by {worst}"
    # ... and no better than its optimum, to the solver's tolerance (the dense solve is the
    # less accurate one: it ends "inaccurate" on some days, 2e-6 of the welfare off)
    assert supported_welfare == pytest.approx(dense_welfare, rel=1e-5)
    n_vars = sum(v.size for v in prob.variables())
    away = int((~ev.plan.connected[: ev.n_ticks]).sum())
    assert n_vars <= dense_vars - 4 * away, "P^c, P^d, Q, R exist only where an EV is plugged in"
    s = block.schedule()
    off = ~ev.plan.connected[: ev.n_ticks]
    assert np.all(s.p_kw[off] == 0) and np.all(s.q_kvar[off] == 0) and np.all(s.fr_kw[off] == 0)


def test_a_supported_variable_is_zero_off_its_support() -> None:
    support = np.array([[True, False, False], [False, True, True]])
    x = supported_variable(support, nonneg=True)
    assert x.shape == (2, 3)
    prob = cp.Problem(cp.Maximize(cp.sum(x)), [x <= 2.0])
    solve(prob)
    np.testing.assert_allclose(x.value, 2.0 * support, atol=1e-6)
    assert sum(v.size for v in prob.variables()) == support.sum()
    empty = supported_variable(np.zeros((2, 3), dtype=bool))
    assert np.all(empty.value == 0) and not empty.variables()
