"""Benchmark: how much a hand-written per-agent gradient could save (issue 21 §5, first idea).

LA-DPPO and DPPO need every agent's own gradient ∇L_i (``lapg_trainer.grads.per_agent_gradients``:
one ``vmap(grad(...))`` over the agent axis). The issue suggests writing it as batched matrix
products per layer (X_aᵀ·δ_a over each agent's 96 samples) instead. Any such scheme does at least
the work of one backward pass of the summed loss Σ_i L_i over the same 120 × 96 samples: the same
forward, the same δ's, and weight gradients whose FLOPs equal the per-agent ones' (one
(out × 11,520)·(11,520 × in) product against 120 of (out × 96)·(96 × in)), without writing the
120 gradient copies. So the ratio

    per-agent gradients (vmap) / one backward of the summed loss

bounds what the per-layer rewrite can gain. Both are timed side by side on the same synthetic
batch (the network of ``config/scenarios/ieee33_train.yaml``: 400 × 300 actor and critic, the
default observation; 37 % decision ticks, as on training days), alternating, one torch thread
unless ``--threads``.

Rerun: ``.venv/bin/python benchmarks/per_agent_grads.py [--reps 10] [--threads 1]``. Prints a
table, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from functools import partial

import _paths  # noqa: F401  (the workspace's packages on sys.path)
import torch

from ev_agents.network import ActorCritic, identity_norm_buffers
from ev_agents.observation import OBS_LAYOUT
from lapg_trainer.grads import Batch, _agent_loss, per_agent_gradients

N_AGENTS, N_TICKS, DECISION_SHARE = 120, 96, 0.37
CLIP, ENTROPY, BOUND = 0.2, 0.0, (0.0, 0.0)


def synthetic_batch(policy: ActorCritic, seed: int) -> Batch:
    """A batch shaped as one training day's: values do not change the FLOPs."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(N_AGENTS, N_TICKS, policy.obs_dim, generator=g)
    with torch.no_grad():
        mean, std = policy.actor(obs.reshape(-1, policy.obs_dim))
    raw = (mean + std * torch.randn(mean.shape, generator=g)).reshape(N_AGENTS, N_TICKS, -1)
    logp = torch.distributions.Normal(mean, std).log_prob(raw.reshape(mean.shape)).sum(-1)
    mask = (torch.rand(N_AGENTS, N_TICKS, generator=g) < DECISION_SHARE).float()
    return Batch(
        obs=obs,
        raw_actions=raw,
        old_log_prob=logp.reshape(N_AGENTS, N_TICKS),
        advantages=torch.randn(N_AGENTS, N_TICKS, generator=g),
        returns=torch.randn(N_AGENTS, N_TICKS, generator=g),
        mask=mask,
    )


def per_agent(policy: ActorCritic, params: dict, batch: Batch) -> None:
    per_agent_gradients(policy, params, batch, CLIP, ENTROPY, norms=False)


def summed_batched(policy: ActorCritic, params: dict, batch: Batch) -> None:
    """One backward of Σ_i L_i, the agents' samples as one batch: the floor of any per-agent
    scheme."""
    loss = partial(_agent_loss, policy, identity_norm_buffers(policy), CLIP, ENTROPY, BOUND)
    leaves = {k: v.detach().requires_grad_(True) for k, v in params.items()}
    total, _ = loss(leaves, *batch.as_tuple())
    torch.autograd.grad(total.sum(), list(leaves.values()))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--reps", type=int, default=10)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    policy = ActorCritic(OBS_LAYOUT, (400, 300), seed=0)
    params = dict(policy.named_parameters())
    batch = synthetic_batch(policy, 0)
    fns = {"per_agent_vmap": per_agent, "summed_one_backward": summed_batched}
    times: dict[str, list[float]] = {k: [] for k in fns}
    for fn in fns.values():  # warm-up
        fn(policy, params, batch)
    for _ in range(args.reps):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn(policy, params, batch)
            times[name].append(time.perf_counter() - t0)
    med = {k: 1000.0 * statistics.median(v) for k, v in times.items()}
    ratio = med["per_agent_vmap"] / med["summed_one_backward"]
    print(f"{'computation':24} {'median ms':>10}")
    for k, v in med.items():
        print(f"{k:24} {v:10.1f}")
    print(
        f"\nper-agent (vmap) / one summed backward = {ratio:.2f}: at most "
        f"{100 * (1 - 1 / ratio):.0f} % of the per-agent gradient time for a per-layer rewrite "
        f"({args.reps} alternating reps, {args.threads} thread(s), "
        f"{N_AGENTS} agents x {N_TICKS} ticks)"
    )
    out = {f"{k}_median_ms": round(v, 1) for k, v in med.items()}
    out.update(ratio=round(ratio, 3), threads=args.threads, reps=args.reps)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
