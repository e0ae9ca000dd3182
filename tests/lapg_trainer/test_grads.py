"""Batched per-agent gradients equal a loop over agents; stacked PPO equals separate networks."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from small_scenario import synthetic_episode

from ev_agents.checkpoint import flatten_parameters
from ev_agents.network import ActorCritic, RunningNorm
from ev_agents.observation import OBS_LAYOUT
from lapg_trainer import ppo
from lapg_trainer.algos import IndependentLearner, make_batch
from lapg_trainer.config import TrainConfig
from lapg_trainer.grads import (
    ROW_CHUNK,
    FlatLayout,
    flat_agent_gradients,
    per_agent_gradients,
    row_sq_norms,
)

pytestmark = pytest.mark.fast

N, T = 5, 12


def _reference_loss(pol: ActorCritic, ep, batch, i: int, cfg: TrainConfig) -> torch.Tensor:
    """Agent i's loss through the module's own evaluate (its RunningNorm included)."""
    obs = torch.from_numpy(ep.obs[i])
    logp, ent, value = pol.evaluate(obs, batch.raw_actions[i])
    a = ppo.actor_loss(
        logp,
        batch.old_log_prob[i],
        batch.advantages[i],
        ent,
        batch.mask[i],
        cfg.clip_epsilon,
        cfg.entropy_coef,
    )
    return a.loss + ppo.critic_loss(value, batch.returns[i])


def test_flat_layout_is_the_wire_order() -> None:
    pol = ActorCritic(seed=3)
    layout = FlatLayout.of(pol)
    flat = layout.flatten(dict(pol.named_parameters())).detach().numpy()
    np.testing.assert_array_equal(flat, flatten_parameters(pol))
    n_actor = sum(p.numel() for n, p in pol.named_parameters() if not n.startswith("critic"))
    assert layout.n_actor == n_actor and layout.n_params == flat.size


def test_batched_per_agent_gradients_equal_a_loop() -> None:
    cfg = TrainConfig(seed=0, entropy_coef=0.01)
    pol = ActorCritic(OBS_LAYOUT, seed=4)
    pol.obs_norm.update(np.random.default_rng(0).normal(2.0, 3.0, size=(50, 8)))
    ep = synthetic_episode(lambda o: pol.step(o, torch.Generator().manual_seed(1)), N, T, 2)
    ep.log_prob[:] += np.random.default_rng(3).normal(0, 0.3, size=ep.log_prob.shape)  # ζ ≠ 1
    with torch.no_grad():
        obs_n = pol.obs_norm(torch.from_numpy(ep.obs.reshape(-1, 8))).reshape(N, T, 8)
    batch = make_batch(ep, obs_n, cfg)
    layout = FlatLayout.of(pol)
    g = per_agent_gradients(pol, dict(pol.named_parameters()), batch, 0.2, 0.01)
    ga, gc = flat_agent_gradients(layout, g)
    for i in range(N):
        pol.zero_grad()
        _reference_loss(pol, ep, batch, i, cfg).backward()
        want = flatten_parameters({n: p.grad for n, p in pol.named_parameters()}, None)
        got = torch.cat([ga[i], gc[i]]).numpy()
        assert np.abs(got - want).max() <= 1e-6
        assert np.abs(want).max() > 1e-3  # not a comparison of zeros


def test_stacked_ppo_equals_separate_networks() -> None:
    """Two PPO iterations: the stacked learner vs n ActorCritics each with its own two Adams
    (at a fixed rate: the KL guard's one rate for all agents is test_epochs.py's)."""
    cfg = TrainConfig(algo="ppo", seed=5, entropy_coef=0.01, target_kl=0.0)
    ids = [f"ev{i:04d}" for i in range(N)]
    learner = IndependentLearner(OBS_LAYOUT, ids, cfg)
    refs = [learner.policy_of(i) for i in range(N)]
    opts = [
        (
            torch.optim.Adam(
                [p for n, p in r.named_parameters() if not n.startswith("critic")],
                lr=cfg.actor_lr,
                eps=cfg.adam_eps,
            ),
            torch.optim.Adam(r.critic.parameters(), lr=cfg.critic_lr, eps=cfg.adam_eps),
        )
        for r in refs
    ]
    assert not torch.equal(refs[0].mean_head.weight, refs[1].mean_head.weight)  # own inits
    for it in range(2):
        ep = synthetic_episode(learner.act, N, T, 10 + it)
        for i, (r, (oa, oc)) in enumerate(zip(refs, opts, strict=True)):
            # the reference normalises with its own RunningNorm, the batch needs the stacked one
            batch = make_batch(ep, learner._normalised(ep.obs), cfg)
            r.zero_grad()
            _reference_loss(r, ep, batch, i, cfg).backward()
            oa.step()
            oc.step()
        learner.update(ep)
        for i, r in enumerate(refs):
            RunningNorm.update(r.obs_norm, ep.obs[i])
            got = learner.policy_of(i)
            for (name, p), (_, q) in zip(r.named_parameters(), got.named_parameters(), strict=True):
                assert (p - q).abs().max() <= 1e-6, (it, i, name)
            torch.testing.assert_close(got.obs_norm.mean, r.obs_norm.mean)
            torch.testing.assert_close(got.obs_norm.var, r.obs_norm.var)


def test_clipping_bounds_each_agents_actor_gradient_only() -> None:
    """Agent 0's actor gradient (3, 4) (norm 5) is scaled to norm 1; agent 1's (0.3, 0.4) is
    within the bound; critic gradients are never scaled. Norms are reported before clipping."""
    from lapg_trainer.grads import clip_agent_norms

    grads = {
        "actor_body.0.weight": torch.tensor([[3.0, 4.0], [0.3, 0.4]]),
        "critic.0.weight": torch.tensor([[10.0], [0.1]]),
    }
    out, actor_norm, critic_norm = clip_agent_norms(grads, 1.0)
    np.testing.assert_allclose(out["actor_body.0.weight"], [[0.6, 0.8], [0.3, 0.4]], rtol=1e-6)
    np.testing.assert_allclose(out["critic.0.weight"], [[10.0], [0.1]], rtol=1e-7)
    assert actor_norm.tolist() == pytest.approx([5.0, 0.5])
    assert critic_norm.tolist() == pytest.approx([10.0, 0.1])
    same, _, _ = clip_agent_norms(grads, 0.0)
    assert same["actor_body.0.weight"] is grads["actor_body.0.weight"]


def test_the_bound_term_pulls_a_saturated_mean_back() -> None:
    """With a_q's Tanh saturated (z ≈ 8), the PPO loss alone has almost no gradient on z; the
    bound term's gradient points back inside (descent lowers z), and vanishes below the limit."""
    cfg = TrainConfig(seed=0)
    pol = ActorCritic(OBS_LAYOUT, seed=4)
    with torch.no_grad():
        pol.mean_head.bias[2] = 8.0  # a_q at +1 for every observation
    ep = synthetic_episode(lambda o: pol.step(o, torch.Generator().manual_seed(1)), N, T, 2)
    batch = make_batch(ep, torch.from_numpy(ep.obs), cfg)
    params = dict(pol.named_parameters())

    def bias_grad(bound: tuple[float, float]) -> torch.Tensor:
        g = per_agent_gradients(pol, params, batch, 0.2, 0.0, mean_bound=bound)
        return g.grads["mean_head.bias"][:, 2]

    plain = bias_grad((0.0, 2.5))
    bounded = bias_grad((1.0, 2.5))
    assert plain.abs().max() < 1e-4
    assert (bounded > 0.1).all()
    assert torch.equal(bias_grad((1.0, 20.0)), plain)  # below the limit: no term


