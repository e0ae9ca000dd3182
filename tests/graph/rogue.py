"""A rogue participant on the DDS domain that speaks in an EV host's name (run as a script).

It learns the host's EV ids and buses from the host's first ``/ev/dispatch`` and, right after
each of the host's dispatches for tick t, publishes for tick t+1 (before the DSO opens it)
dispatches that claim the host's name. Their plugged-in EVs discharge at the power the host
gave them (sign flipped: within each charger's limit, so only the signature can tell):

* ``wrong_key``: signed with the rogue's own key (``--key``), sender field the host's;
* ``unsigned``: no signature;
* ``digest``: the host's own validly signed tick-t message relabelled tick t+1 (the signature
  and payload digest copied, the payload changed);
* ``implausible``: signed like ``wrong_key``, with 500 kW for every EV, plugged in or not;
* ``stale``: the host's own validly signed dispatch of tick t−1, sent again unchanged (a replay
  of an earlier tick of this run);
* ``replay``: with ``--replay BAG``, a dispatch of the host that was validly signed in an earlier
  run (read from that run's graph.mcap), sent unchanged for its tick.

With run.security off (no signatures to copy) the same forgeries go out unsigned. It prints
``matched the DSO`` once the DSO's reader and writers are seen (a test then starts the hosts).
Only once its reader of /ev/dispatch is matched with the impersonated host's writer does it
subscribe to /clock and /dso/grid_state, so a DSO that waits for it (``run.wait_for_nodes``)
opens tick 0 only when the rogue cannot miss the host's dispatches: a short day ends in a
fraction of a second, sooner than discovery between two machines under load. On
SIGINT/SIGTERM it prints one JSON line with the counts it published.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

import numpy as np
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from tsodso_core.signed import DISPATCH, seal
from tsodso_core.signing import Signer
from tsodso_msgs.msg import EvDispatch, GridState

RELIABLE = QoSProfile(
    depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
)
IMPLAUSIBLE_KW = 500.0  # beyond any charger; and power for unplugged EVs


def recorded_dispatches(bag: Path, host: str) -> dict[int, EvDispatch]:
    """The host's dispatches of an earlier run, by tick, from its graph.mcap."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message

    out: dict[int, EvDispatch] = {}
    with bag.open("rb") as fh:
        for _, _channel, message in make_reader(fh).iter_messages(topics=["/ev/dispatch"]):
            msg = deserialize_message(message.data, EvDispatch)
            if msg.host == host:
                out.setdefault(int(msg.tick), msg)
    return out


def forged(of: EvDispatch, tick: int, implausible: bool = False) -> EvDispatch:
    """A dispatch in ``of``'s name for ``tick``: plugged-in EVs discharge at ``of``'s |P|
    (every EV at 500 kW if ``implausible``)."""
    out = EvDispatch(tick=tick, host=of.host, policy_sha256=of.policy_sha256, ev_id=of.ev_id)
    out.header.stamp.sec = of.header.stamp.sec + 900 * (tick - int(of.tick))
    out.bus, out.connected = of.bus, of.connected
    conn = np.asarray(of.connected, dtype=bool)
    p = -np.abs(np.asarray(of.p_kw, dtype=float))
    out.p_kw = np.full(conn.shape, -IMPLAUSIBLE_KW) if implausible else np.where(conn, p, 0.0)
    out.q_kvar = np.zeros(conn.shape)
    out.fr_kw = np.zeros(conn.shape)
    out.fr_scheduled_kw = np.asarray(of.fr_scheduled_kw)
    out.energy_kwh = np.asarray(of.energy_kwh)
    return out


def _fingerprint(m: EvDispatch) -> tuple:
    return (int(m.tick), m.run_id, m.signature, tuple(np.asarray(m.p_kw, dtype=float).tolist()))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--impersonate", required=True, help="the EV host's name")
    ap.add_argument("--key", help="keystore,party: the rogue's own key (signs wrong_key)")
    ap.add_argument("--replay", type=Path, help="graph.mcap of an earlier run")
    args = ap.parse_args()
    key = None
    if args.key:
        folder, party = args.key.split(",")
        key = Signer.from_keystore(Path(folder), party)
    recorded = recorded_dispatches(args.replay, args.impersonate) if args.replay else {}
    sent = {"wrong_key": 0, "implausible": 0, "unsigned": 0, "digest": 0, "stale": 0, "replay": 0}
    earlier: dict[int, EvDispatch] = {}  # the host's own dispatches of this run, by tick
    rclpy.init()
    node = rclpy.create_node("rogue_participant")
    pub = node.create_publisher(EvDispatch, "/ev/dispatch", RELIABLE)
    seen: set[int] = set()
    mine: set[tuple] = set()  # what the rogue sent (its own subscription receives it too)

    def publish(m: EvDispatch) -> None:
        mine.add(_fingerprint(m))
        pub.publish(m)

    def on_dispatch(msg: EvDispatch) -> None:
        t = int(msg.tick)
        if msg.host != args.impersonate or t in seen or _fingerprint(msg) in mine:
            return
        seen.add(t)
        earlier[t] = msg
        if t - 1 in earlier:
            publish(earlier[t - 1])
            sent["stale"] += 1
        nxt = t + 1
        if key is not None:  # signed by the rogue, the sender field still the host's
            for kind, implausible in (("wrong_key", False), ("implausible", True)):
                m = forged(msg, nxt, implausible)
                seal(m, key, DISPATCH, msg.run_id, nxt)
                publish(m)
                sent[kind] += 1
        m = forged(msg, nxt)
        m.run_id = msg.run_id
        publish(m)
        sent["unsigned"] += 1
        m = forged(msg, nxt)
        m.run_id, m.payload_sha256, m.signature = msg.run_id, msg.payload_sha256, msg.signature
        publish(m)
        sent["digest"] += 1
        if nxt in recorded:
            publish(recorded[nxt])
            sent["replay"] += 1

    sub = node.create_subscription(EvDispatch, "/ev/dispatch", on_dispatch, RELIABLE)

    def host_matched() -> bool:
        """The host's writer is seen and every writer of /ev/dispatch (the rogue's own too) is
        matched with the rogue's reader."""
        writers = node.get_publishers_info_by_topic("/ev/dispatch")
        names = {i.node_name for i in writers}
        return args.impersonate in names and sub.get_publisher_count() >= len(writers)

    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    matched = listening = False
    try:
        while not stop:
            rclpy.spin_once(node, timeout_sec=0.1)
            if not matched and pub.get_subscription_count() > 0 and node.count_publishers("/clock"):
                matched = True
                print("matched the DSO", flush=True)
            if not listening and host_matched():
                listening = True
                node.create_subscription(Clock, "/clock", lambda _: None, RELIABLE)
                node.create_subscription(GridState, "/dso/grid_state", lambda _: None, RELIABLE)
                print(f"matched {args.impersonate}", flush=True)
    finally:
        print(json.dumps(sent), flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
