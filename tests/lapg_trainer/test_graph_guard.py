"""The KL guard through the graph (``train.target_kl``), without the graph: what the EV hosts
measure of a step adds up to what the offline trainer measures, and the graph trainer sets its
rate from the hosts' sums as the offline trainer does from its own (lapg_trainer.edge,
lapg_trainer.coordinator). The run through real nodes: tests/graph/test_train_graph.py."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest
import torch
from small_scenario import synthetic_episode

from ev_agents.checkpoint import flatten_parameters
from ev_agents.observation import OBS_LAYOUT
from lapg_trainer import ppo
from lapg_trainer.algos import DIAG_AGENTS, SharedLearner
from lapg_trainer.config import TrainConfig
from lapg_trainer.coordinator import Coordinator, IterationLog
from lapg_trainer.edge import EdgeLearner

pytestmark = pytest.mark.fast

N, T = 4, 12
IDS = [f"ev{i:04d}" for i in range(N)]
GROUPS = np.arange(N) % 2


def _broadcast(policy) -> tuple:
    on = policy.obs_norm
    norm = (on.mean.numpy().copy(), on.var.numpy().copy(), float(on.count))
    return flatten_parameters(policy), norm


def test_the_hosts_step_sums_add_up_to_the_offline_kl() -> None:
    cfg = TrainConfig(algo="dppo", seed=3, actor_lr=3e-3)
    offline = SharedLearner(OBS_LAYOUT, IDS, GROUPS, cfg)
    offline.policy.obs_norm.update(np.random.default_rng(1).normal(size=(50, 8)))
    theta0, norm0 = _broadcast(offline.policy)
    rows = ([0, 2], [1, 3])  # two hosts, each with agents of the first DIAG_AGENTS
    hosts = [EdgeLearner(OBS_LAYOUT, cfg, r, N, GROUPS[r]) for r in rows]
    for h in hosts:
        h.begin(0, "2016-03-02", cfg.seed, theta0, norm0, 0.0)
        assert h.last_step is None  # no earlier episode here
    offline.begin_iteration(0)
    ep = synthetic_episode(offline.act, N, T, 7)
    for k in range(T):  # each host acts on its rows with the fleet's noise, as offline
        for h, r in zip(hosts, rows, strict=True):
            step = h.act(ep.obs[r, k])
            # float32 rounding of the smaller batch's forward pass aside
            np.testing.assert_allclose(step.raw_actions, ep.raw_actions[r, k], atol=1e-6)
            h.settled(ep.rewards_gbp[r, k], ep.connected[r, k])
    for h in hosts:
        h.finish()
    stats = offline.update(ep)  # θ^1, and its KL against θ^0 on the first DIAG_AGENTS
    theta1, norm1 = _broadcast(offline.policy)
    for h in hosts:
        h.begin(1, "2016-06-07", cfg.seed, theta1, norm1, 0.0)
    total = ppo.StepMeasure.total([h.last_step for h in hosts])
    assert total.n_decisions == int(ep.connected.sum())
    kl, clip = total.diagnostics()
    assert stats.approx_kl > 0 and kl == pytest.approx(stats.approx_kl, rel=1e-5, abs=1e-12)
    assert clip == pytest.approx(stats.clip_fraction, abs=1e-12)
    # a later θ without a learned episode in between measures nothing
    hosts[0].begin(3, "2016-06-07", cfg.seed, theta1, norm1, 0.0)
    assert hosts[0].last_step is None
    # a host without agents among the fleet's first DIAG_AGENTS measures nothing
    far = EdgeLearner(OBS_LAYOUT, cfg, [DIAG_AGENTS], DIAG_AGENTS + 1, [0])
    assert far.measured_rows.numel() == 0


def _log(iteration: int, measures: dict[str, ppo.StepMeasure | None]) -> IterationLog:
    log = IterationLog(iteration, "2016-03-02")
    for host, m in measures.items():
        log.reports[host] = {
            "obs_count": 0.0,
            "obs_mean": [],
            "obs_var": [],
            "skipped_agent_ids": [],
            "uploaded_agent_ids": [],
            "step_measured": m is not None,
            "step_kl_sum": m.kl_sum if m else 0.0,
            "step_n_clipped": m.n_clipped if m else 0,
            "step_n_decisions": m.n_decisions if m else 0,
        }
    return log


def test_the_graph_trainer_sets_its_rate_from_the_hosts_sums() -> None:
    cfg = TrainConfig(algo="la-dppo", seed=0, actor_lr=1e-3, target_kl=0.01)
    core = Coordinator(OBS_LAYOUT, IDS, cfg, [dt.date(2016, 3, 2)])
    row = core.apply(_log(0, {"a": None, "b": None}))  # iteration 0: no step before it
    assert row["actor_lr"] == 1e-3 and row["last_step_kl"] == ""
    big = {"a": ppo.StepMeasure(0.3, 1, 10), "b": None, "c": ppo.StepMeasure(0.2, 0, 5)}
    row = core.apply(_log(1, big))  # KL 0.5/15 > 2·target: the step is taken at rate / 1.5
    assert row["last_step_kl"] == pytest.approx(0.5 / 15) and row["last_step_clip_fraction"] == (
        pytest.approx(1 / 15)
    )
    assert row["actor_lr"] == pytest.approx(1e-3 / 1.5) == core.server.actor_lr
    row = core.apply(_log(2, {"a": None}))  # nobody measured: the rate stays
    assert row["actor_lr"] == pytest.approx(1e-3 / 1.5) and row["last_step_kl"] == ""
    row = core.apply(_log(3, {"a": ppo.StepMeasure(1e-4, 0, 10)}))  # small: back up, capped
    assert row["actor_lr"] == pytest.approx(1e-3)
    # without the guard the same reports leave the rate alone (and still log the KL)
    plain = Coordinator(OBS_LAYOUT, IDS, cfg.replace(target_kl=0.0), [dt.date(2016, 3, 2)])
    plain.apply(_log(0, {}))
    row = plain.apply(_log(1, big))
    assert row["actor_lr"] == 1e-3 and row["last_step_kl"] == pytest.approx(0.5 / 15)
    assert torch.is_tensor(core.server.aggregate_actor)
