"""ev.forecast: declared: the day-ahead sees declarations, the day deviates, nothing leaks.

Real fitted errors (config/forecast/acn_declaration_errors.yaml, ACN-Data); no solver.
"""

from __future__ import annotations

import dataclasses
import datetime as dt

import numpy as np
import pytest

from ev_agents.dispatch import FleetDay
from tsodso_core.clock import TICKS_PER_DAY
from tsodso_core.fleet import (
    HOME,
    Fleet,
    FleetConfigError,
    plan_known_at,
    uncertainty_from_scenario,
)

pytestmark = pytest.mark.fast

DAY = dt.date(2016, 12, 8)
N = 60


def _scenario(**decl) -> dict:
    return {"ev": {"forecast": "declared", "declarations": decl}}


@pytest.fixture(scope="module")
def fleets() -> tuple[Fleet, Fleet]:
    stations = [
        {"name": "home_a", "type": "home", "bus": 18},
        {"name": "office_a", "type": "office", "bus": 25},
    ]
    perfect = Fleet.from_config({}, stations, N, seed=4)
    declared = Fleet.from_config({}, stations, N, 4, uncertainty_from_scenario(_scenario()))
    return perfect, declared


def test_perfect_days_are_their_own_declaration(fleets) -> None:
    perfect, _ = fleets
    day, decl = perfect.day(DAY), perfect.declared_day(DAY)
    for f in dataclasses.fields(day):
        a, b = getattr(day, f.name), getattr(decl, f.name)
        same = (
            np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
            if isinstance(a, np.ndarray)
            else a == b
        )
        assert same, f.name
    np.testing.assert_array_equal(perfect.day_ahead(DAY).connected, day.connected)
    assert perfect.forecast_kind == "perfect"


