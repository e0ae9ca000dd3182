"""``train.action_noise_scale``: a run that trains on a narrower Gaussian samples, scores and
measures it alike (offline and on a learning EV host), and saves the network's own std."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ev_agents.checkpoint import flatten_parameters
from ev_agents.network import ActorCritic
from ev_agents.observation import OBS_LAYOUT
from lapg_trainer.algos import SharedLearner, shared_log_prob
from lapg_trainer.config import TrainConfig
from lapg_trainer.edge import EdgeLearner

pytestmark = pytest.mark.fast

N = 4
IDS = [f"ev{i:04d}" for i in range(N)]
GROUPS = np.arange(N) % 2


def _obs(seed: int = 3) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, 1.0, size=(N, len(OBS_LAYOUT)))


def test_the_rollout_samples_and_scores_the_scaled_gaussian() -> None:
    obs = _obs()
    one = SharedLearner(OBS_LAYOUT, IDS, GROUPS, TrainConfig(seed=0))
    half = SharedLearner(OBS_LAYOUT, IDS, GROUPS, TrainConfig(seed=0, action_noise_scale=0.5))
    # the same θ⁰: the scale is not a weight
    np.testing.assert_array_equal(flatten_parameters(one.policy), flatten_parameters(half.policy))
    one.begin_iteration(0)
    half.begin_iteration(0)
    a, b = one.act(obs), half.act(obs)
    mean, std = one.policy.mean_std(obs)  # the network's own Gaussian
    eps = (a.raw_actions - mean) / std
    np.testing.assert_allclose(b.raw_actions, mean + 0.5 * std * eps, rtol=0, atol=1e-6)
    want = torch.distributions.Normal(torch.tensor(mean), torch.tensor(0.5 * std))
    np.testing.assert_allclose(
        b.log_prob, want.log_prob(torch.tensor(b.raw_actions)).sum(-1).numpy(), atol=1e-4
    )
    assert b.log_prob.mean() > a.log_prob.mean() + 2.0  # 3 dims × log 2 narrower
    # the step's KL is measured on the same narrower Gaussian
    o = half._normalised(obs.astype(np.float32)[:, None, :])[:, 0].float()
    lp = shared_log_prob(half.policy, half.params, o, torch.from_numpy(b.raw_actions).float())
    np.testing.assert_allclose(lp.detach().numpy(), b.log_prob, atol=1e-4)


def test_the_saved_policy_keeps_the_networks_std() -> None:
    half = SharedLearner(OBS_LAYOUT, IDS, GROUPS, TrainConfig(seed=0, action_noise_scale=0.25))
    state = half.policy.state_dict()
    plain = ActorCritic(OBS_LAYOUT, TrainConfig().hidden_sizes, min_std=TrainConfig().min_std)
    assert state.keys() == plain.state_dict().keys()
    plain.load_state_dict(state)
    obs = _obs(5)
    _, std_file = plain.mean_std(obs)
    _, std_run = half.policy.mean_std(obs)
    np.testing.assert_allclose(std_run, 0.25 * std_file, rtol=1e-6)


def test_a_learning_host_samples_as_the_offline_trainer() -> None:
    """graph = offline: a host's rows of the fleet's draw under the same scale."""
    cfg = TrainConfig(seed=0, action_noise_scale=0.5)
    offline = SharedLearner(OBS_LAYOUT, IDS, GROUPS, cfg)
    rows = list(range(N))  # one host of the whole fleet: the same batch, so bit for bit
    host = EdgeLearner(OBS_LAYOUT, cfg, rows, N, GROUPS[rows])
    on = offline.policy.obs_norm
    norm = (on.mean.tolist(), on.var.tolist(), float(on.count))
    host.begin(0, "2016-03-02", 0, flatten_parameters(offline.policy), norm, 0.0)  # as broadcast
    offline.begin_iteration(0)
    obs = _obs(7)
    a = offline.act(obs)
    b = host.act(obs[rows])
    np.testing.assert_array_equal(b.raw_actions, a.raw_actions[rows])
    np.testing.assert_array_equal(b.log_prob, a.log_prob[rows])


def test_a_scale_out_of_range_is_refused() -> None:
    with pytest.raises(ValueError, match="std_scale must be in"):
        ActorCritic(OBS_LAYOUT, std_scale=0.0)
    with pytest.raises(ValueError, match="std_scale must be in"):
        ActorCritic(OBS_LAYOUT, std_scale=1.5)
