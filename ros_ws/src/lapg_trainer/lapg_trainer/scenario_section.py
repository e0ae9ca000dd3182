"""The scenario's ``train`` section, owned here: every hyper-parameter of the trainer.

Imported by the core's scenario loader (``package.xml`` exports this module). The values the
paper gives (Sec. V.A.3: Adam, actor rate 1e-3, critic rate 1e-4, γ = 0.99, ε = 0.2, hidden 400
and 300) are the defaults; the others are ours, chosen on training days and explained in
``lapg_trainer.algos``. ``lapg_trainer.config.TrainConfig.from_scenario`` reads this section.
"""

from __future__ import annotations

import datetime as dt
from typing import Any

from tsodso_core.scenario import Field, register_item_check, register_section, section

ALGOS = ("la-dppo", "dppo", "ppo")
THRESHOLD_BASES = ("gradient", "step")
ADVANTAGE_NORMS = ("agent", "none")


def _day(item: Any, parent: dict) -> None:
    """A training day: YYYY-MM-DD in 2016, January to November (December is the test month)."""
    try:
        day = dt.date.fromisoformat(str(item))
    except ValueError:
        raise ValueError(f"{item!r} is not a date; write YYYY-MM-DD") from None
    if day.year != 2016 or day.month == 12:
        raise ValueError(f"{day} is not a training day (2016, January to November)")


def _hidden(item: Any, parent: dict) -> None:
    if isinstance(item, bool) or not isinstance(item, int) or item < 1:
        raise ValueError(f"hidden layer width {item!r} must be an integer >= 1")


TRAIN_SECTION = section(
    "offline and live training of the EV policy (lapg_trainer, paper Sec. IV)",
    algo=Field(
        str,
        "la-dppo (lazy aggregation), dppo (all upload), ppo (one policy per EV)",
        default="la-dppo",
        choices=ALGOS,
    ),
    iterations=Field(
        int,
        "iterations = episodes = days trained (paper: 10,000)",
        default=10000,
        min=1,
        max=10_000_000,
    ),
    seed=Field(
        int,
        "seed of network init, action sampling and day draws (-1: the scenario's)",
        default=-1,
        min=-1,
    ),
    days=Field(
        list,
        "training days to draw from (YYYY-MM-DD); empty: all of January-November",
        default=[],
        items="train.days",
    ),
    hidden_sizes=Field(
        list,
        "hidden layer widths of actor and critic (paper: 400, 300)",
        default=[400, 300],
        items="train.hidden_sizes",
    ),
    min_std=Field(
        float,
        "σ_min: floor of the policy's std, std = Softplus(·) + σ_min (raw action units; "
        "1e-3 let one LA-DPPO seed of three collapse, reports/learning-std1e-3/README.md)",
        default=0.05,
        min=1e-6,
        max=0.49,
    ),
    actor_lr=Field(
        float, "Adam learning rate of the actor (paper: 1e-3)", default=1e-3, min=0.0, max=1.0
    ),
    critic_lr=Field(
        float, "Adam learning rate of the critic (paper: 1e-4)", default=1e-4, min=0.0, max=1.0
    ),
    adam_eps=Field(float, "Adam epsilon", default=1e-5, min=0.0, max=1.0),
    gamma=Field(float, "discount factor γ (paper: 0.99)", default=0.99, min=0.0, max=1.0),
    gae_lambda=Field(float, "GAE λ of eq. mappo advantage", default=0.95, min=0.0, max=1.0),
    clip_epsilon=Field(
        float, "PPO clip ε of eq. mappo clip policy (paper: 0.2)", default=0.2, min=0.0, max=1.0
    ),
    epochs=Field(
        int,
        "gradient exchanges per episode pass (1: one upload round per iteration)",
        default=1,
        min=1,
        max=100,
    ),
    minibatches=Field(
        int,
        "minibatches per epoch, split along the day (each one exchange)",
        default=1,
        min=1,
        max=96,
    ),
    entropy_coef=Field(
        float, "weight of the entropy bonus in the actor loss", default=0.0, min=0.0, max=10.0
    ),
    max_grad_norm=Field(
        float,
        "each agent's actor gradient is clipped to this norm before it is uploaded "
        "(0: no clipping; the critic's is never clipped)",
        default=0.0,
        min=0.0,
        max=1e9,
    ),
    max_step_norm=Field(
        float,
        "largest ||Δθ||/α of the actor's Adam step (a trust region; PPO: per agent; 0: none)",
        default=0.0,
        min=0.0,
        max=1e9,
    ),
    advantage_norm=Field(
        str,
        "agent: each agent standardises its own day's advantages (decision ticks); none: raw",
        default="agent",
        choices=ADVANTAGE_NORMS,
    ),
    reward_scale=Field(
        float,
        "multiplies the GBP rewards inside the losses (metrics stay GBP)",
        default=1.0,
        min=1e-6,
        max=1e9,
    ),
    lapg_d=Field(
        int,
        "D of eq. condition: past parameter steps in the threshold",
        default=10,
        min=1,
        max=1000,
    ),
    lapg_xi=Field(
        float,
        "ξ of eq. condition (0 with sigma2 0: LA-DPPO is DPPO)",
        default=0.1,
        min=0.0,
        max=1e6,
    ),
    lapg_sigma2=Field(
        (float, int, type(None)),
        "σ² of eq. condition; null or negative: estimated each iteration",
        default=-1.0,
    ),
    threshold_basis=Field(
        str,
        "gradient: ||Δθ||²/α² read as the applied aggregate's ||∇||²; "
        "step: the Adam step as printed",
        default="gradient",
        choices=THRESHOLD_BASES,
    ),
    max_staleness=Field(
        int,
        "S: most consecutive iterations an agent may skip its upload",
        default=2,
        min=0,
        max=100000,
    ),
    checkpoint_every=Field(
        int,
        "iterations between checkpoints (checkpoint.pt in the run)",
        default=100,
        min=1,
        max=10_000_000,
    ),
    upload_deadline_s=Field(
        float,
        "training through the graph: wall seconds after an episode's last tick that the "
        "trainer waits for the hosts' reports; a host later than that counts as skipped",
        default=10.0,
        min=0.0,
    ),
)


register_section("train", TRAIN_SECTION, rank=60)
register_item_check("train.days", _day)
register_item_check("train.hidden_sizes", _hidden)
