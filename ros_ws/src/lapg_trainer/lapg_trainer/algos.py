"""The three learners: LA-DPPO, DPPO (one shared policy) and independent PPO (one per EV).

One iteration (Algorithm 1, algorithm:gmappo) = one episode = one day with every EV acting with
θ^k, then the update: per-agent advantages (``ppo.gae``) and reward-to-go, per-agent gradients
of each agent's own loss (``grads.per_agent_gradients``, batched over agents), then

* **LA-DPPO**: innovations, Condition 1, lazy aggregation and one Adam step (``lapg``);
* **DPPO**: the same with every agent uploading every iteration (so with ξ = σ² = 0 LA-DPPO ≡
  DPPO bit for bit);
* **PPO**: every EV its own actor-critic; all of them stacked (``torch.func.stack_module_state``)
  and updated by one vmapped forward/backward and one Adam over the stacked tensors. Adam works
  element by element, so one Adam over stacked tensors is exactly n separate Adams.

A communication round is one agent → trainer gradient upload. DPPO and PPO make n per exchange
(PPO needs no exchange at all, but the paper counts its rounds the same: 1200k for 120 EVs ×
10,000 iterations); LA-DPPO makes the uploads Condition 1 and the staleness bound select.

**Hyper-parameters**: the same for all three; their one declaration (defaults, bounds, help)
is the trainer's scenario section, and how each was chosen on training days is in
``reports/learning/README.md`` ("How the hyper-parameters were chosen").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch
from torch.func import functional_call, stack_module_state

from ev_agents.checkpoint import load_policy
from ev_agents.network import ActorCritic, PolicyStep, raw_to_env_actions, widen_policy
from ev_agents.observation import check_obs

from . import ppo
from .config import ALGOS, TrainConfig, require_seed
from .grads import (
    AgentGradients,
    Batch,
    FlatLayout,
    adam,
    evaluate_stacked,
    flat_agent_gradients,
    identity_norm_buffers,
    is_actor,
    load_adam,
    normalise,
    per_agent_gradients,
)
from .lapg import LapgAgents, LapgServer, upload_request_bytes
from .rollout import Episode

# Approximate KL and clip fraction are measured on the first DIAG_AGENTS agents' day only: a
# diagnostic, and on all 120 EVs its extra forward pass would cost ~15 % of an iteration.
DIAG_AGENTS = 16


@dataclass
class UpdateStats:
    """What one iteration's update did (one row of metrics.csv, with the episode's reward)."""

    actor_loss: float = 0.0
    critic_loss: float = 0.0
    entropy: float = 0.0
    approx_kl: float = 0.0
    clip_fraction: float = 0.0
    uploads: int = 0
    skipped: int = 0
    forced: int = 0
    upload_bytes: int = 0
    threshold: float = 0.0
    sigma2_term: float = 0.0  # mean over agents of 6σ²
    innovation_sq_norm: float = 0.0  # mean over agents of ||actor innovation||²
    aggregate_sq_norm: float = 0.0  # ||∇^k_actor||² of the last step
    step_sq_norm_over_lr2: float = 0.0  # ||Δθ_actor||²/α² of the last step
    actor_grad_norm_p50: float = 0.0  # median over agents of ||actor gradient||, before clip
    actor_grad_norm_max: float = 0.0
    clipped_share: float = 0.0  # share of agents whose actor gradient was clipped
    actor_lr: float = 0.0  # the actor rate α of this iteration's step(s)
    exchanges: int = 0

    def as_row(self) -> dict[str, float | int]:
        return dict(self.__dict__)


class Learner(Protocol):
    """What the training loop needs of an algorithm."""

    def begin_iteration(self, iteration: int) -> None: ...
    def act(self, obs: np.ndarray) -> PolicyStep: ...
    def update(self, episode: Episode) -> UpdateStats: ...
    def state_dict(self) -> dict[str, Any]: ...
    def load_state_dict(self, state: Mapping[str, Any]) -> None: ...


def make_batch(episode: Episode, obs_n: torch.Tensor, cfg: TrainConfig) -> Batch:
    """Tensors of one episode: normalised obs, advantages Λ̂ and targets R̂ in scaled units."""
    rewards = episode.rewards_gbp * cfg.reward_scale
    adv = ppo.gae(rewards, episode.value, cfg.gamma, cfg.gae_lambda)
    if cfg.advantage_norm == "agent":
        adv = ppo.standardise_per_agent(adv, episode.connected)
    ret = ppo.reward_to_go(rewards, cfg.gamma)
    f32 = torch.float32
    return Batch(
        obs=obs_n.to(f32),
        raw_actions=torch.as_tensor(episode.raw_actions, dtype=f32),
        old_log_prob=torch.as_tensor(episode.log_prob, dtype=f32),
        advantages=torch.as_tensor(adv, dtype=f32),
        returns=torch.as_tensor(ret, dtype=f32),
        mask=torch.as_tensor(episode.connected, dtype=f32),
    )


def normalised_obs(policy: ActorCritic, obs: np.ndarray) -> torch.Tensor:
    """Observations (n, T, d) through the policy's running normalisation (as at θ^k)."""
    n, t, d = obs.shape
    with torch.no_grad():
        z = policy.obs_norm(torch.from_numpy(obs.reshape(n * t, d)))
    return z.reshape(n, t, d)