def test_skipping_the_norms_leaves_the_gradients_bit_for_bit() -> None:
    """``norms=False`` (every exchange but the logged one) changes nothing a step uses."""
    pol = ActorCritic(OBS_LAYOUT, seed=4)
    ep = synthetic_episode(lambda o: pol.step(o, torch.Generator().manual_seed(1)), N, T, 2)
    batch = make_batch(ep, torch.from_numpy(ep.obs), TrainConfig(seed=0))
    params = dict(pol.named_parameters())
    with_norms = per_agent_gradients(pol, params, batch, 0.2, 0.0)
    without = per_agent_gradients(pol, params, batch, 0.2, 0.0, norms=False)
    assert without.actor_norm is None and with_norms.actor_norm is not None
    for name, g in with_norms.grads.items():
        assert torch.equal(g, without.grads[name])
    clipped = per_agent_gradients(pol, params, batch, 0.2, 0.0, max_grad_norm=0.01, norms=False)
    assert clipped.actor_norm is not None  # clipping needs them, so they are computed anyway


def test_the_multi_tensor_adam_steps_as_torch_s_default_does() -> None:
    """grads.adam (foreach kernels, faster over PPO's stacked tensors) gives the bits of the
    single-tensor loop torch uses by default on the CPU, and keeps its kernels on a resume."""
    from lapg_trainer.grads import adam, load_adam

    gen = torch.Generator().manual_seed(0)
    shapes = [(7, 300, 5), (7, 300), (7, 3)]
    start = [torch.randn(s, generator=gen) for s in shapes]
    grads = [[torch.randn(s, generator=gen) for s in shapes] for _ in range(4)]
    runs = []
    for make in (lambda p: torch.optim.Adam(p, lr=1e-3, eps=1e-5), lambda p: adam(p, 1e-3, 1e-5)):
        ps = [torch.nn.Parameter(t.clone()) for t in start]
        opt = make(ps)
        for gs in grads:
            for p, g in zip(ps, gs, strict=True):
                p.grad = g
            opt.step()
        runs.append((ps, opt))
    for a, b, s0 in zip(runs[0][0], runs[1][0], start, strict=True):
        assert torch.equal(a, b) and not torch.equal(a, s0)  # the same steps, and they moved
    resumed = adam([torch.nn.Parameter(t.clone()) for t in start], 1e-3, 1e-5)
    load_adam(resumed, runs[0][1].state_dict())  # a state saved by torch's default Adam
    assert all(g["foreach"] for g in resumed.param_groups)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("rows", [1, 2, ROW_CHUNK, ROW_CHUNK + 1, ROW_CHUNK + 2, 120, 121])
def test_row_sq_norms_are_vecdot_bit_for_bit(rows: int, threads: int) -> None:
    """The chunked squared norms decide Condition 1: they must be vecdot's, not a rounding off
    (a one-row last chunk, which torch sums another way with two threads, is what broke)."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        g = torch.Generator().manual_seed(rows)
        for cols in (300, 40_000, 125_003):
            x = torch.randn(rows, cols, generator=g)
            assert torch.equal(row_sq_norms(x), torch.linalg.vecdot(x, x)), (rows, cols)
        wide = torch.randn(cols, rows, generator=g).T  # a transposed (strided) view
        assert torch.equal(row_sq_norms(wide), torch.linalg.vecdot(wide, wide))
        actor = torch.randn(rows, 2 * cols, generator=g)[:, :cols]  # rows sliced from wider ones
        assert torch.equal(row_sq_norms(actor), torch.linalg.vecdot(actor, actor))
    finally:
        torch.set_num_threads(before)
