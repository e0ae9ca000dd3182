"""Network namespaces for graph tests and benchmarks: one "core" namespace with a Linux bridge,
one namespace per EV host joined to it by a veth pair, each with an address of its own.

Pure ``ip`` commands (iproute2), run as root. Everything made carries the prefix of one
:class:`Topology` (``tsx<pid>``), and :meth:`Topology.close` deletes its namespaces (which deletes
their veth ends and the bridge with them); :func:`sweep` removes leftovers of dead processes.
Used by ``tests/graph/test_edge.py`` and ``benchmarks/graph_edge.py``.

Layouts (N: a subnet number of this process)::

    multicast=True (one LAN):   core ns: br0 10.77.N.1 ── c<i> ══ h0 in host ns <i>: 10.77.N.(10+i)
    multicast=False (routed):   core ns: k0 10.77.N.1 ══ r0 in router ns ── c<i> ══ h0 in host
                                ns <i>: 10.(78+i).N.10, default routes via the router

Every namespace has ``lo`` up. On the LAN, a route for 224.0.0.0/4 lets Fast DDS's SPDP
multicast (239.255.0.1) reach every participant. The routed layout forwards unicast only (a
bridge cannot stop multicast reaching the namespace that owns it: tried), as across a WAN
without multicast: there only a static peer list discovers.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
from dataclasses import dataclass, field

PREFIX = "tsx"  # every namespace this module makes starts with it


def _ip(*args: str, ns: str | None = None, check: bool = True) -> subprocess.CompletedProcess:
    cmd = ["ip", *(["-n", ns] if ns else []), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=20)
    if check and proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr.strip()}")
    return proc


def available() -> str | None:
    """Why namespaces cannot be used here (None: they can)."""
    if os.geteuid() != 0:
        return "needs root (ip netns, veth pairs)"
    if shutil.which("ip") is None:
        return "iproute2's `ip` is not installed"
    probe = f"{PREFIX}probe{os.getpid()}"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"`ip netns add` fails here: {made.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep(only_dead: bool = True) -> list[str]:
    """Delete namespaces of this module left by processes that are gone (or all of them)."""
    out = _ip("netns", "list", check=False).stdout
    removed = []
    for name in re.findall(rf"^({PREFIX}\S*)", out, flags=re.M):
        m = re.match(rf"{PREFIX}(?:probe)?(\d+)", name)
        if only_dead and m and _alive(int(m.group(1))):
            continue
        _ip("netns", "del", name, check=False)
        removed.append(name)
    return removed


@dataclass
class Topology:
    """A core namespace with a bridge and ``n_hosts`` host namespaces joined by veth pairs."""

    n_hosts: int
    multicast: bool = True  # False: the routed layout, which forwards no multicast
    net: int = 77  # second octet is fixed (10.77); third octet: one subnet per topology
    prefix: str = field(default_factory=lambda: f"{PREFIX}{os.getpid()}")
    made: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.subnet = 1 + (os.getpid() + self.net) % 250

    # --- names and addresses ----------------------------------------------------------------
    @property
    def core(self) -> str:
        return f"{self.prefix}c"

    def host(self, i: int) -> str:
        return f"{self.prefix}h{i}"

    @property
    def core_ip(self) -> str:
        return f"10.77.{self.subnet}.1"

    @property
    def router(self) -> str:
        """The router namespace of the routed (``multicast=False``) layout."""
        return f"{self.prefix}r"

    def host_ip(self, i: int) -> str:
        if self.multicast:
            return f"10.77.{self.subnet}.{10 + i}"
        return f"10.{78 + i}.{self.subnet}.10"

    def core_link(self, i: int) -> str:
        """The outer veth end of host ``i``: take it down to cut the host off."""
        return f"c{i}"

    @property
    def outer(self) -> str:
        """The namespace holding the outer veth ends (core, or the router when routed)."""
        return self.core if self.multicast else self.router

    # --- lifecycle --------------------------------------------------------------------------
    def __enter__(self) -> Topology:
        try:
            self.create()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _add_ns(self, name: str) -> None:
        _ip("netns", "add", name)
        self.made.append(name)
        _ip("link", "set", "lo", "up", ns=name)

    def create(self) -> None:
        if self.multicast:
            self._create_bridged()
        else:
            self._create_routed()

    def _veth(self, i: int, outer_ns: str) -> None:
        """Host ``i``'s veth pair: ``c<i>`` in ``outer_ns``, ``h0`` in the host's namespace."""
        ns = self.host(i)
        self._add_ns(ns)
        # Both ends are made in the outer namespace, then one end moves to the host's.
        _ip("link", "add", self.core_link(i), "type", "veth", "peer", "name", "h0", ns=outer_ns)
        _ip("link", "set", "h0", "netns", ns, ns=outer_ns)

    def _create_bridged(self) -> None:
        self._add_ns(self.core)
        _ip("link", "add", "br0", "type", "bridge", ns=self.core)
        _ip("addr", "add", f"{self.core_ip}/24", "dev", "br0", ns=self.core)
        _ip("link", "set", "br0", "up", ns=self.core)
        _ip("route", "add", "224.0.0.0/4", "dev", "br0", ns=self.core)
        for i in range(self.n_hosts):
            ns = self.host(i)
            self._veth(i, self.core)
            _ip("link", "set", self.core_link(i), "master", "br0", ns=self.core)
            _ip("link", "set", self.core_link(i), "up", ns=self.core)
            _ip("addr", "add", f"{self.host_ip(i)}/24", "dev", "h0", ns=ns)
            _ip("link", "set", "h0", "up", ns=ns)
            _ip("route", "add", "224.0.0.0/4", "dev", "h0", ns=ns)

    def _create_routed(self) -> None:
        """Every host on a subnet of its own behind a router namespace that forwards unicast
        only (the kernel routes no multicast without a multicast routing daemon)."""
        self._add_ns(self.core)
        self._add_ns(self.router)
        subprocess.run(
            ["ip", "netns", "exec", self.router, "sysctl", "-qw", "net.ipv4.ip_forward=1"],
            check=True,
            timeout=20,
        )
        _ip("link", "add", "r0", "type", "veth", "peer", "name", "k0", ns=self.router)
        _ip("link", "set", "k0", "netns", self.core, ns=self.router)
        _ip("addr", "add", f"{self.core_ip}/24", "dev", "k0", ns=self.core)
        _ip("addr", "add", f"10.77.{self.subnet}.254/24", "dev", "r0", ns=self.router)
        _ip("link", "set", "k0", "up", ns=self.core)
        _ip("link", "set", "r0", "up", ns=self.router)
        _ip("route", "add", "default", "via", f"10.77.{self.subnet}.254", ns=self.core)
        for i in range(self.n_hosts):
            ns = self.host(i)
            self._veth(i, self.router)
            net = f"10.{78 + i}.{self.subnet}"
            _ip("addr", "add", f"{net}.254/24", "dev", self.core_link(i), ns=self.router)
            _ip("link", "set", self.core_link(i), "up", ns=self.router)
            _ip("addr", "add", f"{self.host_ip(i)}/24", "dev", "h0", ns=ns)
            _ip("link", "set", "h0", "up", ns=ns)
            _ip("route", "add", "default", "via", f"{net}.254", ns=ns)

    def close(self) -> None:
        """Delete every namespace made (their veths and the bridge go with them)."""
        for name in reversed(self.made):
            _ip("netns", "del", name, check=False)
        self.made.clear()

    # --- using it ---------------------------------------------------------------------------
    def set_link(self, i: int, up: bool) -> None:
        """Cut (``up=False``) or restore host ``i``'s link, on the core side of its veth."""
        _ip("link", "set", self.core_link(i), "up" if up else "down", ns=self.outer)

    def add_delay(self, i: int, delay_ms: float) -> None:
        """Delay every packet leaving the outer end of host ``i``'s veth (``tc netem``)."""
        cmd = ["ip", "netns", "exec", self.outer, "tc", "qdisc", "add", "dev"]
        cmd += [self.core_link(i), "root", "netem", "delay", f"{delay_ms}ms"]
        subprocess.run(cmd, check=True, capture_output=True, timeout=20)

    def wrap(self, ns: str, argv: list[str]) -> list[str]:
        """``argv`` run inside namespace ``ns`` (the environment is kept by ``ip netns exec``)."""
        return ["ip", "netns", "exec", ns, *argv]

    def peers(self) -> list[str]:
        """Every address of the topology (for ROS_STATIC_PEERS)."""
        return [self.core_ip, *(self.host_ip(i) for i in range(self.n_hosts))]


def netem_unavailable() -> str | None:
    """Why ``tc qdisc … netem`` cannot add a delay here (None: it can)."""
    probe = f"{PREFIX}{os.getpid()}netem"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"`ip netns add` fails: {made.stderr.strip()}"
    try:
        _ip("link", "add", "va", "type", "veth", "peer", "name", "vb", ns=probe)
        tc = ["ip", "netns", "exec", probe, "tc", "qdisc", "add", "dev", "va", "root"]
        proc = subprocess.run(
            [*tc, "netem", "delay", "10ms"], capture_output=True, text=True, timeout=20
        )
        if proc.returncode != 0:
            return f"tc netem fails: {(proc.stderr or proc.stdout).strip()}"
        return None
    except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
        return f"tc netem fails: {exc}"
    finally:
        _ip("netns", "del", probe, check=False)


@contextlib.contextmanager
def topology(n_hosts: int, multicast: bool = True):
    """``with topology(2) as t:`` — the namespaces exist inside the block only."""
    sweep()
    with Topology(n_hosts, multicast=multicast) as t:
        yield t
