"""PPO math (eqs. mappo advantage, mappo value function, mappo clip policy, critic train)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lapg_trainer import ppo

pytestmark = pytest.mark.fast


def test_gae_by_hand() -> None:
    """δ_t = r_t + γV_{t+1} − V_t with V_T = 0; Λ̂_t = Σ_h (γλ)^{h−t} δ_h."""
    r = np.array([[1.0, 2.0, 3.0]])
    v = np.array([[0.5, 1.0, 1.5]])
    adv = ppo.gae(r, v, gamma=0.9, lam=0.8)
    deltas = [1 + 0.9 * 1.0 - 0.5, 2 + 0.9 * 1.5 - 1.0, 3 - 1.5]
    want = [sum(0.72 ** (h - t) * deltas[h] for h in range(t, 3)) for t in range(3)]
    np.testing.assert_allclose(adv[0], want, rtol=1e-12)
    np.testing.assert_allclose(adv[0], [3.8696, 3.43, 1.5], rtol=1e-12)


def test_gae_is_batched_over_agents() -> None:
    rng = np.random.default_rng(0)
    r, v = rng.normal(size=(5, 7)), rng.normal(size=(5, 7))
    adv = ppo.gae(r, v, 0.99, 0.95)
    for i in range(5):
        np.testing.assert_array_equal(adv[i], ppo.gae(r[i : i + 1], v[i : i + 1], 0.99, 0.95)[0])


def test_lambda_one_advantage_is_reward_to_go_minus_value() -> None:
    rng = np.random.default_rng(1)
    r, v = rng.normal(size=(3, 6)), rng.normal(size=(3, 6))
    np.testing.assert_allclose(ppo.gae(r, v, 0.9, 1.0), ppo.reward_to_go(r, 0.9) - v, atol=1e-12)


def test_reward_to_go_by_hand() -> None:
    np.testing.assert_allclose(ppo.reward_to_go(np.array([[1.0, 2.0, 3.0]]), 0.9), [[5.23, 4.7, 3]])


def test_clipped_surrogate_by_hand() -> None:
    """ζ = 1.5: with Λ̂ = +1 the clip binds (1.2), with Λ̂ = −1 the unclipped term (−1.5)."""
    lp = torch.tensor([[math.log(1.5), math.log(1.5), 0.0, 5.0]])
    old = torch.zeros(1, 4)
    adv = torch.tensor([[1.0, -1.0, 2.0, 9.0]])
    mask = torch.tensor([[1.0, 1.0, 1.0, 0.0]])  # the last tick has no decision
    ent = torch.tensor([[1.0, 1.0, 1.0, 1.0]])
    t = ppo.actor_loss(lp, old, adv, ent, mask, clip_epsilon=0.2, entropy_coef=0.1)
    assert float(t.surrogate[0]) == pytest.approx((1.2 - 1.5 + 2.0) / 4)
    assert float(t.entropy[0]) == pytest.approx(3 / 4)
    assert float(t.loss[0]) == pytest.approx(-(1.7 / 4) - 0.1 * 0.75)


def test_critic_loss_and_diagnostics() -> None:
    v, ret = torch.tensor([[1.0, 2.0]]), torch.tensor([[0.0, 4.0]])
    assert float(ppo.critic_loss(v, ret)[0]) == pytest.approx((1 + 4) / 2)
    lp = torch.tensor([[0.0, math.log(2.0)]])
    kl, frac = ppo.diagnostics(lp, torch.zeros(1, 2), torch.ones(1, 2), 0.2)
    assert kl == pytest.approx(((2 - 1) - math.log(2)) / 2)
    assert frac == 0.5


def test_standardise_per_agent_by_hand() -> None:
    """Agent 0: decision ticks 1, 3, 5 → (x − 3)/√(8/3); off-mask ticks 0; agent 1 (one tick) 0."""
    adv = np.array([[9.0, 1.0, 9.0, 3.0, 9.0, 5.0], [7.0, 7.0, 7.0, 7.0, 7.0, 7.0]])
    mask = np.array([[0, 1, 0, 1, 0, 1], [0, 0, 1, 0, 0, 0]], dtype=bool)
    out = ppo.standardise_per_agent(adv, mask)
    s = math.sqrt(8.0 / 3.0)
    np.testing.assert_allclose(out[0], [0, -2 / s, 0, 0, 0, 2 / s], atol=1e-7)
    np.testing.assert_array_equal(out[1], np.zeros(6))


def test_standardise_per_agent_keeps_the_sign_and_drops_the_scale() -> None:
    """A flipped advantage stays flipped (the learning test's sabotage still bites); a scaled one
    is unchanged (so the actor's step does not depend on reward_scale)."""
    rng = np.random.default_rng(3)
    adv, mask = rng.normal(size=(4, 10)), rng.random((4, 10)) < 0.7
    out = ppo.standardise_per_agent(adv, mask)
    np.testing.assert_allclose(ppo.standardise_per_agent(-adv, mask), -out, atol=1e-12)
    np.testing.assert_allclose(ppo.standardise_per_agent(100.0 * adv + 5.0, mask), out, atol=1e-9)
    for i in range(4):
        z = out[i][mask[i]]
        assert abs(z.mean()) < 1e-9 and abs(z.std() - 1.0) < 1e-6
    with pytest.raises(ValueError, match=r"\(n, T\)"):
        ppo.standardise_per_agent(adv, mask[:, :5])


def test_kl_guarded_rate_slows_a_large_step_and_recovers_up_to_the_configured_rate() -> None:
    lr, target = 1e-3, 0.01
    slower = ppo.kl_guarded_rate(lr, 0.03, target, lr)  # KL > 2·target
    assert slower == pytest.approx(lr / 1.5)
    assert ppo.kl_guarded_rate(slower, 0.01, target, lr) == slower  # within the band: kept
    assert ppo.kl_guarded_rate(slower, 0.001, target, lr) == pytest.approx(lr)  # back, capped
    assert ppo.kl_guarded_rate(lr, 0.001, target, lr) == lr  # never above the configured rate
    assert ppo.kl_guarded_rate(lr, float("nan"), target, lr) == pytest.approx(lr / 1.5)
    rate = lr
    for _ in range(50):
        rate = ppo.kl_guarded_rate(rate, 10.0, target, lr)
    assert rate == pytest.approx(ppo.KL_RATE_FLOOR_SHARE * lr)  # the floor
    with pytest.raises(ValueError, match="target_kl > 0"):
        ppo.kl_guarded_rate(lr, 0.1, 0.0, lr)
