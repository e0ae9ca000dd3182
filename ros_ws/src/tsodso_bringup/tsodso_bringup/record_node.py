"""The recorder node: every topic of a run into ``<run_dir>/graph.mcap`` (rosbag2's MCAP).

It subscribes the run's topics (:data:`tsodso_bringup.recorder.RUN_TOPICS`) first and then logs
``recording into …``, the line the launcher waits for before it starts the other nodes, so no
tick is lost; every ``discovery_period_s`` it subscribes any other topic that has publishers,
with the QoS they offer. Messages are taken raw (their CDR bytes, never re-serialized) and
written by :class:`tsodso_bringup.recorder.BagWriter`. SIGINT or SIGTERM: it takes what is still
queued, closes the file (complete, indexed) and exits 0.
"""

from __future__ import annotations

import importlib
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from tsodso_bringup.recorder import (
    READY,
    RECORD_FILE,
    RECORDER_DEPTH,
    RUN_TOPICS,
    BagWriter,
    Qos,
    RecordError,
    request_for,
    split_type,
)
from tsodso_core.ros import declare_parameters, exit_if_shutdown_hangs

DRAIN_QUIET_S = 0.3  # at shutdown: stop taking once nothing arrived for this long ...
DRAIN_MAX_S = 3.0  # ... or after this long (the launcher's SIGINT grace is 5 s)

PARAMETERS = {
    "run_dir": (
        ParameterType.PARAMETER_STRING,
        "",
        f"run folder; the record is <run_dir>/{RECORD_FILE}",
    ),
    "discovery_period_s": (
        ParameterType.PARAMETER_DOUBLE,
        0.5,
        "wall seconds between looks for topics that are not recorded yet",
    ),
    "flush_period_s": (
        ParameterType.PARAMETER_DOUBLE,
        1.0,
        "wall seconds between writes of the chunk in progress (what a killed recorder keeps)",
    ),
}


def message_class(type_name: str) -> type:
    """The Python class of ``pkg/msg/Type`` (for the subscription; messages stay raw)."""
    package, name = split_type(type_name)
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError):
        raise RecordError(
            f"message type {type_name!r} is not importable: source the workspace that builds "
            f"{package} (scripts/env.sh)"
        ) from None


