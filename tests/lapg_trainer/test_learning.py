"""A short LA-DPPO run learns: the trained policy beats the untrained one on held-out days.

8 EVs, 16 ticks (00:00–04:00), 4 training days, 100 iterations per run (about 10 s), three
seeds, the scenario's defaults (``ev.forecast: declared``, the actor's bound term on). The
untrained policy offers half the scheduled FR reserve (a_fr = 0.5) and pays the penalty on the
rest; learning to hold it and to stop charging at night lifts the held-out days' reward per EV.
A single short run is noisy, so the test asks it of the mean over the seeds, and asks the same
runs with the advantage's sign flipped to lose as much: that is what makes this a test of the
learning and not of the environment. Seeds 1, 2, 3, mean gain per EV per held-out day
(2026-12-22): +0.054 GBP, flipped −0.223 (under ``perfect``: +0.072 and −0.227). The bound term
(train.mean_bound_coef 1) slows these first 100 iterations, where holding FR wants a_fr at its
bound: without it the gains were +0.159 (declared) and +0.175 (perfect), flipped −0.238 and
−0.411; over 800 iterations on the training days it is what keeps a_q from sticking at a bound
(reports/learning-bound).
"""

from __future__ import annotations

import numpy as np
import pytest
from small_scenario import HELD_OUT_DAYS, TRAIN_DAYS

from lapg_trainer import ppo
from lapg_trainer.config import TrainConfig
from lapg_trainer.train import Trainer, make_env
from tso_node.schedules import DayAheadProvider
from tsodso_experiments.evaluate import day_rewards_per_ev

pytestmark = pytest.mark.fast

ITERATIONS = 100
SEEDS = (1, 2, 3)
MARGIN_GBP = 0.035  # mean over the seeds, per EV per held-out day


def _improvement(scenario: dict, provider: DayAheadProvider, tmp_path) -> float:
    """Mean over SEEDS of the held-out reward gain per EV per day after ITERATIONS."""
    env = make_env(scenario, TRAIN_DAYS + HELD_OUT_DAYS, provider)
    gains = []
    for seed in SEEDS:
        cfg = TrainConfig.from_section(scenario["train"], scenario["seed"]).replace(seed=seed)
        run_dir = tmp_path / f"seed{seed}"
        trainer = Trainer(scenario, cfg, run_dir, TRAIN_DAYS, env, "test", progress=False)
        before = day_rewards_per_ev(env.core, trainer.learner.act_deterministic, HELD_OUT_DAYS)
        for _ in range(ITERATIONS):
            trainer.step()
        after = day_rewards_per_ev(env.core, trainer.learner.act_deterministic, HELD_OUT_DAYS)
        gains.append(float(np.mean(after - before)))
    return float(np.mean(gains))


@pytest.mark.full
def test_la_dppo_learns(scenario: dict, provider: DayAheadProvider, tmp_path) -> None:
    assert _improvement(scenario, provider, tmp_path) > MARGIN_GBP


@pytest.mark.full
def test_flipped_advantage_does_not_learn(
    scenario: dict, provider: DayAheadProvider, tmp_path, monkeypatch: pytest.MonkeyPatch
) -> None:
    gae = ppo.gae
    monkeypatch.setattr(ppo, "gae", lambda *a, **k: -gae(*a, **k))
    assert _improvement(scenario, provider, tmp_path) < -MARGIN_GBP
