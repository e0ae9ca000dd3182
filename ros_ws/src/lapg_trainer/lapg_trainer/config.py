"""One dataclass of every training hyper-parameter (the scenario's ``train`` section).

Field meanings and ranges are in ``lapg_trainer.scenario_section``; the reasons for the values
in ``lapg_trainer.algos``.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .lapg import LapgConfig


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of DPPO, LA-DPPO and PPO (the same values for all three)."""

    algo: str = "la-dppo"
    iterations: int = 10000
    seed: int = 0
    days: tuple[str, ...] = ()
    hidden_sizes: tuple[int, ...] = (400, 300)
    min_std: float = 0.05  # 1e-3 let an LA-DPPO seed collapse (reports/learning-std1e-3/)
    actor_lr: float = 1e-3
    critic_lr: float = 1e-4
    adam_eps: float = 1e-5
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    epochs: int = 1
    minibatches: int = 1
    entropy_coef: float = 0.0
    max_grad_norm: float = 0.0
    max_step_norm: float = 0.0
    advantage_norm: str = "agent"
    reward_scale: float = 1.0
    lapg_d: int = 10
    lapg_xi: float = 0.1
    lapg_sigma2: float | None = None
    threshold_basis: str = "gradient"
    max_staleness: int = 2
    checkpoint_every: int = 100

    @classmethod
    def from_section(cls, train: Mapping[str, Any], scenario_seed: int = 0) -> TrainConfig:
        """From a resolved ``train`` section; seed −1 becomes the scenario's seed."""
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in train.items() if k in names}
        if kw.get("seed", -1) < 0:
            kw["seed"] = int(scenario_seed)
        sigma2 = kw.get("lapg_sigma2")
        kw["lapg_sigma2"] = None if sigma2 is None or sigma2 < 0 else float(sigma2)
        kw["days"] = tuple(_iso(d) for d in kw.get("days", ()))
        kw["hidden_sizes"] = tuple(int(h) for h in kw.get("hidden_sizes", (400, 300)))
        return cls(**kw)

    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def lapg(self) -> LapgConfig:
        """The LAPG rule of this algorithm (DPPO: everybody uploads)."""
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
        """Plain values (for metadata, JSON and the checkpoint)."""
        d = dataclasses.asdict(self)
        d["days"] = list(self.days)
        d["hidden_sizes"] = list(self.hidden_sizes)
        return d


def _iso(day: Any) -> str:
    if isinstance(day, dt.date):
        return day.isoformat()
    return dt.date.fromisoformat(str(day)).isoformat()
