"""The learning side of one EV host in the live graph (Algorithm 1, lines 4–19, at the edge).

Pure (no rclpy): ``edge_node.py`` wraps it. A host runs its agents' episode with θ^k (from
``/lapg/policy``), keeps their trajectories, computes each agent's gradient from its own
trajectory (``algos.episode_gradients``, the offline trainer's computation), and holds the
agents' LAPG memories (``lapg.LapgAgents``): the trainer never sees them. Actions use the
fleet's noise of iteration k (``algos.episode_generator``), this host's rows only, so a host
acts exactly as the offline trainer's agents do.

When θ^{k+1} arrives, the host measures the step it took: the approximate KL and clip fraction
of θ^{k+1} against θ^k on episode k of its agents among the fleet's first ``DIAG_AGENTS`` (the
agents the offline trainer measures), as sums (``ppo.StepMeasure``) that the trainer adds up
over the hosts' reports: the KL that guards the actor's rate (``train.target_kl``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ev_agents.checkpoint import load_flat_parameters, state_dict_sha256
from ev_agents.network import ActorCritic, PolicyStep

from . import ppo
from .algos import (
    DIAG_AGENTS,
    episode_generator,
    episode_gradients,
    normalised_obs,
    shared_log_prob,
    step_with_noise,
)
from .config import TrainConfig
from .grads import FlatLayout
from .lapg import LapgAgents, Selection
from .rollout import Episode


class EdgeError(ValueError):
    """Parameters from the trainer that this host cannot use; the message says why."""


@dataclass(frozen=True)
class EdgeResult:
    """One episode's outcome at the host: the selection and what the report carries."""

    selection: Selection
    actor_grads: torch.Tensor  # (n, P_actor)
    critic_grads: torch.Tensor  # (n, P_critic)
    n_samples: int  # transitions per agent
    obs_count: float
    obs_mean: np.ndarray
    obs_var: np.ndarray
    reward_gbp: float


@dataclass(frozen=True)
class _StepData:
    """What measuring iteration k's step needs of its episode: the measured agents' normalised
    observations (θ^k's norm), actions, log π_θ^k and decision mask."""

    iteration: int
    obs: torch.Tensor
    raw_actions: torch.Tensor
    old_log_prob: torch.Tensor
    mask: torch.Tensor


