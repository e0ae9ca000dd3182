"""Deterministic evaluation of a learner's policy on given days (mean actions, no sampling)."""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence

import numpy as np

from tsodso_env.env import VectorEnvCore

from .rollout import ActFn, rollout


def day_rewards_per_ev(core: VectorEnvCore, act: ActFn, days: Sequence[dt.date]) -> np.ndarray:
    """Each day's reward summed over ticks and averaged over EVs, GBP (len(days),)."""
    out = []
    for day in days:
        ep = rollout(core, act, day)
        out.append(float(ep.rewards_gbp.sum()) / ep.n_agents)
    return np.array(out)
