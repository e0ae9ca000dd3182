"""Edge deployment: EV hosts on other machines of the DDS domain, as network namespaces.

Real nodes, real DDS (rmw_fastrtps_cpp), real links (veth pairs): the DSO side runs in a core
namespace with every host in ``run.external_hosts``; each EV host runs alone
(``scripts/launch.py --host``) in a namespace of its own, with its own run folder, as on
another machine. Checked:
- the two-stage day (TSO and DSO in the core namespace) equals the same day on localhost
  (ticks.csv and ev.csv, every column: both hold simulated time only, no wall-clock column),
  with every tick dispatched by every host, over multicast discovery (a LAN) and over a static
  peer list behind a router that forwards no multicast (the test first shows it does not);
- meanwhile a stray participant on a third machine publishes dispatches from an unexpected host
  and under an expected host's name with EVs of another group, and a /tso/day_ahead for
  another day: rejected and counted (summary.json), never settled (the day stays identical),
  the schedule ignored with a warning by the DSO and both hosts;
- a host's link cut mid-day: the DSO goes on at its deadline with that host missing; the host
  rejoins after the link is back, no tick settled twice, its records match what the DSO settled,
  the missed ticks marked (``dispatch_settled`` 0, idle, energies unchanged);
- a host's link cut during training through the graph: its agents count as skipped in that
  iteration, and after the link heals it reports (and trains) with the current θ again.
Every namespace is deleted at the end, also when a test fails (netns.Topology).
"""

from __future__ import annotations

import csv
import json
import re
import sys
import time
from pathlib import Path

import netns
import numpy as np
import pandas as pd
import pytest
from edge_runs import (
    HOSTS,
    REPO,
    SCENARIO,
    SHORT_DAY,
    EdgeRun,
    Proc,
    env_for,
    launch_argv,
    missing_ticks,
    read_ev,
    read_ticks,
    tick_walls,
)

pytestmark = [pytest.mark.graph, pytest.mark.full]
STRAY = Path(__file__).with_name("stray.py")
# The whole two-stage graph: the TSO (beside the DSO) schedules the day, the DSO buys at its LMP.
WITH_TSO = ("--set", "tso.enabled=true", "--set", "dso.substation_price.source=tso")
MC_PROBE = """
import socket, struct, sys, time
group, port = "239.255.0.1", 7399
if sys.argv[1] == "recv":
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("", port))
    mreq = struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton(sys.argv[2]))
    s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
    s.settimeout(3.0)
    try:
        s.recv(64)
        print("received")
    except OSError:
        print("nothing")
else:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(sys.argv[2]))
    for _ in range(10):
        s.sendto(b"probe", (group, port))
        time.sleep(0.1)
"""


def _multicast_crosses(topo: netns.Topology) -> bool:
    """Does a UDP datagram to 239.255.0.1 from host 0 reach the core namespace?"""
    recv = [sys.executable, "-c", MC_PROBE, "recv", topo.core_ip]
    send = [sys.executable, "-c", MC_PROBE, "send", topo.host_ip(0)]
    import subprocess

    r = subprocess.Popen(topo.wrap(topo.core, recv), stdout=subprocess.PIPE, text=True)
    time.sleep(0.3)
    subprocess.run(topo.wrap(topo.host(0), send), check=True, timeout=20)
    return r.communicate(timeout=20)[0].strip() == "received"


_reference: dict[str, Path] = {}


@pytest.fixture(scope="module")
def tso_cache(tmp_path_factory) -> Path:
    """One day-ahead cache for the module: the TSO solves the short day once."""
    return tmp_path_factory.mktemp("day_ahead_cache")


