"""The DSO node: steps a day of 15-minute ticks in lockstep, solving the DistFlow OPF each tick.

Publishes ``/clock`` (simulated time) and ``/dso/grid_state``; subscribes ``/ev/dispatch`` (waits,
up to a deadline, for every expected EV host's dispatch of the tick) and ``/tso/day_ahead``
(latched; the substation price when the scenario's price source is ``tso``). With
``run.security: signed`` it latches the run's nonce on ``/dso/run``, settles only dispatches its
host signed for that nonce and the open tick, and signs each GridState. In train mode it
serves ``/dso/run_day`` instead and runs only the days the trainer asks for, each with the
schedule of ``/tso/solve_day_ahead``. All domain logic lives in :mod:`dso_node.day`,
:mod:`dso_node.episodes` and :mod:`dso_node.distflow`; this file only moves data in and out of ROS.
"""

from __future__ import annotations

import datetime as dt
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from dso_node.day import (
    DISPATCH_TIMING_COLUMNS,
    TICK_COLUMNS,
    TIMING_COLUMNS,
    DsoDay,
    PriceError,
    substation_prices,
    tso_price_gbp_per_kwh,
)
from dso_node.dispatch_gate import (
    SECOND_DISPATCH,
    DispatchGate,
    hosts_announced,
    parse_host_groups,
)
from dso_node.distflow import TickResult
from dso_node.episodes import ACCEPTED, Episode, EpisodeOrder
from tsodso_core.clock import TICK_S, tick_time
from tsodso_core.fleet import fleet_from_scenario
from tsodso_core.ros import (
    KEYSTORE_PARAMETER,
    PROGRESS_LOGGER,
    QOS_LATCHED,
    QOS_SETTLED,
    QOS_STREAM,
    Bounds,
    declare_parameters,
    exit_if_shutdown_hangs,
)
from tsodso_core.runfolder import CsvAppender, write_json
from tsodso_core.scenario import ScenarioError, load_scenario
from tsodso_core.signed import (
    DAY_AHEAD,
    GRID_STATE,
    RUN,
    dispatch_digest,
    seal,
    verify,
)
from tsodso_core.signing import Signer, Verifier, load_party, new_run_id
from tsodso_msgs.msg import DayAheadSchedule, EvDispatch, GridState, RunAnnouncement
from tsodso_msgs.srv import RunDay, SolveDayAhead

# name -> (type, default, description)
CLOCK_REPEAT_S = 0.25  # while waiting for dispatch, /clock of the tick is repeated this often
FINAL_ACK_S = 5.0  # longest wait, after the day, for every subscriber to acknowledge the last tick