class EdgeLearner:
    """θ^k, the host's agents' trajectories, their gradients and LAPG memories."""

    def __init__(
        self,
        obs_layout: Sequence[str],
        cfg: TrainConfig,
        fleet_index: Sequence[int],
        n_fleet: int,
        groups: Sequence[int],
    ) -> None:
        if cfg.algo not in ("la-dppo", "dppo") or cfg.epochs != 1 or cfg.minibatches != 1:
            raise EdgeError(
                "training through the graph runs la-dppo or dppo with one gradient exchange "
                "per iteration (train.epochs = train.minibatches = 1)"
            )
        self.cfg = cfg
        self.index = torch.as_tensor(np.asarray(fleet_index, dtype=np.int64))
        self.n_fleet = int(n_fleet)
        self.policy = ActorCritic(
            obs_layout,
            cfg.hidden_sizes,
            seed=0,
            min_std=cfg.min_std,
            std_scale=cfg.action_noise_scale,  # samples as the trainer's θ^k does
        )
        self.params = dict(self.policy.named_parameters())
        self.layout = FlatLayout.of(self.policy)
        self.agents = LapgAgents(len(self.index), self.layout, cfg.lapg(), groups)
        self.measured_rows = torch.nonzero(self.index < DIAG_AGENTS).flatten()
        self.iteration = -1
        self.threshold = 0.0
        self.step_data: _StepData | None = None
        # the step θ^{k−1} → θ^k measured when θ^k arrived (None: no agents measured here, or
        # no episode k−1 learned here)
        self.last_step: ppo.StepMeasure | None = None
        self.day = ""
        self.sha = ""
        self._generator: torch.Generator | None = None
        self._cols: dict[str, list[np.ndarray]] = {}
        self._warm_up()

    def _warm_up(self) -> None:
        """One gradient pass on a one-tick dummy episode: torch.func's first call is slow
        (seconds), and it should not eat into the first iteration's upload deadline."""
        n, d = self.n, self.policy.obs_dim
        zeros = np.zeros((n, 1))
        ep = Episode(
            "",
            np.zeros((n, 1, d), np.float32),
            np.zeros((n, 1, 3)),
            zeros,
            zeros,
            zeros,
            np.ones((n, 1), bool),
            0.0,
            0.0,
        )
        episode_gradients(self.policy, self.params, self.layout, ep, self.cfg)

    @property
    def n(self) -> int:
        return int(self.index.numel())

    def begin(
        self,
        iteration: int,
        day: str,
        seed: int,
        parameters: Sequence[float] | np.ndarray,
        norm: tuple[Sequence[float], Sequence[float], float],
        threshold: float,
    ) -> None:
        """Take θ^k (flat, wire order) and its observation norm; start the episode of ``day``."""
        try:
            load_flat_parameters(self.policy, parameters)
        except ValueError as exc:
            raise EdgeError(f"the trainer's θ^{iteration} does not fit this host: {exc}") from None
        self.last_step = self._measure_step(int(iteration))
        mean, var, count = norm
        on = self.policy.obs_norm
        if len(mean) != on.mean.numel() or len(var) != on.var.numel():
            raise EdgeError("the trainer's observation norm has another observation layout")
        with torch.no_grad():
            on.mean.copy_(torch.as_tensor(np.asarray(mean, dtype=np.float64)))
            on.var.copy_(torch.as_tensor(np.asarray(var, dtype=np.float64)))
            on.count.fill_(float(count))
        self.iteration, self.day, self.threshold = int(iteration), str(day), float(threshold)
        self.sha = state_dict_sha256(self.policy.state_dict())
        self._generator = episode_generator(int(seed), int(iteration))
        self._cols = {k: [] for k in ("o", "u", "lp", "v", "r", "c")}

    @torch.no_grad()
    def _measure_step(self, iteration: int) -> ppo.StepMeasure | None:
        """θ^k (just loaded) against θ^{k−1} on episode k−1 of the measured agents, as the
        offline trainer's ``SharedLearner._diagnostics``."""
        d = self.step_data
        if d is None or d.iteration != iteration - 1:
            return None
        logp = shared_log_prob(self.policy, self.params, d.obs, d.raw_actions)
        return ppo.StepMeasure.of(logp, d.old_log_prob, d.mask, self.cfg.clip_epsilon)

    def act(self, obs: np.ndarray) -> PolicyStep:
        """This tick's stochastic actions: the fleet's noise draw, this host's rows."""
        if self._generator is None:
            raise RuntimeError("act() before begin(): no θ^k yet")
        noise = torch.randn((self.n_fleet, 3), generator=self._generator, dtype=torch.float32)
        step = step_with_noise(self.policy, obs, noise[self.index])
        self._cols["o"].append(np.asarray(obs, dtype=np.float32))
        self._cols["u"].append(step.raw_actions)
        self._cols["lp"].append(step.log_prob)
        self._cols["v"].append(step.value)
        return step

    def settled(self, rewards_gbp: np.ndarray, connected: np.ndarray) -> None:
        """The tick's rewards (eq. reward dso) and plug-in state, once the DSO settled it."""
        self._cols["r"].append(np.asarray(rewards_gbp, dtype=np.float64))
        self._cols["c"].append(np.asarray(connected, dtype=bool))

    @property
    def n_settled(self) -> int:
        return len(self._cols.get("r", ()))

    def episode(self) -> Episode:
        if not self._cols or not self._cols["r"] or len(self._cols["o"]) != len(self._cols["r"]):
            raise RuntimeError("the episode has no complete ticks to learn from")
        st = {k: np.stack(v, axis=1) for k, v in self._cols.items()}
        return Episode(self.day, st["o"], st["u"], st["lp"], st["v"], st["r"], st["c"], 0.0, 0.0)

    def finish(self) -> EdgeResult:
        """Gradients of every agent's own trajectory and Condition 1; memories unchanged."""
        ep = self.episode()
        ga, gc, _ = episode_gradients(self.policy, self.params, self.layout, ep, self.cfg)
        sel = self.agents.select(ga, gc, self.threshold)
        self.step_data = self._step_data(ep)
        flat = ep.obs.reshape(-1, ep.obs.shape[-1]).astype(np.float64)
        return EdgeResult(
            sel,
            ga,
            gc,
            ep.n_ticks,
            float(flat.shape[0]),
            flat.mean(0),
            flat.var(0),
            float(ep.rewards_gbp.sum()),
        )

    def _step_data(self, ep: Episode) -> _StepData | None:
        rows = self.measured_rows.numpy()
        if rows.size == 0:
            return None
        f32 = torch.float32
        return _StepData(
            self.iteration,
            normalised_obs(self.policy, ep.obs[rows]).to(f32),
            torch.as_tensor(ep.raw_actions[rows], dtype=f32),
            torch.as_tensor(ep.log_prob[rows], dtype=f32),
            torch.as_tensor(ep.connected[rows], dtype=f32),
        )

    def commit(self, result: EdgeResult) -> None:
        """The uploads were sent: ĝ ← g for the uploaders, staleness counters advance."""
        self.agents.commit(result.selection, result.actor_grads, result.critic_grads)
