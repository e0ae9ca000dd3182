"""``scripts/load-policy``: swap a live EV host's policy with a request the operator signs.

    scripts/load-policy --host ev_host_home [--keystore K] policies/new.pt

With ``run.security: signed`` a host obeys ``~/load_policy`` only when the operator's key signed
the request for that host and path, within the last two minutes (tsodso_core.signed); a plain
``ros2 service call`` or ``ros2 param set`` is refused and the old policy keeps running.
Without ``--keystore`` the request goes unsigned (for run.security: off).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import rclpy

from tsodso_core.signed import LOAD_POLICY, load_policy_digest
from tsodso_core.signing import OPERATOR, KeyStoreError, Signer
from tsodso_msgs.srv import LoadPolicy


def signed_request(signer: Signer | None, host: str, path: str, now_ns: int) -> LoadPolicy.Request:
    """The request for ``host`` to run ``path``, signed by ``signer`` (None: unsigned)."""
    req = LoadPolicy.Request(path=path, issued_at_ns=int(now_ns))
    if signer is not None:
        req.signer = signer.party
        req.payload_sha256 = load_policy_digest(host, path)
        req.signature = signer.sign(LOAD_POLICY, host, int(now_ns), req.payload_sha256)
    return req


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="scripts/load-policy", description=__doc__.split("\n\n")[0])
    ap.add_argument("path", help="checkpoint inside the host's policy_dir, or rule:<name>")
    ap.add_argument("--host", required=True, help="the EV host's node name, e.g. ev_host_home")
    ap.add_argument("--keystore", default="", help="keystore with the operator's private key")
    ap.add_argument("--party", default=OPERATOR, help="whose key signs (default operator)")
    ap.add_argument("--timeout-s", type=float, default=20.0, help="longest wait for the host")
    args = ap.parse_args(argv)
    try:
        signer = Signer.from_keystore(Path(args.keystore), args.party) if args.keystore else None
    except KeyStoreError as exc:
        print(f"load-policy: error: {exc}", file=sys.stderr)
        return 2
    rclpy.init()
    node = rclpy.create_node("operator_load_policy")
    try:
        client = node.create_client(LoadPolicy, f"/{args.host}/load_policy")
        if not client.wait_for_service(timeout_sec=args.timeout_s):
            print(
                f"load-policy: error: no /{args.host}/load_policy within {args.timeout_s} s: "
                "is the host running on this ROS domain?",
                file=sys.stderr,
            )
            return 1
        future = client.call_async(signed_request(signer, args.host, args.path, time.time_ns()))
        rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout_s)
        if not future.done():
            print("load-policy: error: the host did not answer", file=sys.stderr)
            return 1
        res = future.result()
        print(f"load-policy: {args.host}: {res.message} (live policy {res.policy_sha256[:12]})")
        return 0 if res.success else 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