PARAMETERS = {
    "scenario": (ParameterType.PARAMETER_STRING, "", "resolved scenario YAML of the run"),
    "run_dir": (
        ParameterType.PARAMETER_STRING,
        "",
        "run folder for ticks.csv and summary.json ('' = write nothing)",
    ),
    "feeder": (ParameterType.PARAMETER_STRING, "", "feeder override: ieee33 | ieee69"),
    "day": (ParameterType.PARAMETER_STRING, "", "day override, YYYY-MM-DD (2016)"),
    "n_ticks": (
        ParameterType.PARAMETER_INTEGER,
        0,
        "ticks to run (0 = the scenario's)",
        Bounds(0, 96),
    ),
    "pacing": (ParameterType.PARAMETER_STRING, "fast", "fast | realtime"),
    "real_time_factor": (
        ParameterType.PARAMETER_DOUBLE,
        60.0,
        "simulated seconds per wall second when pacing is realtime",
        Bounds(1e-3),
    ),
    "dispatch_deadline_s": (
        ParameterType.PARAMETER_DOUBLE,
        5.0,
        "wall seconds to wait for each expected host's dispatch",
        Bounds(0.0),
    ),
    "tso_wait_s": (
        ParameterType.PARAMETER_DOUBLE,
        120.0,
        "wall seconds to wait for /tso/day_ahead when prices come from the TSO",
        Bounds(0.0),
    ),
    "expected_hosts": (
        ParameterType.PARAMETER_STRING,
        "",
        "comma-separated EV host names whose dispatch each tick waits for",
    ),
    "host_groups": (
        ParameterType.PARAMETER_STRING,
        "",
        "JSON {host: {ev_id: IEEE bus}}: the EVs each expected host may dispatch (a host "
        "without an entry has its EV ids unchecked); written by scripts/launch.py",
    ),
    "host_wait_s": (
        ParameterType.PARAMETER_DOUBLE,
        120.0,
        "longest wait before tick 0 for the expected hosts to come up",
        Bounds(0.0),
    ),
    "wait_for_subscribers": (
        ParameterType.PARAMETER_INTEGER,
        0,
        "subscribers of /dso/grid_state to wait for before tick 0",
        Bounds(0),
    ),
    "wait_for_subscribers_s": (
        ParameterType.PARAMETER_DOUBLE,
        30.0,
        "longest wait for those subscribers and nodes",
        Bounds(0.0),
    ),
    "wait_for_nodes": (
        ParameterType.PARAMETER_STRING,
        "",
        "comma-separated nodes (e.g. the recorder) that must subscribe to both /clock and "
        "/dso/grid_state, matched by this node's publishers, before tick 0",
    ),
    "keystore": KEYSTORE_PARAMETER,
    "train_mode": (
        ParameterType.PARAMETER_BOOL,
        False,
        "training through the graph: run the day of each /dso/run_day request (none "
        "unasked), until the trainer's last",
    ),
    "episode_start_wait_s": (
        ParameterType.PARAMETER_DOUBLE,
        5.0,
        "train mode: wall seconds tick 0 of an iteration waits for the hosts (they rebuild "
        "their day first); later ticks wait dispatch_deadline_s",
        Bounds(0.0),
    ),
    "tso_solve_timeout_s": (
        ParameterType.PARAMETER_DOUBLE,
        300.0,
        "train mode: longest wait for /tso/solve_day_ahead of an iteration's day",
        Bounds(0.0),
    ),
}


