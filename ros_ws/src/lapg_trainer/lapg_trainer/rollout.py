"""One episode (one day, Algorithm 1 lines 4–15): every EV acts with θ^k, trajectories kept.

The environment is ``tsodso_env.env.VectorEnvCore`` (the arrays API the live graph's code
shares); the policy is any callable obs (n, d) → ``ev_agents.network.PolicyStep``.
"""

from __future__ import annotations

import datetime as dt
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ev_agents.network import PolicyStep
from tsodso_env.env import VectorEnvCore

ActFn = Callable[[np.ndarray], PolicyStep]


@dataclass(frozen=True)
class Episode:
    """All agents' trajectories τ_i of one day: arrays (n, T, ...)."""

    day: str
    obs: np.ndarray  # (n, T, d) float32 raw observations o_{i,t}
    raw_actions: np.ndarray  # (n, T, 3) Gaussian samples u
    log_prob: np.ndarray  # (n, T) log π_θk(u|o)
    value: np.ndarray  # (n, T) V_φk(o)
    rewards_gbp: np.ndarray  # (n, T) eq. reward dso, GBP per tick, one vehicle
    connected: np.ndarray  # (n, T) bool: plugged in (a decision tick)
    env_s: float  # wall seconds in reset + step (TSO cache, DSO solves, rewards)
    policy_s: float  # wall seconds in the policy calls

    @property
    def n_agents(self) -> int:
        return int(self.obs.shape[0])

    @property
    def n_ticks(self) -> int:
        return int(self.obs.shape[1])


def rollout(core: VectorEnvCore, act: ActFn, day: dt.date) -> Episode:
    """Run ``day`` to its end with ``act`` (stochastic, its own seeded generator)."""
    t0 = time.perf_counter()
    obs, _ = core.reset_arrays(day=day)
    env_s, policy_s = time.perf_counter() - t0, 0.0
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("o", "u", "lp", "v", "r", "c")}
    done = False
    while not done:
        t1 = time.perf_counter()
        step = act(obs)
        t2 = time.perf_counter()
        next_obs, rewards, done, info = core.step_arrays(step.actions)
        t3 = time.perf_counter()
        policy_s += t2 - t1
        env_s += t3 - t2
        cols["o"].append(np.asarray(obs, dtype=np.float32))
        cols["u"].append(step.raw_actions)
        cols["lp"].append(step.log_prob)
        cols["v"].append(step.value)
        cols["r"].append(np.asarray(rewards, dtype=np.float64))
        cols["c"].append(np.asarray(info["dispatch"]["connected"], dtype=bool))
        obs = next_obs
    stack = {k: np.stack(v, axis=1) for k, v in cols.items()}
    return Episode(
        day=day.isoformat(),
        obs=stack["o"],
        raw_actions=stack["u"],
        log_prob=stack["lp"],
        value=stack["v"],
        rewards_gbp=stack["r"],
        connected=stack["c"],
        env_s=env_s,
        policy_s=policy_s,
    )
