"""The package's Clarabel (``clarabel_solver``) hands Clarabel the same data as cvxpy's own.

Its restructuring of the parameter tensor must be cvxpy's product to the bit (entries, order,
explicit zeros), on a synthetic program with every cone it handles and on ADMM's own programs
(the DSO's Z-update and a station group's X-update of the small real case); a program with
another cone (exponential) falls back to cvxpy's code. Real solves, no mocks.
"""

from __future__ import annotations

import datetime as dt

import cvxpy as cp
import numpy as np
import pytest
from small_scenario import OVERRIDES, SCENARIO

from tsodso_baselines import admm
from tsodso_baselines.clarabel_solver import CLARABEL_SOLVER, restructure
from tsodso_baselines.oracle import ev_day_of, grid_day_of
from tsodso_baselines.scenarios import reduced_cases
from tsodso_core.scenario import load_scenario
from tsodso_env.env import TsoDsoEvEnv

pytestmark = pytest.mark.fast

DAY = dt.date(2016, 3, 2)


def _bits(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64).view(np.int64)


def _same_tensor(a, b) -> bool:
    a, b = a.tocoo(), b.tocoo()
    return (
        a.shape == b.shape
        and np.array_equal(a.row, b.row)
        and np.array_equal(a.col, b.col)
        and np.array_equal(_bits(a.data), _bits(b.data))
    )


def _same_matrix(a, b) -> bool:
    a, b = a.tocsc(), b.tocsc()
    return (
        a.shape == b.shape
        and np.array_equal(a.indptr, b.indptr)
        and np.array_equal(a.indices, b.indices)
        and np.array_equal(_bits(a.data), _bits(b.data))
    )


def assert_same_data(make) -> None:
    """``make()`` builds a fresh parametrised problem twice; both solvers' data agree bitwise."""
    ours, theirs = make(), make()
    d_ours, _, _ = ours.get_problem_data(CLARABEL_SOLVER)
    d_theirs, _, _ = theirs.get_problem_data(cp.CLARABEL)
    assert _same_tensor(d_ours["param_prob"].A, d_theirs["param_prob"].A)
    assert ("P" in d_ours) == ("P" in d_theirs)
    for key in ("A", "P") if "P" in d_ours else ("A",):
        assert _same_matrix(d_ours[key], d_theirs[key]), key
    for key in ("b", "c"):
        assert np.array_equal(_bits(d_ours[key]), _bits(d_theirs[key])), key
    ours.solve(solver=CLARABEL_SOLVER)
    theirs.solve(solver=cp.CLARABEL)
    assert ours.status == theirs.status
    for u, v in zip(ours.variables(), theirs.variables(), strict=True):
        assert np.array_equal(_bits(u.value), _bits(v.value))


def synthetic() -> cp.Problem:
    rng = np.random.default_rng(3)
    x = cp.Variable((6, 4))
    y = cp.Variable(5, nonneg=True)
    t = cp.Variable()
    w = cp.Parameter(nonneg=True, value=0.7)
    target = cp.Parameter((6, 4), value=rng.normal(size=(6, 4)))
    m = rng.normal(size=(5, 6))
    m[0, :] = 0.0  # rows of zeros: explicit zeros in the tensor
    cons = [
        cp.SOC(cp.vec(1.0 + y[:4], order="C"), x[:2] * w, axis=0),  # 4 cones of dimension 3
        cp.SOC(t, cp.vec(x, order="C")),  # one long cone
        cp.SOC(y[0] + 2.0, y[1]),  # a scalar x
        m @ x[:, 0] <= y,
        cp.sum(x, axis=0) == w * target[0],
        x >= -3.0,
    ]
    objective = cp.sum_squares(w * x - target) + t + cp.sum(y)
    return cp.Problem(cp.Minimize(objective), cons)


def test_the_synthetic_program_gets_cvxpys_data_to_the_bit() -> None:
    assert_same_data(synthetic)


def _with_exp_cone() -> cp.Problem:
    x = cp.Variable(3)
    a = cp.Parameter(value=2.0)
    return cp.Problem(
        cp.Minimize(cp.sum(x)), [cp.ExpCone(x[0], cp.Constant(1.0), x[1]), x[1] >= a, x <= 5]
    )


def _unformatted(problem: cp.Problem, solver) -> object:
    """The ParamConeProg the solver's format_constraints receives."""
    _, chain, _ = problem.get_problem_data(solver)
    for reduction in chain.reductions[:-1]:
        problem, _ = reduction.apply(problem)
    return problem


def test_other_cones_fall_back_to_cvxpy() -> None:
    assert restructure(_unformatted(_with_exp_cone(), CLARABEL_SOLVER)) is None
    assert restructure(_unformatted(synthetic(), CLARABEL_SOLVER)) is not None
    assert_same_data(_with_exp_cone)


@pytest.fixture(scope="module")
def admm_programs(provider):
    scenario = load_scenario(SCENARIO, {**OVERRIDES, "ev.forecast": "declared"})
    core = TsoDsoEvEnv(scenario, provider=provider, split="train", days=[DAY]).core
    core.reset_arrays(day=DAY)
    ev = ev_day_of(core, declared=True)
    grid = grid_day_of(core, reduced_cases(core.dso, core.day, 2))
    groups = admm.station_groups(core.fleet.station_index)
    buses = np.array([int(np.unique(ev.bus_index[g])[0]) for g in groups])
    return ev, grid, groups, buses


def _with_values(prog, seed: int):
    rng = np.random.default_rng(seed)
    prog.sqrt_rho.value = 0.03
    prog.target_p.value = rng.normal(size=prog.target_p.shape)
    prog.target_q.value = rng.normal(size=prog.target_q.shape)
    return prog.problem


def test_admms_dso_and_group_programs_get_cvxpys_data_to_the_bit(admm_programs) -> None:
    ev, grid, groups, buses = admm_programs
    assert_same_data(lambda: _with_values(admm._Dso(grid, buses, ev.horizon), 1))
    assert_same_data(lambda: _with_values(admm._Group([ev.select(groups[0])], [1.0]), 2))


def test_a_stalled_program_is_retried_with_more_regularisation() -> None:
    """day_problem.solve's retries, in order: the tight tolerance, Clarabel's defaults, then a
    10× static regularisation (the oracle's program that stalled twice on InsufficientProgress
    solves with it); a program that fails all three still raises. The retry logic only: the
    problem is a stand-in that records the settings it was asked to solve with."""
    from tsodso_baselines.day_problem import solve

    class Stalls:
        def __init__(self, failures: int) -> None:
            self.failures, self.calls, self.status = failures, [], None

        def solve(self, **kw) -> None:
            self.calls.append(kw)
            if len(self.calls) <= self.failures:
                raise cp.error.SolverError("InsufficientProgress")
            self.status = "optimal"

    twice = Stalls(2)
    solve(twice, 1e-7)
    assert [sorted(k for k in c if k != "solver") for c in twice.calls] == [
        ["tol_feas", "tol_gap_abs", "tol_gap_rel"],
        [],
        ["static_regularization_constant"],
    ]
    assert twice.calls[2]["static_regularization_constant"] == 1e-7
    once = Stalls(0)
    solve(once, 1e-7)
    assert len(once.calls) == 1  # a program that solves is solved once, as before
    with pytest.raises(cp.error.SolverError):
        solve(Stalls(3), 1e-7)
