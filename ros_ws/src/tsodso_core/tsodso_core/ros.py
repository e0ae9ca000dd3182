"""What every tsodso node shares on the ROS side: QoS profiles and typed parameter declaration.

The one module of tsodso_core that imports rclpy; only ``node.py`` files import it.
"""

from __future__ import annotations

import math
import os
import sys
import threading
from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import Any

import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Per-tick streams (/clock, /dso/grid_state, /ev/dispatch): reliable, volatile, room for a
# slow subscriber to fall 100 ticks behind without losing one.
# run.security: signed: every signing node's keystore parameter (tsodso_core.signing)
KEYSTORE_PARAMETER = (
    ParameterType.PARAMETER_STRING,
    "",
    "run.security: signed: the keystore with this node's private key and every party's public "
    "key (scripts/keys; scripts/launch.py provisions one for a local run)",
)
# The launcher's {host: {ev_id: bus}}, where a receiver checks which agents a host speaks for
HOST_GROUPS_PARAMETER = (
    ParameterType.PARAMETER_STRING,
    "",
    "JSON {host: {ev_id: IEEE bus}}: the EVs each host may dispatch, offer or upload for "
    "('' = any); written by scripts/launch.py",
)


def host_agents(text: str) -> dict[str, set[str]]:
    """The ``host_groups`` parameter as {host: its EV agent ids} ('' = no groups known)."""
    import json

    return {str(h): set(evs) for h, evs in json.loads(text).items()} if text.strip() else {}


QOS_STREAM = QoSProfile(
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
)
# /dso/grid_state as the DSO publishes it: reliable and transient_local with a day's history
# (96 ticks), so a host that (re)joins, after a restart or a cut link that outlasted the DDS
# lease, receives every settlement it missed, in order. Volatile subscribers still match.
QOS_SETTLED = QoSProfile(
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)
# The day-ahead schedule: latched, so late joiners (a restarted host, the CLI) get it.
QOS_LATCHED = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)

# The TSO's reader of /ev/reserve_offer (each host publishes its offer with QOS_LATCHED): deep
# enough to hold one offer from each of up to 1000 hosts (one per EV at 700 EVs) at once.
QOS_LATCHED_OFFERS = QoSProfile(
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)

# Child logger (``<node>.progress``) of a node's per-tick / per-iteration lines: the launcher sets
# it to WARN unless --verbose, its progress bar showing that progress from the graph instead.
PROGRESS_LOGGER = "progress"


class NodeFinished(Exception):  # noqa: N818 (a clean end, not an error)
    """Raised in a callback when the node's work is done: ``spin_node`` then exits 0."""


@dataclass(frozen=True)
class Bounds:
    """Inclusive range of a numeric parameter (``high=None``: unbounded above).

    Declared as the descriptor's IntegerRange/FloatingPointRange, so rclpy refuses a value
    outside it and ``ros2 param describe`` shows it.
    """

    low: float
    high: float | None = None


# name -> (ParameterType, default, description) or (ParameterType, default, description, Bounds)
ParameterTable = dict[str, tuple[int, Any, str] | tuple[int, Any, str, Bounds]]

_INT64_MAX = 2**63 - 1


def _descriptor(name: str, ptype: int, doc: str, bounds: Bounds | None, live: bool):
    """The descriptor of one parameter: typed, documented, ranged, read-only unless ``live``."""
    d = ParameterDescriptor(name=name, type=ptype, description=doc, read_only=not live)
    if bounds is None:
        return d
    if ptype == ParameterType.PARAMETER_INTEGER:
        high = _INT64_MAX if bounds.high is None else int(bounds.high)
        d.integer_range = [IntegerRange(from_value=int(bounds.low), to_value=high, step=0)]
    elif ptype == ParameterType.PARAMETER_DOUBLE:
        high = math.inf if bounds.high is None else float(bounds.high)
        d.floating_point_range = [
            FloatingPointRange(from_value=float(bounds.low), to_value=high, step=0.0)
        ]
    else:
        raise TypeError(f"parameter {name}: Bounds apply to integer and double parameters only")
    return d


def declare_parameters(
    node: Node, table: ParameterTable, live: Collection[str] = ()
) -> dict[str, Any]:
    """Declare every parameter of ``table`` and return their values.

    Each gets its type, description and range; all are read-only (fixed at start: rclpy then
    refuses ``ros2 param set`` with the reason) except those named in ``live``, which the node
    re-reads or reacts to while running. A value outside its range is a ``ValueError``.
    """
    unknown = sorted(set(live) - set(table))
    if unknown:
        raise ValueError(f"live parameters {unknown} are not in the node's parameter table")
    for name, (ptype, default, doc, *extra) in table.items():
        bounds = extra[0] if extra else None
        try:
            node.declare_parameter(
                name, default, _descriptor(name, ptype, doc, bounds, name in live)
            )
        except InvalidParameterValueException as exc:
            if bounds is None:
                raise
            high = "any larger value" if bounds.high is None else bounds.high
            raise ValueError(
                f"parameter {name} of {node.get_name()} is refused ({exc}): give a value from "
                f"{bounds.low} to {high} (its declared range)"
            ) from exc
    return {name: node.get_parameter(name).value for name in table}


def spin_node(
    program: str,
    make: Callable[[], Node],
    errors: tuple[type[BaseException], ...],
    args: list[str] | None = None,
    start: Callable[[Node], None] | None = None,
) -> int:
    """Run a node until shutdown (the Jazzy pattern); return the process exit code.

    ``start`` runs once before spinning (e.g. the first solve); an exception of ``errors`` is
    printed as one ``<node>: error: …`` line and exits 1; Ctrl-C, external shutdown and
    :class:`NodeFinished` exit 0.
    """
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = make()
        if start is not None:
            start(node)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException, NodeFinished):
        code = 0
    except errors as exc:
        print(f"{program}: error: {exc}", file=sys.stderr, flush=True)
        code = 1
    finally:
        exit_if_shutdown_hangs(program, code)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


#: how long tearing down a node's DDS participant may take before the process ends without it
SHUTDOWN_GRACE_S = 15.0


def exit_if_shutdown_hangs(program: str, code: int, grace_s: float = SHUTDOWN_GRACE_S) -> None:
    """End the process with ``code`` if destroying the node does not return in time.

    Fast DDS can deadlock in its participant's teardown (``rmw_destroy_node`` spinning in
    ``DomainParticipant::set_listener`` while a discovery thread waits on a mutex it holds, the
    family of eProsima/Fast-DDS#6193): seen once here, a restarted EV host then spun at 75 % of
    a core for an hour, deaf to SIGINT and SIGTERM. Everything a node writes is flushed before
    it is destroyed, so nothing is lost by leaving without the teardown."""

    def leave() -> None:
        print(
            f"{program}: warning: the DDS teardown did not finish in {grace_s:g} s; "
            "leaving without it",
            file=sys.stderr,
            flush=True,
        )
        os._exit(code)

    timer = threading.Timer(grace_s, leave)
    timer.daemon = True
    timer.start()
