"""PPO as PPO (issue 21 §3): ``train.epochs`` × ``train.minibatches`` exchanges per iteration on
the same data move the probability ratio away from 1, so the clipped surrogate binds; one
exchange (the paper's one-step variants) leaves the ratio at 1 while the gradient is taken."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from small_scenario import synthetic_episode

from ev_agents.observation import OBS_LAYOUT
from lapg_trainer.algos import IndependentLearner, SharedLearner, exchange_ticks
from lapg_trainer.config import TrainConfig

pytestmark = pytest.mark.fast

N, T = 4, 12
IDS = [f"ev{i:04d}" for i in range(N)]
GROUPS = np.arange(N) % 2


def test_each_epoch_visits_every_tick_once_in_its_minibatches() -> None:
    cfg = TrainConfig(seed=0, epochs=3, minibatches=4)
    ticks = exchange_ticks(T, cfg, np.random.default_rng(0))
    assert len(ticks) == 12
    for e in range(3):
        epoch = torch.cat(ticks[4 * e : 4 * e + 4])
        assert sorted(epoch.tolist()) == list(range(T))
        assert all(bool((t[1:] > t[:-1]).all()) for t in ticks[4 * e : 4 * e + 4])
    assert [t.tolist() for t in exchange_ticks(T, TrainConfig(seed=0), None)] == [list(range(T))]
    # more minibatches than ticks: the empty ones are dropped, not exchanged
    assert len(exchange_ticks(3, cfg.replace(minibatches=5), np.random.default_rng(0))) == 9


@pytest.mark.parametrize("algo", ["dppo", "ppo"])
def test_several_exchanges_move_the_ratio_so_the_clip_binds(algo: str) -> None:
    def one_iteration(epochs: int, minibatches: int):
        cfg = TrainConfig(algo=algo, seed=5, epochs=epochs, minibatches=minibatches, actor_lr=1e-4)
        if algo == "dppo":
            learner = SharedLearner(OBS_LAYOUT, IDS, GROUPS, cfg)
        else:
            learner = IndependentLearner(OBS_LAYOUT, IDS, cfg)
        return learner.update(synthetic_episode(learner.act, N, T, 7))

    one, many = one_iteration(1, 1), one_iteration(4, 3)
    assert (one.exchanges, many.exchanges) == (1, 12)
    assert many.uploads == 12 * N  # every agent takes part in every exchange
    # a small step leaves every ratio within 1 ± ε; twelve on the same data do not
    assert one.clip_fraction == 0.0 and many.clip_fraction >= 0.1
    assert many.approx_kl > 10 * one.approx_kl > 0


def test_independent_ppo_guards_its_one_rate_and_keeps_it_in_its_state() -> None:
    """All agents' networks step with one Adam rate: the guard moves it for all of them."""
    cfg = TrainConfig(algo="ppo", seed=0, actor_lr=1e-3, target_kl=1e-7)  # every KL is larger
    learner = IndependentLearner(OBS_LAYOUT, IDS, cfg)
    rates = []
    for k in range(3):
        learner.begin_iteration(k)
        stats = learner.update(synthetic_episode(learner.act, N, T, k))
        rates.append(stats.actor_lr)
        assert stats.approx_kl > 2 * cfg.target_kl
    assert rates == pytest.approx([1e-3, 1e-3 / 1.5, 1e-3 / 1.5**2])
    assert learner.actor_lr == pytest.approx(1e-3 / 1.5**3)
    again = IndependentLearner(OBS_LAYOUT, IDS, cfg)
    again.load_state_dict(learner.state_dict())
    assert again.actor_lr == learner.actor_lr
    fixed = IndependentLearner(OBS_LAYOUT, IDS, cfg.replace(target_kl=0.0))
    fixed.update(synthetic_episode(fixed.act, N, T, 0))
    assert fixed.actor_lr == 1e-3
