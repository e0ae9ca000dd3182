"""A learning EV host: an ``ev_agents`` host whose agents train with the LAPG trainer.

Per iteration k (``/lapg/policy``): take θ^k, run the day with it (stochastic actions, the
fleet's noise of iteration k), then compute every agent's gradient from its own trajectory,
keep the agents' last uploaded gradients here at the edge, and call
``/lapg/upload_innovation`` only for the agents that pass Condition 1 (or reached the maximum
staleness). One ``/lapg/report`` per host names the agents that skipped, so the trainer never
waits on silence. Domain logic: :mod:`lapg_trainer.edge`; the host itself:
:class:`ev_agents.node.EvHostNode`.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import sys
import time

import numpy as np
import torch
from rclpy.serialization import serialize_message

from ev_agents.dispatch import Dispatch, RewardBreakdown
from ev_agents.host import EvHost, PolicyRefusedError
from ev_agents.node import EvHostNode
from ev_agents.observation import scenario_layout
from tsodso_core.fleet import fleet_from_scenario
from tsodso_core.ros import QOS_LATCHED, QOS_STREAM, spin_node
from tsodso_core.scenario import ScenarioError
from tsodso_core.signed import (
    LAPG_REPORT,
    POLICY,
    UPLOAD,
    seal,
    verify,
)
from tsodso_msgs.msg import DayAheadSchedule, LapgReport, PolicyParameters
from tsodso_msgs.srv import UploadInnovation

from .config import TrainConfig
from .edge import EdgeError, EdgeLearner, EdgeResult

TRAINER = "lapg_trainer"  # the party whose /lapg/policy a learning host trusts


class EdgeHostNode(EvHostNode):
    """EV host + the agent side of LAPG (memories, Condition 1, uploads)."""

    EXIT_AFTER_DAY = False  # one day per iteration, until the trainer's last
    # No replay of the DSO's history: it holds earlier episodes' ticks, which a fresh
    # episode must never settle (the same tick numbers, maybe the same day).
    GRID_STATE_QOS = QOS_STREAM

    def __init__(self) -> None:
        super().__init__()
        fleet = fleet_from_scenario(self.scenario)
        self.fleet_n = fleet.n
        self.fleet_index = np.asarray(self.host.idx)
        self.groups = np.asarray(fleet.station_index)[self.fleet_index]
        self.cfg = TrainConfig.from_section(self.scenario["train"], self.scenario["seed"])
        self.learner: EdgeLearner | None = None
        self.key: tuple[int, str] | None = None
        self.uploads: _Uploads | None = None
        self.schedules: dict[str, DayAheadSchedule] = {}
        self.trainer_run_id = ""  # the run_id of the trainer's latest /lapg/policy
        self.upload_client = self.create_client(UploadInnovation, "/lapg/upload_innovation")
        self.report_pub = self.create_publisher(LapgReport, "/lapg/report", QOS_STREAM)
        self.create_subscription(PolicyParameters, "/lapg/policy", self._on_policy, QOS_LATCHED)

    # --- episodes ---------------------------------------------------------------------------
    def _on_schedule(self, msg: DayAheadSchedule) -> None:
        self.schedules[msg.day] = msg  # a later episode of that day needs it again
        if msg.day == self.host.day.isoformat():  # other days: kept for their episodes
            super()._on_schedule(msg)

    def _on_policy(self, msg: PolicyParameters) -> None:
        key = (int(msg.iteration), str(msg.policy_sha256))
        if key == self.key:
            return
        if self.verifier is not None:
            cause = verify(self.verifier, msg, POLICY, msg.iteration, TRAINER, msg.run_id)
            if cause:
                self.get_logger().error(
                    f"ignored a /lapg/policy of iteration {msg.iteration}: not the trainer's "
                    f"({cause})"
                )
                return
            self.trainer_run_id = msg.run_id
        self.key = key
        if msg.iteration >= msg.n_iterations:
            self.get_logger().info(f"training over after {msg.n_iterations} iterations")
            return
        if self.learner is None:
            cfg = self.cfg.replace(algo=msg.algo, max_staleness=int(msg.max_staleness))
            self.learner = EdgeLearner(
                scenario_layout(self.scenario), cfg, self.fleet_index, self.fleet_n, self.groups
            )
        try:
            self.learner.begin(
                msg.iteration,
                msg.day,
                msg.seed,
                np.asarray(msg.parameters, dtype=np.float32),
                (msg.obs_norm_mean, msg.obs_norm_var, msg.obs_norm_count),
                msg.selection_threshold,
            )
        except EdgeError as exc:
            self.get_logger().error(f"iteration {msg.iteration} refused: {exc}")
            return
        day = dt.date.fromisoformat(msg.day)
        self.host = EvHost(
            {**self.scenario, "day": day},
            self.stations,
            self.get_name(),
            self.ev_id_filter,
        )
        self.ready, self.deferred, self.pending_policy = False, None, None
        self.policy, self.policy_sha = self.learner.policy, self.learner.sha
        if msg.day in self.schedules:
            super()._on_schedule(self.schedules[msg.day])

    def _dispatch_for_tick(self, tick: int) -> Dispatch:
        if self.learner is None or self.learner.iteration < 0:
            return super()._dispatch_for_tick(tick)  # no θ yet: the starting policy
        h = self.host
        step = self.learner.act(h.observations(self.learner.policy.obs_layout))
        h.pending = h.fleet_day.dispatch(step.actions, h.schedule.fr_scheduled_kw[h.tick])
        return h.pending

    def _on_settled(self, tick: int, d: Dispatch, rw: RewardBreakdown) -> None:
        if self.learner is None or self.learner.iteration < 0:
            return
        self.learner.settled(rw.total_gbp, d.connected)
        if tick == self.host.n_ticks - 1:
            self._learn()

    # --- the upload -------------------------------------------------------------------------
    def _learn(self) -> None:
        lr = self.learner
        assert lr is not None
        ids = self.host.ev_ids
        if lr.n_settled != self.host.n_ticks:  # ticks missed (a restart): nothing to learn
            self._report([], [], list(ids), 0, None)
            return
        res = lr.finish()
        sel = res.selection
        up = np.flatnonzero(sel.upload.numpy())
        ua, uc = sel.uploads()
        requests = []
        for j, i in enumerate(up):
            requests.append(
                UploadInnovation.Request(
                    host=self.get_name(),
                    agent_id=ids[i],
                    iteration=lr.iteration,
                    innovation=np.concatenate([ua[j].numpy(), uc[j].numpy()]).astype(np.float32),
                    innovation_sq_norm=float(sel.innovation_sq_norm[i]),
                    n_samples=res.n_samples,
                    forced=bool(sel.forced[i]),
                )
            )
        if self.signer is not None:
            for r in requests:
                seal(r, self.signer, UPLOAD, self.trainer_run_id, r.iteration)
        sent_bytes = sum(len(serialize_message(r)) for r in requests)
        self.uploads = _Uploads(self, [int(i) for i in up], requests, res)
        self.uploads.send_next()
        forced = [ids[i] for i in up if bool(sel.forced[i])]
        skipped = [ids[i] for i in np.flatnonzero(~sel.upload.numpy())]
        self._report([ids[i] for i in up], forced, skipped, sent_bytes, res)

    def _report(
        self,
        uploaded: list[str],
        forced: list[str],
        skipped: list[str],
        sent_bytes: int,
        res: EdgeResult | None,
    ) -> None:
        msg = LapgReport(
            host=self.get_name(),
            iteration=self.learner.iteration if self.learner else 0,
            uploaded_agent_ids=uploaded,
            forced_agent_ids=forced,
            skipped_agent_ids=skipped,
            upload_bytes=sent_bytes,
        )
        step = self.learner.last_step if self.learner else None
        if step is not None:
            msg.step_measured, msg.step_kl_sum = True, step.kl_sum
            msg.step_n_clipped, msg.step_n_decisions = step.n_clipped, step.n_decisions
        if res is not None:
            msg.obs_count = res.obs_count
            msg.obs_mean, msg.obs_var = res.obs_mean, res.obs_var
            msg.episode_reward_gbp = res.reward_gbp
        if self.signer is not None:
            seal(msg, self.signer, LAPG_REPORT, self.trainer_run_id, msg.iteration)
        self.report_pub.publish(msg)


class _Uploads:
    """One episode's uploads, sent one at a time (each ~1 MB: no bursts), a request without
    an answer after ``RETRY_S`` sent again (the trainer keeps one per agent); the memories are
    committed for the accepted ones once all are answered."""

    RETRY_S = 2.0
    MAX_TRIES = 5

    def __init__(self, node: EdgeHostNode, rows: list[int], requests: list, res: EdgeResult):
        self.node, self.rows, self.requests, self.res = node, rows, requests, res
        self.accepted: dict[int, bool] = {}
        self.k, self.tries, self.sent_at, self.token = 0, 0, 0.0, 0
        self.timer = node.create_timer(0.5, self._check) if requests else None
        if not requests:
            self._commit()

    def send_next(self) -> None:
        if self.k >= len(self.requests):
            return
        self.token += 1
        token = self.token
        self.tries += 1
        self.sent_at = time.monotonic()
        future = self.node.upload_client.call_async(self.requests[self.k])
        future.add_done_callback(lambda f: self._done(token, f))

    def _done(self, token: int, future) -> None:
        if token != self.token:
            return  # an answer to a request sent again meanwhile
        reply = future.result()
        self.accepted[self.rows[self.k]] = bool(reply is not None and reply.accepted)
        self.k, self.tries = self.k + 1, 0
        if self.k < len(self.requests):
            self.send_next()
        else:
            self._commit()

    def _check(self) -> None:
        if self.k >= len(self.requests) or time.monotonic() - self.sent_at < self.RETRY_S:
            return
        if self.tries >= self.MAX_TRIES:
            self.node.get_logger().warning(
                f"upload of {self.requests[self.k].agent_id} unanswered after "
                f"{self.MAX_TRIES} tries; it counts as not uploaded"
            )
            self.accepted[self.rows[self.k]] = False
            self.k, self.tries = self.k + 1, 0
            if self.k < len(self.requests):
                self.send_next()
            else:
                self._commit()
            return
        self.send_next()

    def _commit(self) -> None:
        if self.timer is not None:
            self.timer.cancel()
            self.node.destroy_timer(self.timer)
            self.timer = None
        sel = self.res.selection
        accepted = torch.zeros_like(sel.upload)
        ok = [i for i, a in self.accepted.items() if a]
        accepted[ok] = True
        selection = dataclasses.replace(sel, upload=accepted) if self.rows else sel
        self.node.learner.commit(dataclasses.replace(self.res, selection=selection))


def main(args: list[str] | None = None) -> int:
    return spin_node(
        "lapg_edge", EdgeHostNode, (ScenarioError, PolicyRefusedError, ValueError), args
    )


if __name__ == "__main__":
    sys.exit(main())
