"""The trainer's side of LA-DPPO / DPPO through the live graph (pure; ``node.py`` wraps it).

Per iteration k (Algorithm 1): draw the day (the offline trainer's seeded day generator),
publish θ^k with the selection threshold, collect the innovations the hosts upload and one
report per host, then ∇^k = ∇^{k−1} + Σ innovations (``lapg.LapgServer``), one Adam step, and
the hosts' observation moments merged into the running normalisation. The innovations are
summed in the fleet's agent order whatever order they arrived in, so the result equals the
offline trainer's (``algos.SharedLearner``) up to float rounding of the merged moments.

Under ``train.target_kl`` the rate of step k is set, before the step, from step k−1's KL: the
hosts measure it when θ^k arrives, on their agents among the fleet's first ``DIAG_AGENTS`` (the
offline trainer's), and report the sums with episode k (``ppo.StepMeasure``). The offline
trainer sets the same rate right after step k−1. Where no report carries the measure (every
measuring host late, or restarted since), the rate stays as it is.
"""

from __future__ import annotations

import datetime as dt
import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ev_agents.checkpoint import flatten_parameters, parameter_layout, state_dict_sha256
from tsodso_core.runfolder import atomic_write_bytes

from . import ppo
from .algos import initial_policy, load_init_policy
from .config import TrainConfig, require_seed
from .grads import FlatLayout
from .lapg import LapgServer

CHECKPOINT_FORMAT = "tsodso-lapg-graph-trainer"
RUN_DAY_FIELDS = ("iteration", "n_iterations", "day", "policy_sha256")


class DsoRefusedError(ValueError):
    """The DSO refused an iteration's /dso/run_day request; the message says why and what to do."""


def run_day_fields(broadcast: dict[str, Any]) -> dict[str, Any]:
    """The /dso/run_day request of a broadcast θ^k: its iteration, day and policy hash.

    The day is the one the trainer drew for the iteration (the DSO runs it, never chooses);
    the final broadcast (iteration == n_iterations) asks for no day, which ends the DSO's run.
    """
    fields = {k: broadcast[k] for k in RUN_DAY_FIELDS}
    if fields["iteration"] >= fields["n_iterations"]:
        fields["day"] = ""
    return fields


@dataclass
class IterationLog:
    """What arrived for one iteration (the metrics row of the graph trainer)."""

    iteration: int
    day: str
    uploads: dict[str, tuple[np.ndarray, bool]] = field(default_factory=dict)  # id -> (v, forced)
    upload_bytes: int = 0
    reports: dict[str, Any] = field(default_factory=dict)  # host -> LapgReport fields
    report_bytes: int = 0
    reward_gbp: float = 0.0