def episode_gradients(
    policy: ActorCritic,
    params: Mapping[str, torch.Tensor],
    layout: FlatLayout,
    episode: Episode,
    cfg: TrainConfig,
) -> tuple[torch.Tensor, torch.Tensor, AgentGradients]:
    """Each agent's actor and critic gradient (n, P) of its own trajectory: the agent side of
    one exchange, the same computation offline and in an EV host of the live graph."""
    batch = make_batch(episode, normalised_obs(policy, episode.obs), cfg)
    g = per_agent_gradients(
        policy,
        params,
        batch,
        cfg.clip_epsilon,
        cfg.entropy_coef,
        max_grad_norm=cfg.max_grad_norm,
        mean_bound=cfg.mean_bound,
    )
    ga, gc = flat_agent_gradients(layout, g)
    return ga, gc, g


def exchange_ticks(n_ticks: int, cfg: TrainConfig, rng: np.random.Generator) -> list[torch.Tensor]:
    """Tick indices of every exchange: ``epochs`` passes of ``minibatches`` slices of the day."""
    if cfg.epochs == 1 and cfg.minibatches == 1:
        return [torch.arange(n_ticks)]
    out = []
    for _ in range(cfg.epochs):
        perm = rng.permutation(n_ticks) if cfg.minibatches > 1 else np.arange(n_ticks)
        out += [torch.as_tensor(np.sort(c)) for c in np.array_split(perm, cfg.minibatches)]
    return [t for t in out if t.numel()]


def _loss_means(g: AgentGradients) -> tuple[float, float, float]:
    return float(g.actor_loss.mean()), float(g.critic_loss.mean()), float(g.entropy.mean())


def _norm_stats(stats: UpdateStats, g: AgentGradients, max_norm: float) -> None:
    """Median and largest per-agent actor gradient norm, and the share of agents clipped."""
    stats.actor_grad_norm_p50 = float(g.actor_norm.median())
    stats.actor_grad_norm_max = float(g.actor_norm.max())
    stats.clipped_share = float((g.actor_norm > max_norm).double().mean()) if max_norm > 0 else 0.0


