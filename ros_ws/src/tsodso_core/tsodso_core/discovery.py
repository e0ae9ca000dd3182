"""DDS discovery of a run: which ROS 2 environment variables the launcher gives its nodes.

Pure (no rclpy). ROS 2 Jazzy reads ``ROS_AUTOMATIC_DISCOVERY_RANGE`` (SUBNET, the default:
multicast on the local networks; LOCALHOST; OFF; SYSTEM_DEFAULT) and ``ROS_STATIC_PEERS``
(semicolon-separated addresses contacted by unicast). The scenario's ``run.discovery`` section
sets them for the nodes a launcher starts; a variable already set in the launcher's environment
wins (a site's setting beats a scenario's). Checked with rmw_fastrtps_cpp across network
namespaces (tests/graph/test_edge.py): SUBNET discovers over multicast; LOCALHOST plus static
peers discovers across machines without multicast; OFF discovers nothing, static peers included.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

RANGE_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"
PEERS_VAR = "ROS_STATIC_PEERS"
RANGES = {
    "subnet": "SUBNET",
    "localhost": "LOCALHOST",
    "off": "OFF",
    "system_default": "SYSTEM_DEFAULT",
}


def check_peer(peer: Any, section: Mapping[str, Any]) -> None:
    """One ``run.discovery.static_peers`` item: an address or host name, usable with the range."""
    if not isinstance(peer, str) or not peer.strip():
        raise ValueError(f"{peer!r} is not an address: write an IP address or host name")
    if any(c in peer for c in "; \t"):
        raise ValueError(f"{peer!r} holds a separator: give one address per list item")
    if section.get("range") == "off":
        raise ValueError(
            "range off disables discovery entirely, static peers included: use range "
            "localhost with static_peers for a network without multicast"
        )


def discovery_env(
    section: Mapping[str, Any], environ: Mapping[str, str]
) -> tuple[dict[str, str], list[str]]:
    """The variables to set for the nodes, and one line per variable saying where it came from.

    ``section`` is the resolved ``run.discovery`` (``range``: '' or a key of :data:`RANGES`;
    ``static_peers``: list of addresses). A variable set (non-empty) in ``environ`` is kept.
    """
    wanted: dict[str, str] = {}
    if section.get("range"):
        wanted[RANGE_VAR] = RANGES[section["range"]]
    peers: Sequence[str] = section.get("static_peers") or []
    if peers:
        wanted[PEERS_VAR] = ";".join(peers)
    out: dict[str, str] = {}
    notes: list[str] = []
    for var in (RANGE_VAR, PEERS_VAR):
        if environ.get(var):
            notes.append(f"{var}={environ[var]} (from the environment)")
            out[var] = environ[var]
        elif var in wanted:
            notes.append(f"{var}={wanted[var]} (from run.discovery)")
            out[var] = wanted[var]
    return out, notes
