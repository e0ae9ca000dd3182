"""The real ``ros2`` command line against a live, paced two-stage graph (docs/ros.md).

One graph (TSO, DSO, two EV hosts, paced at 60 simulated s per wall s) serves every check, each
a ``ros2 ... --no-daemon`` subprocess in the graph's ROS domain: the node and topic lists, a
settled /dso/grid_state by field name, the QoS the README states, a read-only parameter that
``ros2 param set`` cannot change, an unsigned ``ros2 service call`` to swap a policy refused
(run.security: signed), a swap signed by ``scripts/load-policy`` seen in the next dispatch's
hash, a refused path, the TSO's contingency service, and an interface definition. Skips where
no ``ros2`` is on PATH (scripts/bootstrap --with-ros2cli installs it for the wheels).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import yaml
from conftest import Launch, _need_workspace, fresh_domain
from graphutil import REPO

pytestmark = [pytest.mark.graph, pytest.mark.full]
SCENARIO = REPO / "config" / "scenarios" / "ieee33_test_day.yaml"
SHIPPED = "la-dppo-ieee33-120ev-seed0.pt"  # in policies/, the only folder hosts load from
N_TICKS = 40  # 10 wall minutes at the pace below: longer than the checks take
DISCOVERY = ["--no-daemon", "--spin-time", "3"]


class Ros2:
    """The ``ros2`` command, run in one ROS domain (with localhost discovery)."""

    def __init__(self, exe: str, env: dict[str, str], keystore: Path | None = None) -> None:
        self.exe, self.env, self.keystore = exe, env, keystore

    def __call__(self, *args: str, timeout_s: float = 60.0) -> str:
        """stdout and stderr of ``ros2 args...``; a non-zero exit fails the test."""
        done = subprocess.run(
            [self.exe, *args],
            env=self.env,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
        )
        out = done.stdout + done.stderr
        assert done.returncode == 0, f"ros2 {' '.join(args)} exited {done.returncode}:\n{out}"
        return out

    def until(self, holds: Callable[[str], bool], *args: str, within_s: float = 45.0) -> str:
        """``ros2 args...`` again until its output ``holds`` (discovery is only eventual).

        One ``--spin-time`` of discovery can miss a live node's endpoints on a loaded 2-core
        machine (CI once listed every node but the TSO); a node that is really gone still fails.
        """
        deadline = time.monotonic() + within_s
        out = self(*args)
        while not holds(out) and time.monotonic() < deadline:
            time.sleep(1.0)
            out = self(*args)
        return out


def _response(out: str, field: str) -> str:
    """One field of a ``ros2 service call`` response (its repr line)."""
    match = re.search(rf"""\b{field}=('(?:[^'\\]|\\.)*'|"(?:[^"\\]|\\.)*"|[^,)]+)""", out)
    assert match, f"no {field} in:\n{out}"
    value = match.group(1)
    return value[1:-1] if value[:1] in ("'", '"') else value


@pytest.fixture(scope="module")
def ros2(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Ros2]:
    """``ros2`` in the domain of this module's paced graph (running while the tests do)."""
    exe = shutil.which("ros2")
    if exe is None:
        pytest.skip(
            "no `ros2` on PATH: install it with scripts/bootstrap --with-ros2cli (the wheels "
            "have none), then source scripts/env.sh"
        )
    _need_workspace()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ROS_DOMAIN_ID", str(fresh_domain()))
        mp.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        run = Launch(
            [
                str(SCENARIO),
                "--ticks",
                str(N_TICKS),
                "--pacing",
                "realtime",
                "--rtf",
                "60",
                "--set",
                "ev.n_ev=8",
                "--set",
                "ev.fleet.cohort_size=750",  # the TSO sees the default 6,000 vehicles
                "--set",
                "tso.time_limit_s=60",
                "--set",
                "tso.mip_gap=0.05",
                "--set",
                "ev.policy=rule:price_following",  # the day starts on a rule, then swaps
            ],
            tmp_path_factory.mktemp("ros2cli") / "runs",
        )
        try:
            deadline = time.monotonic() + 240
            ticks = None
            while time.monotonic() < deadline and run.proc.poll() is None:
                if ticks is None and run.out_dir.is_dir() and any(run.out_dir.iterdir()):
                    ticks = run.run_dir_guess() / "ticks.csv"
                if ticks is not None and ticks.is_file():
                    break  # the DSO settled tick 0: every node is up
                time.sleep(1.0)
            if ticks is None or not ticks.is_file():
                run.stop()
                run.wait(30)
                pytest.fail(f"the graph did not settle tick 0 in 240 s:\n{run.output}")
            yield Ros2(exe, dict(os.environ), run.run_dir_guess() / "keys")
        finally:
            run.stop()