def load_init_policy(cfg: TrainConfig, obs_layout: Sequence[str]) -> ActorCritic | None:
    """The policy of ``cfg.init_policy`` (None where it is empty), checked against the run's
    network: ValueError naming the mismatch and the fix otherwise. A file of a layout that the
    run's extends (``base`` for a ``grid`` run) is widened to it (``network.widen_policy``)."""
    if not cfg.init_policy:
        return None
    try:
        start = load_policy(cfg.init_policy)
        if start.obs_layout != tuple(obs_layout):
            start = widen_policy(start, obs_layout)
    except ValueError as exc:  # PolicyFileError is one; so is widen_layout's refusal
        raise ValueError(
            f"train.init_policy: {exc}; pass a policy of this run's ev.observation (or of a "
            "layout it extends) or set train.init_policy to '' for the seeded init"
        ) from exc
    theirs = (start.hidden_sizes, start.min_std)
    ours = (tuple(cfg.hidden_sizes), float(cfg.min_std))
    if theirs != ours:
        raise ValueError(
            f"train.init_policy: {cfg.init_policy} has hidden_sizes {list(theirs[0])} and "
            f"min_std {theirs[1]}, the run {list(ours[0])} and {ours[1]}; set train.hidden_sizes "
            "and train.min_std to the file's"
        )
    return start


def initial_policy(
    obs_layout: Sequence[str], cfg: TrainConfig, seed: int, start: ActorCritic | None
) -> ActorCritic:
    """θ⁰, φ⁰ and the observation norm: the seeded init, or ``start``'s (``load_init_policy``:
    the file of ``cfg.init_policy``, loaded once by the caller however many networks it builds)."""
    policy = ActorCritic(
        obs_layout,
        cfg.hidden_sizes,
        seed=seed,
        min_std=cfg.min_std,
        std_scale=cfg.action_noise_scale,
    )
    if start is not None:
        policy.load_state_dict(start.state_dict(), strict=True)
    return policy


def shared_log_prob(
    policy: ActorCritic, params: Mapping[str, torch.Tensor], obs: torch.Tensor, raw: torch.Tensor
) -> torch.Tensor:
    """log π_θ(u | o) summed over the action dims, with θ = ``params`` on observations already
    normalised (the norm's buffers as identity): what a step's KL is measured with, offline and
    on the EV hosts alike."""
    buffers = identity_norm_buffers(policy)
    mean, std, _ = functional_call(policy, (params, buffers), (obs,))
    return torch.distributions.Normal(mean, std).log_prob(raw).sum(-1)