def qos_of(profile: QoSProfile) -> Qos:
    """A publisher's offered QoS (rclpy) as the recorder stores it."""
    return Qos(
        reliability=profile.reliability.name.lower(),
        durability=profile.durability.name.lower(),
        history=profile.history.name.lower(),
        depth=int(profile.depth),
        deadline_ns=int(profile.deadline.nanoseconds),
        lifespan_ns=int(profile.lifespan.nanoseconds),
        liveliness=profile.liveliness.name.lower(),
        liveliness_lease_duration_ns=int(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def rclpy_qos(qos: Qos) -> QoSProfile:
    """The recorder's subscription profile for a request (keep_last, deep)."""
    return QoSProfile(
        depth=RECORDER_DEPTH,
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE
        if qos.reliability == "reliable"
        else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if qos.durability == "transient_local"
        else DurabilityPolicy.VOLATILE,
    )


class RecordNode(Node):
    """Thin ROS side of :class:`BagWriter`: subscriptions, discovery, timers."""

    def __init__(self) -> None:
        super().__init__("recorder")
        p = declare_parameters(self, PARAMETERS)
        if not p["run_dir"]:
            raise RecordError("parameter run_dir is empty: give the run folder to record into")
        run_dir = Path(p["run_dir"])
        if not run_dir.is_dir():
            raise RecordError(f"run_dir {run_dir} is not a folder: create the run folder first")
        self.writer = BagWriter(run_dir / RECORD_FILE)
        self.requested: dict[str, Qos] = {}  # topic -> the QoS subscribed with
        self.warned: set[str] = set()
        for topic, (type_name, latched) in RUN_TOPICS.items():
            durability = "transient_local" if latched else "volatile"
            self._subscribe(topic, type_name, Qos(durability=durability))
        self.create_timer(float(p["discovery_period_s"]), self._discover)
        self.create_timer(float(p["flush_period_s"]), self.writer.flush)
        self.get_logger().info(
            f"{READY} {self.writer.path}: {len(self.requested)} topics, more as they appear"
        )

    def _subscribe(self, topic: str, type_name: str, qos: Qos) -> None:
        def on_message(data: bytes, info: dict[str, Any]) -> None:
            self._record(topic, type_name, data, info)

        self.create_subscription(
            message_class(type_name), topic, on_message, rclpy_qos(qos), raw=True
        )
        self.requested[topic] = qos

    def _record(self, topic: str, type_name: str, data: bytes, info: dict[str, Any]) -> None:
        if topic not in self.writer.topics:  # first message: the publishers are known now
            infos = self.get_publishers_info_by_topic(topic)
            type_hash = str(infos[0].topic_type_hash) if infos else ""
            offers = [qos_of(i.qos_profile) for i in infos]
            self.writer.add_topic(
                topic, type_name, offers, "" if type_hash == "INVALID" else type_hash
            )
        received_ns = int(info.get("received_timestamp") or time.time_ns())
        self.writer.write(
            topic, data, received_ns, int(info.get("source_timestamp") or received_ns)
        )

    def _discover(self) -> None:
        """Subscribe every topic with publishers not yet recorded; warn once where a run
        topic's publishers offer less than the recorder asked (it would receive nothing)."""
        for topic, types in self.get_topic_names_and_types():
            offers = [qos_of(i.qos_profile) for i in self.get_publishers_info_by_topic(topic)]
            if not offers or any(part.startswith("_") for part in topic.split("/")):
                continue
            if topic in self.requested:
                self._check(topic, offers)
            elif len(types) != 1:
                self._warn_once(topic, f"{topic} has several types {types}: not recorded")
            else:
                self._subscribe(topic, types[0], request_for(offers))
                self.get_logger().info(f"recording {topic} ({types[0]})")

    def _check(self, topic: str, offers: list[Qos]) -> None:
        asked, can = self.requested[topic], request_for(offers)
        if (asked.durability, asked.reliability) == (can.durability, can.reliability):
            return
        if asked.durability == "volatile" and asked.reliability == can.reliability:
            return  # a volatile reader matches a latched publisher
        self._warn_once(
            topic,
            f"{topic} is offered {can.reliability}/{can.durability} but recorded "
            f"{asked.reliability}/{asked.durability}: its messages are not recorded; fix "
            "tsodso_bringup.recorder.RUN_TOPICS",
        )

    def _warn_once(self, topic: str, text: str) -> None:
        if topic not in self.warned:
            self.warned.add(topic)
            self.get_logger().warning(text)

    def drain(self, executor: SingleThreadedExecutor) -> None:
        """Take what is still queued (e.g. the last tick's state) before the file closes."""
        end = time.monotonic() + DRAIN_MAX_S
        quiet_since, seen = time.monotonic(), self.writer.message_count
        while time.monotonic() < end and time.monotonic() - quiet_since < DRAIN_QUIET_S:
            executor.spin_once(timeout_sec=0.05)
            if self.writer.message_count != seen:
                quiet_since, seen = time.monotonic(), self.writer.message_count

    def close(self) -> None:
        self.writer.close()
        self.get_logger().info(
            f"{self.writer.path}: {self.writer.message_count} messages on "
            f"{len(self.writer.topics)} topics"
        )


def main(args: list[str] | None = None) -> int:
    # Own signal handling: rclpy's would shut the context down before the queue is drained.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda _signum, _frame: stop.set())
    node = None
    code = 0
    try:
        node = RecordNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
        node.drain(executor)
    except ExternalShutdownException:
        code = 0
    except (RecordError, OSError) as exc:
        print(f"record_node: error: {exc}", file=sys.stderr, flush=True)
        code = 1
    finally:
        if node is not None:
            node.close()
            exit_if_shutdown_hangs("record_node", code)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
