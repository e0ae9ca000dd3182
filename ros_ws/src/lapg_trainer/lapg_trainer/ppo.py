"""PPO math of the paper (Sec. IV.C–D), batched over agents: tensors are (n_agents, T).

* :func:`gae` — the generalised advantage Λ̂ of eqs. mappo advantage and mappo value function.
* :func:`standardise_per_agent` — each agent's advantages standardised over its own day.
* :func:`reward_to_go` — R̂_t = Σ_{h ≥ t} γ^{h−t} r_h, the critic target of eq. critic train.
* :func:`actor_loss` — minus the clipped surrogate of eq. mappo clip policy (ratio of eq. mappo
  probability), minus the entropy bonus, per agent.
* :func:`critic_loss` — the mean squared error of eq. critic train, per agent.
* :func:`diagnostics`, :class:`StepMeasure` — a step's approximate KL and clip fraction.
* :func:`kl_guarded_rate` — the next actor rate from the last step's KL (``train.target_kl``).

Each agent's loss is an average over the day's T ticks (the E_t of eqs. drl_obj and mappo clip
policy; eq. actor train writes a sum over t, which is T times the same and only rescales the
gradient). The day is the horizon: the value after the last tick is 0, so δ_{T−1} = r_{T−1} −
V(o_{T−1}), also for scenarios shorter than 96 ticks (their horizon is n_ticks).

Ticks on which an EV is not plugged in carry no decision (the environment ignores the action),
so their terms of the actor loss are masked out (``mask``); they still count in the 1/T and in
the critic loss. This removes pure noise from the policy gradient and nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


def gae(rewards: np.ndarray, values: np.ndarray, gamma: float, lam: float) -> np.ndarray:
    """Λ̂ (n, T) of eqs. mappo advantage and mappo value function, with V(o_T) = 0.

    The paper prints Λ̂_t = δ_t + (γλ)δ_{t+1} + … + (γλ)^{T−t+1}δ_{T−1}; the last exponent of
    that sum is T−1−t (one per step from t to T−1), the usual GAE recursion
    Λ̂_t = δ_t + γλ Λ̂_{t+1}, which is what is computed here.
    """
    r = np.asarray(rewards, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if r.shape != v.shape or r.ndim != 2:
        raise ValueError(f"rewards and values must both be (n, T), got {r.shape} and {v.shape}")
    next_v = np.concatenate([v[:, 1:], np.zeros((v.shape[0], 1))], axis=1)
    delta = r + gamma * next_v - v  # eq. mappo value function
    adv = np.zeros_like(delta)
    running = np.zeros(r.shape[0])
    for t in range(r.shape[1] - 1, -1, -1):
        running = delta[:, t] + gamma * lam * running
        adv[:, t] = running
    return adv


def standardise_per_agent(adv: np.ndarray, mask: np.ndarray, eps: float = 1e-8) -> np.ndarray:
    """Each agent's advantages (n, T) minus their mean, over their std, on its decision ticks.

    Computed from the agent's own day only, so an EV host can do it at the edge. It removes
    what every action of an agent's day shares (a day of high prices lifts them all, and a
    young critic cannot yet tell days apart), which is noise for the policy gradient, and
    makes the actor's loss independent of the reward's scale. Ticks off the mask become 0; an
    agent with fewer than two decision ticks gets all zeros.
    """
    a = np.asarray(adv, dtype=np.float64)
    m = np.asarray(mask, dtype=bool)
    if a.shape != m.shape or a.ndim != 2:
        raise ValueError(f"advantages and mask must both be (n, T), got {a.shape} and {m.shape}")
    cnt = m.sum(1, keepdims=True)
    mean = np.where(m, a, 0.0).sum(1, keepdims=True) / np.maximum(cnt, 1)
    var = np.where(m, (a - mean) ** 2, 0.0).sum(1, keepdims=True) / np.maximum(cnt, 1)
    out = np.where(m, (a - mean) / (np.sqrt(var) + eps), 0.0)
    return np.where(cnt >= 2, out, 0.0)


def reward_to_go(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """R̂_t = Σ_{h=t}^{T−1} γ^{h−t} r_h (n, T): the discounted reward-to-go of Sec. IV.D."""
    r = np.asarray(rewards, dtype=np.float64)
    out = np.zeros_like(r)
    running = np.zeros(r.shape[0])
    for t in range(r.shape[1] - 1, -1, -1):
        running = r[:, t] + gamma * running
        out[:, t] = running
    return out


@dataclass(frozen=True)
class ActorTerms:
    """Per-agent parts of the actor loss (each (n,) or () for one agent)."""

    loss: torch.Tensor  # −surrogate − c·entropy: what is minimised
    surrogate: torch.Tensor  # eq. mappo clip policy, averaged over t
    entropy: torch.Tensor  # mean entropy of the decision ticks' policy, per tick of the day


def actor_loss(
    log_prob: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantages: torch.Tensor,
    entropy: torch.Tensor,
    mask: torch.Tensor,
    clip_epsilon: float,
    entropy_coef: float,
) -> ActorTerms:
    """−L (eq. mappo clip policy) − c·H per agent; inputs (..., T), reduced over the last axis.

    ζ = π_θ(a|o)/π_θold(a|o) (eq. mappo probability) from log-probabilities; the min of ζΛ̂ and
    clip(ζ, 1−ε, 1+ε)Λ̂, masked to decision ticks, averaged over the T ticks.
    """
    ratio = torch.exp(log_prob - old_log_prob)
    clipped = torch.clamp(ratio, 1.0 - clip_epsilon, 1.0 + clip_epsilon)
    surr = torch.minimum(ratio * advantages, clipped * advantages)
    surrogate = (surr * mask).mean(-1)
    ent = (entropy * mask).mean(-1)
    return ActorTerms(-surrogate - entropy_coef * ent, surrogate, ent)


def mean_bound_loss(pre_tanh: torch.Tensor, mask: torch.Tensor, limit: float) -> torch.Tensor:
    """Σ_dims relu(|z| − limit)² of the pre-Tanh mean z (..., T, 3), averaged over the T ticks
    on decision ticks: the Tanh mean's gradient dies where |z| is large (tanh'(5) = 2e-4), so a
    policy whose a_q drifted to a bound could not come back (reports/learning-declared/README.md,
    the Q-action trap); the term pulls z back below ``limit`` (tanh(3) = 0.995)."""
    over = torch.relu(pre_tanh.abs() - limit).pow(2).sum(-1)
    return (over * mask).mean(-1)


def critic_loss(values: torch.Tensor, returns: torch.Tensor) -> torch.Tensor:
    """(1/T) Σ_t (V_φ(o_t) − R̂_t)² per agent (eq. critic train, one trajectory)."""
    return (values - returns).pow(2).mean(-1)


def diagnostics(
    log_prob: torch.Tensor, old_log_prob: torch.Tensor, mask: torch.Tensor, clip_epsilon: float
) -> tuple[float, float]:
    """(approximate KL(π_old‖π), clip fraction) over the decision ticks of all agents.

    KL is the unbiased estimator E[(ζ − 1) − log ζ] (Schulman's "k3", as CleanRL logs it);
    the clip fraction is the share of decision ticks with |ζ − 1| > ε.
    """
    return StepMeasure.of(log_prob, old_log_prob, mask, clip_epsilon).diagnostics()


@dataclass(frozen=True)
class StepMeasure:
    """Sums behind :func:`diagnostics` over some agents' decision ticks, so that parts measured
    apart (the EV hosts of the graph, each on its own agents) add up to the whole's KL."""

    kl_sum: float  # Σ (ζ − 1) − log ζ
    n_clipped: int  # ticks with |ζ − 1| > ε
    n_decisions: int  # decision ticks

    @staticmethod
    def of(
        log_prob: torch.Tensor, old_log_prob: torch.Tensor, mask: torch.Tensor, clip_epsilon: float
    ) -> StepMeasure:
        m = mask.bool()
        logr = (log_prob - old_log_prob)[m].double()
        ratio = torch.exp(logr)
        return StepMeasure(
            float(((ratio - 1.0) - logr).sum()),
            int(((ratio - 1.0).abs() > clip_epsilon).sum()),
            int(m.sum()),
        )

    @staticmethod
    def total(parts: list[StepMeasure]) -> StepMeasure:
        return StepMeasure(
            sum(p.kl_sum for p in parts),
            sum(p.n_clipped for p in parts),
            sum(p.n_decisions for p in parts),
        )

    def diagnostics(self) -> tuple[float, float]:
        """(approximate KL, clip fraction), as :func:`diagnostics`; (0, 0) without decisions."""
        if self.n_decisions == 0:
            return 0.0, 0.0
        return self.kl_sum / self.n_decisions, self.n_clipped / self.n_decisions


KL_RATE_FACTOR = 1.5  # rsl_rl's and rl_games' factor of the adaptive schedule
KL_RATE_FLOOR_SHARE = 0.01  # the rate never falls below this share of train.actor_lr


def kl_guarded_rate(rate: float, kl: float, target_kl: float, max_rate: float) -> float:
    """The actor rate for the next iteration after a step whose approximate KL was ``kl``.

    Heess et al. (2017, arXiv:1707.02286, the DPPO of the paper's baseline) and rsl_rl's
    ``schedule="adaptive"``: a step that moved the policy by more than 2·target_kl divides the
    rate by 1.5, one below target_kl/2 multiplies it by 1.5. Here the rate never exceeds
    ``max_rate`` (the configured ``actor_lr``: the guard only slows a step down) nor falls below
    1 % of it. A non-finite KL counts as too large.
    """
    if target_kl <= 0 or max_rate <= 0:
        raise ValueError("kl_guarded_rate needs target_kl > 0 and max_rate > 0")
    if not np.isfinite(kl) or kl > 2.0 * target_kl:
        rate = rate / KL_RATE_FACTOR
    elif kl < 0.5 * target_kl:
        rate = rate * KL_RATE_FACTOR
    return float(min(max(rate, KL_RATE_FLOOR_SHARE * max_rate), max_rate))