class DsoNode(Node):
    """Thin ROS wrapper of :class:`dso_node.day.DsoDay`."""

    def __init__(self) -> None:
        super().__init__("dso_node")
        p = declare_parameters(self, PARAMETERS)
        self.p = p
        overrides = {
            k: v
            for k, v in (("dso.feeder", p["feeder"]), ("day", p["day"]), ("n_ticks", p["n_ticks"]))
            if v
        }
        self.scenario = load_scenario(p["scenario"], overrides)
        self.model = DsoDay(self.scenario)
        self.prices = substation_prices(self.scenario, self.model.n_ticks)
        self.hosts = [h.strip() for h in p["expected_hosts"].split(",") if h.strip()]
        self.dispatch: dict[int, dict[str, EvDispatch]] = {}
        self.signer: Signer | None = None
        verifier: Verifier | None = None
        self.run_id = ""
        if self.scenario["run"]["security"] == "signed":
            self.signer, verifier = load_party(p["keystore"], self.get_name())
            self.run_id = new_run_id()
        self.gate = DispatchGate(
            self.hosts,
            parse_host_groups(p["host_groups"]),
            self.model.feeder.bus_numbers,
            limits=_charger_limits(self.scenario),
            verifier=verifier,
        )
        self.tick_now = 0  # the tick being collected; dispatches of earlier ticks are stale
        self.schedule: DayAheadSchedule | None = None

        self.clock_pub = self.create_publisher(Clock, "/clock", QOS_STREAM)
        self.state_pub = self.create_publisher(GridState, "/dso/grid_state", QOS_SETTLED)
        self.create_subscription(EvDispatch, "/ev/dispatch", self._on_dispatch, QOS_STREAM)
        self.create_subscription(DayAheadSchedule, "/tso/day_ahead", self._on_schedule, QOS_LATCHED)
        if self.signer is not None:
            self._announce_run()
        self.episodes = EpisodeOrder()
        if p["train_mode"]:
            self.create_service(RunDay, "/dso/run_day", self._on_run_day)
        self.run_dir = Path(p["run_dir"]) if p["run_dir"] else None
        self.ticks_csv = self.timing_csv = self.dispatch_timing_csv = None
        if self.run_dir is not None and not p["train_mode"]:  # train mode: no per-day files
            self.ticks_csv = CsvAppender(self.run_dir / "ticks.csv", TICK_COLUMNS)
            self.timing_csv = CsvAppender(self.run_dir / "timing.csv", TIMING_COLUMNS)
            self.dispatch_timing_csv = CsvAppender(
                self.run_dir / "dispatch_timing.csv", DISPATCH_TIMING_COLUMNS
            )
        # (tick, host) -> time.monotonic() when its dispatch reached this node's callback
        self.received_s: dict[tuple[int, str], float] = {}

    def _announce_run(self) -> None:
        """Latch this run's nonce on /dso/run, signed, for the hosts to sign their dispatches."""
        msg = RunAnnouncement(sender=self.get_name(), run_id=self.run_id)
        msg.day = "" if self.p["train_mode"] else self.model.day.isoformat()
        msg.header.stamp = self.get_clock().now().to_msg()
        seal(msg, self.signer, RUN, self.run_id, 0)
        self.run_pub = self.create_publisher(RunAnnouncement, "/dso/run", QOS_LATCHED)
        self.run_pub.publish(msg)
        self.get_logger().info(f"run.security signed: run {self.run_id[:12]} announced on /dso/run")

    # --- callbacks --------------------------------------------------------------------------
    def _on_dispatch(self, msg: EvDispatch) -> None:
        if self.p["train_mode"] and msg.header.stamp.sec != self._stamp(int(msg.tick)).sec:
            return  # a dispatch of an earlier training episode's day: never settled
        tick = int(msg.tick)
        cause = self.gate.check_message(msg, self.run_id, self.tick_now)
        if not cause and tick < self.tick_now:
            return  # settled already (e.g. resent by DDS after a link came back): never twice
        if not cause and msg.host in self.dispatch.get(tick, {}):
            cause = SECOND_DISPATCH
        if cause:
            count = self.gate.reject(msg.host, cause)
            if self.gate.should_log(count):
                self.get_logger().warning(
                    f"tick {tick}: rejected /ev/dispatch from host '{msg.host}' "
                    f"({len(msg.ev_id)} EVs): {cause} [{count} so far]; not settled"
                )
            return
        self.received_s.setdefault((tick, msg.host), time.monotonic())
        self.dispatch.setdefault(tick, {})[msg.host] = msg

    def _on_run_day(self, req: RunDay.Request, res: RunDay.Response) -> RunDay.Response:
        """Queue the trainer's next episode (answered at once; the day loop runs it)."""
        reason = self.episodes.offer(req.iteration, req.n_iterations, req.day, req.policy_sha256)
        res.accepted, res.reason = reason == ACCEPTED, reason
        if res.accepted:
            self.get_logger().info(
                f"/dso/run_day: accepted iteration {req.iteration} ({req.day or 'training over'}, "
                f"policy {req.policy_sha256[:12]})"
            )
        else:
            self.get_logger().warning(f"/dso/run_day: refused iteration {req.iteration}: {reason}")
        return res

    def _on_schedule(self, msg: DayAheadSchedule) -> None:
        if self.p["train_mode"]:
            return  # each iteration's schedule comes from /tso/solve_day_ahead
        if msg.day != self.model.day.isoformat():
            self.get_logger().warning(
                f"ignored a /tso/day_ahead for {msg.day or '(no day)'} (scenario "
                f"{msg.scenario!r}): this DSO runs {self.model.day}",
                throttle_duration_sec=10.0,
            )
            return
        if msg.first_round:  # firm FR: the re-plan with the EVs' offers follows
            self.get_logger().info(f"the TSO's first round for {msg.day}: waiting for the final")
            return
        cause = self._unauthentic_schedule(msg)
        if cause:
            self.get_logger().error(f"ignored a /tso/day_ahead for {msg.day}: {cause}")
            return
        self.schedule = msg
        self.get_logger().info(f"received the TSO day-ahead schedule for {msg.day}")

    def _unauthentic_schedule(self, msg: DayAheadSchedule) -> str:
        """'' if a final schedule is the TSO's (or run.security is off), else the cause."""
        if self.gate.verifier is None:
            return ""
        cause = verify(self.gate.verifier, msg, DAY_AHEAD, 1, "tso_node", msg.run_id)
        return f"not signed by tso_node ({cause})" if cause else ""

    # --- the day ----------------------------------------------------------------------------
    def run_day(self, executor: SingleThreadedExecutor) -> None:
        """Step every tick in lockstep; returns after the last tick's state is published."""
        self._wait_for_subscribers(executor)
        self._wait_for_hosts(executor)
        prices = self.prices if self.prices is not None else self._tso_prices(executor)
        self._run_ticks(executor, prices)
        self.write_summary(complete=True)
        # Exiting right after the last publish can lose that GridState on its way to a host on
        # another machine (seen across network namespaces): the host would never settle the
        # last tick. Wait (bounded) until every reader has acknowledged it.
        if not self.state_pub.wait_for_all_acked(Duration(seconds=float(FINAL_ACK_S))):
            self.get_logger().warning(
                f"the last /dso/grid_state was not acknowledged by every subscriber within "
                f"{FINAL_ACK_S} s (a host cut off?)"
            )

    def run_training(self, executor: SingleThreadedExecutor) -> int:
        """Train mode: the day of each /dso/run_day request, until the trainer's last.

        Each iteration's day-ahead schedule comes from /tso/solve_day_ahead (the TSO's cache
        makes a day solved before cheap); the ticks then run in lockstep as in ``run_day``.
        Returns the number of episodes run.
        """
        self._wait_for_subscribers(executor)
        self._wait_for_hosts(executor)
        client = self.create_client(SolveDayAhead, "/tso/solve_day_ahead")
        episodes = 0
        while True:
            episode = self._next_episode(executor)
            if episode.final:
                self.get_logger().info(f"training over after {episode.n_iterations} iterations")
                return episodes
            day = episode.day
            sched = self._solve_day(executor, client, day)
            self.model = DsoDay({**self.scenario, "day": day})
            self.dispatch.clear()
            prices = self._prices_of(sched)
            self.get_logger().info(f"iteration {episode.iteration}: the day {day}")
            # The environment's reset solves tick 0 without EVs first (the hosts' observation
            # of tick 0); the same first solve here leaves the solver as the environment's, so
            # the day's prices match the offline trainer's to the last bit.
            self.model.solve_tick(0, float(prices[0]))
            self._run_ticks(executor, prices)
            episodes += 1

    def _next_episode(self, executor: SingleThreadedExecutor) -> Episode:
        """Spin until the trainer's next accepted /dso/run_day request."""
        while (episode := self.episodes.take()) is None:
            executor.spin_once(timeout_sec=0.05)
        return episode

    def _solve_day(self, executor: SingleThreadedExecutor, client, day: dt.date):
        timeout = float(self.p["tso_solve_timeout_s"])
        if not client.wait_for_service(timeout_sec=timeout):
            raise PriceError("train mode needs the TSO node's /tso/solve_day_ahead service")
        future = client.call_async(SolveDayAhead.Request(day=day.isoformat()))
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        if not future.done() or not future.result().success:
            why = future.result().message if future.done() else f"no answer in {timeout} s"
            raise PriceError(f"the TSO could not schedule {day}: {why}")
        schedule = future.result().schedule
        cause = self._unauthentic_schedule(schedule)
        if cause:
            raise PriceError(f"the schedule /tso/solve_day_ahead answered for {day}: {cause}")
        return schedule

    def _run_ticks(self, executor: SingleThreadedExecutor, prices: np.ndarray) -> None:
        """Every tick of ``self.model``'s day in lockstep: clock, dispatch, solve, publish."""
        n = self.model.n_ticks
        start_wall = time.monotonic()
        tick_wall_s = TICK_S / self.p["real_time_factor"]
        for tick in range(n):
            clock_s = time.monotonic()
            self._publish_clock(tick)
            wait_s = float(self.p["dispatch_deadline_s"])
            if tick == 0 and self.p["train_mode"]:
                wait_s = max(wait_s, float(self.p["episode_start_wait_s"]))
            self.tick_now = tick
            ev_p, ev_q, settled = self._collect_dispatch(tick, executor, wait_s)
            missing = len(self.hosts) - len(settled)
            gathered_s = time.monotonic()
            result = self.model.solve_tick(tick, float(prices[tick]), ev_p, ev_q)
            self.model.summary.add(tick, result, missing)
            solved_s = time.monotonic()
            msg = self._grid_state(tick, result, float(prices[tick]), missing)
            msg.settled_hosts = list(settled)
            msg.settled_dispatch_sha256 = list(settled.values())
            msg.n_dispatch_rejected = self.gate.n_rejected
            if self.signer is not None:
                seal(msg, self.signer, GRID_STATE, self.run_id, tick)
            self.state_pub.publish(msg)
            published_s = time.monotonic()
            if self.ticks_csv is not None:
                self.ticks_csv.write_rows(self.model.tick_rows(tick, result, ev_p, ev_q))
            self._write_timing(tick, (clock_s, gathered_s, solved_s, published_s), missing)
            flag = "" if result.feasible else " INFEASIBLE (slack used)"
            self.get_logger().get_child(PROGRESS_LOGGER).info(
                f"tick {tick + 1}/{n} solved in {result.solve_time_ms:.2f} ms, "
                f"v {np.min(result.voltage_pu):.4f}..{np.max(result.voltage_pu):.4f} p.u.{flag}"
            )
            if self.p["pacing"] == "realtime":
                self._spin_until(executor, start_wall + (tick + 1) * tick_wall_s)
            else:
                executor.spin_once(timeout_sec=0.0)

    def _wait_for_subscribers(self, executor: SingleThreadedExecutor) -> None:
        """Before tick 0: ``wait_for_subscribers`` readers of /dso/grid_state, and each node of
        ``wait_for_nodes`` on both /clock and /dso/grid_state, with every discovered reader of
        the two topics matched by this node's writers (a recorder misses no /clock of the day)."""
        want = int(self.p["wait_for_subscribers"])
        nodes = [n for n in str(self.p["wait_for_nodes"]).split(",") if n]
        deadline = time.monotonic() + float(self.p["wait_for_subscribers_s"])

        def ready() -> bool:
            if self.state_pub.get_subscription_count() < want:
                return False
            for topic, pub in (("/clock", self.clock_pub), ("/dso/grid_state", self.state_pub)):
                seen = [i.node_name for i in self.get_subscriptions_info_by_topic(topic)]
                if not set(nodes) <= set(seen) or pub.get_subscription_count() < len(seen):
                    return False
            return True

        while not ready() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        if not ready():
            self.get_logger().warning(
                f"started tick 0 after {self.p['wait_for_subscribers_s']} s without every "
                f"awaited subscriber ({want} of /dso/grid_state; nodes {nodes or 'none'})"
            )

    def _wait_for_hosts(self, executor: SingleThreadedExecutor) -> None:
        """Before tick 0, wait (up to host_wait_s) until every expected host publishes."""
        named = [h for h in self.hosts if h in self.gate.groups]

        def up() -> bool:
            nodes = [i.node_name for i in self.get_publishers_info_by_topic("/ev/dispatch")]
            return hosts_announced(self.hosts, named, nodes)

        deadline = time.monotonic() + float(self.p["host_wait_s"])
        while not up() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        if not up():
            nodes = sorted({i.node_name for i in self.get_publishers_info_by_topic("/ev/dispatch")})
            self.get_logger().warning(
                f"not every EV host of {self.hosts} is up after {self.p['host_wait_s']} s "
                f"(publishing /ev/dispatch: {nodes}); starting anyway"
            )

    def _tso_prices(self, executor: SingleThreadedExecutor) -> np.ndarray:
        deadline = time.monotonic() + float(self.p["tso_wait_s"])
        while self.schedule is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        if self.schedule is None:
            raise PriceError(
                f"no schedule on /tso/day_ahead within {self.p['tso_wait_s']} s: "
                "start the TSO node (scenario tso section) or set "
                "dso.substation_price.source to constant or csv"
            )
        return self._prices_of(self.schedule)

    def _prices_of(self, s: DayAheadSchedule) -> np.ndarray:
        """λ^T per tick of the current day from a TSO schedule (the LMP of the DSO's bus)."""
        return tso_price_gbp_per_kwh(
            np.asarray(s.lmp_gbp_per_mwh),
            len(s.bus_names),
            int(s.dso_bus_index),
            self.model.n_ticks,
        )

    def _collect_dispatch(
        self, tick: int, executor: SingleThreadedExecutor, wait_s: float
    ) -> tuple[np.ndarray, np.ndarray, dict[str, str]]:
        """Per-bus EV P and Q of this tick, and the hosts settled with the payload digest of the
        dispatch settled for each; hosts missing at the deadline count as idle."""
        n_bus = self.model.feeder.n_bus
        ev_p, ev_q = np.zeros(n_bus), np.zeros(n_bus)
        if not self.hosts:
            return ev_p, ev_q, {}
        deadline = time.monotonic() + wait_s
        repeat_at = time.monotonic() + CLOCK_REPEAT_S
        while time.monotonic() < deadline and len(
            self.dispatch.get(tick, {}).keys() & set(self.hosts)
        ) < len(self.hosts):
            executor.spin_once(timeout_sec=0.01)
            if time.monotonic() >= repeat_at:  # a host that missed /clock gets another chance
                self._publish_clock(tick)
                repeat_at += CLOCK_REPEAT_S
        got = self.dispatch.pop(tick, {})
        for stale in [t for t in self.dispatch if t < tick]:
            del self.dispatch[stale]
        settled: dict[str, str] = {}
        for host in self.hosts:
            msg = got.get(host)
            if msg is None:
                self.get_logger().warning(
                    f"tick {tick}: no dispatch from host '{host}' by the "
                    "deadline; its EVs are treated as idle"
                )
                continue
            idx = [self.model.feeder.bus_index(int(b)) for b in msg.bus]
            np.add.at(ev_p, idx, np.asarray(msg.p_kw))
            np.add.at(ev_q, idx, np.asarray(msg.q_kvar))
            settled[host] = msg.payload_sha256 or dispatch_digest(msg)
        return ev_p, ev_q, settled

    def _write_timing(self, tick: int, stamps_s: tuple[float, ...], missing: int) -> None:
        """timing.csv and dispatch_timing.csv rows of a tick (time.monotonic() seconds)."""
        received = {
            h: self.received_s.pop((tick, h)) for h in self.hosts if (tick, h) in self.received_s
        }
        for key in [k for k in self.received_s if k[0] <= tick]:  # late or unexpected hosts
            del self.received_s[key]
        if self.timing_csv is None:
            return
        self.timing_csv.write_rows([(tick, *stamps_s, missing)])
        self.dispatch_timing_csv.write_rows([(tick, h, s) for h, s in received.items()])

    def _spin_until(self, executor: SingleThreadedExecutor, wall_deadline: float) -> None:
        while (left := wall_deadline - time.monotonic()) > 0:
            executor.spin_once(timeout_sec=min(left, 0.1))

    # --- messages and files -----------------------------------------------------------------
    def _stamp(self, tick: int) -> Time:
        seconds = tick_time(self.model.day, tick).timestamp()
        return Time(sec=int(seconds), nanosec=round((seconds % 1) * 1e9))

    def _publish_clock(self, tick: int) -> None:
        self.clock_pub.publish(Clock(clock=self._stamp(tick)))

    def _grid_state(self, tick: int, r: TickResult, price: float, missing: int) -> GridState:
        f = self.model.feeder
        msg = GridState()
        msg.header.stamp = self._stamp(tick)
        msg.header.frame_id = f.name
        msg.tick, msg.n_ticks, msg.feeder = tick, self.model.n_ticks, f.name
        msg.time_iso = tick_time(self.model.day, tick).isoformat()
        msg.bus = [int(b) for b in f.bus_numbers]
        for name in (
            "p_lmp_gbp_per_kwh",
            "q_lmp_gbp_per_kvarh",
            "voltage_pu",
            "p_inj_kw",
            "q_inj_kvar",
            "branch_p_kw",
            "branch_q_kvar",
            "branch_loading_pct",
            "dg_p_kw",
            "dg_q_kvar",
            "pv_curtailment_kw",
        ):
            setattr(msg, name, np.asarray(getattr(r, name), dtype=float))
        msg.branch_from_bus = [int(b) for b in f.branch_from_bus]
        msg.branch_to_bus = [int(b) for b in f.branch_to_bus]
        for name in (
            "losses_kw",
            "substation_p_kw",
            "substation_q_kvar",
            "relaxation_gap_pu",
            "max_voltage_violation_pu",
            "max_ampacity_violation_pct",
            "solve_time_ms",
            "cost_gbp_per_h",
        ):
            setattr(msg, name, float(getattr(r, name)))
        msg.substation_price_gbp_per_kwh = price
        msg.feasible = bool(r.feasible)
        msg.n_voltage_violations = int(r.n_voltage_violations)
        msg.n_ampacity_violations = int(r.n_ampacity_violations)
        msg.solver_status = str(r.solver_status)
        msg.n_ev_missing = missing
        return msg

    def write_summary(self, complete: bool) -> None:
        """Write summary.json (also for an interrupted day, marked ``complete: false``)."""
        if self.run_dir is None or self.model.summary.n_ticks == 0:
            return
        summary = self.model.summary
        text = summary.text() if complete else ["(interrupted)", *summary.text()]
        write_json(
            self.run_dir / "summary.json",
            {
                "scenario": self.scenario["name"],
                "complete": complete,
                "dso": summary.to_dict(),
                "dispatch_rejected": self.gate.summary(),
                "text": text,
                "written_at": dt.datetime.now(dt.UTC).isoformat(),
            },
        )

    def close(self) -> None:
        for appender in (self.ticks_csv, self.timing_csv, self.dispatch_timing_csv):
            if appender is not None:
                appender.close()


def _charger_limits(scenario: dict) -> dict[str, tuple[float, float]]:
    """(P̄ kW, S̄ kVA) of every planned EV: what the gate holds each dispatch against."""
    if scenario["ev"]["n_ev"] == 0:
        return {}
    fleet = fleet_from_scenario(scenario)
    lim = fleet.limits
    return {
        e: (float(lim.p_max_kw[i]), float(lim.s_max_kva[i])) for i, e in enumerate(fleet.agent_ids)
    }


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = DsoNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        if node.p["train_mode"]:
            node.run_training(executor)
        else:
            node.run_day(executor)
            node.get_logger().info("day complete")
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
        if node is not None:
            node.write_summary(complete=False)
    except (ScenarioError, PriceError, ValueError) as exc:
        print(f"dso_node: error: {exc}", file=sys.stderr, flush=True)
        code = 1
    finally:
        if node is not None:
            node.close()
            exit_if_shutdown_hangs("dso_node", code)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