def test_the_day_ahead_is_the_declared_day_and_the_day_deviates(fleets) -> None:
    perfect, declared = fleets
    assert declared.forecast_kind == "declared"
    a = perfect.day_ahead(DAY)
    b = declared.forecast(declared.declared_day(DAY))  # before the presence filter
    for name in ("connected", "travel_energy_kwh", "departure_energy_kwh", "e_init_kwh"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    real, plan = declared.day(DAY), declared.declared_day(DAY)
    np.testing.assert_array_equal(real.declared_departure_tick, plan.departure_tick)
    np.testing.assert_array_equal(real.declared_target_kwh, plan.departure_target_kwh)
    moved = real.departure_tick != plan.departure_tick
    assert moved.mean() > 0.5  # the fitted errors have a spread of hours
    assert (real.departure_tick < plan.departure_tick).any()
    assert (real.departure_tick > plan.departure_tick).any()
    # every realised day keeps its structure: one departure, one arrival, plugged in between
    home = declared.station_type == HOME
    t = np.arange(TICKS_PER_DAY)[:, None]
    dep, arr = real.departure_tick, real.arrival_tick
    expect = np.where(home, (t < dep) | (t >= arr), (t >= arr) & (t < dep))
    np.testing.assert_array_equal(real.connected, expect)
    assert np.all(dep >= 1) and np.all(np.where(home, dep < arr, arr < dep))


def test_plugged_in_evs_know_the_declared_deadline_only(fleets) -> None:
    _, declared = fleets
    real, plan = declared.day(DAY), declared.declared_day(DAY)
    t = np.arange(TICKS_PER_DAY)[:, None]
    before = real.connected & (t < real.departure_tick)
    ttd = np.where(before, real.ticks_to_departure, np.nan)
    expect = np.where(before, np.maximum(plan.departure_tick - t, 1), np.nan)
    np.testing.assert_array_equal(ttd, expect)
    pending = np.where(before, real.pending_target_kwh, np.nan)
    np.testing.assert_array_equal(pending, np.where(before, plan.departure_target_kwh, np.nan))


def _run(fleet: Fleet, plan, declared, actions: np.ndarray) -> tuple[list, FleetDay]:
    fd = FleetDay(fleet.limits, plan, declared=declared)
    seen = []
    while not fd.done:
        seen.append(fd.features())
        fd.advance(fd.dispatch(actions, np.zeros(fleet.n)))
    return seen, fd


def test_what_an_ev_sees_does_not_depend_on_its_future(fleets) -> None:
    """Two realisations of one declared day: each EV's observation features are identical at
    every tick before its two realisations first differ (a plan that read the realised
    departure would see it earlier)."""
    _, fleet = fleets
    plan = fleet.declared_day(DAY)
    days = [fleet.realise(DAY, np.random.default_rng(s)) for s in (1, 2)]
    differ = np.any(days[0].connected != days[1].connected, axis=0) | np.any(
        days[0].travel_energy_kwh != days[1].travel_energy_kwh, axis=0
    )
    first = np.where(
        differ,
        np.argmax(
            (days[0].connected != days[1].connected)
            | (days[0].travel_energy_kwh != days[1].travel_energy_kwh),
            axis=0,
        ),
        TICKS_PER_DAY,
    )
    assert (first < TICKS_PER_DAY).sum() > N // 2
    actions = np.tile([0.3, -0.4, 0.1], (fleet.n, 1))
    runs = [_run(fleet, d, plan, actions)[0] for d in days]
    compared = 0
    for t in range(TICKS_PER_DAY):
        same = first > t
        for key in runs[0][t]:
            np.testing.assert_array_equal(runs[0][t][key][same], runs[1][t][key][same], key)
        compared += int(same.sum())
    assert compared > N * 10


def test_an_early_leaver_leaves_short_and_is_counted(fleets) -> None:
    """With the declared deadline, an EV that leaves well before it may not have its real
    need; the day says so (shortfall, satisfaction) and nothing raises on the road."""
    _, fleet = fleets
    real, plan = fleet.day(DAY), fleet.declared_day(DAY)
    # discharge whenever the mapping allows: the declared deadline alone keeps the energy up
    _, fd = _run(fleet, real, plan, np.tile([0.0, -1.0, 0.0], (fleet.n, 1)))
    short = fd.departure_shortfall_kwh()
    early = real.departure_tick < plan.departure_tick
    assert np.all((short > 0) <= fd.departed())
    assert (short > 0).any() and np.all(early[short > 0])
    assert fd.user_satisfaction() == pytest.approx(1.0 - (short > 0).sum() / fd.departed().sum())
    assert np.all(fd.energy_kwh >= fleet.limits.e_min_kwh - 1e-9)


def test_the_mapping_holds_the_declared_target_at_the_declared_departure(fleets) -> None:
    _, fleet = fleets
    real, plan = fleet.day(DAY), fleet.declared_day(DAY)
    late = np.flatnonzero(
        (real.departure_tick > plan.departure_tick) & (fleet.station_type != HOME)
    )
    assert late.size
    _, fd = _run(fleet, real, plan, np.tile([0.0, -1.0, 0.0], (fleet.n, 1)))
    # an office EV that stays on past its declared departure already had its declared target
    for i in late:
        assert fd.energy_at_departure_kwh[i] >= plan.departure_target_kwh[i] - 1e-6


def test_bad_declaration_settings_give_one_clear_error(tmp_path) -> None:
    with pytest.raises(FleetConfigError, match="site 'mars'"):
        uncertainty_from_scenario(_scenario(site="mars"))
    from tsodso_core.declaration_sampler import DeclarationModelError

    with pytest.raises(DeclarationModelError, match="scripts/fit-forecast"):
        uncertainty_from_scenario(_scenario(model=str(tmp_path / "missing.yaml")))


def test_the_plan_known_at_a_tick_reads_no_later_presence(fleets) -> None:
    """admm-mpc's model of the day at tick t: another realisation that agrees up to t gives
    the same known plan, and it agrees with the realised presence up to t."""
    _, fleet = fleets
    home = fleet.station_type == HOME
    plan = fleet.declared_day(DAY)
    a, b = (fleet.realise(DAY, np.random.default_rng(s)) for s in (1, 2))
    for tick in (0, 20, 36, 60, 80):
        same = np.all(a.connected[: tick + 1] == b.connected[: tick + 1], axis=0)
        ka = plan_known_at(a, plan, tick, home)
        kb = plan_known_at(b, plan, tick, home)
        np.testing.assert_array_equal(ka.connected[: tick + 1], a.connected[: tick + 1])
        for name in ("connected", "ticks_to_departure", "pending_target_kwh"):
            np.testing.assert_array_equal(
                getattr(ka, name)[:, same], getattr(kb, name)[:, same], name
            )
        assert same.sum() > 0
        # an office EV plugged in now is believed to stay until its declared departure
        staying = a.connected[tick] & ~home & (plan.departure_tick > tick + 1)
        assert np.all(ka.connected[tick + 1][staying])


def _assert_same_fields(a, b, skip: tuple[str, ...] = ()) -> None:
    for f in dataclasses.fields(a):
        if f.name not in skip:
            x, y = getattr(a, f.name), getattr(b, f.name)
            assert np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y, f.name


def _filtered_fleet(q: float) -> Fleet:
    stations = [
        {"name": "home_a", "type": "home", "bus": 18},
        {"name": "office_a", "type": "office", "bus": 25},
    ]
    unc = uncertainty_from_scenario(_scenario(presence_min_share=q, presence_draws=20))
    return Fleet.from_config({}, stations, N, 4, unc)


def test_the_tso_counts_on_an_ev_only_where_it_is_likely_there(fleets, monkeypatch) -> None:
    """ev.declarations.presence_min_share q: the day ahead keeps a declared plugged-in tick only
    where the EV is plugged in in at least q of the scenario draws, stays feasible for the
    TSO's energy check, reads nothing of the realised day, and with it less R̃ can fall on EVs
    that are really away (the κ they owe)."""
    from tso_node.errors import EvForecastError
    from tso_node.inputs import agent_energy_bounds

    _, declared = fleets
    full = declared.forecast(declared.declared_day(DAY))
    _assert_same_fields(full, _filtered_fleet(0.0).day_ahead(DAY))  # q = 0: the declared one
    fleet = _filtered_fleet(0.7)
    fc = fleet.day_ahead(DAY)
    share = np.mean([d.connected for d in fleet.scenario_days(DAY, 20)], axis=0)
    assert not (fc.connected & ~full.connected).any()  # never a tick the driver did not declare
    dropped = full.connected & ~fc.connected
    assert dropped.sum() > 0.1 * full.connected.sum()
    assert (share[dropped] < 0.7).all()
    kept_evs = (fc.connected == full.connected).all(axis=0)
    filtered = full.connected & (share >= 0.7)
    fallback = kept_evs & (filtered != full.connected).any(axis=0)
    np.testing.assert_array_equal(fc.connected[:, ~kept_evs], filtered[:, ~kept_evs])
    agent_energy_bounds(fc, TICKS_PER_DAY, False)  # the TSO's own check: no EvForecastError
    assert fallback.any()  # an EV the shorter window would strand keeps its declared one
    strand = dataclasses.replace(full, connected=filtered)
    with pytest.raises(EvForecastError, match="cannot hold the energy"):
        agent_energy_bounds(strand, TICKS_PER_DAY, False)
    _assert_same_fields(full, fc, skip=("connected",))
    # the realised day does not enter: with it out of reach, a fleet that has not memoised the
    # share draws it again and gives the same day ahead
    real = fleet.day(DAY).connected
    monkeypatch.setattr(Fleet, "day", lambda *a, **k: pytest.fail("read the realised day"))
    monkeypatch.setattr(Fleet, "realise", lambda *a, **k: pytest.fail("read the realised day"))
    np.testing.assert_array_equal(_filtered_fleet(0.7).day_ahead(DAY).connected, fc.connected)
    assert (fc.connected & ~real).sum() < 0.5 * (full.connected & ~real).sum()
    with pytest.raises(FleetConfigError, match="presence_min_share"):
        from tsodso_core.fleet import likely_presence

        likely_presence(full, share, 1.5)
