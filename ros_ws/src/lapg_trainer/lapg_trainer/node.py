"""The LAPG trainer node: θ^k on ``/lapg/policy``, innovations via ``/lapg/upload_innovation``.

One iteration (Algorithm 1): publish θ^k with its day and the selection threshold (latched),
then ask the DSO to run that day (``/dso/run_day``, asynchronous: the answer comes back through
a future, so the trainer's executor never blocks); the DSO runs it in lockstep with the EV
hosts, who act with θ^k; each host uploads the innovations of its agents that
pass Condition 1 and publishes one ``/lapg/report``. When every expected host has reported and
its announced uploads have arrived — or ``upload_deadline_s`` after the day's last tick, when a
missing host's agents count as skipped — the trainer aggregates, steps, writes a metrics row
(bytes as serialised, wall time) and publishes θ^{k+1}. It checkpoints every
``checkpoint_every`` iterations; restarted with the same run folder it resumes from there. After
the last iteration it writes ``policy.pt``, publishes a final message and sends the DSO a
final request without a day, so the run ends.
Domain logic: :mod:`lapg_trainer.coordinator`.
"""

from __future__ import annotations

import datetime as dt
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rclpy.serialization import serialize_message

from dso_node.profiles import days_of_split
from ev_agents.checkpoint import save_policy
from ev_agents.network import set_torch_threads
from ev_agents.observation import scenario_layout
from tsodso_core.fleet import fleet_from_scenario
from tsodso_core.ros import (
    HOST_GROUPS_PARAMETER,
    KEYSTORE_PARAMETER,
    PROGRESS_LOGGER,
    QOS_LATCHED,
    QOS_STREAM,
    Bounds,
    declare_parameters,
    host_agents,
    spin_node,
)
from tsodso_core.runfolder import CsvAppender, keep_csv_rows, write_json
from tsodso_core.scenario import ScenarioError, load_scenario
from tsodso_core.signed import (
    LAPG_REPORT,
    POLICY,
    UPLOAD,
    seal,
    verify,
)
from tsodso_core.signing import NOT_OPEN, Signer, Verifier, load_party, new_run_id
from tsodso_msgs.msg import GridState, LapgReport, PolicyParameters
from tsodso_msgs.srv import RunDay, UploadInnovation

from .config import TrainConfig
from .coordinator import Coordinator, DsoRefusedError, IterationLog, run_day_fields

PARAMETERS = {
    "scenario": (ParameterType.PARAMETER_STRING, "", "resolved scenario YAML of the run"),
    "run_dir": (ParameterType.PARAMETER_STRING, "", "run folder (metrics.csv, checkpoints)"),
    "expected_hosts": (
        ParameterType.PARAMETER_STRING,
        "",
        "comma-separated EV host names whose report each iteration waits for",
    ),
    "iterations": (
        ParameterType.PARAMETER_INTEGER,
        0,
        "iterations (0 = train.iterations)",
        Bounds(0, 10_000_000),
    ),
    "algo": (ParameterType.PARAMETER_STRING, "", "la-dppo | dppo ('' = train.algo)"),
    "days": (
        ParameterType.PARAMETER_STRING,
        "",
        "comma-separated training days YYYY-MM-DD ('' = train.days, else every training day)",
    ),
    "upload_deadline_s": (
        ParameterType.PARAMETER_DOUBLE,
        TrainConfig().upload_deadline_s,
        "wall seconds after the day's last tick to wait for reports; later hosts count skipped",
        Bounds(0.0),
    ),
    "checkpoint_every": (
        ParameterType.PARAMETER_INTEGER,
        0,
        "iterations between checkpoints (0 = train.checkpoint_every)",
        Bounds(0, 10_000_000),
    ),
    "torch_threads": (
        ParameterType.PARAMETER_INTEGER,
        0,
        "torch intra-op threads (0 = $TSODSO_TORCH_THREADS or 1)",
        Bounds(0),
    ),
    "keystore": KEYSTORE_PARAMETER,
    "host_groups": HOST_GROUPS_PARAMETER,
}
FOREIGN_AGENT = "agent outside the host's group"
FINAL_ANSWER_S = 30.0  # after the last iteration, longest wait for the DSO's final answer
METRICS = (
    "iteration",
    "day",
    "uploads",
    "forced",
    "skipped",
    "skipped_reported",
    "hosts_reported",
    "upload_bytes",
    "report_bytes",
    "threshold",
    "aggregate_sq_norm",
    "episode_reward_gbp",
    "actor_lr",
    "last_step_kl",
    "last_step_clip_fraction",
    "wall_s",
    "uploaded_agents",
)