def test_graph_through_the_ros2_cli(ros2: Ros2) -> None:
    expected = {"/tso_node", "/dso_node", "/ev_host_home", "/ev_host_office"}
    nodes = ros2.until(lambda out: expected <= set(out.split()), "node", "list", *DISCOVERY)
    assert expected <= set(nodes.split()), nodes
    typed = [
        f"{name} [{msg}]"
        for name, msg in (
            ("/clock", "rosgraph_msgs/msg/Clock"),
            ("/tso/day_ahead", "tsodso_msgs/msg/DayAheadSchedule"),
            ("/dso/grid_state", "tsodso_msgs/msg/GridState"),
            ("/ev/dispatch", "tsodso_msgs/msg/EvDispatch"),
        )
    ]
    topics = ros2.until(lambda out: all(t in out for t in typed), "topic", "list", "-t", *DISCOVERY)
    for topic in typed:
        assert topic in topics, topics
    # A settled state, read by field name (the .msg's names carry the units).
    state = yaml.safe_load(
        ros2("topic", "echo", "/dso/grid_state", "--once", *DISCOVERY).split("\n---")[0]
    )
    assert state["feeder"] == "ieee33" and state["n_ticks"] == N_TICKS
    assert 0 <= state["tick"] < N_TICKS and state["bus"] == list(range(1, 34))
    assert len(state["voltage_pu"]) == 33 and all(0.9 < v < 1.1 for v in state["voltage_pu"])
    assert len(state["p_lmp_gbp_per_kwh"]) == 33 and state["solver_status"]
    # The QoS docs/ros.md states: reliable, transient_local (the DSO's day of history).
    # (the publisher's node name arrives with discovery too: CI once read _NODE_NAME_UNKNOWN_)
    info = ros2.until(
        lambda out: "Node name: dso_node" in out,
        "topic",
        "info",
        "-v",
        "/dso/grid_state",
        *DISCOVERY,
    )
    publisher = info.split("Endpoint type: PUBLISHER", 1)[1].split("Node name:", 1)[0]
    assert "Node name: dso_node" in info and "Publisher count: 1" in info
    assert "Reliability: RELIABLE" in publisher and "Durability: TRANSIENT_LOCAL" in publisher


def test_parameters_fixed_at_start_are_read_only(ros2: Ros2) -> None:
    get = ("param", "get", "/dso_node", "n_ticks", *DISCOVERY)
    assert f"Integer value is: {N_TICKS}" in ros2(*get)
    refused = ros2("param", "set", "/dso_node", "n_ticks", "5", *DISCOVERY)
    assert "Setting parameter failed: Trying to set a read-only parameter: n_ticks" in refused
    assert f"Integer value is: {N_TICKS}" in ros2(*get)  # unchanged
    described = ros2("param", "describe", "/dso_node", "n_ticks", *DISCOVERY)
    assert "Read only: true" in described and "Max value: 96" in described


def _load_policy(ros2: Ros2, path: str) -> tuple[int, str]:
    """scripts/load-policy (the operator's signed request) for ev_host_home: exit, output."""
    cmd = [sys.executable, "-m", "tsodso_bringup.load_policy", "--host", "ev_host_home"]
    cmd += ["--keystore", str(ros2.keystore), path]
    done = subprocess.run(cmd, env=ros2.env, capture_output=True, text=True, timeout=60)
    return done.returncode, done.stdout + done.stderr


def test_policy_swap_and_refusal_through_load_policy(ros2: Ros2, tmp_path: Path) -> None:
    srv = ("service", "call", "/ev_host_home/load_policy", "tsodso_msgs/srv/LoadPolicy")
    unsigned = ros2(*srv, f"{{path: '{SHIPPED}'}}")  # run.security: signed refuses it
    assert _response(unsigned, "success") == "False", unsigned
    assert "only 'operator' may swap" in _response(unsigned, "message")
    old_sha = _response(unsigned, "policy_sha256")  # the rule still live
    outside = tmp_path / SHIPPED
    shutil.copyfile(REPO / "policies" / SHIPPED, outside)
    code, refused = _load_policy(ros2, str(outside))
    assert code == 1 and "outside the policy directory" in refused, refused
    code, swapped = _load_policy(ros2, SHIPPED)
    assert code == 0, swapped
    live_at = int(re.search(r"goes live at tick (\d+)", swapped).group(1))
    new_sha = re.search(r"live policy ([0-9a-f]{12})", swapped).group(1)
    assert not old_sha.startswith(new_sha)
    # The next dispatch of that host from the announced tick carries the new hash.
    dispatch = ros2(
        "topic",
        "echo",
        "/ev/dispatch",
        "--once",
        "--filter",
        f"m.host == 'ev_host_home' and m.tick >= {live_at}",
        *DISCOVERY,
        timeout_s=90.0,
    )
    msg = yaml.safe_load(dispatch.split("\n---")[0])
    assert msg["host"] == "ev_host_home" and msg["policy_sha256"].startswith(new_sha), dispatch


def test_contingency_service_and_interfaces(ros2: Ros2) -> None:
    out = ros2(
        "service",
        "call",
        "/tso/simulate_contingency",
        "tsodso_msgs/srv/SimulateContingency",
        "{period: 0, ev_delivery_fraction: 1.0}",
    )
    assert _response(out, "success") == "True", out[:2000]
    nadir, limit = float(_response(out, "nadir_hz")), float(_response(out, "nadir_limit_hz"))
    assert 45.0 < nadir < 50.0 and nadir >= limit - 1e-3  # the schedule is frequency-secure
    shown = ros2("interface", "show", "tsodso_msgs/srv/LoadPolicy")
    assert "string path" in shown and "bool success" in shown and "string policy_sha256" in shown
