"""The day-ahead extras of the observation (``ev.observation``: time, price, window)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ev_agents.observation import (
    GRID_FEATURES,
    OBS_BOUNDS,
    OBSERVATIONS,
    RANK_FEATURES,
    WINDOW_FEATURES,
    day_ahead_features,
    layout_of,
)
from tsodso_core.clock import TICK_H, TICKS_PER_DAY

pytestmark = pytest.mark.fast


def _reference(t, n_ticks, ttd, conn, lam_t, lam_fr):
    """One EV at a time: the window t … t + k − 1 of the pending (declared) deadline."""
    rows = []
    for i in range(len(conn)):
        if not conn[i]:
            rows.append([0.0] * len(WINDOW_FEATURES))
            continue
        k = int(min(max(ttd[i], 1), n_ticks - t)) if np.isfinite(ttd[i]) else 1
        wt, wf = lam_t[t : t + k], lam_fr[t : t + k]
        rows.append(
            [
                float(np.mean(wt)),
                float(np.min(wt)),
                float(np.max(wt)),
                int(np.argmin(wt)) * TICK_H,
                float(np.mean(wf)),
                float(np.max(wf)),
                int(np.argmax(wf)) * TICK_H,
            ]
        )
    return np.array(rows)


@pytest.mark.parametrize("tick", [0, 37, 95])
def test_window_features_match_a_per_ev_loop(tick: int) -> None:
    rng = np.random.default_rng(tick)
    n, n_ticks = 40, TICKS_PER_DAY
    lam_t = rng.normal(0.05, 0.03, n_ticks)  # negative prices too
    lam_fr = rng.gamma(2.0, 0.01, n_ticks)
    ttd = rng.integers(1, 60, n).astype(float)
    ttd[::7] = np.inf  # no deadline pending
    conn = rng.random(n) < 0.7
    got = day_ahead_features(tick, n_ticks, ttd, conn.astype(float), lam_t, lam_fr)
    want = _reference(tick, n_ticks, ttd, conn, lam_t, lam_fr)
    for j, key in enumerate(WINDOW_FEATURES):
        np.testing.assert_allclose(got[key], want[:, j], rtol=0, atol=1e-15, err_msg=key)
    assert got["lmp_t_gbp_per_kwh"] == lam_t[tick]
    phase = 2 * np.pi * tick / TICKS_PER_DAY
    assert got["time_of_day_sin"] == pytest.approx(np.sin(phase))
    assert got["time_of_day_cos"] == pytest.approx(np.cos(phase))
    for key in WINDOW_FEATURES:  # inside the bounds the observation space states
        lo, hi = OBS_BOUNDS[key]
        assert (got[key] >= lo).all() and (got[key] <= hi).all()


def test_prices_beyond_the_window_or_the_horizon_change_nothing() -> None:
    """Only λ over t … t + k − 1 (the declared window, inside the horizon) enters."""
    rng = np.random.default_rng(3)
    lam_t, lam_fr = rng.random(96), rng.random(96)
    ttd, conn = np.array([4.0, 10.0]), np.ones(2)
    a = day_ahead_features(20, 40, ttd, conn, lam_t, lam_fr)
    lam_t2, lam_fr2 = lam_t.copy(), lam_fr.copy()
    lam_t2[30:], lam_fr2[30:] = 9.0, 9.0  # after both windows (20 + 10 = 30)
    b = day_ahead_features(20, 40, ttd, conn, lam_t2, lam_fr2)
    for key in WINDOW_FEATURES:
        np.testing.assert_array_equal(a[key], b[key])
    lam_t2[25] = -5.0  # inside the second EV's window only
    c = day_ahead_features(20, 40, ttd, conn, lam_t2, lam_fr2)
    assert c["window_lmp_t_min_gbp_per_kwh"][0] == a["window_lmp_t_min_gbp_per_kwh"][0]
    assert c["window_lmp_t_min_gbp_per_kwh"][1] == -5.0 and c["hours_to_lmp_t_min"][1] == 1.25


@pytest.mark.parametrize("tick", [0, 37, 95])
def test_rank_features_count_the_windows_cheaper_and_dearer_hours(tick: int) -> None:
    rng = np.random.default_rng(10 + tick)
    n, n_ticks = 40, TICKS_PER_DAY
    lam_t = np.round(rng.normal(0.05, 0.03, n_ticks), 2)  # rounded: ties with the present too
    ttd = rng.integers(1, 60, n).astype(float)
    ttd[::7] = np.inf
    conn = rng.random(n) < 0.7
    got = day_ahead_features(tick, n_ticks, ttd, conn.astype(float), lam_t, lam_t)
    for i in range(n):
        k = int(min(max(ttd[i], 1), n_ticks - tick)) if np.isfinite(ttd[i]) else 1
        w = lam_t[tick : tick + k]
        want = (np.sum(w < w[0]) * TICK_H, np.sum(w > w[0]) * TICK_H) if conn[i] else (0.0, 0.0)
        assert (got["window_hours_cheaper"][i], got["window_hours_dearer"][i]) == want
    assert (got["window_hours_cheaper"] + got["window_hours_dearer"] < n_ticks * TICK_H).all()


def test_the_layouts_grow_step_by_step_and_bad_names_are_refused() -> None:
    names = list(OBSERVATIONS)
    assert names == ["paper", "base", "time", "price", "window", "grid", "rank"]
    for a, b in itertools.pairwise(names[:-2]):
        assert OBSERVATIONS[b][: len(OBSERVATIONS[a])] == OBSERVATIONS[a]
    assert OBSERVATIONS["grid"] == OBSERVATIONS["base"] + GRID_FEATURES  # beside the steps
    assert OBSERVATIONS["rank"] == OBSERVATIONS["price"] + RANK_FEATURES
    assert all(k in OBS_BOUNDS for layout in OBSERVATIONS.values() for k in layout)
    with pytest.raises(ValueError, match="use one of"):
        layout_of("everything")