def training_days(spec: str, cfg: TrainConfig) -> list[dt.date]:
    """The trainer's days: the parameter, else ``train.days``, else January–November."""
    names = [d.strip() for d in spec.split(",") if d.strip()] or list(cfg.days)
    return [dt.date.fromisoformat(d) for d in names] if names else list(days_of_split("train"))


def _keep_rows_before(path: Path, iteration: int) -> None:
    """Drop metrics rows of iterations the checkpoint does not cover (they are run again), in
    today's layout."""
    keep_csv_rows(path, METRICS, lambda r: int(r["iteration"]) < iteration)


class LapgTrainerNode(Node):
    """Thin ROS wrapper of :class:`lapg_trainer.coordinator.Coordinator`."""

    def __init__(self) -> None:
        super().__init__("lapg_trainer")
        p = declare_parameters(self, PARAMETERS)
        set_torch_threads(int(p["torch_threads"]))
        self.scenario = load_scenario(p["scenario"])
        cfg = TrainConfig.from_section(self.scenario["train"], self.scenario["seed"])
        changes = {"iterations": p["iterations"], "algo": p["algo"]}
        changes["checkpoint_every"] = p["checkpoint_every"]
        cfg = cfg.replace(**{k: v for k, v in changes.items() if v})
        fleet = fleet_from_scenario(self.scenario)
        self.core = Coordinator(
            scenario_layout(self.scenario), fleet.agent_ids, cfg, training_days(p["days"], cfg)
        )
        self.cfg = cfg
        self.hosts = [h.strip() for h in p["expected_hosts"].split(",") if h.strip()]
        self.signer: Signer | None = None
        self.verifier: Verifier | None = None
        self.run_id = ""
        if self.scenario["run"]["security"] == "signed":
            self.signer, self.verifier = load_party(p["keystore"], self.get_name())
            self.run_id = new_run_id()
        self.groups = host_agents(p["host_groups"])
        self.rejected: Counter[tuple[str, str]] = Counter()
        self.deadline_s = float(p["upload_deadline_s"])
        self.n_ticks = int(self.scenario["n_ticks"])
        self.run_dir = Path(p["run_dir"]) if p["run_dir"] else None
        self.metrics = None
        if self.run_dir is not None:
            ck = self.run_dir / "trainer_checkpoint.pt"
            if ck.is_file():
                self.core.load(ck)
                self.get_logger().info(f"resumed from {ck} at iteration {self.core.iteration}")
                _keep_rows_before(self.run_dir / "metrics.csv", self.core.iteration)
            self.metrics = CsvAppender(self.run_dir / "metrics.csv", METRICS)
        self.pub = self.create_publisher(PolicyParameters, "/lapg/policy", QOS_LATCHED)
        self.create_service(UploadInnovation, "/lapg/upload_innovation", self._on_upload)
        self.create_subscription(LapgReport, "/lapg/report", self._on_report, QOS_STREAM)
        self.create_subscription(GridState, "/dso/grid_state", self._on_grid_state, QOS_STREAM)
        self.log: IterationLog | None = None
        self.uploading: set[str] = set()  # hosts with an upload in the current iteration
        self.day_over_at: float | None = None
        self.started_at = 0.0
        self.finished = False
        self.finished_at = 0.0
        self.shutdown_timer = None
        self.run_day = self.create_client(RunDay, "/dso/run_day")
        self.run_day_req: RunDay.Request | None = None  # this iteration's, until it is sent
        self.run_day_answered: int | None = None  # iteration of the DSO's latest answer
        self.refused: str | None = None  # why the DSO refused a request (the run then fails)
        self.create_timer(0.02, self._step)

    # --- callbacks --------------------------------------------------------------------------
    def _on_upload(
        self, req: UploadInnovation.Request, res: UploadInnovation.Response
    ) -> UploadInnovation.Response:
        res.iteration = self.core.iteration
        log = self.log
        cause = self._unauthentic(req, UPLOAD, req.iteration, req.host)
        if not cause and req.host in self.groups and req.agent_id not in self.groups[req.host]:
            cause = FOREIGN_AGENT
        if cause:
            self._reject("upload", req.host, cause)
            res.accepted, res.message = False, f"rejected: {cause}"
            return res
        if log is None or req.iteration != log.iteration:
            res.accepted, res.message = False, f"iteration {req.iteration} is not the current"
            return res
        if req.agent_id not in self.core.index:
            res.accepted, res.message = False, f"unknown agent {req.agent_id!r}"
            return res
        log.uploads[req.agent_id] = (np.asarray(req.innovation, dtype=np.float32), req.forced)
        self.uploading.add(req.host)
        log.upload_bytes += len(serialize_message(req))
        res.accepted, res.message = True, "accepted"
        return res

    def _unauthentic(self, msg, kind: str, iteration: int, host: str) -> str:
        """'' if a host's upload or report is signed by it for this run and the open iteration
        (or run.security is off), else the cause."""
        if self.verifier is None:
            return ""
        cause = verify(self.verifier, msg, kind, iteration, host, self.run_id)
        if not cause and (self.log is None or int(iteration) != self.log.iteration):
            cause = NOT_OPEN
        return cause

    def _reject(self, what: str, host: str, cause: str) -> None:
        """Count a rejected upload or report by (host, cause); log the 1st, 2nd, 4th, ..."""
        self.rejected[(host, cause)] += 1
        n = self.rejected[(host, cause)]
        if n & (n - 1) == 0:
            self.get_logger().warning(
                f"rejected a {what} from host '{host}': {cause} [{n} so far]; not used"
            )

    def _on_report(self, msg: LapgReport) -> None:
        if self.log is None or msg.iteration != self.log.iteration or msg.host not in self.hosts:
            return
        cause = self._unauthentic(msg, LAPG_REPORT, msg.iteration, msg.host)
        if cause:
            self._reject("report", msg.host, cause)
            return
        self.log.reports[msg.host] = {
            "obs_count": msg.obs_count,
            "obs_mean": list(msg.obs_mean),
            "obs_var": list(msg.obs_var),
            "skipped_agent_ids": list(msg.skipped_agent_ids),
            "uploaded_agent_ids": list(msg.uploaded_agent_ids),
            "step_measured": bool(msg.step_measured),
            "step_kl_sum": float(msg.step_kl_sum),
            "step_n_clipped": int(msg.step_n_clipped),
            "step_n_decisions": int(msg.step_n_decisions),
        }
        self.log.report_bytes += len(serialize_message(msg))
        self.log.reward_gbp += float(msg.episode_reward_gbp)

    def _on_grid_state(self, msg: GridState) -> None:
        if self.log is not None and int(msg.tick) == self.n_ticks - 1:
            self.day_over_at = time.monotonic()

    # --- the iteration ----------------------------------------------------------------------
    def _complete(self) -> bool:
        """Every expected host reported and its announced uploads arrived; or the deadline.

        A host that has started uploading (or reported) is waited for until its report and
        its announced uploads are in, up to three deadlines: only silent hosts are cut at one.
        """
        log = self.log
        assert log is not None
        announced = {a for r in log.reports.values() for a in r["uploaded_agent_ids"]}
        settled = announced <= set(log.uploads)
        if set(self.hosts) <= set(log.reports) and settled:
            return True
        if self.day_over_at is None:
            return False
        late = time.monotonic() - self.day_over_at
        busy = self.uploading - set(log.reports)
        if (busy or not settled) and late < 3.0 * self.deadline_s:
            return False
        return late > self.deadline_s

    def _step(self) -> None:
        if self.refused is not None:
            raise DsoRefusedError(self.refused)
        self._send_run_day()
        if self.finished:
            self._end_when_answered()
            return
        if self.log is None:
            if self.core.iteration >= self.cfg.iterations:
                self._finish()
                return
            day = self.core.next_day()
            self.log = IterationLog(self.core.iteration, day.isoformat())
            self.uploading = set()
            self.day_over_at, self.started_at = None, time.monotonic()
            self._publish()
            return
        if not self._complete():
            return
        log = self.log
        missing = sorted(set(self.hosts) - set(log.reports))
        if missing:
            self.get_logger().warning(
                f"iteration {log.iteration}: no report from {missing} by the deadline; "
                "their agents count as skipped"
            )
        row = self.core.apply(log)
        row.update(
            iteration=log.iteration,
            day=log.day,
            wall_s=round(time.monotonic() - self.started_at, 4),
            uploaded_agents=" ".join(sorted(log.uploads, key=self.core.index.__getitem__)),
        )
        if self.metrics is not None:
            self.metrics.write_rows([[row[k] for k in METRICS]])
        self.get_logger().get_child(PROGRESS_LOGGER).info(
            f"iteration {log.iteration + 1}/{self.cfg.iterations}: {row['uploads']} uploads, "
            f"{row['upload_bytes']} bytes, {row['wall_s']:.2f} s"
        )
        self.log = None
        every = max(int(self.cfg.checkpoint_every), 1)
        if self.run_dir is not None and self.core.iteration % every == 0:
            self.core.save(self.run_dir / "trainer_checkpoint.pt")

    def _publish(self) -> None:
        """θ^k on /lapg/policy, then the DSO asked to run its day (sent once it serves)."""
        msg = PolicyParameters()
        fields = self.core.broadcast()
        for name, value in fields.items():
            setattr(msg, name, value)
        msg.header.stamp = self.get_clock().now().to_msg()
        if self.signer is not None:
            seal(msg, self.signer, POLICY, self.run_id, msg.iteration)
        self.pub.publish(msg)
        self.run_day_req = RunDay.Request(**run_day_fields(fields))
        self._send_run_day()

    # --- episode control: /dso/run_day --------------------------------------------------------
    def _send_run_day(self) -> None:
        """Send the pending /dso/run_day request once the DSO serves it (never blocking)."""
        req = self.run_day_req
        if req is None:
            return
        if not self.run_day.service_is_ready():
            self.get_logger().info(
                f"iteration {req.iteration}: waiting for the DSO's /dso/run_day",
                throttle_duration_sec=10.0,
            )
            return
        self.run_day_req = None
        self.run_day.call_async(req).add_done_callback(lambda f: self._on_run_day(req, f))

    def _on_run_day(self, req: RunDay.Request, future) -> None:
        """The DSO's answer: a refusal fails the run at the next step (one clear error)."""
        res = future.result()
        self.run_day_answered = int(req.iteration)
        if res is not None and res.accepted:
            return
        why = res.reason if res is not None else "no answer"
        self.refused = (
            f"the DSO refused /dso/run_day for iteration {req.iteration} "
            f"({req.day or 'training over'}): {why}; one trainer drives one DSO from its start: "
            "restart the whole run (scripts/launch.py --resume RUN goes on from the checkpoint)"
        )

    def _end_when_answered(self) -> None:
        """After the last iteration: shut down once the DSO has its final request."""
        if self.shutdown_timer is not None:
            return
        answered = self.run_day_answered == self.core.iteration  # the final request's
        if not answered and time.monotonic() - self.finished_at < FINAL_ANSWER_S:
            return
        if not answered:
            self.get_logger().warning(
                f"the DSO did not answer the final /dso/run_day within {FINAL_ANSWER_S} s"
            )
        self.shutdown_timer = self.create_timer(
            1.0, lambda: rclpy.try_shutdown(context=self.context)
        )

    def _finish(self) -> None:
        self.finished, self.finished_at = True, time.monotonic()
        if self.run_dir is not None:
            self.core.save(self.run_dir / "trainer_checkpoint.pt")
            meta = {
                "scenario": self.scenario["name"],
                "training_command": f"scripts/launch.py --mode train ({self.run_dir.name})",
                "seed": self.cfg.seed,
                "algo": self.cfg.algo,
                "iterations": self.core.iteration,
                "train_config": self.cfg.to_dict(),
                "trained_through": "the live ROS graph (lapg_trainer node)",
            }
            save_policy(self.run_dir / "policy.pt", self.core.policy, meta)
            rejected = [
                {"host": h, "cause": c, "count": n} for (h, c), n in sorted(self.rejected.items())
            ]
            write_json(
                self.run_dir / "train_summary.json",
                {**meta, "complete": True, "rejected": rejected},
            )
        self._publish()  # iteration == n_iterations: the DSO and the hosts stop
        self.get_logger().info(f"training done after {self.core.iteration} iterations")


def main(args: list[str] | None = None) -> int:
    return spin_node("lapg_trainer", LapgTrainerNode, (ScenarioError, ValueError), args)


if __name__ == "__main__":
    sys.exit(main())
