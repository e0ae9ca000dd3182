"""A participant that forges gradient uploads and reports in an EV host's name (run as a script).

It copies the host's EV agent ids from its ``/ev/dispatch`` and, for every iteration announced
on ``/lapg/policy``, calls ``/lapg/upload_innovation`` for each of those agents with an
innovation of 1e3 in every parameter (it would poison the shared policy if used): once unsigned,
once signed with its own key (``--key``) in the host's name; and it publishes a ``/lapg/report``
in the host's name that claims every agent skipped. On SIGINT/SIGTERM it prints one JSON line
with what it sent and what the trainer answered.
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

from tsodso_core.signed import UPLOAD, seal
from tsodso_core.signing import Signer
from tsodso_msgs.msg import EvDispatch, LapgReport, PolicyParameters
from tsodso_msgs.srv import UploadInnovation

RELIABLE = QoSProfile(
    depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
)
LATCHED = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--impersonate", required=True, help="the EV host's name")
    ap.add_argument("--key", required=True, help="keystore,party: the forger's own key")
    args = ap.parse_args()
    folder, party = args.key.split(",")
    key = Signer.from_keystore(Path(folder), party)
    rclpy.init()
    node = rclpy.create_node("forger_participant")
    client = node.create_client(UploadInnovation, "/lapg/upload_innovation")
    report_pub = node.create_publisher(LapgReport, "/lapg/report", RELIABLE)
    agents: list[str] = []
    done: set[int] = set()
    sent = {"unsigned": 0, "wrong_key": 0, "reports": 0, "accepted": 0, "answers": []}

    def on_dispatch(msg: EvDispatch) -> None:
        if msg.host == args.impersonate and not agents:
            agents.extend(msg.ev_id)

    def answered(future) -> None:
        res = future.result()
        if res is not None:
            sent["accepted"] += int(res.accepted)
            if len(sent["answers"]) < 4:
                sent["answers"].append(res.message)

    latest: list[PolicyParameters] = []

    def forge() -> None:
        """Once per iteration, as soon as the host's agents are known."""
        if not latest:
            return
        msg = latest[-1]
        k = int(msg.iteration)
        if k in done or k >= msg.n_iterations or not agents or not client.service_is_ready():
            return
        done.add(k)
        poison = np.full(len(msg.parameters), 1e3, dtype=np.float32)  # actor, then critic
        for agent in agents:
            for kind in ("unsigned", "wrong_key"):
                req = UploadInnovation.Request(
                    host=args.impersonate, agent_id=agent, iteration=k, innovation=poison
                )
                req.innovation_sq_norm, req.n_samples, req.forced = 1e9, 16, True
                if kind == "wrong_key":
                    seal(req, key, UPLOAD, msg.run_id, k)
                client.call_async(req).add_done_callback(answered)
                sent[kind] += 1
        report = LapgReport(host=args.impersonate, iteration=k, skipped_agent_ids=agents)
        report_pub.publish(report)
        sent["reports"] += 1

    node.create_subscription(EvDispatch, "/ev/dispatch", on_dispatch, RELIABLE)
    node.create_subscription(PolicyParameters, "/lapg/policy", latest.append, LATCHED)
    node.create_timer(0.05, forge)
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    try:
        while not stop:
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        print(json.dumps(sent), flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
