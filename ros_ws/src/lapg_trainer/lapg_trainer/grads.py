"""Per-agent gradients of each agent's own PPO loss, all agents in one batched computation.

Agent i's loss is ``ppo.actor_loss`` + ``ppo.critic_loss`` on its own trajectory only (the
L_i of eq. drl_obj, its critic part of eq. critic train). Its gradient is the
∇̂^{N,T}_θ L_i(θ^k) that Algorithm 1 (algorithm:gmappo) uploads, or whose innovation it uploads.
``torch.func.grad`` of that loss is ``vmap``-ed over the agent axis (no Python loop over agents):

* shared policy (DPPO, LA-DPPO): the parameters are the same for every agent (``in_dims=None``);
* stacked independent policies (PPO): each agent has its own parameters (``in_dims=0``).

Actor and critic parameters are disjoint, so one gradient of actor + critic loss gives the
actor gradient of the actor loss and the critic gradient of the critic loss.

Flat vectors follow ``ev_agents.checkpoint.parameter_layout`` (``named_parameters`` order: the
wire order of PolicyParameters.msg and UploadInnovation.srv). In it the actor's tensors
(actor_body, mean_head, std_head) come first, then the critic's, so the flat gradient is
``[actor | critic]`` and can be sent as it is.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import torch
from torch.func import functional_call, grad, vmap

from ev_agents.checkpoint import parameter_layout
from ev_agents.network import (  # noqa: F401  (evaluate_stacked, normalise: algos imports them)
    ActorCritic,
    evaluate_stacked,
    identity_norm_buffers,
    normalise,
)

from . import ppo

ACTOR_PREFIXES = ("actor_body.", "mean_head.", "std_head.")
CRITIC_PREFIX = "critic."


def is_actor(name: str) -> bool:
    """Whether a parameter name belongs to the actor (θ) rather than the critic (φ)."""
    return name.startswith(ACTOR_PREFIXES)


@dataclass(frozen=True)
class FlatLayout:
    """The wire order of a policy's trainable tensors, split into actor then critic."""

    names: tuple[str, ...]
    shapes: tuple[tuple[int, ...], ...]
    n_actor: int  # values of the actor's tensors (the first n_actor of the flat vector)
    n_critic: int

    @classmethod
    def of(cls, policy: ActorCritic) -> FlatLayout:
        layout = parameter_layout(policy)
        names = tuple(n for n, _ in layout)
        shapes = tuple(tuple(s) for _, s in layout)
        kinds = [is_actor(n) for n in names]
        if kinds != sorted(kinds, reverse=True) or not all(
            k or n.startswith(CRITIC_PREFIX) for n, k in zip(names, kinds, strict=True)
        ):
            raise ValueError(f"parameter order {names} is not [actor | critic]; wire order broke")
        sizes = [_numel(s) for s in shapes]
        n_actor = sum(sz for sz, k in zip(sizes, kinds, strict=True) if k)
        return cls(names, shapes, n_actor, sum(sizes) - n_actor)

    @property
    def n_params(self) -> int:
        return self.n_actor + self.n_critic

    def flatten(self, tensors: Mapping[str, torch.Tensor], batch_dims: int = 0) -> torch.Tensor:
        """Concatenate named tensors (with ``batch_dims`` leading dims) in wire order."""
        parts = []
        for name in self.names:
            t = tensors[name]
            parts.append(t.reshape(*t.shape[:batch_dims], -1))
        return torch.cat(parts, dim=batch_dims)

    def unflatten(self, flat: torch.Tensor) -> dict[str, torch.Tensor]:
        """Split a flat vector (or (..., P) batch) back into named tensors of the layout."""
        sizes = [_numel(s) for s in self.shapes]
        pieces = torch.split(flat, sizes, dim=-1)
        lead = flat.shape[:-1]
        return {
            n: p.reshape(*lead, *s) for n, s, p in zip(self.names, self.shapes, pieces, strict=True)
        }


# Rows per torch.linalg.vecdot call in row_sq_norms, and the row length from which it chunks.
ROW_CHUNK = 8
ROW_CHUNK_MIN_COLS = 32_768  # at::internal::GRAIN_SIZE: from it up every chunk reduces in parallel


