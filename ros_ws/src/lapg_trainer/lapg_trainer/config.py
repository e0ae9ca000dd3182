"""The one declaration of every training hyper-parameter: :class:`TrainConfig`.

Each field is a :func:`tsodso_core.declared.setting` (default, help, bounds, choices): the
scenario's ``train`` section (``lapg_trainer.scenario_section``) is derived from it, and
:meth:`TrainConfig.from_section` reads the resolved section back, so a new hyper-parameter is one
new field here. The values the paper gives (Sec. V.A.3: Adam, actor rate 1e-3, critic rate 1e-4,
γ = 0.99, ε = 0.2, hidden 400 and 300) are the defaults; the others are ours, chosen on training
days and explained in ``lapg_trainer.algos``.

Imported by the scenario loader in every process: no torch here (``lapg`` loads it lazily).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from tsodso_core.declared import from_section, setting, to_section

if TYPE_CHECKING:
    from .lapg import LapgConfig

ALGOS = ("la-dppo", "dppo", "ppo")
THRESHOLD_BASES = ("gradient", "step")
ADVANTAGE_NORMS = ("agent", "none")


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of DPPO, LA-DPPO and PPO (the same values for all three)."""

    algo: str = setting(
        "la-dppo",
        "la-dppo (lazy aggregation), dppo (all upload), ppo (one policy per EV)",
        choices=ALGOS,
    )
    iterations: int = setting(
        10000, "iterations = episodes = days trained (paper: 10,000)", min=1, max=10_000_000
    )
    seed: int | None = setting(
        None,
        "seed of network init, action sampling and day draws (null: the scenario's seed; "
        "older files: -1)",
        min=0,
        legacy_none=(-1, 0),
    )
    days: tuple[str, ...] = setting(
        (),
        "training days to draw from (YYYY-MM-DD); empty: all of January-November",
        items="train.days",
    )
    hidden_sizes: tuple[int, ...] = setting(
        (400, 300),
        "hidden layer widths of actor and critic (paper: 400, 300)",
        items="train.hidden_sizes",
    )
    min_std: float = setting(
        0.05,
        "σ_min: floor of the policy's std, std = Softplus(·) + σ_min (raw action units; "
        "1e-3 let one LA-DPPO seed of three collapse, reports/learning-std1e-3/README.md)",
        min=1e-6,
        max=0.49,
    )
    action_noise_scale: float = setting(
        1.0,
        "multiplies the policy's std while training (ActorCritic.std_scale): rollouts sample "
        "u = mean + scale·std·ε and the loss, ratio and KL use that Gaussian. Below 1 the fleet "
        "trains closer to how it acts at its mean (issue 21 §4). The saved policy keeps the "
        "network's std; act as trained with scripts/evaluate POLICY@sample:SEED:SCALE",
        min=1e-3,
        max=1.0,
    )
    init_policy: str = setting(
        "",
        "a policy file (save_policy) to start from: its actor, critic and observation norm "
        "replace the seeded init (fine-tuning, e.g. the shipped policy under "
        "ev.fr_delivery=firm). Its hidden_sizes and min_std must be the run's, its observation "
        "layout the run's or one the run's extends (base for grid: widened, acting as before); "
        "PPO: every agent starts from it. Empty: the seeded init. The seed still draws "
        "the days and the noise",
    )
    actor_lr: float = setting(
        1e-3, "Adam learning rate of the actor (paper: 1e-3)", min=0.0, max=1.0
    )
    critic_lr: float = setting(
        1e-4, "Adam learning rate of the critic (paper: 1e-4)", min=0.0, max=1.0
    )
    adam_eps: float = setting(1e-5, "Adam epsilon", min=0.0, max=1.0)
    gamma: float = setting(0.99, "discount factor γ (paper: 0.99)", min=0.0, max=1.0)
    gae_lambda: float = setting(0.95, "GAE λ of eq. mappo advantage", min=0.0, max=1.0)
    clip_epsilon: float = setting(
        0.2, "PPO clip ε of eq. mappo clip policy (paper: 0.2)", min=0.0, max=1.0
    )
    epochs: int = setting(
        1, "gradient exchanges per episode pass (1: one upload round per iteration)", min=1, max=100
    )
    minibatches: int = setting(
        1, "minibatches per epoch, split along the day (each one exchange)", min=1, max=96
    )
    entropy_coef: float = setting(
        0.0, "weight of the entropy bonus in the actor loss", min=0.0, max=10.0
    )
    mean_bound_coef: float = setting(
        1.0,
        "weight of the actor's bound term Σ relu(|z| − mean_bound_limit)² on the pre-Tanh mean "
        "z (0: none). Without it a_q got stuck at a bound in 3 of 6 declared runs "
        "(reports/learning-declared); with 1 none of 6 did (reports/learning-bound)",
        min=0.0,
        max=1e6,
    )
    mean_bound_limit: float = setting(
        3.0,
        "|z| above which the bound term acts (tanh(3) = 0.995 of the action range, tanh'(3) = "
        "0.01: a mean there still gets a gradient)",
        min=0.0,
        max=20.0,
    )
    max_grad_norm: float = setting(
        0.0,
        "each agent's actor gradient is clipped to this norm before it is uploaded "
        "(0: no clipping; the critic's is never clipped)",
        min=0.0,
        max=1e9,
    )
    max_step_norm: float = setting(
        0.0,
        "largest ||Δθ||/α of the actor's Adam step (a trust region; PPO: per agent; 0: none)",
        min=0.0,
        max=1e9,
    )
    target_kl: float = setting(
        0.01,
        "KL-guarded actor rate (Heess et al. 2017's adaptive rate, rsl_rl's 'adaptive' "
        "schedule): after an iteration whose approximate KL of θ^{k+1} against the rollout's "
        "θ^k exceeds 2·target_kl the actor rate is divided by 1.5 (not below actor_lr/100); "
        "below target_kl/2 it is multiplied by 1.5 (not above actor_lr). 0: a fixed rate. "
        "The KL is measured on the first 16 agents (in the graph, by their hosts); independent "
        "PPO's agents share the one rate",
        min=0.0,
        max=10.0,
    )
    advantage_norm: str = setting(
        "agent",
        "agent: each agent standardises its own day's advantages (decision ticks); none: raw",
        choices=ADVANTAGE_NORMS,
    )
    reward_scale: float = setting(
        1.0, "multiplies the GBP rewards inside the losses (metrics stay GBP)", min=1e-6, max=1e9
    )
    lapg_d: int = setting(
        10, "D of eq. condition: past parameter steps in the threshold", min=1, max=1000
    )
    lapg_xi: float = setting(
        0.1, "ξ of eq. condition (0 with sigma2 0: LA-DPPO is DPPO)", min=0.0, max=1e6
    )
    lapg_sigma2: float | None = setting(
        None,
        "σ² of eq. condition; null: estimated each iteration (older files: negative)",
        min=0.0,
        legacy_none=(-float("inf"), 0.0),
    )
    threshold_basis: str = setting(
        "gradient",
        "gradient: ||Δθ||²/α² read as the applied aggregate's ||∇||²; "
        "step: the Adam step as printed",
        choices=THRESHOLD_BASES,
    )
    max_staleness: int = setting(
        2, "S: most consecutive iterations an agent may skip its upload", min=0, max=100000
    )
    checkpoint_every: int = setting(
        100, "iterations between checkpoints (checkpoint.pt in the run)", min=1, max=10_000_000
    )
    upload_deadline_s: float = setting(
        10.0,
        "training through the graph: wall seconds after an episode's last tick that the "
        "trainer waits for the hosts' reports; a host later than that counts as skipped",
        min=0.0,
    )

    @classmethod
    def from_section(cls, train: Mapping[str, Any], scenario_seed: int = 0) -> TrainConfig:
        """From a resolved ``train`` section; a null seed becomes the scenario's seed."""
        cfg = from_section(cls, train)
        return cfg if cfg.seed is not None else cfg.replace(seed=int(scenario_seed))

    @property
    def mean_bound(self) -> tuple[float, float]:
        """(coefficient, limit) of the actor's pre-Tanh bound term (``ppo.mean_bound_loss``)."""
        return (self.mean_bound_coef, self.mean_bound_limit)

    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def lapg(self) -> LapgConfig:
        """The LAPG rule of this algorithm (DPPO: everybody uploads)."""
        from .lapg import LapgConfig  # torch: not at import time (see the module docstring)

        return LapgConfig(
            d=self.lapg_d,
            xi=self.lapg_xi,
            sigma2=self.lapg_sigma2,
            max_staleness=self.max_staleness,
            threshold_basis=self.threshold_basis,  # type: ignore[arg-type]
            always_upload=self.algo == "dppo",
            max_step_norm=self.max_step_norm,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain values, as a resolved ``train`` section holds them (metadata, JSON, checkpoint)."""
        return to_section(self)


# Settings whose default is not what runs did before the setting existed: a run folder written
# before them (its train.json config lacks the key) resumes with the value it trained with.
BEFORE_DECLARED = {"mean_bound_coef": 0.0, "target_kl": 0.0}


def as_trained(cfg: TrainConfig, recorded: Mapping[str, Any]) -> TrainConfig:
    """``cfg`` with the :data:`BEFORE_DECLARED` value of each setting ``recorded`` (a run's
    config as written when it started) does not name."""
    return cfg.replace(**{k: v for k, v in BEFORE_DECLARED.items() if k not in recorded})


def require_seed(cfg: TrainConfig) -> int:
    """The config's seed; a clear error where it was built without one (not via from_section)."""
    if cfg.seed is None:
        raise ValueError(
            "TrainConfig.seed is None (the scenario's seed): build it with "
            "TrainConfig.from_section(section, scenario_seed) or pass seed="
        )
    return cfg.seed
