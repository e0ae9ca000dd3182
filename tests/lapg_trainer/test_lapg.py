"""The LAPG rule (eq. condition, eq. lapg_update) against hand-computed numbers."""

from __future__ import annotations

import math

import pytest
import torch

from lapg_trainer.grads import FlatLayout
from lapg_trainer.lapg import (
    LapgAgents,
    LapgConfig,
    LapgServer,
    upload_request_bytes,
    within_group_sigma2,
)

pytestmark = pytest.mark.fast

LAYOUT = FlatLayout(("actor_body.0.weight", "critic.0.weight"), ((2,), (1,)), 2, 1)


def _pair(cfg: LapgConfig, n: int = 3, lr: float = 0.1) -> tuple[LapgAgents, LapgServer]:
    params = {
        "actor_body.0.weight": torch.nn.Parameter(torch.zeros(2)),
        "critic.0.weight": torch.nn.Parameter(torch.zeros(1)),
    }
    agents = LapgAgents(n, LAYOUT, cfg)
    return agents, LapgServer(params, LAYOUT, n, cfg, actor_lr=lr, critic_lr=lr, adam_eps=1e-8)


def _iterate(agents: LapgAgents, server: LapgServer, ga: list, gc: list):
    a, c = torch.tensor(ga, dtype=torch.float32), torch.tensor(gc, dtype=torch.float32)
    sel = agents.select(a, c, server.threshold())
    server.receive(*sel.uploads())
    agents.commit(sel, a, c)
    server.step()
    return sel


def test_condition_and_aggregation_by_hand() -> None:
    """ξ = 0.5, σ² = 0.25, D = 2, three agents, two-value actor and one-value critic."""
    agents, server = _pair(LapgConfig(d=2, xi=0.5, sigma2=0.25, max_staleness=2))
    # k = 0: nobody has uploaded yet, so everybody does; only agent 0 fails the condition
    # (||g||² = 1, 4, 2 against 0 + 6·0.25 = 1.5), so its upload is the forced one.
    sel = _iterate(agents, server, [[1, 0], [0, 2], [1, 1]], [[1], [2], [3]])
    assert sel.upload.tolist() == [True, True, True]
    assert sel.forced.tolist() == [True, False, False]
    assert sel.innovation_sq_norm.tolist() == [1.0, 4.0, 2.0]
    assert server.aggregate_actor.tolist() == [2.0, 3.0]  # the sum, not the mean
    assert server.aggregate_critic.tolist() == [6.0]
    assert server.history == [13.0]  # ||∇^0||² = 2² + 3²
    # k = 1: threshold ξ/|I|² · 13 = 13/18, right-hand side 13/18 + 1.5 = 2.2222...
    assert server.threshold() == pytest.approx(13 / 18)
    sel = _iterate(agents, server, [[1, 0.5], [0, 2], [3, 1]], [[1], [2], [4]])
    assert sel.innovation_sq_norm.tolist() == [0.25, 0.0, 4.0]
    assert sel.upload.tolist() == [False, False, True]
    assert sel.forced.tolist() == [False, False, False]
    assert sel.upload_actor.tolist() == [[2.0, 0.0]] and sel.upload_critic.tolist() == [[1.0]]
    # ∇^1 = ∇^0 + innovation of agent 2 = the sum of the last uploaded gradients
    assert server.aggregate_actor.tolist() == [4.0, 3.0]
    assert server.aggregate_critic.tolist() == [7.0]
    assert agents.memory_actor.tolist() == [[1, 0], [0, 2], [3, 1]]
    assert agents.skips.tolist() == [1, 1, 0]
    assert server.history == [13.0, 25.0]
    assert server.threshold() == pytest.approx(0.5 * 38 / 9)


def test_first_adam_step_moves_every_parameter_by_the_rate() -> None:
    """Adam's first step is −α·sign(∇): ||Δθ||²/α² counts coordinates (the 'step' basis)."""
    agents, server = _pair(LapgConfig(d=3, xi=1.0, sigma2=0.0, threshold_basis="step"))
    _iterate(agents, server, [[1e-4, -3.0], [0.0, 0.0], [0.0, 0.0]], [[5], [0], [0]])
    assert server.params["actor_body.0.weight"].tolist() == pytest.approx([-0.1, 0.1], rel=1e-3)
    assert server.params["critic.0.weight"].tolist() == pytest.approx([-0.1], rel=1e-6)
    assert server.history == pytest.approx([2.0], rel=1e-3)  # whatever the gradient's size
    assert server.threshold() == pytest.approx(2.0 / 9, rel=1e-3)


def test_forced_upload_at_max_staleness() -> None:
    """An agent whose gradient never changes skips S times, then has to upload."""
    agents, server = _pair(LapgConfig(d=1, xi=0.0, sigma2=10.0, max_staleness=2))
    g, c = [[1, 1], [2, 0], [0, 3]], [[0], [0], [0]]
    uploads, forced = [], []
    for _ in range(5):
        sel = _iterate(agents, server, g, c)
        uploads.append(sel.upload.tolist())
        forced.append(sel.forced.tolist())
    assert uploads == [[True] * 3, [False] * 3, [False] * 3, [True] * 3, [False] * 3]
    assert forced == uploads  # every one of them forced: first upload, then staleness S = 2
    assert server.aggregate_actor.tolist() == [3.0, 4.0]  # re-uploads add zero innovations


def test_zero_xi_and_sigma2_select_everybody() -> None:
    agents, server = _pair(LapgConfig(d=4, xi=0.0, sigma2=0.0, max_staleness=100))
    for _ in range(3):
        sel = _iterate(agents, server, [[1, 1], [1, 1], [1, 1]], [[0], [0], [0]])
        assert sel.n_upload == 3 and sel.n_forced == 0  # ||0||² >= 0 holds too


