"""Firm FR through the live graph: the TSO's two rounds over DDS (``ev.fr_delivery: firm``).

The TSO publishes a first round (``first_round`` true) and waits; each EV host answers on
``/ev/reserve_offer`` with R̂ of its EVs; the TSO re-plans with every agent's offer and publishes
the final schedule; only then do the DSO and the hosts run the day, the hosts holding the final
R̃'. The graph's final schedule and the EVs' delivered FR equal the environment's two rounds.
"""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from graphutil import REPO

pytestmark = [pytest.mark.graph, pytest.mark.full]
SCENARIO = REPO / "config" / "scenarios" / "ieee33_test_day.yaml"
N_TICKS, N_EV = 12, 8
OVERRIDES = {
    "ev.n_ev": N_EV,
    "tso.enabled": True,
    "dso.substation_price.source": "tso",
    "ev.fr_delivery": "firm",
}


@pytest.fixture(scope="module")
def shared_cache(tmp_path_factory) -> Path:
    """One day-ahead cache for this file's two launches: the TSO's first round (the same
    forecast in both) is solved once; each re-plan with offers has its own key."""
    return tmp_path_factory.mktemp("firm-cache")


def _reserve_kw(day_ahead: dict, agents: list[str]) -> np.ndarray:
    return np.array([[p["ev_reserve_kw"][a] for a in agents] for p in day_ahead["periods"]])


def test_the_tso_replans_with_the_hosts_offers_and_the_hosts_hold_it(
    launch, ros_domain: int, shared_cache: Path, monkeypatch
) -> None:
    monkeypatch.setenv("TSODSO_CACHE_DIR", str(shared_cache))
    args = [str(SCENARIO), "--ticks", str(N_TICKS), "--verbose"]
    for k, v in OVERRIDES.items():
        args += ["--set", f"{k}={str(v).lower() if isinstance(v, bool) else v}"]
    run = launch(*args)
    assert run.wait(240) == 0, run.output[-6000:]
    log = run.output
    assert "first round for 2016-12-07 out" in log
    assert log.count("offered the TSO firm reserve for 4 EVs") == 2  # both station hosts
    assert f"re-planned with the firm offers of {N_EV} EV agents" in log
    # The DSO took only the final schedule, after the first round (never bought at its LMP).
    assert log.index("first round for 2016-12-07 out") < log.index("received the TSO day-ahead")
    run_dir = run.run_dir()
    first = json.loads((run_dir / "day_ahead_first_round.json").read_text())
    final = json.loads((run_dir / "day_ahead.json").read_text())
    agents = list(final["ev_agent_ids"])
    r_first, r_final = _reserve_kw(first, agents), _reserve_kw(final, agents)
    assert (r_final <= r_first + 1e-6).all()

    # The environment's two rounds of the same day: the same offer and re-plan (each host
    # solves R̂ for its own EVs, the environment for all at once: equal to solver tolerance).
    from ev_agents.firm_reserve import SLACK_KW
    from tsodso_core.scenario import load_scenario, parse_override
    from tsodso_env.env import TsoDsoEvEnv

    over = {k: v for k, v in (parse_override(f"{k}={v}") for k, v in OVERRIDES.items())}
    scenario = load_scenario(SCENARIO, {**over, "n_ticks": N_TICKS})
    env = TsoDsoEvEnv(scenario, split="test", days=[dt.date(2016, 12, 7)])
    env.core.reset_arrays(day=dt.date(2016, 12, 7))
    cols = [env.core.agent_ids.index(a) for a in agents]
    np.testing.assert_allclose(r_final, env.core.schedule.fr_scheduled_kw[:, cols], atol=1e-4)
    lmp = np.array(
        [[p["lmp_gbp_per_mwh"][b] for b in final["bus_names"]] for p in final["periods"]]
    )
    np.testing.assert_allclose(lmp, env.core.schedule.lmp_gbp_per_mwh, rtol=1e-6, atol=1e-6)

    # Every connected EV held its final R̃' in every tick (less firm_reserve.SLACK_KW).
    ev = pd.read_csv(run_dir / "ev.csv")
    assert len(ev) == N_TICKS * N_EV and (ev["dispatch_settled"] == 1).all()
    col = {a: j for j, a in enumerate(agents)}
    want = np.array([r_final[t, col[a]] for t, a in zip(ev["tick"], ev["ev_id"], strict=True)])
    on = ev["connected"].to_numpy() == 1
    # R̃' stays due while an EV is away (under declared, one the TSO scheduled as declared can
    # be away): it holds nothing, so κ applies and the frequency report counts the shortfall
    np.testing.assert_allclose(ev["fr_scheduled_kw"], want, atol=1e-9)
    held = ev["fr_kw"].to_numpy()
    assert (held[~on] == 0).all()
    assert (held[on] >= want[on] - SLACK_KW - 1e-6).all() and (held <= want + 1e-6).all()
    assert want[on].sum() > 0  # the EVs carried reserve in the window


def test_pooled_hosts_hold_in_the_graph_what_the_environment_holds(
    launch, ros_domain: int, shared_cache: Path, monkeypatch
) -> None:
    """ev.firm_pool: host under declared (home EVs leaving in the window): each station's host
    offers and holds for its EVs together over DDS, re-planning as its EVs come and go; every
    EV's FR of every tick equals the environment's two rounds and pooled holding of the same
    day (to solver tolerance), and no host holds more than its award."""
    from tsodso_core.scenario import load_scenario, parse_override
    from tsodso_env.env import TsoDsoEvEnv
    from tsodso_experiments.evaluate import load_method

    monkeypatch.setenv("TSODSO_CACHE_DIR", str(shared_cache))
    pooled = {
        **OVERRIDES,
        "ev.firm_pool": "host",
        "ev.firm_pool_margin": 0.3,
        "ev.policy": "rule:price_following",
    }
    args = [str(SCENARIO), "--ticks", str(N_TICKS), "--verbose"]
    for k, v in pooled.items():
        args += ["--set", f"{k}={str(v).lower() if isinstance(v, bool) else v}"]
    run = launch(*args)
    assert run.wait(240) == 0, run.output[-6000:]
    ev = pd.read_csv(run.run_dir() / "ev.csv")
    assert len(ev) == N_TICKS * N_EV and (ev["dispatch_settled"] == 1).all()

    over = dict(parse_override(f"{k}={v}") for k, v in pooled.items())
    scenario = load_scenario(SCENARIO, {**over, "n_ticks": N_TICKS})
    core = TsoDsoEvEnv(scenario, split="test", days=[dt.date(2016, 12, 7)]).core
    method = load_method("rule:price_following", core)
    obs, _ = core.reset_arrays(day=dt.date(2016, 12, 7))
    method.begin_day(core)
    fr_env = []
    for _ in range(N_TICKS):
        obs, _, _, info = core.step_arrays(method.act(obs))
        fr_env.append(info["dispatch"]["fr_kw"])
    col = {a: j for j, a in enumerate(core.agent_ids)}
    want = np.array([fr_env[t][col[a]] for t, a in zip(ev["tick"], ev["ev_id"], strict=True)])
    np.testing.assert_allclose(ev["fr_kw"], want, rtol=0, atol=1e-5)
    by_host = ev.groupby(["host", "tick"])[["fr_kw", "fr_scheduled_kw"]].sum()
    assert (by_host["fr_kw"] <= by_host["fr_scheduled_kw"] + 1e-6).all()
    assert by_host["fr_kw"].sum() > 0