def _localhost_day(tmp_path: Path, n_ticks: int) -> Path:
    """The same short day with every node on localhost (the launcher starts the hosts)."""
    key = str(n_ticks)
    if key not in _reference:
        env = env_for({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
        args = ("--ticks", str(n_ticks), *SHORT_DAY, *WITH_TSO)
        argv = launch_argv(*args, out_dir=tmp_path / "local")
        p = Proc(argv, env, tmp_path / "local.log")
        try:
            assert p.wait(240) == 0, p.output[-4000:]
        finally:
            p.stop()
        _reference[key] = Path(p.last_line())
    return _reference[key]


def _groups(n_ticks: int) -> dict[str, list[str]]:
    from tsodso_core.fleet import fleet_from_scenario
    from tsodso_core.scenario import load_scenario, parse_override

    over = dict(parse_override(a) for a in SHORT_DAY[1::2])
    fleet = fleet_from_scenario(load_scenario(SCENARIO, {**over, "n_ticks": n_ticks}))
    return {
        f"ev_host_{s}": [fleet.agent_ids[i] for i in fleet.station_indices(s)]
        for s in ("home", "office")
    } | {"bus_office": [str(int(fleet.bus[fleet.station_indices("office")[0]]))]}


@pytest.mark.parametrize("discovery", ["multicast", "static_peers"])
def test_hosts_in_namespaces_run_the_localhost_day_and_strays_are_rejected(
    discovery: str, ros_domain: int, topology_of, tmp_path: Path, tso_cache: Path, monkeypatch
) -> None:
    monkeypatch.setenv("TSODSO_CACHE_DIR", str(tso_cache))
    n_ticks = 6
    reference = _localhost_day(tmp_path, n_ticks)
    multicast = discovery == "multicast"
    topo = topology_of(3, multicast=multicast)  # hosts 0, 1: EV hosts; host 2: the stray
    if multicast:
        env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}  # from the environment
        extra: tuple[str, ...] = ()
    else:
        assert not _multicast_crosses(topo), "the routed layout should carry no multicast"
        env = None  # from the scenario: run.discovery (no discovery variable in the env)
        peers = ",".join(topo.peers())
        extra = ("--set", "run.discovery.range=localhost")
        extra += ("--set", f"run.discovery.static_peers=[{peers}]")
    stray_env = env_for(
        env
        or {
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "ROS_STATIC_PEERS": ";".join(topo.peers()),
        }
    )
    groups = _groups(n_ticks)
    stray_argv = [sys.executable, "-u", str(STRAY), "--day", "2016-12-07"]
    stray_argv += ["--other-day", "2016-12-08", "--impersonate", "ev_host_home"]
    stray_argv += ["--foreign-evs", ",".join(groups["ev_host_office"])]
    stray_argv += ["--foreign-bus", groups["bus_office"][0]]
    stray = Proc(topo.wrap(topo.host(2), stray_argv), stray_env, tmp_path / "stray.log")
    # Paced at 1 s a tick: a lockstep day is over some 0.2 s after the hosts are ready, which
    # under load can be sooner than a host discovers the stray (its other day then never seen).
    # Every host's dispatch arrives within the DSO's deadline, so the day is still the lockstep
    # localhost day, bit for bit.
    pacing = ("--pacing", "realtime", "--rtf", "900")
    args = ("--ticks", str(n_ticks), *SHORT_DAY, *WITH_TSO, *pacing, *extra)
    run = EdgeRun(
        topo, args, tmp_path / discovery, env, core_args=("--verbose",), start_hosts=False
    )
    try:
        # The hosts only once the stray and the DSO see each other: the day would not wait for
        # a late stray.
        deadline = time.monotonic() + 120
        while "matched the DSO" not in stray.output and time.monotonic() < deadline:
            assert run.core.proc.poll() is None and stray.proc.poll() is None, stray.output
            time.sleep(0.1)
        assert "matched the DSO" in stray.output, "the stray never saw the DSO:\n" + run.report()
        run.start_hosts()
        assert run.wait(240), "the edge run did not finish in 240 s:\n" + run.report()
    finally:
        run.stop()
        stray.stop()
    assert run.core.proc.returncode == 0, run.report()
    assert all(h.proc.returncode == 0 for h in run.hosts), run.report()
    dso_log = run.core.output
    if not multicast:
        assert "ROS_STATIC_PEERS=" in dso_log and "(from run.discovery)" in dso_log
    # Every tick dispatched by every host, and the day is the localhost day, bit for bit.
    assert sorted(tick_walls(dso_log)) == list(range(n_ticks))
    for host in HOSTS:
        assert missing_ticks(dso_log, host) == [], run.report()
    pd.testing.assert_frame_equal(read_ticks(run.run_dir()), read_ticks(reference))
    edge_ev, local_ev = read_ev(run.host_dirs()), read_ev([reference])
    assert len(edge_ev) == 8 * n_ticks and (edge_ev["dispatch_settled"] == 1).all()
    pd.testing.assert_frame_equal(edge_ev, local_ev)
    # The stray: rejected and counted, by host and cause; its schedule ignored, with warnings.
    sent = json.loads(stray.last_line())
    assert sent["unexpected_host"] >= 1 and sent["foreign_evs"] >= 1, stray.output
    rejected = json.loads((run.run_dir() / "summary.json").read_text())["dispatch_rejected"]
    counts = {(r["host"], r["cause"]): r["count"] for r in rejected["by_host"]}
    from dso_node.dispatch_gate import FOREIGN_EVS, UNEXPECTED_HOST

    assert 1 <= counts.get(("stray_host", UNEXPECTED_HOST), 0) <= sent["unexpected_host"]
    assert 1 <= counts.get(("ev_host_home", FOREIGN_EVS), 0) <= sent["foreign_evs"]
    assert rejected["n_rejected"] == sum(counts.values())
    # ... and in the DSO's GridState: every tick settled both hosts, the count only grows.
    states = {int(t): v for t, v in sent["grid_states"].items()}
    assert sorted(states) == list(range(n_ticks)), stray.output
    assert all(v["settled_hosts"] == sorted(HOSTS) for v in states.values())
    seen = [states[t]["n_dispatch_rejected"] for t in range(n_ticks)]
    assert seen == sorted(seen) and 2 <= seen[-1] <= rejected["n_rejected"]
    assert "rejected /ev/dispatch from host 'stray_host'" in dso_log
    for proc in (run.core, *run.hosts):
        assert "ignored a /tso/day_ahead for 2016-12-08" in proc.output, proc.output[-3000:]
        assert "runs 2016-12-07" in proc.output  # the DSO and both hosts: another day
    # The TSO's schedule crossed the namespaces: both hosts and the DSO ran on it.
    assert "received the TSO day-ahead schedule for 2016-12-07" in dso_log


def test_a_host_whose_link_goes_down_and_up_rejoins_consistently(
    ros_domain: int, topology_of, tmp_path: Path
) -> None:
    n_ticks, cut = 24, 1  # host 1 of HOSTS: the home station (its EVs charge at night)
    topo = topology_of(2)
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    args = ("--ticks", str(n_ticks), *SHORT_DAY, "--pacing", "realtime", "--rtf", "900")
    args += ("--set", "run.dispatch_deadline_s=0.4")
    run = EdgeRun(topo, args, tmp_path / "link", env, core_args=("--verbose",))
    host = HOSTS[cut]
    try:
        deadline = time.monotonic() + 180
        while len(tick_walls(run.core.output)) < 5 and time.monotonic() < deadline:
            assert run.core.proc.poll() is None, run.report()
            time.sleep(0.1)
        topo.set_link(cut, up=False)
        while len(missing_ticks(run.core.output, host)) < 3 and time.monotonic() < deadline:
            time.sleep(0.1)
        topo.set_link(cut, up=True)
        assert run.wait(180), "the edge run did not finish:\n" + run.report()
    finally:
        topo.set_link(cut, up=True)
        run.stop()
    assert run.core.proc.returncode == 0, run.report()
    assert all(h.proc.returncode == 0 for h in run.hosts), run.report()
    dso_log = run.core.output
    # The DSO went on at its deadline: one run of ticks without the host, over before the end.
    missed = missing_ticks(dso_log, host)
    assert len(missed) >= 3 and missed == list(range(missed[0], missed[-1] + 1)), run.report()
    assert missed[-1] < n_ticks - 1 and missing_ticks(dso_log, HOSTS[1 - cut]) == []
    # The host: every tick settled exactly once, the missed ones marked and idle.
    ev = read_ev([run.host_dirs()[cut]])
    per_tick = ev.groupby("tick")["ev_id"].agg(["count", "nunique"])
    assert list(per_tick.index) == list(range(n_ticks))
    assert (per_tick["count"] == per_tick["nunique"]).all() and per_tick["count"].nunique() == 1
    marked = sorted(ev.loc[ev["dispatch_settled"] == 0, "tick"].unique())
    assert marked == missed
    idle = ev[ev["dispatch_settled"] == 0]
    assert (idle[["p_kw", "q_kvar", "fr_kw", "reward_gbp"]] == 0).all().all()
    # Its records are what the DSO settled: the EV power at its bus, tick by tick ...
    ticks = read_ticks(run.run_dir())
    bus = int(ev["bus"].iloc[0])
    dso_p = ticks[ticks["bus"] == bus].set_index("tick")["ev_p_kw"]
    host_p = ev.groupby("tick")["p_kw"].sum()
    np.testing.assert_allclose(host_p.to_numpy(), dso_p.loc[host_p.index].to_numpy(), atol=1e-9)
    assert (dso_p.loc[missed] == 0).all()
    # ... and energies as settled: unchanged over an idle tick of a plugged-in EV.
    e = ev.pivot(index="tick", columns="ev_id", values="energy_kwh")
    plugged = ev.pivot(index="tick", columns="ev_id", values="connected").astype(bool)
    for t in missed:
        stay = plugged.loc[t] & plugged.loc[t + 1]
        np.testing.assert_allclose(e.loc[t + 1][stay], e.loc[t][stay], rtol=0, atol=1e-12)
    assert (ev.loc[ev["tick"] > missed[-1], "dispatch_settled"] == 1).all()  # back in lockstep
    # The host says when it rejoined: once, or again when its first late dispatch also missed
    # the deadline; its idle ticks add up to the DSO's run of missed ticks.
    rejoins = [
        (int(t), int(k))
        for t, k in re.findall(r"rejoined at tick (\d+): (\d+) ticks idle", run.hosts[cut].output)
    ]
    assert rejoins and rejoins[-1][0] == missed[-1] + 1, run.hosts[cut].output[-3000:]
    assert sum(k for _, k in rejoins) == len(missed), rejoins


def _metrics(folder: Path) -> list[dict[str, str]]:
    path = next(folder.glob("core/*/metrics.csv"), None) if folder.exists() else None
    if path is None:
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def test_a_host_cut_off_during_training_is_skipped_then_trains_on(
    ros_domain: int, topology_of, tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.setenv("TSODSO_CACHE_DIR", str(tmp_path / "cache"))
    topo = topology_of(2)
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    scenario = str(REPO / "config" / "scenarios" / "ieee33_train.yaml")
    args = ("--mode", "train", "--iterations", "8", "--set", "n_ticks=16")
    args += ("--set", "ev.n_ev=8", "--set", "train.days=[2016-03-02, 2016-06-07]")
    args += ("--set", "run.dispatch_deadline_s=0.3", "--set", "train.upload_deadline_s=4.0")
    cut = 1  # the home host
    run = EdgeRun(topo, args, tmp_path / "train", env, scenario=Path(scenario))
    folder = tmp_path / "train"
    try:
        deadline = time.monotonic() + 360
        while len(_metrics(folder)) < 2 and time.monotonic() < deadline:
            assert run.core.proc.poll() is None, run.report()
            time.sleep(0.1)
        cut_after = len(_metrics(folder))
        topo.set_link(cut, up=False)
        while len(_metrics(folder)) < cut_after + 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        healed_after = len(_metrics(folder))
        topo.set_link(cut, up=True)
        assert run.core.wait(max(deadline - time.monotonic(), 1)) == 0, run.report()
    finally:
        topo.set_link(cut, up=True)
        run.stop()
    from tsodso_core.fleet import fleet_from_scenario
    from tsodso_core.scenario import load_scenario

    fleet = fleet_from_scenario(load_scenario(run.run_dir() / "config.yaml"))
    home = {fleet.agent_ids[i] for i in fleet.station_indices("home")}
    rows = _metrics(folder)
    assert [int(r["iteration"]) for r in rows] == list(range(8))
    assert all(int(r["hosts_reported"]) == 2 for r in rows[: cut_after - 1]), rows
    partitioned = [r for r in rows if int(r["hosts_reported"]) == 1]
    assert partitioned, "no iteration without the cut host's report"
    for r in partitioned:
        assert int(r["skipped"]) >= len(home)  # the home host's agents, and maybe others
        assert not home & set(r["uploaded_agents"].split())
    later = rows[healed_after + 1 :]
    assert later, "the run ended before the healed host could report again"
    # The trainer takes a report only for its current iteration: the healed host acts with,
    # and reports on, the current θ.
    assert all(int(r["hosts_reported"]) == 2 for r in later), later
    # ... and its uploads are accepted again (only those of the current iteration are): the
    # staleness bound forces its agents, skipped while it was cut off, to upload.
    assert any(home & set(r["uploaded_agents"].split()) for r in later), later
