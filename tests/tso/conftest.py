"""Fixtures of the TSO tests: the case, synthetic fleets and a few solved schedules (cached)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
for p in (HERE, REPO / "ros_ws/src/tso_node", REPO / "ros_ws/src/tsodso_core"):
    if str(p) not in sys.path:  # until the lead's setup.py files exist
        sys.path.insert(0, str(p))

from tso_synthetic_fleet import (  # noqa: E402
    CASE_YAML,
    DAY,
    SHORT_FIRST,
    SHORT_T,
    synthetic_forecast,
)

from tso_node.case import load_tso_case  # noqa: E402
from tso_node.fcuc import solve_day_ahead  # noqa: E402


@pytest.fixture(scope="session")
def case():
    return load_tso_case(CASE_YAML)


@pytest.fixture(scope="session")
def short_forecast():
    return synthetic_forecast(
        n_agents=40, n_periods=SHORT_T, first_period=SHORT_FIRST, cohort_size=150.0
    )


@pytest.fixture(scope="session")
def short_result(case, short_forecast):
    return solve_day_ahead(
        case, short_forecast, DAY, first_period=SHORT_FIRST, time_limit_s=30.0, mip_gap=1e-4
    )


@pytest.fixture(scope="session")
def day_forecast():
    return synthetic_forecast(n_agents=120, cohort_size=50.0)


@pytest.fixture(scope="session")
def day_result(case, day_forecast):
    """The one full 96-period solve of the suite."""
    return solve_day_ahead(case, day_forecast, DAY, time_limit_s=60.0, mip_gap=0.01)