def row_sq_norms(x: torch.Tensor) -> torch.Tensor:
    """||x_i||² of every row of a 2-D tensor, in x's dtype: ``torch.linalg.vecdot(x, x)`` bit
    for bit, a few rows at a time.

    vecdot multiplies into an (n, P) temporary and then sums it; over the (120, 125k) gradient
    rows that is a round trip through memory, 25 ms on one thread, where the same products
    taken 8 rows at a time stay in cache (3 ms). Every row is summed by the same reduction
    either way: torch reduces a row alone on one thread, and with several threads splits the
    long row dimension the same way for every chunk of at least two rows and ``GRAIN_SIZE``
    elements; a chunk is never one row (a single row's sum takes another path). Rows may be
    a column slice of a wider tensor (the actor's part of the flat gradients). Shorter rows, and
    views whose rows are strided (which torch reduces side by side), are summed in one call.
    """
    n = x.shape[0]
    if x.dim() != 2 or x.stride(1) != 1 or n <= ROW_CHUNK or x.shape[1] < ROW_CHUNK_MIN_COLS:
        return torch.linalg.vecdot(x, x)
    out = torch.empty(n, dtype=x.dtype)
    starts = list(range(0, n, ROW_CHUNK))
    if n - starts[-1] < 2:  # no one-row chunk: the last row joins the chunk before it
        starts.pop()
    for i, j in zip(starts, [*starts[1:], n], strict=True):
        out[i:j] = torch.linalg.vecdot(x[i:j], x[i:j])
    return out


def _numel(shape: Sequence[int]) -> int:
    out = 1
    for s in shape:
        out *= int(s)
    return out


def adam(params: Sequence[torch.Tensor], lr: float, eps: float) -> torch.optim.Adam:
    """Adam over ``params`` with the multi-tensor (``foreach``) kernels.

    On the CPU torch's default is a Python loop of single-tensor updates; the foreach kernels
    compute the same arithmetic, bit for bit (each element's update is the same sequence of
    float32 operations), in fewer passes: over PPO's stacked 120 × 250k parameters a step took
    0.135 s against 0.221 s. (``fused=True`` took 0.035 s but rounds differently.)
    """
    return torch.optim.Adam(params, lr=lr, eps=eps, foreach=True)


def load_adam(opt: torch.optim.Adam, state: Mapping[str, Any]) -> None:
    """``opt.load_state_dict`` that keeps :func:`adam`'s kernels: a saved state carries its
    param groups' options, and a checkpoint written before them would turn foreach off."""
    opt.load_state_dict(state)
    for group in opt.param_groups:
        group["foreach"] = True


@dataclass(frozen=True)
class Batch:
    """One exchange's data of every agent, all (n, T_b, ...) float32 tensors.

    ``obs`` is already normalised (the policy's running norm of the rollout); ``raw_actions`` are
    the Gaussian samples u; ``old_log_prob`` from the rollout; ``advantages`` and ``returns``
    (R̂) in scaled reward units; ``mask`` is 1 on decision ticks (EV plugged in).
    """

    obs: torch.Tensor
    raw_actions: torch.Tensor
    old_log_prob: torch.Tensor
    advantages: torch.Tensor
    returns: torch.Tensor
    mask: torch.Tensor

    def select(self, ticks: torch.Tensor) -> Batch:
        """The same agents on a subset of ticks (a minibatch along the day)."""
        return Batch(*(t[:, ticks] for t in self.as_tuple()))

    def select_agents(self, n_first: int) -> Batch:
        """The first ``n_first`` agents (all of them if there are fewer)."""
        return Batch(*(t[:n_first] for t in self.as_tuple()))

    def as_tuple(self) -> tuple[torch.Tensor, ...]:
        return (
            self.obs,
            self.raw_actions,
            self.old_log_prob,
            self.advantages,
            self.returns,
            self.mask,
        )