def test_always_upload_is_dppo() -> None:
    agents, server = _pair(LapgConfig(xi=1e9, sigma2=1e9, always_upload=True))
    sel = _iterate(agents, server, [[1, 2], [3, 4], [5, 6]], [[1], [1], [1]])
    assert sel.n_upload == 3 and sel.n_skipped == 0 and sel.n_forced == 0
    assert server.aggregate_actor.tolist() == [9.0, 12.0]


def test_within_group_sigma2_is_the_sample_variance() -> None:
    gen = torch.Generator().manual_seed(0)
    g = torch.randn(9, 50, generator=gen) + 3.0
    groups = torch.tensor([0, 0, 0, 1, 1, 1, 1, 2, 0])  # group 2 has a single agent
    got = within_group_sigma2(g, groups)
    for i in range(9):
        members = g[groups == groups[i]]
        if len(members) > 1:
            want = (members - members.mean(0)).pow(2).sum() / (len(members) - 1)
        else:
            want = (g - g.mean(0)).pow(2).sum() / (len(g) - 1)
        assert float(got[i]) == pytest.approx(float(want), rel=1e-5)


def test_agent_memories_round_trip() -> None:
    agents, server = _pair(LapgConfig(sigma2=0.5))
    _iterate(agents, server, [[1, 2], [3, 4], [5, 6]], [[1], [2], [3]])
    other, _ = _pair(LapgConfig(sigma2=0.5))
    other.load_state_dict(agents.state_dict())
    for k, v in agents.state_dict().items():
        assert torch.equal(v, other.state_dict()[k])


def test_upload_bytes() -> None:
    """host and agent id (4 + len + NUL each), k 4, array 4 + 4·P, norm 8, n 4, forced 1, and
    the signature's run id, digest and signature (4 + len + NUL each: 32, 64, 128 hex)."""
    sig = (4 + 32 + 1) + (4 + 64 + 1) + (4 + 128 + 1)
    fixed = (4 + 4 + 1) + (4 + 6 + 1) + 4 + 44 + 8 + 4 + 1
    assert upload_request_bytes("ev0001", 10, "home") == fixed + sig
    assert upload_request_bytes("ev0001", 10, "home", signed=False) == fixed + 3 * 5
    assert math.isclose(upload_request_bytes("x", 0, signed=False), 32 + 15)


def test_the_step_bound_scales_adams_step_back_along_its_direction() -> None:
    """Adam's first step moves each actor parameter by α (here (α, α), norm α√2); with the
    bound at 1 (||Δθ|| ≤ 1·α) the same direction is kept at norm α. The critic is not bound."""
    lr = 0.1
    free_agents, free = _pair(LapgConfig(xi=0.0, sigma2=0.0), n=1, lr=lr)
    agents, bound = _pair(LapgConfig(xi=0.0, sigma2=0.0, max_step_norm=1.0), n=1, lr=lr)
    _iterate(free_agents, free, [[3.0, 4.0]], [[2.0]])
    _iterate(agents, bound, [[3.0, 4.0]], [[2.0]])
    step_free = -free.params["actor_body.0.weight"].detach()
    step = -bound.params["actor_body.0.weight"].detach()
    assert step_free.tolist() == pytest.approx([lr, lr])
    assert step.tolist() == pytest.approx([lr / math.sqrt(2), lr / math.sqrt(2)])
    assert bound.params["critic.0.weight"].item() == pytest.approx(-lr)
    with pytest.raises(ValueError, match="max_step_norm"):
        LapgConfig(max_step_norm=-1.0)


def test_ppo_bounds_each_agents_step_on_its_own() -> None:
    """Independent PPO: agent 0 stepped (0.3, 0.4) (norm 0.5 = 5α at α = 0.1) is scaled back to
    norm 2α = 0.2; agent 1's step of norm 0.1 is within the bound and stays."""
    from lapg_trainer.algos import bound_agent_steps

    before = {"actor_body.0.weight": torch.zeros(2, 2)}
    params = {"actor_body.0.weight": torch.tensor([[0.3, 0.4], [0.06, 0.08]])}
    bound_agent_steps(params, before, lr=0.1, max_step_norm=2.0)
    got = params["actor_body.0.weight"]
    assert got[0].tolist() == pytest.approx([0.12, 0.16])
    assert got[1].tolist() == pytest.approx([0.06, 0.08])


def test_set_actor_lr_scales_the_next_step_and_survives_a_checkpoint() -> None:
    cfg = LapgConfig(xi=0.0, sigma2=0.0, always_upload=True)
    grads = ([[1.0, -2.0]] * 3, [[0.5]] * 3)
    agents, server = _pair(cfg)
    _iterate(agents, server, *grads)  # first Adam step: ±α on every coordinate
    first = server.params["actor_body.0.weight"].detach().clone()
    server.set_actor_lr(0.01)
    _iterate(agents, server, *grads)
    second = server.params["actor_body.0.weight"].detach() - first
    assert torch.allclose(second.abs(), torch.full((2,), 0.01), rtol=1e-4)
    state = server.state_dict()
    _, fresh = _pair(cfg)
    fresh.load_state_dict(state)
    assert fresh.actor_lr == 0.01 and fresh.actor_opt.param_groups[0]["lr"] == 0.01
    del state["actor_lr"]  # a checkpoint written before the rate could change
    _, old = _pair(cfg)
    old.load_state_dict(state)
    assert old.actor_lr == 0.01
    with pytest.raises(ValueError, match="must be > 0"):
        server.set_actor_lr(0.0)
