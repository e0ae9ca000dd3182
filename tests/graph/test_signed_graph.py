"""Signed hosts (run.security: signed) against a participant that speaks in a host's name.

Real nodes, real DDS. Across network namespaces as in the edge tests (the DSO side in the core
namespace, each EV host alone in its own with a keystore holding only its own private key, and a
rogue on a third machine), the rogue copies ``ev_host_home``'s name, EV ids and buses from its
dispatches and publishes first for the next tick: signed with its own key, implausible, unsigned,
the host's signature on another payload, and replays of dispatches the host validly signed, for
an earlier tick of this run and in an earlier run. Every one is rejected and counted by cause,
and the day's ``ticks.csv`` and ``ev.csv`` are bit-identical to the same day without the rogue.
With ``run.security: off`` on localhost, the same rogue gets its forgery settled, and the host
says so and marks those ticks in ``ev.csv`` (``dispatch_settled`` -1): the host and the DSO never
disagree silently. A host whose key is missing or not the pair of its public key fails at start
with one clear error.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from edge_runs import (
    HOSTS,
    SHORT_DAY,
    EdgeRun,
    Proc,
    env_for,
    launch_argv,
    read_ev,
    read_ticks,
)

pytestmark = [pytest.mark.graph, pytest.mark.full]
ROGUE = Path(__file__).with_name("rogue.py")
N_TICKS = 6
VICTIM = "ev_host_home"
LOCAL = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
WAIT_FOR_ROGUE = (
    "--set",
    "run.wait_for_nodes=[rogue_participant]",
    "--set",
    "run.wait_for_subscribers_s=180",
)


def _day(tmp_path: Path, name: str, *extra: str) -> Path:
    """The short day on localhost (the launcher starts the hosts), recorded: its run folder."""
    args = ("--ticks", str(N_TICKS), *SHORT_DAY, *extra)
    p = Proc(launch_argv(*args, out_dir=tmp_path / name), env_for(LOCAL), tmp_path / f"{name}.log")
    try:
        assert p.wait(240) == 0, p.output[-4000:]
    finally:
        p.stop()
    return Path(p.last_line())


def _wait_matched(rogue: Proc, alive, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while "matched the DSO" not in rogue.output and time.monotonic() < deadline:
        assert alive() and rogue.proc.poll() is None, rogue.output
        time.sleep(0.1)
    assert "matched the DSO" in rogue.output, "the rogue never saw the DSO:\n" + rogue.output


def test_a_rogue_that_copies_a_host_is_rejected_and_the_day_is_unchanged(
    ros_domain: int, topology_of, tmp_path: Path
) -> None:
    from dso_node.dispatch_gate import OVER_LIMIT, POWER_UNPLUGGED
    from tsodso_core.signing import (
        DIGEST_MISMATCH,
        NOT_OPEN,
        OTHER_RUN,
        UNSIGNED,
        WRONG_KEY,
        init_keystore,
    )

    # An earlier run with the same keys (the edge run's keystores are split from this master):
    # its graph.mcap holds dispatches the host validly signed, for that run's nonce.
    master = tmp_path / "edge" / "keys" / "master"
    init_keystore(master, ["dso_node", "tso_node", "lapg_trainer", *HOSTS, "operator"])
    earlier = _day(tmp_path, "earlier", "--set", f"run.keystore={master}")
    reference = earlier  # the same day without the rogue (keys do not enter the results)
    topo = topology_of(3)  # hosts 0, 1: the EV hosts; host 2: the rogue
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    init_keystore(tmp_path / "rogue_keys", ["rogue"])
    argv = [sys.executable, "-u", str(ROGUE), "--impersonate", VICTIM]
    argv += ["--key", f"{tmp_path / 'rogue_keys'},rogue", "--replay", str(earlier / "graph.mcap")]
    rogue = Proc(topo.wrap(topo.host(2), argv), env_for(env), tmp_path / "rogue.log")
    args = ("--ticks", str(N_TICKS), *SHORT_DAY)
    # tick 0 waits for the rogue, which listens only once it has the victim's writer matched
    core = ("--verbose", *WAIT_FOR_ROGUE)
    run = EdgeRun(topo, args, tmp_path / "edge", env, core_args=core, start_hosts=False)
    try:
        _wait_matched(rogue, lambda: run.core.proc.poll() is None)
        run.start_hosts()
        assert run.wait(240), "the edge run did not finish in 240 s:\n" + run.report()
    finally:
        run.stop()
        rogue.stop()
    assert run.core.proc.returncode == 0, run.report()
    assert all(h.proc.returncode == 0 for h in run.hosts), run.report()
    sent = json.loads(rogue.last_line())
    assert min(sent.values()) >= 1, sent  # every kind went out at least once
    # The day is the day without the rogue, bit for bit, every tick settled with the hosts' own.
    pd.testing.assert_frame_equal(read_ticks(run.run_dir()), read_ticks(reference))
    edge_ev = read_ev(run.host_dirs())
    assert (edge_ev["dispatch_settled"] == 1).all()
    pd.testing.assert_frame_equal(edge_ev, read_ev([reference]))
    # Rejected and counted by cause (summary.json), each kind under the host's name.
    rejected = json.loads((run.run_dir() / "summary.json").read_text())["dispatch_rejected"]
    counts = {(r["host"], r["cause"]): r["count"] for r in rejected["by_host"]}
    assert counts.get((VICTIM, WRONG_KEY), 0) >= 1, counts
    assert counts.get((VICTIM, UNSIGNED), 0) >= 1, counts
    assert counts.get((VICTIM, DIGEST_MISMATCH), 0) >= 1, counts
    assert counts.get((VICTIM, OTHER_RUN), 0) >= 1, counts  # the earlier run's, replayed
    assert counts.get((VICTIM, NOT_OPEN), 0) >= 1, counts  # this run's tick t-1, replayed
    assert counts.get((VICTIM, POWER_UNPLUGGED), 0) + counts.get((VICTIM, OVER_LIMIT), 0) >= 1
    assert sum(counts.values()) == rejected["n_rejected"]
    assert all(h == VICTIM for h, _ in counts), counts  # the real hosts: nothing rejected
    assert "rejected /ev/dispatch from host 'ev_host_home'" in run.core.output


def test_without_signatures_the_forgery_is_settled_and_the_host_says_so(
    ros_domain: int, tmp_path: Path
) -> None:
    off = ("--set", "run.security=off")
    argv = [sys.executable, "-u", str(ROGUE), "--impersonate", VICTIM]
    rogue = Proc(argv, env_for(LOCAL), tmp_path / "rogue.log")
    try:
        args = ("--ticks", str(N_TICKS), *SHORT_DAY, *off, *WAIT_FOR_ROGUE)  # tick 0 waits
        run = Proc(
            launch_argv(*args, out_dir=tmp_path / "off"), env_for(LOCAL), tmp_path / "off.log"
        )
        assert run.wait(240) == 0, run.output[-4000:]
    finally:
        rogue.stop()
    sent = json.loads(rogue.last_line())
    assert sent["unsigned"] >= 1, sent
    ev = pd.read_csv(Path(run.last_line()) / "ev.csv")
    home = ev[ev["host"] == VICTIM]
    foreign = sorted(home.loc[home["dispatch_settled"] == -1, "tick"].unique())
    assert foreign, "the DSO settled the rogue's dispatch, and the host did not notice"
    assert (ev.loc[ev["host"] != VICTIM, "dispatch_settled"] == 1).all()
    assert "settled a dispatch in this host's name that is not its own" in run.output


def test_a_host_with_a_missing_or_wrong_key_fails_at_start_with_one_clear_error(
    ros_domain: int, tmp_path: Path
) -> None:
    from tsodso_core.signing import init_keystore

    keys = tmp_path / "keys"
    init_keystore(keys, ["dso_node"])
    launch = [*launch_argv("--ticks", "2", *SHORT_DAY, out_dir=tmp_path / "runs")]
    base = [*launch, "--set", f"run.keystore={keys}", "--host", HOSTS[0]]
    missing = subprocess.run(base, capture_output=True, text=True, timeout=120, check=False)
    assert missing.returncode == 2, missing.stdout + missing.stderr
    assert f"no private key of '{HOSTS[0]}'" in missing.stderr, missing.stderr
    assert missing.stderr.count("error:") == 1
    # A private key that is not the pair of the keystore's public key of that host.
    init_keystore(keys, [HOSTS[0], "other"])
    other = (keys / "private" / "other.pem").read_bytes()
    (keys / "private" / f"{HOSTS[0]}.pem").write_bytes(other)
    wrong = subprocess.run(base, capture_output=True, text=True, timeout=120, check=False)
    assert wrong.returncode == 2 and "is not the pair of" in wrong.stderr, wrong.stderr
    # The same, started as a bare node (no launcher): it exits with the same cause.
    node = [sys.executable, "-m", "ev_agents.node", "--ros-args", "-r", f"__node:={HOSTS[0]}"]
    scenario = Path(launch[3])
    node += ["-p", f"scenario:={scenario}", "-p", "stations:=office", "-p", f"keystore:={keys}"]
    bare = subprocess.run(node, capture_output=True, text=True, timeout=120, check=False)
    assert bare.returncode != 0 and "is not the pair of" in bare.stdout + bare.stderr