def _agent_loss(
    model: ActorCritic,
    buffers: Mapping[str, torch.Tensor],
    clip_epsilon: float,
    entropy_coef: float,
    bound: tuple[float, float],
    params: Mapping[str, torch.Tensor],
    obs: torch.Tensor,
    raw: torch.Tensor,
    old_logp: torch.Tensor,
    adv: torch.Tensor,
    ret: torch.Tensor,
    mask: torch.Tensor,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Actor + critic loss of one agent's trajectory (T, ...), with its parts as aux.

    ``bound`` = (coefficient, limit) of ``ppo.mean_bound_loss``, part of the actor's loss.
    """
    mean, std, value, z = functional_call(model, (params, buffers), (obs,), {"pre_tanh": True})
    dist = torch.distributions.Normal(mean, std)
    logp = dist.log_prob(raw).sum(-1)
    ent = dist.entropy().sum(-1)
    a = ppo.actor_loss(logp, old_logp, adv, ent, mask, clip_epsilon, entropy_coef)
    actor = a.loss
    if bound[0] > 0:
        actor = actor + bound[0] * ppo.mean_bound_loss(z, mask, bound[1])
    c = ppo.critic_loss(value, ret)
    aux = {"actor_loss": actor, "critic_loss": c, "entropy": a.entropy}
    return actor + c, aux


@dataclass(frozen=True)
class AgentGradients:
    """Per-agent gradients and loss parts (all leading dim n)."""

    grads: dict[str, torch.Tensor]  # name -> (n, *shape)
    actor_loss: torch.Tensor  # (n,)
    critic_loss: torch.Tensor  # (n,)
    entropy: torch.Tensor  # (n,)
    actor_norm: torch.Tensor | None  # (n,) ||actor gradient|| before clipping (None: not
    critic_norm: torch.Tensor | None  # (n,) ||critic gradient||      computed, ``norms=False``)


def clip_agent_norms(
    grads: Mapping[str, torch.Tensor], max_norm: float
) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
    """Scale each agent's actor gradient to norm ≤ ``max_norm``; the critic's is left as it is.

    ``torch.nn.utils.clip_grad_norm_`` per agent (CleanRL's ``max_grad_norm``), done at the
    agent before its innovation is formed, so one agent's outlier day moves the shared aggregate
    by a bounded amount and, in LA-DPPO, cannot sit in the aggregate for S iterations at full
    size. The actor only: the instability it was tried against is the actor's (``algos``: it does
    not prevent it, so it is off by default), while the critic's per-agent norms are ~30 at the
    start and ~2–10 later (120 EVs, ieee33): one bound for both would clip every critic upload
    of the first iterations. ``max_norm`` 0 turns it
    off. Returns the gradients and the actor's and critic's norms before clipping, (n,) each.
    """
    sq = {"actor": 0.0, "critic": 0.0}
    for name, g in grads.items():
        part = "actor" if is_actor(name) else "critic"
        flat = g.flatten(1)
        # summed in float32 (as lapg._row_sq_norms), then float64: no float64 copy of the
        # (n, P) gradients, which took 0.44 s of a 1.3 s update at 120 EVs
        sq[part] = sq[part] + row_sq_norms(flat).double()
    norms = {k: torch.as_tensor(v, dtype=torch.float64).sqrt() for k, v in sq.items()}
    if max_norm <= 0:
        return dict(grads), norms["actor"], norms["critic"]
    scale = (max_norm / (norms["actor"] + 1e-6)).clamp(max=1.0)
    out = {}
    for name, g in grads.items():
        if is_actor(name):
            g = g * scale.to(g.dtype).reshape(-1, *([1] * (g.dim() - 1)))
        out[name] = g
    return out, norms["actor"], norms["critic"]


def per_agent_gradients(
    model: ActorCritic,
    params: Mapping[str, torch.Tensor],
    batch: Batch,
    clip_epsilon: float,
    entropy_coef: float,
    stacked: bool = False,
    max_grad_norm: float = 0.0,
    mean_bound: tuple[float, float] = (0.0, 0.0),
    norms: bool = True,
) -> AgentGradients:
    """∇ of every agent's own loss in one ``vmap(grad(...))`` over the agent axis, each agent's
    actor part clipped to ``max_grad_norm`` (:func:`clip_agent_norms`).

    ``norms=False`` skips the per-agent norms where nothing needs them (no clipping, and not the
    exchange whose norms are logged): over PPO's stacked (120, 250k) gradients they were a
    memory-bound pass of 65 ms per exchange, 1 s of a 4-epoch × 4-minibatch update.

    ``params`` are the shared policy's tensors (``stacked=False``) or stacked per-agent tensors
    (n, *shape) (``stacked=True``). ``model`` gives the architecture (its own weights unused).
    ``mean_bound``: (coefficient, limit) of the actor's pre-Tanh bound term (0: none).
    """
    buffers = identity_norm_buffers(model)
    bound = (float(mean_bound[0]), float(mean_bound[1]))
    loss = partial(_agent_loss, model, buffers, clip_epsilon, entropy_coef, bound)
    fn = vmap(grad(loss, has_aux=True), in_dims=(0 if stacked else None, 0, 0, 0, 0, 0, 0))
    detached = {k: v.detach() for k, v in params.items()}
    grads, aux = fn(detached, *batch.as_tuple())
    if norms or max_grad_norm > 0:
        grads, actor_norm, critic_norm = clip_agent_norms(grads, max_grad_norm)
    else:
        actor_norm = critic_norm = None
    return AgentGradients(
        grads, aux["actor_loss"], aux["critic_loss"], aux["entropy"], actor_norm, critic_norm
    )


def flat_agent_gradients(
    layout: FlatLayout, g: AgentGradients
) -> tuple[torch.Tensor, torch.Tensor]:
    """(actor (n, P_actor), critic (n, P_critic)) flat float32 gradients in wire order."""
    flat = layout.flatten(g.grads, batch_dims=1).to(torch.float32)
    return flat[:, : layout.n_actor], flat[:, layout.n_actor :]