class Coordinator:
    """θ, the LAPG server, the day draws and the iteration counter of a graph run."""

    def __init__(
        self,
        obs_layout: Sequence[str],
        agent_ids: Sequence[str],
        cfg: TrainConfig,
        days: Sequence[dt.date],
    ) -> None:
        if cfg.algo not in ("la-dppo", "dppo"):
            raise ValueError(f"the graph trainer runs la-dppo or dppo, not {cfg.algo!r}")
        if not days:
            raise ValueError("the graph trainer needs at least one training day")
        require_seed(cfg)
        self.cfg = cfg
        self.agent_ids = tuple(agent_ids)
        self.index = {a: i for i, a in enumerate(self.agent_ids)}
        self.days = list(days)
        start = load_init_policy(cfg, obs_layout)
        self.policy = initial_policy(obs_layout, cfg, cfg.seed, start)  # as SharedLearner's
        self.params = dict(self.policy.named_parameters())
        self.layout = FlatLayout.of(self.policy)
        self.server = LapgServer(
            self.params,
            self.layout,
            len(self.agent_ids),
            cfg.lapg(),
            cfg.actor_lr,
            cfg.critic_lr,
            cfg.adam_eps,
        )
        self.day_rng = np.random.default_rng([cfg.seed, 3])  # as the offline Trainer
        self.iteration = 0
        self.day: dt.date | None = None

    # ---------------------------------------------------------------- one iteration
    def next_day(self) -> dt.date:
        """The day of iteration k (drawn once per iteration, as offline)."""
        self.day = self.days[int(self.day_rng.integers(len(self.days)))]
        return self.day

    def broadcast(self) -> dict[str, Any]:
        """The fields of PolicyParameters for θ^k."""
        on = self.policy.obs_norm
        layout = parameter_layout(self.policy)
        return {
            "iteration": self.iteration,
            "n_iterations": self.cfg.iterations,
            "algo": self.cfg.algo,
            "day": self.day.isoformat() if self.day else "",
            "seed": self.cfg.seed,
            "policy_sha256": state_dict_sha256(self.policy.state_dict()),
            "tensor_names": [n for n, _ in layout],
            "tensor_ndim": [len(s) for _, s in layout],
            "tensor_shape": [int(d) for _, s in layout for d in s],
            "parameters": flatten_parameters(self.policy),
            "obs_norm_mean": on.mean.numpy().copy(),
            "obs_norm_var": on.var.numpy().copy(),
            "obs_norm_count": float(on.count),
            "selection_threshold": self.server.threshold(),
            "max_staleness": self.cfg.max_staleness,
        }

    def apply(self, log: IterationLog) -> dict[str, float]:
        """Aggregate the uploads (in agent order), step, merge the observation moments."""
        step = self._last_step(log)
        kl, clip = step.diagnostics() if step is not None else ("", "")
        if step is not None and self.cfg.target_kl > 0:  # ppo.kl_guarded_rate
            rate = ppo.kl_guarded_rate(
                self.server.actor_lr, kl, self.cfg.target_kl, self.cfg.actor_lr
            )
            self.server.set_actor_lr(rate)
        actor_lr = self.server.actor_lr
        n_a = self.layout.n_actor
        rows = sorted(log.uploads.items(), key=lambda kv: self.index[kv[0]])
        if rows:
            mat = torch.as_tensor(np.stack([v for _, (v, _) in rows]).astype(np.float32))
            self.server.receive(mat[:, :n_a].contiguous(), mat[:, n_a:].contiguous())
        threshold = self.server.threshold()
        info = self.server.step()
        for host in sorted(log.reports):
            r = log.reports[host]
            self.policy.obs_norm.merge(
                float(r["obs_count"]),
                torch.as_tensor(np.asarray(r["obs_mean"])),
                torch.as_tensor(np.asarray(r["obs_var"])),
            )
        self.iteration += 1
        forced = sum(1 for _, (_, f) in rows if f)
        reported = {a for r in log.reports.values() for a in r["skipped_agent_ids"]}
        return {
            "iteration": self.iteration,
            "uploads": len(rows),
            "forced": forced,
            "skipped": len(self.agent_ids) - len(rows),
            "skipped_reported": len(reported),
            "hosts_reported": len(log.reports),
            "upload_bytes": log.upload_bytes,
            "report_bytes": log.report_bytes,
            "threshold": threshold,
            "aggregate_sq_norm": info.aggregate_sq_norm,
            "episode_reward_gbp": log.reward_gbp,
            "actor_lr": actor_lr,
            "last_step_kl": kl,
            "last_step_clip_fraction": clip,
        }

    def _last_step(self, log: IterationLog) -> ppo.StepMeasure | None:
        """Step k−1's measure: the sums of the reports that carry it, in host order."""
        parts = [
            ppo.StepMeasure(r["step_kl_sum"], r["step_n_clipped"], r["step_n_decisions"])
            for _, r in sorted(log.reports.items())
            if r.get("step_measured")
        ]
        return ppo.StepMeasure.total(parts) if parts and log.iteration > 0 else None

    # ---------------------------------------------------------------- checkpoints
    def save(self, path: Path) -> Path:
        blob = {
            "format": CHECKPOINT_FORMAT,
            "iteration": self.iteration,
            "config": self.cfg.to_dict(),
            "policy": {k: v.clone() for k, v in self.policy.state_dict().items()},
            "server": self.server.state_dict(),
            "day_rng": self.day_rng.bit_generator.state,
        }
        buf = io.BytesIO()
        torch.save(blob, buf)
        return atomic_write_bytes(path, buf.getvalue())

    def load(self, path: Path) -> None:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        if blob.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path} is not a graph trainer checkpoint")
        self.policy.load_state_dict(blob["policy"])
        self.server.load_state_dict(blob["server"])
        self.day_rng.bit_generator.state = blob["day_rng"]
        self.iteration = int(blob["iteration"])
        # A resumed graph run restarts its hosts too, and their gradient memories (kept at the
        # edge, never in a checkpoint here) are gone: every agent's next upload is its whole
        # gradient (a forced first upload), so the aggregate ∇ = Σ_i ĝ_i starts again from 0.
        # Adam's moments and the threshold history are kept.
        self.server.aggregate_actor.zero_()
        self.server.aggregate_critic.zero_()
