"""A stray participant on the DDS domain, for the edge tests: run as a script in a namespace.

On every new ``/clock`` tick it publishes two dispatches the DSO must reject: one from a host the
DSO does not expect, one under an expected host's name with EV ids of another host's group. Once
it latches a ``/tso/day_ahead`` for another day, which the DSO and the hosts must ignore. On
discovering the DSO (its /ev/dispatch reader matched, its /clock and /dso/grid_state writers seen)
it prints ``matched the DSO``, so a test can start the hosts only then: a lockstep day of a few
ticks is over in well under a second once the hosts are in, sooner than static-peer discovery of a
late participant (Fast DDS re-announces every few seconds); the hosts, started later, need a paced
day to be sure to see the stray's schedule. On
SIGINT/SIGTERM it prints one JSON line with what it published and, per tick, what the DSO's
``/dso/grid_state`` said: the hosts it settled and its count of rejected dispatches.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import signal
import sys

import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from tsodso_msgs.msg import DayAheadSchedule, EvDispatch, GridState

RELIABLE = QoSProfile(
    depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
)
STATE = QoSProfile(  # as the DSO publishes /dso/grid_state: every tick's state, also if late
    depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--day", required=True, help="the run's day, YYYY-MM-DD")
    ap.add_argument("--other-day", required=True, help="day of the stray /tso/day_ahead")
    ap.add_argument("--impersonate", required=True, help="an expected host's name")
    ap.add_argument("--foreign-evs", required=True, help="comma-separated EV ids not its own")
    ap.add_argument("--foreign-bus", type=int, required=True, help="their station's bus")
    args = ap.parse_args()
    day0 = dt.datetime.combine(dt.date.fromisoformat(args.day), dt.time(), dt.UTC).timestamp()
    evs = args.foreign_evs.split(",")
    sent = {"unexpected_host": 0, "foreign_evs": 0, "day_ahead": 0}
    rclpy.init()
    node = rclpy.create_node("stray_participant")
    dispatch = node.create_publisher(EvDispatch, "/ev/dispatch", RELIABLE)
    sched = node.create_publisher(DayAheadSchedule, "/tso/day_ahead", LATCHED)
    seen: set[int] = set()

    def on_clock(msg: Clock) -> None:
        tick = int((msg.clock.sec - day0) // 900)
        if tick in seen:
            return
        seen.add(tick)
        if not sent["day_ahead"]:
            sched.publish(DayAheadSchedule(scenario="stray", day=args.other_day, n_periods=96))
            sent["day_ahead"] += 1
        for host, ids, key in (
            ("stray_host", evs, "unexpected_host"),
            (args.impersonate, evs, "foreign_evs"),
        ):
            n = len(ids)
            out = EvDispatch(tick=tick, host=host, policy_sha256="stray", ev_id=ids)
            out.header.stamp = msg.clock
            out.bus, out.connected = [args.foreign_bus] * n, [True] * n
            out.p_kw, out.q_kvar = [500.0] * n, [0.0] * n  # would overload the feeder if settled
            out.fr_kw = out.fr_scheduled_kw = [0.0] * n
            out.energy_kwh = [10.0] * n
            dispatch.publish(out)
            sent[key] += 1

    states: dict[int, dict] = {}

    def on_state(msg: GridState) -> None:
        states[int(msg.tick)] = {
            "settled_hosts": sorted(msg.settled_hosts),
            "n_dispatch_rejected": int(msg.n_dispatch_rejected),
        }

    node.create_subscription(Clock, "/clock", on_clock, RELIABLE)
    node.create_subscription(GridState, "/dso/grid_state", on_state, STATE)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    matched = False
    try:
        while not stop:
            rclpy.spin_once(node, timeout_sec=0.1)
            if not matched and _sees_the_dso(node, dispatch):
                matched = True
                print("matched the DSO", flush=True)
    finally:
        print(json.dumps({**sent, "grid_states": states}), flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _sees_the_dso(node, dispatch) -> bool:
    """The DSO's /ev/dispatch reader matched, its /clock and /dso/grid_state writers known."""
    return (
        dispatch.get_subscription_count() > 0
        and node.count_publishers("/clock") > 0
        and node.count_publishers("/dso/grid_state") > 0
    )


if __name__ == "__main__":
    sys.exit(main())
