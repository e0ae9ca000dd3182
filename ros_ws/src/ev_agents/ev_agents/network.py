"""The shared EV policy network: a Gaussian actor-critic MLP (paper Sec. V.A.3).

The actor outputs a Gaussian in raw space u ∈ R³ with mean Tanh(·) ∈ (−1, 1) and std
Softplus(·) + σ_min (``min_std``, 1e-3 unless the policy was built with another floor; a policy
file records its own). Env actions are u clipped to [−1, 1], then a_fr = (u_fr + 1)/2 ∈ [0, 1];
a_p, a_q = u_p, u_q. Clipping (not a tanh squash of the sample) keeps the Gaussian log-prob of u
exact for PPO; the ratio is computed on u. Observations are normalised by running moments kept
in the state_dict (``RunningNorm``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn
from torch.func import functional_call, vmap

from .dispatch import ACTION_DIM, ACTION_HIGH, ACTION_LOW
from .observation import OBS_LAYOUT, WIDEN_PRIOR, check_obs, widen_layout

ACTION_LAYOUT: tuple[str, ...] = ("a_fr", "a_p", "a_q")
TORCH_THREADS_ENV = "TSODSO_TORCH_THREADS"
# One intra-op thread: the network is small, and on a busy 2-core machine torch's default of
# one thread per core made a PPO update over this environment about 100x slower.
DEFAULT_TORCH_THREADS = 1
HIDDEN_SIZES: tuple[int, int] = (400, 300)
MIN_STD = 1e-3
INIT_STD = 0.5
OBS_CLIP = 10.0


class Policy(Protocol):
    """What an EV host needs: batched actions in the env boxes."""

    obs_layout: tuple[str, ...]

    def act(
        self, obs: np.ndarray, deterministic: bool = True, generator: torch.Generator | None = None
    ) -> np.ndarray: ...


def raw_to_env_actions(raw: np.ndarray) -> np.ndarray:
    """Raw Gaussian actions u (n, 3) → env boxes: clip to [−1, 1], a_fr = (u_fr + 1)/2."""
    u = np.clip(np.asarray(raw, dtype=float), -1.0, 1.0)
    out = u.copy()
    out[:, 0] = 0.5 * (u[:, 0] + 1.0)
    return np.clip(out, ACTION_LOW, ACTION_HIGH)


def action_noise(seed: int, day_ordinal: int, agents: Sequence[int], n_ticks: int) -> np.ndarray:
    """The standard normal ε (len(agents), n_ticks, 3) of sampled actions u = mean + std·ε on
    one day, for the EVs of fleet indices ``agents``: EV k's own stream,
    ``SeedSequence([seed, day_ordinal, k])``, so an EV's noise does not depend on the fleet's
    size or on which process (environment or live host) acts for it (common random numbers)."""
    shape = (n_ticks, len(ACTION_LOW))
    streams = (np.random.default_rng([seed, day_ordinal, int(k)]) for k in agents)
    draws = [g.standard_normal(shape) for g in streams]
    return np.stack(draws) if draws else np.zeros((0, *shape))


def sampled_actions(mean: np.ndarray, std: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """Env actions (n, 3) of the Gaussian samples u = mean + std·ε (:func:`action_noise`)."""
    return raw_to_env_actions(mean + std * eps)


class DayNoise:
    """One day's ε of the EVs of fleet indices ``agents`` (:func:`action_noise`), and the
    sampled actions of any policy with ``mean_std`` at a tick: what the environment's
    ``POLICY@sample`` and a live host's ``ev.action_seed`` both act with.

    ``scale`` multiplies the policy's std (u = mean + scale·std·ε; ``ev.action_noise_scale``):
    1 samples the trained Gaussian, 0 acts at its mean, in between dithers the shared mean
    with less noise than training used."""

    def __init__(
        self,
        seed: int,
        day_ordinal: int,
        agents: Sequence[int],
        n_ticks: int,
        scale: float = 1.0,
    ) -> None:
        if not scale >= 0.0:
            raise ValueError(f"noise scale {scale!r} must be ≥ 0 (1: the trained Gaussian)")
        self.eps = action_noise(seed, day_ordinal, agents, n_ticks) * scale  # ×1.0 is exact

    def actions(self, policy: Any, obs: np.ndarray, tick: int) -> np.ndarray:
        """Env actions (n, 3) of ``policy`` (one with ``mean_std``) for ``obs`` at ``tick``."""
        mean, std = policy.mean_std(obs)
        return sampled_actions(mean, std, self.eps[:, tick])


class RunningNorm(nn.Module):
    """Running mean/variance of observations (buffers, so they are saved in the state_dict)."""

    def __init__(self, dim: int, clip: float = OBS_CLIP, eps: float = 1e-8) -> None:
        super().__init__()
        self.clip, self.eps = clip, eps
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: np.ndarray | torch.Tensor) -> None:
        """Merge a batch (m, dim) into the running moments (Chan et al. parallel update)."""
        b = torch.as_tensor(np.asarray(x), dtype=torch.float64)
        if b.ndim != 2 or b.shape[1] != self.mean.shape[0] or b.shape[0] == 0:
            raise ValueError(f"update needs a batch (m>0, {self.mean.shape[0]}), got {b.shape}")
        self.merge(float(b.shape[0]), b.mean(0), b.var(0, unbiased=False))

    @torch.no_grad()
    def merge(self, m: float, b_mean: torch.Tensor, b_var: torch.Tensor) -> None:
        """Merge the moments (count, mean, population variance) of a batch seen elsewhere."""
        if m <= 0:
            return
        b_mean = torch.as_tensor(b_mean, dtype=torch.float64)
        b_var = torch.as_tensor(b_var, dtype=torch.float64)
        n = float(self.count)
        tot = n + m
        delta = b_mean - self.mean
        self.mean += delta * (m / tot)
        self.var.copy_((self.var * n + b_var * m + delta.pow(2) * n * m / tot) / tot)
        self.count.fill_(tot)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if float(self.count) == 0.0:  # no statistics yet: identity
            return x
        z = (x.double() - self.mean) / torch.sqrt(self.var + self.eps)
        return z.clamp(-self.clip, self.clip).to(x.dtype)


def identity_norm_buffers(policy: ActorCritic) -> dict[str, torch.Tensor]:
    """Buffers that turn the policy's RunningNorm into the identity (count 0).

    For functional calls on observations already normalised outside the network
    (``policy.obs_norm`` for a shared policy, :func:`normalise` per agent for stacked ones).
    """
    return {
        name: torch.zeros_like(b) if name.endswith("count") else b.clone()
        for name, b in policy.named_buffers()
    }


def normalise(
    obs: torch.Tensor,
    mean: torch.Tensor,
    var: torch.Tensor,
    count: torch.Tensor,
    clip: float,
    eps: float,
) -> torch.Tensor:
    """``RunningNorm.forward`` with per-agent moments: obs (n, T, d), mean/var (n, d), count (n,).

    Agents whose count is 0 see raw observations (as RunningNorm without statistics).
    """
    z = (obs.double() - mean[:, None, :]) / torch.sqrt(var[:, None, :] + eps)
    z = z.clamp(-clip, clip).to(obs.dtype)
    fresh = (count == 0)[:, None, None]
    return torch.where(fresh, obs, z)


def evaluate_stacked(
    model: ActorCritic, params: Mapping[str, torch.Tensor], obs: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(mean, std, value) of stacked per-agent networks (``params``: (n, *shape) tensors, the
    architecture of ``model``) on pre-normalised obs (n, m, d), in one vmapped call."""
    buffers = identity_norm_buffers(model)

    def one(p: Mapping[str, torch.Tensor], o: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return functional_call(model, (p, buffers), (o,))

    return vmap(one)(params, obs)


def batch_invariant_softplus(x: torch.Tensor) -> torch.Tensor:
    """Softplus of a float32 tensor, computed in float64 and rounded back to float32.

    torch's float32 softplus takes a vectorised path for most elements and a scalar one for a
    tensor's tail, and the two round differently; which elements take which depends on the
    tensor's length. A host acting for 4 of 8 agents then got another std (by one ulp) than the
    offline trainer acting for all 8, and training through the graph drifted from offline
    training (1.2e-5 in θ after 4 iterations on an AMD EPYC). In float64 both paths agree to far
    below float32's resolution, so each element's std no longer depends on the batch around it.
    """
    return nn.functional.softplus(x.double()).to(x.dtype)


def _mlp(sizes: Sequence[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers += [nn.Linear(sizes[i], sizes[i + 1]), nn.Tanh()]
    return nn.Sequential(*layers)


def set_torch_threads(n: int | None = None) -> int:
    """Set torch's intra-op threads: ``n`` if > 0, else ``$TSODSO_TORCH_THREADS``, else 1.

    Every entry point that runs torch (EV hosts, trainer, benchmarks) calls this first.
    """
    if n is None or n <= 0:
        raw = os.environ.get(TORCH_THREADS_ENV, "")
        try:
            n = int(raw) if raw else DEFAULT_TORCH_THREADS
        except ValueError:
            raise ValueError(
                f"{TORCH_THREADS_ENV}={raw!r} is not an integer: set it to a thread count, e.g. 1"
            ) from None
        n = max(n, 1)
    torch.set_num_threads(int(n))
    return int(n)


@dataclass(frozen=True)
class PolicyStep:
    """One batched policy call for training: env actions, raw samples, log-probs, values."""

    actions: np.ndarray  # (n, 3) in the env boxes
    raw_actions: np.ndarray  # (n, 3) Gaussian samples u
    log_prob: np.ndarray  # (n,) log π(u|o), summed over the 3 dims
    value: np.ndarray  # (n,) critic V(o)


class ActorCritic(nn.Module):
    """Gaussian actor (Tanh mean, Softplus std) and critic, both MLPs with hidden 400 and 300.

    Hidden activations are Tanh (the paper names none; Tanh is the usual PPO choice). Weights are
    orthogonally initialised from a seeded ``torch.Generator`` (gain √2 hidden, 0.01 actor heads,
    1 critic head).

    ``std_scale`` (``train.action_noise_scale``, 1 by default) multiplies the std everywhere the
    module computes it: a run that sets it samples, scores and measures the KL of the narrower
    Gaussian N(mean, (scale·std)²) alike, so its PPO ratio stays exact. It is the training run's,
    not the file's: ``save_policy`` keeps the network's own std, which a host or
    ``scripts/evaluate POLICY@sample:SEED:SCALE`` scales at acting time.
    """

    def __init__(
        self,
        obs_layout: Sequence[str] = OBS_LAYOUT,
        hidden_sizes: Sequence[int] = HIDDEN_SIZES,
        seed: int = 0,
        min_std: float = MIN_STD,
        std_scale: float = 1.0,
    ) -> None:
        super().__init__()
        if not 0.0 < std_scale <= 1.0:
            raise ValueError(f"std_scale must be in (0, 1] (1: the network's std), got {std_scale}")
        self.std_scale = float(std_scale)
        self.obs_layout = tuple(obs_layout)
        self.hidden_sizes = tuple(int(h) for h in hidden_sizes)
        self.min_std = float(min_std)
        if not 0.0 < self.min_std < INIT_STD:
            raise ValueError(f"min_std must be in (0, {INIT_STD}) (the initial std), got {min_std}")
        if not self.obs_layout or len(set(self.obs_layout)) != len(self.obs_layout):
            raise ValueError("obs_layout must be a non-empty list of distinct feature names")
        if not self.hidden_sizes or min(self.hidden_sizes) < 1:
            raise ValueError("hidden_sizes must be positive layer widths, e.g. (400, 300)")
        self.obs_dim, self.act_dim = len(self.obs_layout), ACTION_DIM
        self.metadata: dict[str, Any] = {}
        sizes = (self.obs_dim, *self.hidden_sizes)
        self.obs_norm = RunningNorm(self.obs_dim)
        self.actor_body = _mlp(sizes)
        self.mean_head = nn.Linear(sizes[-1], self.act_dim)
        self.std_head = nn.Linear(sizes[-1], self.act_dim)
        self.critic = nn.Sequential(_mlp(sizes), nn.Linear(sizes[-1], 1))
        self._init_weights(seed)

    @torch.no_grad()
    def _init_weights(self, seed: int) -> None:
        g = torch.Generator().manual_seed(int(seed))
        for mod in [*self.actor_body, *self.critic[0]]:
            if isinstance(mod, nn.Linear):
                nn.init.orthogonal_(mod.weight, gain=math.sqrt(2.0), generator=g)
                nn.init.zeros_(mod.bias)
        for head, gain in ((self.mean_head, 0.01), (self.std_head, 0.01), (self.critic[1], 1.0)):
            nn.init.orthogonal_(head.weight, gain=gain, generator=g)
            nn.init.zeros_(head.bias)
        self.std_head.bias.fill_(math.log(math.expm1(INIT_STD - self.min_std)))  # softplus⁻¹

    def actor(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, std) of the Gaussian policy for raw (unnormalised) observations."""
        pre, std = self.actor_pre_tanh(obs)
        return torch.tanh(pre), std

    def actor_pre_tanh(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(z, std) with mean = Tanh(z): z is what the training loss keeps off saturation."""
        h = self.actor_body(self.obs_norm(obs))
        std = batch_invariant_softplus(self.std_head(h)) + self.min_std
        if self.std_scale != 1.0:  # leaves scale-1 runs' arithmetic as it was, bit for bit
            std = std * self.std_scale
        return self.mean_head(h), std

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """Critic V(o), shape (n,)."""
        return self.critic(self.obs_norm(obs)).squeeze(-1)

    def forward(self, obs: torch.Tensor, pre_tanh: bool = False) -> tuple[torch.Tensor, ...]:
        """(mean, std, value) for a batch of raw (unnormalised) observations; with
        ``pre_tanh`` also z, the mean before its Tanh (for the loss's bound term)."""
        z, std = self.actor_pre_tanh(obs)
        out = (torch.tanh(z), std, self.value(obs))
        return (*out, z) if pre_tanh else out

    def evaluate(
        self, obs: torch.Tensor, raw_actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(log π(u|o), entropy, V(o)) with gradients, for the PPO loss."""
        mean, std, value = self(obs)
        dist = torch.distributions.Normal(mean, std)
        return dist.log_prob(raw_actions).sum(-1), dist.entropy().sum(-1), value

    def _sample(
        self, o: torch.Tensor, generator: torch.Generator | None, deterministic: bool
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        mean, std = self.actor(o)
        if deterministic:
            return mean, mean, std
        if generator is None:
            raise ValueError("stochastic act needs a seeded torch.Generator (generator=...)")
        u = mean + std * torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        return u, mean, std

    @torch.inference_mode()
    def step(
        self, obs: np.ndarray, generator: torch.Generator | None, deterministic: bool = False
    ) -> PolicyStep:
        """Sample (or take the mean) for all EVs at once, with log-probs and values (training)."""
        o = torch.from_numpy(check_obs(obs, self.obs_dim))
        u, mean, std = self._sample(o, generator, deterministic)
        logp = torch.distributions.Normal(mean, std).log_prob(u).sum(-1)
        raw = u.double().numpy()
        value = self.value(o).double().numpy()
        return PolicyStep(raw_to_env_actions(raw), raw, logp.double().numpy(), value)

    @torch.inference_mode()
    def mean_std(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The Gaussian's mean and std of u (n, 3) for observations (n, obs_dim), float64."""
        mean, std = self.actor(torch.from_numpy(check_obs(obs, self.obs_dim)))
        return mean.double().numpy(), std.double().numpy()

    @torch.inference_mode()
    def act(
        self, obs: np.ndarray, deterministic: bool = True, generator: torch.Generator | None = None
    ) -> np.ndarray:
        """Actions (n, 3) in the env boxes for observations (n, obs_dim); actor only."""
        o = torch.from_numpy(check_obs(obs, self.obs_dim))
        u, _, _ = self._sample(o, generator, deterministic)
        return raw_to_env_actions(u.double().numpy())


@torch.no_grad()
def widen_policy(start: ActorCritic, obs_layout: Sequence[str]) -> ActorCritic:
    """``start`` on a layout that extends its own by new features (e.g. ``base`` → ``grid``),
    acting and valuing exactly as ``start`` does: the first layers of actor and critic get zero
    weights for the new inputs, and the observation norm keeps ``start``'s moments for the old
    features and starts the new ones from ``observation.WIDEN_PRIOR`` (else mean 0, variance 1).

    What fine-tuning a trained policy on a richer observation starts from; ValueError unless
    ``obs_layout`` starts with ``start.obs_layout``.
    """
    new = widen_layout(start.obs_layout, obs_layout)
    wide = ActorCritic(obs_layout, start.hidden_sizes, min_std=start.min_std)
    state = {k: v.clone() for k, v in start.state_dict().items()}
    d0 = start.obs_dim
    for name in ("actor_body.0.weight", "critic.0.0.weight"):
        w = torch.zeros(state[name].shape[0], wide.obs_dim, dtype=state[name].dtype)
        w[:, :d0] = state[name]
        state[name] = w
    prior = torch.tensor([WIDEN_PRIOR.get(k, (0.0, 1.0)) for k in new], dtype=torch.float64)
    state["obs_norm.mean"] = torch.cat([state["obs_norm.mean"], prior[:, 0]])
    state["obs_norm.var"] = torch.cat([state["obs_norm.var"], prior[:, 1]])
    wide.load_state_dict(state, strict=True)
    wide.metadata = dict(start.metadata)
    return wide
