"""The stage-2 POMG environment: PettingZoo API, seeding, vectorised == per-agent, disk cache.

Real solvers throughout: the TSO's FC-UC (SCIP + Clarabel) on a short window of 8 ticks (00:00 to
02:00, solved once per (fleet, day) into a temporary cache) and the DSO's DistFlow every tick.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import os
from pathlib import Path

import numpy as np
import pytest
from ev_reference import as_reference
from pettingzoo.test import parallel_api_test, parallel_seed_test

from ev_agents.dispatch import ActionError
from ev_agents.observation import OBS_LAYOUT
from tso_node.schedules import DayAheadProvider, default_case_path
from tsodso_core.clock import TICK_H
from tsodso_core.scenario import load_scenario
from tsodso_env.env import EnvConfigError, TsoDsoEvEnv

pytestmark = pytest.mark.fast

ROOT = Path(__file__).resolve().parents[2]
N_TICKS = 8
N_EV = 12
DAYS = (dt.date(2016, 3, 2), dt.date(2016, 6, 7))  # training days whose 8-tick FC-UC is quick
# Home EVs leave between 00:15 and 01:45, so the window has departures (the departure guarantee
# of the mapping binds), trips and plugged-in and away EVs side by side.
EARLY_HOME = {"home": {"departure_h": {"mean": 1.0, "std": 0.5, "low": 0.25, "high": 1.75}}}
COL = {k: i for i, k in enumerate(OBS_LAYOUT)}


@pytest.fixture(scope="module")
def scenario() -> dict:
    return load_scenario(ROOT / "config/scenarios/ieee33_test_day.yaml", {"n_ticks": N_TICKS})


@pytest.fixture(scope="module")
def provider(tmp_path_factory: pytest.TempPathFactory) -> DayAheadProvider:
    """One provider (and cache folder) for the module: each (fleet, day) is solved once."""
    return DayAheadProvider(cache_dir=tmp_path_factory.mktemp("day_ahead"))


def make_env(scenario: dict, provider: DayAheadProvider, **kw) -> TsoDsoEvEnv:
    kw.setdefault("n_ev", N_EV)
    kw.setdefault("days", DAYS)
    return TsoDsoEvEnv(scenario, provider=provider, **kw)


def test_parallel_api(scenario: dict, provider: DayAheadProvider) -> None:
    env = make_env(scenario, provider)
    parallel_api_test(env, num_cycles=N_TICKS + 2)


def test_parallel_api_with_the_day_ahead_extras(scenario: dict, provider: DayAheadProvider) -> None:
    """ev.observation: window adds time, λT and the window summaries, inside their bounds."""
    from ev_agents.observation import OBSERVATIONS

    env = make_env({**scenario, "ev": {**scenario["ev"], "observation": "window"}}, provider)
    assert env.core.obs_layout == OBSERVATIONS["window"]
    parallel_api_test(env, num_cycles=N_TICKS + 2)
    with pytest.raises(EnvConfigError, match=r"ev\.observation 'all' is unknown"):
        make_env({**scenario, "ev": {**scenario["ev"], "observation": "all"}}, provider)
    assert env.agents == []  # all done after the day's last tick
    assert env.core.tick == N_TICKS


def test_the_grid_layout_observes_the_voltages_settled_last_tick(
    scenario: dict, provider: DayAheadProvider
) -> None:
    """ev.observation: grid adds the voltage at the EV's bus and the feeder's lowest, both of
    the tick settled before (tick 0: the base solve without EVs), never of the tick to come."""
    env = make_env({**scenario, "ev": {**scenario["ev"], "observation": "grid"}}, provider)
    core = env.core
    obs, info = core.reset_arrays(day=DAYS[0])
    bus, low = (
        core.obs_layout.index("bus_voltage_pu"),
        core.obs_layout.index("feeder_voltage_min_pu"),
    )
    volts = np.asarray(info["grid"]["voltage_pu"])
    for _ in range(N_TICKS):
        np.testing.assert_array_equal(obs[:, bus], volts[core.bus_index])
        np.testing.assert_array_equal(obs[:, low], volts.min())
        a = np.tile([0.0, 1.0, 0.0], (core.n, 1))  # every EV charging: the voltages fall
        obs, _, _, info = core.step_arrays(a)
        volts = np.asarray(info["grid"]["voltage_pu"])
    assert obs[:, low].max() < 1.0


def test_parallel_seed(scenario: dict, provider: DayAheadProvider) -> None:
    parallel_seed_test(lambda: make_env(scenario, provider), num_cycles=N_TICKS)


def test_episode_terminates_or_truncates(scenario: dict, provider: DayAheadProvider) -> None:
    env = make_env(scenario, provider)
    obs, infos = env.reset(seed=3)
    assert set(obs) == set(env.possible_agents) == set(infos)
    assert env.core.day in DAYS
    for t in range(N_TICKS):
        assert len(env.agents) == N_EV  # everyone stays for the whole day
        acts = {a: env.action_space(a).sample() for a in env.agents}
        obs, _, term, trunc, infos = env.step(acts)
        last = t == N_TICKS - 1
        assert all(v == last for v in trunc.values())  # 8 < 96 ticks: a truncated day
        assert not any(term.values())
        for a in env.possible_agents:
            assert env.observation_space(a).contains(obs[a])
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def _run(env: TsoDsoEvEnv, seed: int, actions: list[np.ndarray]) -> list[tuple]:
    obs, _ = env.core.reset_arrays(seed=seed)
    out = [(obs, None, None)]
    for a in actions:
        obs, rew, _, info = env.core.step_arrays(a)
        d = info["dispatch"]
        out.append((obs, rew, np.stack([d["p_kw"], d["q_kvar"], d["fr_kw"]], axis=1)))
    return out


def test_vectorised_equals_per_agent(scenario: dict, provider: DayAheadProvider) -> None:
    """Same seed, same actions: the numpy path and the one-EV-at-a-time path agree to 1e-9."""
    rng = np.random.default_rng(11)
    actions = [rng.uniform(-1.5, 1.5, size=(N_EV, 3)) for _ in range(N_TICKS)]
    actions[2][:, 1] = np.inf  # clipped to full charging
    actions[3][:, 1] = -np.inf  # clipped to full discharging, departures still guaranteed
    actions[4][:, 0] = 1.0  # all the FR reserve offered
    vec = make_env(scenario, provider, fleet_cfg=EARLY_HOME)
    ref = as_reference(make_env(scenario, provider, fleet_cfg=EARLY_HOME))
    a, b = _run(vec, 5, actions), _run(ref, 5, actions)
    assert vec.core.day == ref.core.day
    connected_any = False
    for (oa, ra, da), (ob, rb, db) in zip(a, b, strict=True):
        np.testing.assert_allclose(oa, ob, rtol=0, atol=1e-9)
        if ra is not None:
            np.testing.assert_allclose(ra, rb, rtol=0, atol=1e-9)
            np.testing.assert_allclose(da, db, rtol=0, atol=1e-9)
            connected_any |= bool(np.abs(da).sum() > 0)
    assert connected_any  # the comparison covered EVs that did something
    plan = vec.core.fleet_day.plan
    assert (plan.departure_tick < N_TICKS).any()  # and departures inside the window
    # the mapping guarantees the declared target by the declared departure: only an EV that left
    # before it, or needed more than it declared, leaves short (ev.forecast: declared)
    short = vec.core.fleet_day.departure_shortfall_kwh()
    early = plan.departure_tick < plan.declared_departure_tick
    more = plan.departure_target_kwh > plan.declared_target_kwh
    assert np.all((early | more)[short > 1e-9])


def test_step_is_consistent_with_its_inputs(scenario: dict, provider: DayAheadProvider) -> None:
    """Prices, aggregation, reward and observations fit together as eq. reward dso says."""
    env = make_env(scenario, provider, fleet_cfg=EARLY_HOME, kappa_gbp_per_kw_h=0.07)
    core = env.core
    obs, _ = core.reset_arrays(seed=0, day=DAYS[1])
    sched = core.schedule
    # λ^T is the TSO LMP at the DSO's transmission bus, GBP/MWh → GBP/kWh.
    lmp = sched.day_ahead["periods"][0]["lmp_gbp_per_mwh"][sched.bus_names[sched.dso_bus_index]]
    assert sched.substation_price_gbp_per_kwh[0] == pytest.approx(lmp / 1000.0)
    rng = np.random.default_rng(2)
    for t in range(N_TICKS):
        conn = core.fleet_day.connected.copy()
        e0 = core.fleet_day.energy_kwh.copy()
        np.testing.assert_array_equal(obs[:, COL["connected"]], conn.astype(float))
        np.testing.assert_allclose(obs[:, COL["fr_scheduled_kw"]], sched.fr_scheduled_kw[t] * conn)
        assert np.all(obs[:, COL["fr_price_gbp_per_kw_h"]] == sched.fr_price_gbp_per_kw_h[t])
        obs, rew, done, info = core.step_arrays(rng.uniform(-1, 1, size=(N_EV, 3)))
        d, res = info["dispatch"], core.last_result
        assert res.substation_price_gbp_per_kwh == pytest.approx(
            sched.substation_price_gbp_per_kwh[t]
        )
        # The feeder saw the EVs' per-bus sums: a direct solve with them gives the same LMPs.
        ev_p, ev_q = np.zeros(core.n_bus), np.zeros(core.n_bus)
        for i, bus in enumerate(core.fleet.bus):
            ev_p[core.dso.feeder.bus_index(int(bus))] += d["p_kw"][i]
            ev_q[core.dso.feeder.bus_index(int(bus))] += d["q_kvar"][i]
        direct = core.dso.solve_tick(t, sched.substation_price_gbp_per_kwh[t], ev_p, ev_q)
        np.testing.assert_allclose(direct.p_lmp_gbp_per_kwh, res.p_lmp_gbp_per_kwh, atol=1e-9)
        np.testing.assert_allclose(direct.voltage_pu, info["grid"]["voltage_pu"], atol=1e-9)
        lp, lq = info["lmp_p_gbp_per_kwh"], info["lmp_q_gbp_per_kvarh"]
        np.testing.assert_array_equal(lp, res.p_lmp_gbp_per_kwh[core.bus_index])
        expect = (
            info["fr_price_gbp_per_kw_h"] * d["fr_kw"]
            - 0.07 * (d["fr_scheduled_kw"] - d["fr_kw"])
            - lp * d["p_kw"]
            + lq * d["q_kvar"]
        ) * TICK_H
        np.testing.assert_allclose(rew, expect, rtol=0, atol=1e-12)
        away = ~d["connected"]
        # an EV away holds nothing and pays κ on the R̃ scheduled for it (its declared session)
        assert np.all(d["p_kw"][away] == 0) and np.all(d["fr_kw"][away] == 0)
        np.testing.assert_array_equal(
            d["fr_scheduled_kw"], np.asarray(sched.fr_scheduled_kw[t], dtype=float)
        )
        np.testing.assert_allclose(
            rew[away], -0.07 * d["fr_scheduled_kw"][away] * TICK_H, rtol=0, atol=1e-15
        )
        # The next observation carries the prices just settled and the advanced energy.
        np.testing.assert_array_equal(obs[:, COL["lmp_p_gbp_per_kwh"]], lp)
        np.testing.assert_array_equal(obs[:, COL["lmp_q_gbp_per_kvarh"]], lq)
        eta = core.fleet.limits.efficiency
        gain = (np.maximum(d["p_kw"], 0) * eta + np.minimum(d["p_kw"], 0) / eta) * TICK_H
        travel = core.fleet_day.plan.travel_energy_kwh[t]
        expect_e = np.where(conn, e0 + gain, e0 - travel)
        np.testing.assert_allclose(obs[:, COL["energy_kwh"]], expect_e, atol=1e-6)
        assert done == (t == N_TICKS - 1)
    assert info["end_of_day"]["user_satisfaction"] == core.fleet_day.user_satisfaction()


def test_cache_is_used_on_the_second_reset(scenario: dict, tmp_path: Path, caplog) -> None:
    day = DAYS[0]
    first = DayAheadProvider(cache_dir=tmp_path)
    env = make_env(scenario, first)
    env.reset(options={"day": day})
    assert (first.n_solves, first.n_disk_loads) == (1, 0)
    files = list(tmp_path.glob(f"{day.isoformat()}-*.json"))
    assert len(files) == 1
    mtime = files[0].stat().st_mtime_ns
    s1 = env.core.schedule
    env.reset(options={"day": day.isoformat()})
    assert (first.n_solves, first.n_memory_hits) == (1, 1)

    # A new process (here: a new provider) finds the file and does not solve again.
    second = DayAheadProvider(cache_dir=tmp_path)
    env2 = make_env(scenario, second)
    env2.reset(options={"day": day})
    assert (second.n_solves, second.n_disk_loads) == (0, 1)
    assert files[0].stat().st_mtime_ns == mtime
    s2 = env2.core.schedule
    np.testing.assert_array_equal(s1.substation_price_gbp_per_kwh, s2.substation_price_gbp_per_kwh)
    np.testing.assert_array_equal(s1.fr_price_gbp_per_kw_h, s2.fr_price_gbp_per_kw_h)
    np.testing.assert_array_equal(s1.fr_scheduled_kw, s2.fr_scheduled_kw)

    # Another fleet is another key (a second file); a damaged file is re-solved, not trusted.
    make_env(scenario, second, n_ev=N_EV - 1).reset(options={"day": day})
    assert second.n_solves == 1
    assert len(list(tmp_path.glob(f"{day.isoformat()}-*.json"))) == 2
    files[0].write_text("{not json")
    third = DayAheadProvider(cache_dir=tmp_path)
    env3 = make_env(scenario, third)
    with caplog.at_level(logging.WARNING, logger="tso_node.schedules"):
        env3.reset(options={"day": day})
    assert third.n_solves == 1 and "unusable day-ahead cache file" in caplog.text
    assert json.loads(files[0].read_text())["format"] == "tsodso-day-ahead-cache"
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def test_bad_input_gives_clear_errors(scenario: dict, provider: DayAheadProvider) -> None:
    env = make_env(scenario, provider)
    with pytest.raises(RuntimeError, match="reset"):
        env.core.step_arrays(np.zeros((N_EV, 3)))
    env.reset(seed=1)
    with pytest.raises(ActionError, match=r"shape \(12, 3\)"):
        env.core.step_arrays(np.zeros((N_EV, 2)))
    bad = np.zeros((N_EV, 3))
    bad[4, 2] = np.nan
    with pytest.raises(ActionError, match=r"ev0004.*NaN"):
        env.core.step_arrays(bad)
    acts = {a: np.zeros(3) for a in env.agents}
    acts["ev0003"] = np.zeros(4)
    with pytest.raises(ActionError, match="ev0003"):
        env.step(acts)
    acts["ev0003"] = [0.0, np.nan, 0.0]
    with pytest.raises(ActionError, match="ev0003"):
        env.step(acts)
    del acts["ev0003"]
    with pytest.raises(ActionError, match=r"missing.*ev0003"):
        env.step(acts)
    assert env.core.tick == 0  # nothing was applied
    with pytest.raises(EnvConfigError, match="test split"):
        env.reset(options={"day": dt.date(2016, 12, 7)})
    with pytest.raises(EnvConfigError, match="split"):
        make_env(scenario, provider, split="test", days=[dt.date(2016, 3, 2)])
    with pytest.raises(EnvConfigError, match="unknown features"):
        make_env(scenario, provider, obs_layout=("energy_kwh", "speed_kmh"))
    with pytest.raises(EnvConfigError, match="stations"):
        TsoDsoEvEnv({**scenario, "dso": {**scenario["dso"], "stations": []}}, provider=provider)


def test_defaults_splits_and_scenario_section(scenario: dict, provider: DayAheadProvider) -> None:
    env = TsoDsoEvEnv(scenario)  # no provider: the default TSO case (nothing solved yet)
    assert env.core.provider.case_path.resolve() == default_case_path().resolve()
    assert env.core.provider.case_path.resolve() == (ROOT / "config/cases/tso_6bus.yaml")
    assert len(env.possible_agents) == (scenario.get("ev", {}).get("n_ev") or 120)
    train = TsoDsoEvEnv(scenario, n_ev=4, provider=provider)
    test = TsoDsoEvEnv(scenario, n_ev=4, provider=provider, split="test")
    assert len(train.core.days) == 335 and all(d.month < 12 for d in train.core.days)
    assert len(test.core.days) == 31 and all(d.month == 12 for d in test.core.days)
    sc = {**scenario, "ev": {**scenario["ev"], "n_ev": 7, "kappa_gbp_per_kw_h": 0.3}}
    env = TsoDsoEvEnv(sc, provider=provider)
    assert len(env.possible_agents) == 7 and env.core.kappa_gbp_per_kw_h == 0.3


def test_unwritable_cache_keeps_the_schedule(scenario: dict, tmp_path: Path, caplog) -> None:
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    provider = DayAheadProvider(cache_dir=blocker / "day_ahead")
    env = make_env(scenario, provider)
    with caplog.at_level(logging.WARNING, logger="tso_node.schedules"):
        env.reset(options={"day": DAYS[1]})
    assert "cannot write the day-ahead cache" in caplog.text
    assert env.core.schedule.cache_path is None and provider.n_solves == 1
    env.core.step_arrays(np.zeros((N_EV, 3)))  # the solved schedule is used all the same


@pytest.mark.parametrize(
    ("fr_delivery", "forecast", "observation"),
    [
        ("priced", "perfect", "base"),
        ("firm", "perfect", "base"),
        ("priced", "declared", "base"),
        ("firm", "declared", "base"),
        ("priced", "declared", "window"),
        ("priced", "declared", "rank"),
        ("priced", "declared", "grid"),
    ],
)
def test_live_host_matches_the_environment(
    scenario: dict, provider: DayAheadProvider, fr_delivery: str, forecast: str, observation: str
) -> None:
    """The EV host node's core sees, does and earns exactly what the environment does, so a
    policy trained offline behaves the same in the live graph; with firm FR both hold R̂. Under
    ev.forecast: declared (home EVs leaving inside the window) the host holds only its EVs'
    declarations and the realised day, as the environment does. With the day-ahead extras
    (``window``) the host builds them from its schedule and its EVs' declarations alone; with
    the grid extras (``grid``) from the voltages its settlements carry."""
    from ev_agents.host import EvHost, HostSchedule
    from ev_agents.network import ActorCritic
    from ev_agents.observation import layout_of

    ev = {**scenario["ev"], "n_ev": N_EV, "fr_delivery": fr_delivery, "forecast": forecast}
    ev["observation"] = observation
    if forecast == "declared":
        ev["fleet"] = EARLY_HOME
    env = make_env({**scenario, "ev": ev}, provider)
    core = env.core
    obs, _ = core.reset_arrays(day=DAYS[0])
    live = {**scenario, "day": DAYS[0], "ev": ev}
    host = EvHost(live, [], "test_host")
    assert host.ev_ids == list(core.agent_ids)
    host.set_schedule(
        HostSchedule(core.schedule.fr_price_gbp_per_kw_h, core.schedule.fr_scheduled_kw)
    )
    assert (host.fleet_day.firm is None) == (fr_delivery == "priced")
    host.start(core.schedule.substation_price_gbp_per_kwh)
    policy = ActorCritic(layout_of(observation), seed=11)
    assert core.obs_layout == policy.obs_layout
    for t in range(N_TICKS):
        np.testing.assert_allclose(host.observations(policy.obs_layout), obs, rtol=0, atol=1e-12)
        d = host.act(policy)
        obs, rewards, _, info = core.step_arrays(policy.act(obs, deterministic=True))
        np.testing.assert_allclose(d.p_kw, info["dispatch"]["p_kw"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(d.fr_kw, info["dispatch"]["fr_kw"], rtol=0, atol=1e-12)
        if fr_delivery == "firm":
            held = core.fleet_day.firm.reserve_kw[t] * info["dispatch"]["connected"]
            np.testing.assert_allclose(info["dispatch"]["fr_kw"], held, rtol=0, atol=1e-9)
        res = core.last_result
        _, rw, _ = host.settle(res.p_lmp_gbp_per_kwh, res.q_lmp_gbp_per_kvarh, res.voltage_pu)
        np.testing.assert_allclose(rw.total_gbp, rewards, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(
        host.fleet_day.departure_shortfall_kwh(), core.fleet_day.departure_shortfall_kwh()
    )
    if forecast == "declared":
        plan = core.fleet_day.plan
        assert (plan.departure_tick[:N_EV] != plan.declared_departure_tick).any()


def test_firm_hosts_with_the_fleet_split_hold_what_the_environment_holds(
    scenario: dict, provider: DayAheadProvider
) -> None:
    """Firm FR with the EVs split over two hosts: each host solves R̂ for its own EVs only, the
    environment for the whole fleet at once; the EVs are independent, so both hold the same."""
    from ev_agents.host import EvHost, HostSchedule
    from ev_agents.network import ActorCritic

    ev = {**scenario["ev"], "n_ev": N_EV, "fr_delivery": "firm"}
    env = make_env({**scenario, "ev": ev}, provider)
    core = env.core
    obs, _ = core.reset_arrays(day=DAYS[0])
    live = {**scenario, "day": DAYS[0], "ev": ev}
    ids = list(core.agent_ids)
    hosts = [EvHost(live, [], f"host_{k}", ev_ids=ids[k::2]) for k in (0, 1)]
    cols = [np.array([ids.index(a) for a in h.ev_ids]) for h in hosts]
    assert sorted(np.concatenate(cols).tolist()) == list(range(N_EV))
    assert all(core.fleet_day.firm.reserve_kw[:, c].any() for c in cols)  # both hold reserve
    for h, c in zip(hosts, cols, strict=True):
        sched = core.schedule
        h.set_schedule(HostSchedule(sched.fr_price_gbp_per_kw_h, sched.fr_scheduled_kw[:, c]))
        h.start(sched.substation_price_gbp_per_kwh)
        np.testing.assert_allclose(
            h.fleet_day.firm.reserve_kw, core.fleet_day.firm.reserve_kw[:, c], rtol=0, atol=1e-5
        )
    policy = ActorCritic(seed=11)
    for _ in range(N_TICKS):
        held = [h.act(policy).fr_kw for h in hosts]
        obs, _, _, info = core.step_arrays(policy.act(obs, deterministic=True))
        for h, c, r in zip(hosts, cols, held, strict=True):
            np.testing.assert_allclose(r, info["dispatch"]["fr_kw"][c], rtol=0, atol=1e-5)
            res = core.last_result
            h.settle(res.p_lmp_gbp_per_kwh, res.q_lmp_gbp_per_kvarh)


def test_sampled_hosts_with_the_fleet_split_act_as_the_environment_sampled(
    scenario: dict, provider: DayAheadProvider
) -> None:
    """``ev.action_seed``: two live hosts with every other EV act with the policy's sampled
    actions, each EV's ε its own stream (``action_noise`` by fleet index, times
    ``ev.action_noise_scale``), so together they dispatch what the environment dispatches
    sampling the whole fleet at once, not the mean."""
    from ev_agents.host import EvHost, HostSchedule
    from ev_agents.network import ActorCritic, action_noise, sampled_actions

    env = make_env(scenario, provider)
    core = env.core
    obs, _ = core.reset_arrays(day=DAYS[0])
    ev = {**scenario["ev"], "n_ev": N_EV, "action_seed": 3, "action_noise_scale": 0.5}
    live = {**scenario, "day": DAYS[0], "ev": ev}
    ids = list(core.agent_ids)
    hosts = [EvHost(live, [], f"host_{k}", ev_ids=ids[k::2]) for k in (0, 1)]
    cols = [np.array([ids.index(a) for a in h.ev_ids]) for h in hosts]
    sched = core.schedule
    for h, c in zip(hosts, cols, strict=True):
        h.set_schedule(HostSchedule(sched.fr_price_gbp_per_kw_h, sched.fr_scheduled_kw[:, c]))
        h.start(sched.substation_price_gbp_per_kwh)
    policy = ActorCritic(seed=11)
    eps = 0.5 * action_noise(3, DAYS[0].toordinal(), range(N_EV), N_TICKS)
    apart = 0.0
    for t in range(N_TICKS):
        p_host = [h.act(policy).p_kw for h in hosts]
        actions = sampled_actions(*policy.mean_std(obs), eps[:, t])
        apart = max(apart, float(np.abs(actions - policy.act(obs, deterministic=True)).max()))
        obs, _, _, info = core.step_arrays(actions)
        res = core.last_result
        for h, c, p in zip(hosts, cols, p_host, strict=True):  # float32 of a smaller batch
            np.testing.assert_allclose(p, info["dispatch"]["p_kw"][c], rtol=0, atol=1e-6)
            h.settle(res.p_lmp_gbp_per_kwh, res.q_lmp_gbp_per_kvarh)
    assert apart > 0.1  # sampled, not the mean


def test_firm_fr_holds_the_tsos_replan_of_the_offer_and_is_secure(
    scenario: dict, provider: DayAheadProvider
) -> None:
    """Firm FR: the EVs offer R̂ of the first round, the TSO re-plans (tso_node.firm_replan),
    the EVs hold the re-plan's R̃' in full, and with what they deliver every period's nadir and
    RoCoF are within their limits; the re-plan is cached beside the first round. Under
    ``perfect``: with declarations an EV that leaves early cannot hold what it offered (the
    delivered FR then falls below R̃', as the frequency report shows)."""
    from ev_agents.network import ActorCritic
    from tsodso_experiments.evaluate import day_frequency

    ev = {**scenario["ev"], "n_ev": N_EV, "fr_delivery": "firm", "forecast": "perfect"}
    env = make_env({**scenario, "ev": ev}, provider)
    core = env.core
    obs, _ = core.reset_arrays(day=DAYS[0])
    sched = core.schedule
    first = provider.schedule(core.fleet.day_ahead(DAYS[0]), DAYS[0], N_TICKS)
    report = sched.day_ahead["firm_replan"]
    assert sched.cache_key != first.cache_key and sched.cache_path.is_file()
    assert (core.firm_offer_kw <= first.fr_scheduled_kw + 1e-6).all()
    assert (sched.fr_scheduled_kw <= core.firm_offer_kw + 1e-9).all()
    # The EVs hold all of the re-plan, less firm_reserve.SLACK_KW (kept for solver tolerance).
    from ev_agents.firm_reserve import SLACK_KW

    held = core.fleet_day.firm.reserve_kw
    assert (held >= sched.fr_scheduled_kw - SLACK_KW - 1e-9).all()
    assert len(report["offer_mw"]) == N_TICKS
    policy, fr_kw = ActorCritic(seed=5), []
    for _ in range(N_TICKS):
        obs, _, _, info = core.step_arrays(policy.act(obs, deterministic=True))
        fr_kw.append(info["dispatch"]["fr_kw"])
    for row in day_frequency(core, DAYS[0], fr_kw):
        assert row["nadir_delivered_hz"] >= row["nadir_limit_hz"] - 1e-6, row
        assert row["rocof_hz_per_s"] <= row["rocof_limit_hz_per_s"] + 1e-6, row
    again = DayAheadProvider(cache_dir=provider.cache_dir)  # another process: from disk
    same = again.replanned_schedule(
        core.fleet.day_ahead(DAYS[0]), DAYS[0], core.firm_offer_kw, N_TICKS
    )
    assert again.n_replans == 0 and again.n_solves == 0
    np.testing.assert_array_equal(same.fr_scheduled_kw, sched.fr_scheduled_kw)
    np.testing.assert_array_equal(same.lmp_gbp_per_mwh, sched.lmp_gbp_per_mwh)


def test_infeasible_days_are_skipped_and_remembered(scenario: dict, tmp_path: Path) -> None:
    """A day the TSO proves infeasible is remembered next to the cache; drawing skips it, and
    forcing it raises with the reason."""
    from tso_node.schedules import DayInfeasibleError

    # A RoCoF limit only met with every unit on: their minimum stable generation (4.48 GW) fits
    # the night demand of 2016-11-27 (5.3-5.7 GW from 00:00 to 02:00) but not of 2016-07-31
    # (3.5-3.9 GW), so the first 8 ticks of one day are secure and of the other infeasible.
    bad, good = dt.date(2016, 7, 31), dt.date(2016, 11, 27)
    provider = DayAheadProvider(
        cache_dir=tmp_path, case_overrides={"frequency.rocof_limit_hz_per_s": 0.246}
    )
    with pytest.raises(EnvConfigError, match="every day"):
        make_env(scenario, provider, days=(bad,)).core.reset_arrays()
    assert len(list(tmp_path.glob(f"{bad.isoformat()}-*.infeasible"))) == 1
    env = make_env(scenario, provider, days=(bad, good))
    days = {env.core.reset_arrays()[1]["day"] for _ in range(4)}
    assert days == {good.isoformat()}
    assert provider.n_solves == 1  # the bad day's verdict came from disk, not a new solve
    with pytest.raises(DayInfeasibleError, match=f"FC-UC of {bad} is infeasible"):
        env.core.reset_arrays(day=bad)


def test_env_copies_and_pickles_as_vector_env_wrappers_need(
    scenario: dict, provider: DayAheadProvider
) -> None:
    """Deep-copied and pickled after a reset, a copy steps exactly as the original does."""
    import copy
    import pickle

    env = make_env(scenario, provider, fleet_cfg=EARLY_HOME)
    assert env.render_mode is None and env.render() is None
    env.reset(seed=3)
    clone = copy.deepcopy(env)
    thawed = pickle.loads(pickle.dumps(env))
    rng = np.random.default_rng(5)
    for _ in range(N_TICKS):
        actions = {a: rng.uniform(-1, 1, 3) for a in env.agents}
        outs = [e.step(actions) for e in (env, clone, thawed)]
        for other in outs[1:]:
            for a in env.possible_agents:
                np.testing.assert_array_equal(outs[0][0][a], other[0][a])
                assert outs[0][1][a] == other[1][a]
    end = outs[0][4][env.possible_agents[0]]["end_of_day"]
    assert end == outs[1][4][env.possible_agents[0]]["end_of_day"]
    # The day's end results are in every agent's info of the last step.
    assert 0.0 <= end["user_satisfaction"] <= 1.0 and end["n_departures"] >= 1
    assert isinstance(end["end_target_met"], bool) and "n_end_targets_met" in end
    with pytest.raises(EnvConfigError, match="render_mode"):
        make_env(scenario, provider, render_mode="human")


def test_env_and_live_graph_draw_one_fleet(scenario: dict, provider: DayAheadProvider) -> None:
    """The env's fleet is the draw the TSO node, the hosts and the launcher make."""
    from ev_agents.host import EvHost
    from tso_node.day_ahead import DayAheadPlanner
    from tsodso_core.fleet import fleet_from_scenario
    from tsodso_env.env import scenario_for_env

    env = make_env(scenario, provider)
    live = scenario_for_env(scenario, n_ev=N_EV)
    fleet = fleet_from_scenario(live)
    assert env.core.fleet.agent_ids == fleet.agent_ids
    for name in ("e_min_kwh", "e_max_kwh", "p_max_kw", "s_max_kva", "efficiency"):
        np.testing.assert_array_equal(
            getattr(env.core.fleet.limits, name), getattr(fleet.limits, name)
        )
    day = DAYS[0]
    planner = DayAheadPlanner.from_scenario({**live, "day": day})
    np.testing.assert_array_equal(
        planner.forecast(day).connected, env.core.fleet.day_ahead(day).connected
    )
    host = EvHost({**live, "day": day}, [s["name"] for s in live["dso"]["stations"]], "h")
    assert host.ev_ids == list(fleet.agent_ids)
    np.testing.assert_array_equal(host.fleet_day.plan.e_init_kwh, fleet.day(day).e_init_kwh)


def test_a_firm_offer_over_scenario_days_holds_in_each_of_them(
    scenario: dict, provider: DayAheadProvider
) -> None:
    """ev.declarations.firm_offer_draws: the EVs offer the least they can hold over their
    declared day and that many scenario days, so the offer is deliverable in every one of them;
    it is at most the declared day's offer and less where a scenario leaves earlier; a host
    offers the same for its EVs."""
    from ev_agents.firm_reserve import SLACK_KW, firm_reserve
    from ev_agents.host import EvHost, HostSchedule

    day = DAYS[0]
    ev = {**scenario["ev"], "n_ev": N_EV, "fr_delivery": "firm", "forecast": "declared"}
    ev["fleet"] = EARLY_HOME
    plain = make_env({**scenario, "ev": ev}, provider).core
    plain.reset_arrays(day=day)
    ev["declarations"] = {**ev.get("declarations", {}), "firm_offer_draws": 4}
    core = make_env({**scenario, "ev": ev}, provider).core
    core.reset_arrays(day=day)
    days = core.fleet.firm_offer_days(day)
    assert len(days) == 4 and plain.fleet.firm_offer_days(day) == []
    first = provider.schedule(core.fleet.day_ahead(day), day, N_TICKS).fr_scheduled_kw
    offer = core.firm_offer_kw
    assert (offer <= plain.firm_offer_kw + 1e-9).all() and offer.sum() < plain.firm_offer_kw.sum()
    e0 = core.fleet_day.plan.e_init_kwh
    for plan in days:  # each scenario's EVs can hold the offer (less the solver margin)
        held = firm_reserve(core.fleet.limits, plan, offer, 0, e0, N_TICKS).reserve_kw
        on = plan.connected[:N_TICKS]
        assert (held[on] >= offer[on] - 2 * SLACK_KW).all()
    host = EvHost({**scenario, "day": day, "ev": ev}, [], "test_host")
    sched = HostSchedule(core.schedule.fr_price_gbp_per_kw_h, first)
    np.testing.assert_allclose(host.firm_offer_kw(sched), offer, rtol=0, atol=1e-6)


def test_pooled_firm_hosts_hold_what_the_environment_holds(
    scenario: dict, provider: DayAheadProvider
) -> None:
    """ev.firm_pool: host under declared with offers over scenario days: each station's host
    offers and holds for its EVs together, the environment for the same pools; their offers
    agree bit for bit, every tick's held FR to solver tolerance (a host's policy forward over
    its own EVs rounds apart from the fleet's, and the pools re-plan from those energies), and
    each pool holds its award in total."""
    from ev_agents.firm_reserve import SLACK_KW
    from ev_agents.host import EvHost, HostSchedule
    from ev_agents.network import ActorCritic

    ev = {**scenario["ev"], "n_ev": N_EV, "fr_delivery": "firm", "firm_pool": "host"}
    ev.update(forecast="declared", fleet=EARLY_HOME)
    ev["declarations"] = {**ev.get("declarations", {}), "firm_offer_draws": 2}
    core = make_env({**scenario, "ev": ev}, provider).core
    obs, _ = core.reset_arrays(day=DAYS[0])
    pools = core.firm_pools()
    assert pools is not None and len(pools) == len(scenario["dso"]["stations"])
    live = {**scenario, "day": DAYS[0], "ev": ev}
    first = provider.schedule(core.fleet.day_ahead(DAYS[0]), DAYS[0], N_TICKS).fr_scheduled_kw
    sched = core.schedule
    hosts = []
    for s, idx in zip(scenario["dso"]["stations"], pools, strict=True):
        h = EvHost(live, [s["name"]], f"host_{s['name']}")
        assert list(h.idx) == list(idx)
        offer = h.firm_offer_kw(HostSchedule(sched.fr_price_gbp_per_kw_h, first[:, idx]))
        np.testing.assert_array_equal(offer, core.firm_offer_kw[:, idx])
        h.set_schedule(HostSchedule(sched.fr_price_gbp_per_kw_h, sched.fr_scheduled_kw[:, idx]))
        h.start(sched.substation_price_gbp_per_kwh)
        hosts.append(h)
    policy = ActorCritic(seed=13)
    for t in range(N_TICKS):
        held = [h.act(policy).fr_kw for h in hosts]
        obs, _, _, info = core.step_arrays(policy.act(obs, deterministic=True))
        for h, idx, r in zip(hosts, pools, held, strict=True):
            np.testing.assert_allclose(r, info["dispatch"]["fr_kw"][idx], rtol=0, atol=1e-5)
            award = sched.fr_scheduled_kw[t, idx].sum()
            assert r.sum() >= award - len(idx) * SLACK_KW - 1e-6 or award == 0
            res = core.last_result
            h.settle(res.p_lmp_gbp_per_kwh, res.q_lmp_gbp_per_kvarh)


def test_a_firm_offer_is_solved_once_then_read_from_the_cache(
    scenario: dict, provider: DayAheadProvider, monkeypatch: pytest.MonkeyPatch
) -> None:
    """tsodso_env.offer_cache: the reset stores the EVs' firm offer under a key of its inputs;
    another environment on the same cache reads it back without solving (the LP is made to
    fail here) and holds the same re-plan; a change of any input is another key."""
    from ev_agents.dispatch import FleetDay
    from tsodso_env import offer_cache

    ev = {**scenario["ev"], "n_ev": N_EV, "fr_delivery": "firm", "forecast": "perfect"}
    core = make_env({**scenario, "ev": ev}, provider).core
    core.reset_arrays(day=DAYS[0])
    first = provider.schedule(core.fleet.day_ahead(DAYS[0]), DAYS[0], N_TICKS)
    fleet_day = FleetDay(
        core.fleet.limits, core.fleet.day(DAYS[0]), declared=core.fleet.declared_day(DAYS[0])
    )
    draws = core.fleet.firm_offer_days(DAYS[0])
    key = offer_cache.offer_key(fleet_day, first.fr_scheduled_kw, N_TICKS, draws, None)
    stored = np.load(offer_cache.offer_file(provider.cache_dir, DAYS[0], key))
    solved = fleet_day.firm_offer_kw(first.fr_scheduled_kw, N_TICKS, draws, None)
    np.testing.assert_array_equal(stored, solved)
    np.testing.assert_array_equal(core.firm_offer_kw, solved)

    def no_solve(*_a, **_k):
        raise AssertionError("the offer was solved again")

    monkeypatch.setattr(FleetDay, "firm_offer_kw", no_solve)
    again = make_env({**scenario, "ev": ev}, DayAheadProvider(cache_dir=provider.cache_dir)).core
    again.reset_arrays(day=DAYS[0])
    np.testing.assert_array_equal(again.firm_offer_kw, solved)
    np.testing.assert_array_equal(again.schedule.fr_scheduled_kw, core.schedule.fr_scheduled_kw)
    monkeypatch.undo()

    other = {
        offer_cache.offer_key(fleet_day, 0.5 * first.fr_scheduled_kw, N_TICKS, draws, None),
        offer_cache.offer_key(fleet_day, first.fr_scheduled_kw, N_TICKS - 1, draws, None),
        offer_cache.offer_key(fleet_day, first.fr_scheduled_kw, N_TICKS, [fleet_day.plan], None),
        offer_cache.offer_key(fleet_day, first.fr_scheduled_kw, N_TICKS, draws, [np.arange(N_EV)]),
    }
    assert len(other) == 4 and key not in other
    with pytest.raises(TypeError, match="cannot hash a dict"):
        offer_cache.offer_key(fleet_day, first.fr_scheduled_kw, N_TICKS, [{"a": 1}], None)