class SharedLearner:
    """DPPO and LA-DPPO: one actor-critic θ, φ shared by all agents (parameter sharing)."""

    def __init__(
        self,
        obs_layout: Sequence[str],
        agent_ids: Sequence[str],
        groups: Sequence[int] | np.ndarray,
        cfg: TrainConfig,
    ) -> None:
        if cfg.algo not in ("la-dppo", "dppo"):
            raise ValueError(f"SharedLearner trains la-dppo or dppo, not {cfg.algo!r}")
        require_seed(cfg)
        self.cfg = cfg
        self.agent_ids = tuple(agent_ids)
        self.n = len(self.agent_ids)
        self.policy = initial_policy(obs_layout, cfg, cfg.seed, load_init_policy(cfg, obs_layout))
        self.layout = FlatLayout.of(self.policy)
        self.params = dict(self.policy.named_parameters())
        lapg_cfg = cfg.lapg()
        self.agents = LapgAgents(self.n, self.layout, lapg_cfg, groups)
        self.server = LapgServer(
            self.params, self.layout, self.n, lapg_cfg, cfg.actor_lr, cfg.critic_lr, cfg.adam_eps
        )
        self.upload_bytes = np.array(
            [upload_request_bytes(a, self.layout.n_params) for a in self.agent_ids]
        )
        self.generator = torch.Generator().manual_seed(cfg.seed + 1)
        self.mb_rng = np.random.default_rng([cfg.seed, 2])

    def begin_iteration(self, iteration: int) -> None:
        """Reseed the action noise for iteration k (:func:`episode_generator`)."""
        self.generator = episode_generator(self.cfg.seed, iteration)

    def act(self, obs: np.ndarray) -> PolicyStep:
        """Stochastic actions of all EVs with θ^k (the rollout's policy)."""
        noise = torch.randn((obs.shape[0], 3), generator=self.generator, dtype=torch.float32)
        return step_with_noise(self.policy, obs, noise)

    def act_deterministic(self, obs: np.ndarray) -> PolicyStep:
        """The mean actions (evaluation); draws nothing from the training generator."""
        return self.policy.step(obs, None, deterministic=True)

    def _normalised(self, obs: np.ndarray) -> torch.Tensor:
        return normalised_obs(self.policy, obs)

    def update(self, episode: Episode) -> UpdateStats:
        """Gradients, selection, aggregation and Adam step(s); then the observation norm."""
        batch = make_batch(episode, self._normalised(episode.obs), self.cfg)
        stats = UpdateStats(actor_lr=self.server.actor_lr)
        for k, ticks in enumerate(exchange_ticks(episode.n_ticks, self.cfg, self.mb_rng)):
            self._exchange(
                batch if ticks.numel() == episode.n_ticks else batch.select(ticks),
                stats,
                first=k == 0,
            )
        stats.approx_kl, stats.clip_fraction = self._diagnostics(batch)
        if self.cfg.target_kl > 0:  # the next iteration's rate (ppo.kl_guarded_rate)
            self.server.set_actor_lr(
                ppo.kl_guarded_rate(
                    self.server.actor_lr, stats.approx_kl, self.cfg.target_kl, self.cfg.actor_lr
                )
            )
        self.policy.obs_norm.update(episode.obs.reshape(-1, episode.obs.shape[-1]))
        return stats

    def _exchange(self, batch: Batch, stats: UpdateStats, first: bool) -> None:
        """One gradient exchange: agents' gradients → Condition 1 → uploads → server step."""
        cfg = self.cfg
        g = per_agent_gradients(
            self.policy,
            self.params,
            batch,
            cfg.clip_epsilon,
            cfg.entropy_coef,
            max_grad_norm=cfg.max_grad_norm,
            mean_bound=cfg.mean_bound,
            norms=first,  # logged for the first exchange only
        )
        ga, gc = flat_agent_gradients(self.layout, g)
        threshold = self.server.threshold()
        sel = self.agents.select(ga, gc, threshold)
        self.server.receive(*sel.uploads())
        self.agents.commit(sel, ga, gc)
        info = self.server.step()
        stats.uploads += sel.n_upload
        stats.skipped += sel.n_skipped
        stats.forced += sel.n_forced
        stats.upload_bytes += int(self.upload_bytes[sel.upload.numpy()].sum())
        stats.exchanges += 1
        stats.aggregate_sq_norm = info.aggregate_sq_norm
        stats.step_sq_norm_over_lr2 = info.step_sq_norm_over_lr2
        if first:
            stats.actor_loss, stats.critic_loss, stats.entropy = _loss_means(g)
            _norm_stats(stats, g, cfg.max_grad_norm)
            stats.threshold = threshold
            stats.sigma2_term = float(6.0 * sel.sigma2.mean())
            stats.innovation_sq_norm = float(sel.innovation_sq_norm.mean())

    @torch.no_grad()
    def _diagnostics(self, batch: Batch) -> tuple[float, float]:
        """Approximate KL and clip fraction of θ^{k+1} against the rollout's θ^k."""
        b = batch.select_agents(DIAG_AGENTS)
        logp = shared_log_prob(self.policy, self.params, b.obs, b.raw_actions)
        return ppo.diagnostics(logp, b.old_log_prob, b.mask, self.cfg.clip_epsilon)

    def export_policy(self) -> ActorCritic:
        """The trained policy (for ``save_policy``)."""
        return self.policy

    def state_dict(self) -> dict[str, Any]:
        return {
            "policy": {k: v.clone() for k, v in self.policy.state_dict().items()},
            "server": self.server.state_dict(),
            "agents": self.agents.state_dict(),
            "generator": self.generator.get_state(),
            "mb_rng": self.mb_rng.bit_generator.state,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.policy.load_state_dict(state["policy"])
        self.server.load_state_dict(state["server"])
        self.agents.load_state_dict(state["agents"])
        self.generator.set_state(state["generator"])
        self.mb_rng.bit_generator.state = state["mb_rng"]


@torch.inference_mode()
def step_with_noise(policy: ActorCritic, obs: np.ndarray, noise: torch.Tensor) -> PolicyStep:
    """u = mean + std · noise for every agent (noise (n, 3) standard normal), with log π(u|o)
    and V(o): the sampling of ``ActorCritic.step`` with the noise given, so an EV host can use
    its agents' rows of the fleet's draw."""
    o = torch.from_numpy(check_obs(obs, policy.obs_dim))
    mean, std = policy.actor(o)
    u = mean + std * noise.to(mean.dtype)
    logp = torch.distributions.Normal(mean, std).log_prob(u).sum(-1)
    raw = u.double().numpy()
    value = policy.value(o).double().numpy()
    return PolicyStep(raw_to_env_actions(raw), raw, logp.double().numpy(), value)


def episode_generator(seed: int, iteration: int) -> torch.Generator:
    """The action-noise generator of iteration k: seeded by (run seed, k) alone.

    Every tick draws one standard normal (n_agents, 3) block for the whole fleet; agent i uses
    row i. An EV host of the live graph builds the same generator and takes its agents' rows,
    so its actions equal the offline trainer's, whatever the split of agents over hosts, and a
    restarted host or trainer needs no stream state but k.
    """
    state = np.random.SeedSequence([int(seed), 1, int(iteration)]).generate_state(2)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


def agent_seed(seed: int, i: int) -> int:
    """The init seed of agent i's own network in independent PPO."""
    return int(np.random.SeedSequence([int(seed), int(i)]).generate_state(1)[0])


class IndependentLearner:
    """Independent PPO: agent i has its own θ_i, φ_i and observation norm, all stacked."""

    def __init__(
        self,
        obs_layout: Sequence[str],
        agent_ids: Sequence[str],
        cfg: TrainConfig,
    ) -> None:
        if cfg.algo != "ppo":
            raise ValueError(f"IndependentLearner trains ppo, not {cfg.algo!r}")
        require_seed(cfg)
        self.cfg = cfg
        self.agent_ids = tuple(agent_ids)
        self.n = len(self.agent_ids)
        start = load_init_policy(cfg, obs_layout)
        models = [
            initial_policy(obs_layout, cfg, agent_seed(cfg.seed, i), start) for i in range(self.n)
        ]
        self.model = models[0]  # the architecture for functional calls (weights unused)
        self.clip, self.eps = self.model.obs_norm.clip, self.model.obs_norm.eps
        params, _ = stack_module_state(models)
        self.params: dict[str, torch.Tensor] = params
        d = len(self.model.obs_layout)
        on = self.model.obs_norm  # zero moments, or init_policy's (every model holds the same)
        self.norm_mean = on.mean.to(torch.float64).expand(self.n, d).clone()
        self.norm_var = on.var.to(torch.float64).expand(self.n, d).clone()
        self.norm_count = torch.full((self.n,), float(on.count), dtype=torch.float64)
        names = list(params)
        self.actor_opt = adam([params[k] for k in names if is_actor(k)], cfg.actor_lr, cfg.adam_eps)
        self.critic_opt = adam(
            [params[k] for k in names if not is_actor(k)], cfg.critic_lr, cfg.adam_eps
        )
        n_params = sum(int(np.prod(v.shape[1:])) for v in params.values())
        self.upload_bytes = sum(upload_request_bytes(a, n_params) for a in self.agent_ids)
        self.generator = torch.Generator().manual_seed(cfg.seed + 1)
        self.mb_rng = np.random.default_rng([cfg.seed, 2])

    def _normalised(self, obs: np.ndarray) -> torch.Tensor:
        o = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))
        return normalise(o, self.norm_mean, self.norm_var, self.norm_count, self.clip, self.eps)

    def begin_iteration(self, iteration: int) -> None:
        """Reseed the action noise for iteration k (:func:`episode_generator`)."""
        self.generator = episode_generator(self.cfg.seed, iteration)

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> PolicyStep:
        """Each EV samples from its own policy (one vmapped forward for all)."""
        o = self._normalised(np.asarray(obs, dtype=np.float32)[:, None, :])
        mean, std, value = evaluate_stacked(self.model, self.params, o)
        mean, std, value = mean[:, 0], std[:, 0], value[:, 0]
        if deterministic:
            u = mean
        else:
            noise = torch.randn(mean.shape, generator=self.generator, dtype=mean.dtype)
            u = mean + std * noise
        logp = torch.distributions.Normal(mean, std).log_prob(u).sum(-1)
        raw = u.double().numpy()
        return PolicyStep(
            raw_to_env_actions(raw), raw, logp.double().numpy(), value.double().numpy()
        )

    def act_deterministic(self, obs: np.ndarray) -> PolicyStep:
        """Each EV's mean action (evaluation)."""
        return self.act(obs, deterministic=True)

    def update(self, episode: Episode) -> UpdateStats:
        """Every agent's PPO step on its own trajectory, all at once; then the norms."""
        batch = make_batch(episode, self._normalised(episode.obs), self.cfg)
        stats = UpdateStats(actor_lr=self.actor_lr)
        for k, ticks in enumerate(exchange_ticks(episode.n_ticks, self.cfg, self.mb_rng)):
            b = batch if ticks.numel() == episode.n_ticks else batch.select(ticks)
            g = per_agent_gradients(
                self.model,
                self.params,
                b,
                self.cfg.clip_epsilon,
                self.cfg.entropy_coef,
                stacked=True,
                max_grad_norm=self.cfg.max_grad_norm,
                mean_bound=self.cfg.mean_bound,
                norms=k == 0,  # logged for the first exchange only
            )
            for name, p in self.params.items():
                p.grad = g.grads[name]
            # the copy a trust region needs (0.44 s an iteration at 16 exchanges): only with one
            bounded = self.cfg.max_step_norm > 0
            before = {
                k: v.detach().clone() for k, v in self.params.items() if bounded and is_actor(k)
            }
            self.actor_opt.step()
            self.critic_opt.step()
            for p in self.params.values():
                p.grad = None
            if bounded:
                bound_agent_steps(self.params, before, self.actor_lr, self.cfg.max_step_norm)
            if k == 0:
                stats.actor_loss, stats.critic_loss, stats.entropy = _loss_means(g)
                _norm_stats(stats, g, self.cfg.max_grad_norm)
            stats.uploads += self.n
            stats.upload_bytes += self.upload_bytes
            stats.exchanges += 1
        stats.approx_kl, stats.clip_fraction = self._diagnostics(batch)
        if self.cfg.target_kl > 0:  # one Adam, one rate α for all the agents' networks
            rate = ppo.kl_guarded_rate(
                self.actor_lr, stats.approx_kl, self.cfg.target_kl, self.cfg.actor_lr
            )
            for group in self.actor_opt.param_groups:
                group["lr"] = rate
        self._update_norms(episode.obs)
        return stats

    @property
    def actor_lr(self) -> float:
        """The actors' Adam rate α (the same for every agent; ``train.target_kl`` moves it)."""
        return float(self.actor_opt.param_groups[0]["lr"])

    @torch.no_grad()
    def _diagnostics(self, batch: Batch) -> tuple[float, float]:
        """Approximate KL and clip fraction of the updated policies (first DIAG_AGENTS)."""
        b = batch.select_agents(DIAG_AGENTS)
        params = {k: v[: b.obs.shape[0]] for k, v in self.params.items()}
        mean, std, _ = evaluate_stacked(self.model, params, b.obs)
        logp = torch.distributions.Normal(mean, std).log_prob(b.raw_actions).sum(-1)
        return ppo.diagnostics(logp, b.old_log_prob, b.mask, self.cfg.clip_epsilon)

    def _update_norms(self, obs: np.ndarray) -> None:
        """``RunningNorm.update`` for every agent with its own day's observations (n, T, d)."""
        b = torch.as_tensor(obs, dtype=torch.float64)
        m = float(b.shape[1])
        b_mean, b_var = b.mean(1), b.var(1, unbiased=False)
        n = self.norm_count[:, None]
        tot = n + m
        delta = b_mean - self.norm_mean
        self.norm_mean = self.norm_mean + delta * (m / tot)
        self.norm_var = (self.norm_var * n + b_var * m + delta.pow(2) * n * m / tot) / tot
        self.norm_count = self.norm_count + m

    def policy_of(self, i: int) -> ActorCritic:
        """Agent i's own policy as an ``ActorCritic`` (for evaluation or ``save_policy``)."""
        pol = ActorCritic(
            self.model.obs_layout, self.model.hidden_sizes, min_std=self.model.min_std
        )  # the network's own std (std_scale 1), as save_policy keeps it
        with torch.no_grad():
            for name, p in pol.named_parameters():
                p.copy_(self.params[name][i])
            pol.obs_norm.mean.copy_(self.norm_mean[i])
            pol.obs_norm.var.copy_(self.norm_var[i])
            pol.obs_norm.count.fill_(float(self.norm_count[i]))
        return pol

    def state_dict(self) -> dict[str, Any]:
        return {
            "params": {k: v.detach().clone() for k, v in self.params.items()},
            "norm": {
                "mean": self.norm_mean.clone(),
                "var": self.norm_var.clone(),
                "count": self.norm_count.clone(),
            },
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "generator": self.generator.get_state(),
            "mb_rng": self.mb_rng.bit_generator.state,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        with torch.no_grad():
            for k, v in self.params.items():
                v.copy_(state["params"][k])
        self.norm_mean = state["norm"]["mean"].clone()
        self.norm_var = state["norm"]["var"].clone()
        self.norm_count = state["norm"]["count"].clone()
        load_adam(self.actor_opt, state["actor_opt"])
        load_adam(self.critic_opt, state["critic_opt"])
        self.generator.set_state(state["generator"])
        self.mb_rng.bit_generator.state = state["mb_rng"]


@torch.no_grad()
def bound_agent_steps(
    params: Mapping[str, torch.Tensor],
    before: Mapping[str, torch.Tensor],
    lr: float,
    max_step_norm: float,
) -> None:
    """PPO's trust region: scale each agent's actor step back to ||Δθ_i|| ≤ max_step_norm·α
    (``lapg.LapgServer._bound_step`` for the shared policy; 0 turns it off)."""
    if max_step_norm <= 0:
        return
    delta = {k: params[k] - b for k, b in before.items()}
    sq = sum(d.double().pow(2).flatten(1).sum(1) for d in delta.values())
    scale = (max_step_norm * lr / (torch.as_tensor(sq).sqrt() + 1e-30)).clamp(max=1.0)
    for k, b in before.items():
        f = scale.to(b.dtype).reshape(-1, *([1] * (b.dim() - 1)))
        params[k].copy_(b + delta[k] * f)


def make_learner(
    cfg: TrainConfig,
    obs_layout: Sequence[str],
    agent_ids: Sequence[str],
    groups: Sequence[int] | np.ndarray,
) -> SharedLearner | IndependentLearner:
    """The learner of ``cfg.algo``."""
    if cfg.algo == "ppo":
        return IndependentLearner(obs_layout, agent_ids, cfg)
    if cfg.algo in ("la-dppo", "dppo"):
        return SharedLearner(obs_layout, agent_ids, groups, cfg)
    raise ValueError(f"unknown algo {cfg.algo!r}: use one of {list(ALGOS)}")
