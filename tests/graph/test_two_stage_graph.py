"""The whole two-stage graph through the launcher: TSO → DSO → EV hosts, over DDS.

One paced run (run.security: signed, the default) exercises, in order: the DSO joining after the
TSO latched its schedule and buying at its LMP; every tick dispatched by every host; policy swaps
refused with the old policy still live: unsigned, signed with another key than the operator's,
the ``policy_path`` parameter (it carries no signature), then signed by the operator but outside
the policy directory or of the wrong observation layout; a swap of each host through a signed
``~/load_policy``, each changing the hash from the next tick with no tick missed; a host killed
mid-run, the DSO going on, and the restarted host rejoining at the current tick.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from graphutil import REPO, processes_mentioning, wait_until

pytestmark = [pytest.mark.graph, pytest.mark.fast]  # the fast tier's live two-stage day
SCENARIO = REPO / "config" / "scenarios" / "ieee33_test_day.yaml"
N_TICKS = 48  # room for a restarted host to rejoin on a slow, loaded machine


def _policies(folder: Path) -> tuple[Path, Path]:
    """A valid checkpoint (randomly initialised, of the grid layout: the hosts observe the
    voltages of /dso/grid_state) and one whose layout asks for a feature no host can build: the
    realised departure, which a host cannot know."""
    from ev_agents.checkpoint import save_policy
    from ev_agents.network import ActorCritic
    from ev_agents.observation import OBSERVATIONS, PAPER_OBS_LAYOUT

    folder.mkdir()
    good, bad = folder / "random_init.pt", folder / "future_layout.pt"
    meta = {"scenario": "test", "training_command": "none: random initialisation (test)"}
    save_policy(good, ActorCritic(obs_layout=OBSERVATIONS["grid"], seed=3), meta)
    future = (*PAPER_OBS_LAYOUT, "realised_departure_h")
    save_policy(bad, ActorCritic(obs_layout=future, seed=3), meta)
    return good, bad


class Peer:
    def __init__(self) -> None:
        import rclpy
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from tsodso_msgs.msg import DayAheadSchedule, EvDispatch, GridState

        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node("two_stage_test_peer")
        reliable = QoSProfile(
            depth=200, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
        )
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.states: list = []
        self.dispatch: list = []
        self.schedule: list = []
        # The DSO keeps its day of states (transient_local): a peer discovered after tick 0 still
        # gets it (CI once saw ticks 1-47 only with a volatile subscription).
        history = QoSProfile(
            depth=200,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.node.create_subscription(GridState, "/dso/grid_state", self.states.append, history)
        self.node.create_subscription(EvDispatch, "/ev/dispatch", self.dispatch.append, reliable)
        self.node.create_subscription(
            DayAheadSchedule, "/tso/day_ahead", self.schedule.append, latched
        )

    def spin(self) -> None:
        self.rclpy.spin_once(self.node, timeout_sec=0.05)

    def tick(self) -> int:
        return self.states[-1].tick if self.states else -1

    def call(self, srv_type, name: str, request, timeout_s: float = 20.0):
        client = self.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout_s), f"{name} not available"
        future = client.call_async(request)
        deadline = time.monotonic() + timeout_s
        while not future.done() and time.monotonic() < deadline:
            self.spin()
        assert future.done(), f"{name} did not answer"
        self.node.destroy_client(client)
        return future.result()

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()


@pytest.fixture
def peer(ros_domain: int):
    p = Peer()
    yield p
    p.close()


def _signed(keystore: Path, host: str, path: str, party: str = "operator"):
    """A ~/load_policy request signed by ``party``'s key of the run's keystore."""
    from tsodso_bringup.load_policy import signed_request
    from tsodso_core.signing import Signer

    return signed_request(Signer.from_keystore(keystore, party), host, path, time.time_ns())


def _hashes(dispatch: list, host: str) -> dict[int, str]:
    return {int(m.tick): m.policy_sha256 for m in dispatch if m.host == host}


def test_two_stage_day_with_policy_swaps_and_a_host_restart(
    launch, peer: Peer, tmp_path: Path
) -> None:
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    from tsodso_msgs.srv import LoadPolicy

    good, bad = _policies(tmp_path / "policies")
    outside = tmp_path / "elsewhere.pt"
    outside.write_bytes(good.read_bytes())
    run = launch(
        str(SCENARIO),
        "--ticks",
        str(N_TICKS),
        "--pacing",
        "realtime",
        "--rtf",
        "900",
        "--set",
        "ev.n_ev=24",
        "--set",
        "ev.fleet.cohort_size=250",  # the TSO sees the default 6,000 vehicles
        "--set",
        "tso.time_limit_s=60",
        "--set",
        "tso.mip_gap=0.05",
        "--set",
        f"ev.policy_dir={tmp_path / 'policies'}",
        "--set",
        "ev.policy=rule:price_following",  # the day starts on a rule, then swaps to files
        "--set",
        "run.dispatch_deadline_s=0.4",
        "--set",
        "run.wait_for_subscribers=3",  # the two hosts and this test
    )
    restarted = None
    try:
        assert wait_until(
            lambda: peer.tick() >= 2 or run.proc.poll() is not None, 240, peer.spin
        ), run.output
        if run.proc.poll() is not None:
            run.wait(10)
            pytest.fail(f"the launcher ended early:\n{run.output}")
        # Stage 1's verification service: nadir and RoCoF of a period's schedule.
        from tsodso_msgs.srv import SimulateContingency

        peer.spin()
        [sched] = peer.schedule[-1:]
        limit = sched.f0_hz - sched.max_deviation_hz
        period = int(np.argmax(np.asarray(sched.ev_reserve_mw)))
        full = peer.call(
            SimulateContingency,
            "/tso/simulate_contingency",
            SimulateContingency.Request(period=period, ev_delivery_fraction=1.0),
        )
        half = peer.call(
            SimulateContingency,
            "/tso/simulate_contingency",
            SimulateContingency.Request(period=period, ev_delivery_fraction=0.5),
        )
        assert full.success and half.success, (full.message, half.message)
        assert full.nadir_hz >= limit - 1e-3 and full.rocof_hz_per_s <= sched.rocof_limit_hz_per_s
        assert half.nadir_hz < full.nadir_hz and len(full.time_s) == len(full.frequency_hz) > 100
        assert full.nadir_limit_hz == pytest.approx(limit)
        keys = run.run_dir_guess() / "keys"
        old_sha = _hashes(peer.dispatch, "ev_host_home")[0]
        # Refused, whatever the file: unsigned; signed by a host's key claiming the operator;
        # a replay of a request obeyed by another host; the parameter.
        forged = _signed(keys, "ev_host_home", good.name, party="ev_host_office")
        forged.signer = "operator"
        other_host = _signed(keys, "ev_host_office", good.name)
        for request, why in (
            (LoadPolicy.Request(path=good.name), "only 'operator'"),
            (forged, "signed with another key"),
            (other_host, "payload does not match"),
        ):
            reply = peer.call(LoadPolicy, "/ev_host_home/load_policy", request)
            assert not reply.success and why in reply.message, reply.message
            assert reply.policy_sha256 == old_sha  # the old policy is still the live one
        param = Parameter(
            name="policy_path",
            value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=good.name),
        )
        result = peer.call(
            SetParameters,
            "/ev_host_office/set_parameters",
            SetParameters.Request(parameters=[param]),
        )
        assert not result.results[0].successful and "signature" in result.results[0].reason
        # Signed, but refused: outside the policy directory, a feature no host can build.
        for path, why in ((outside, "outside the policy directory"), (bad, "layout")):
            reply = peer.call(
                LoadPolicy, "/ev_host_home/load_policy", _signed(keys, "ev_host_home", str(path))
            )
            assert not reply.success and why in reply.message, reply.message
        assert reply.policy_sha256 == old_sha  # the old policy is still the live one
        # Swap through the service, signed by the operator ...
        reply = peer.call(
            LoadPolicy, "/ev_host_home/load_policy", _signed(keys, "ev_host_home", good.name)
        )
        assert reply.success, reply.message
        swapped_at = peer.tick()
        live_at = int(reply.message.rsplit("goes live at tick ", 1)[1])
        new_sha = reply.policy_sha256
        assert new_sha != old_sha
        from rcl_interfaces.srv import GetParameters

        got = peer.call(
            GetParameters,
            "/ev_host_home/get_parameters",
            GetParameters.Request(names=["policy_path"]),
        )
        assert got.values[0].string_value == good.name  # the parameter follows the service
        # ... and the other host, its parameter following.
        reply = peer.call(
            LoadPolicy, "/ev_host_office/load_policy", _signed(keys, "ev_host_office", good.name)
        )
        assert reply.success, reply.message
        param_at = peer.tick()
        # Kill the office host (its whole process group) and check the DSO goes on.
        assert wait_until(lambda: peer.tick() >= param_at + 3, 60, peer.spin)
        params_file = run.run_dir_guess() / "params" / "ev_host_office.params.yaml"
        [pid] = processes_mentioning("__node:=ev_host_office", str(run.out_dir))
        os.killpg(os.getpgid(pid), signal.SIGKILL)
        killed_at = peer.tick()
        assert wait_until(lambda: peer.tick() >= killed_at + 3, 60, peer.spin)
        assert peer.states[-1].n_ev_missing >= 1
        restarted = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "ev_agents.node",
                "--ros-args",
                "-r",
                "__node:=ev_host_office",
                "--params-file",
                str(params_file),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        assert run.wait(240) == 0, run.output
    finally:
        if restarted is not None and restarted.poll() is None:
            os.killpg(restarted.pid, signal.SIGINT)
            try:
                restarted.wait(20)
            except subprocess.TimeoutExpired:  # never leave a host running after the test
                os.killpg(restarted.pid, signal.SIGKILL)
                restarted.wait(5)
    end = time.monotonic() + 2
    while time.monotonic() < end:
        peer.spin()

    # Stage 1 → stage 2: the DSO bought at the latched schedule's LMP of its bus.
    lmp = np.asarray(sched.lmp_gbp_per_mwh).reshape(-1, len(sched.bus_names))
    assert [s.tick for s in peer.states] == list(range(N_TICKS))
    for s in peer.states:
        assert s.substation_price_gbp_per_kwh == pytest.approx(
            lmp[s.tick, sched.dso_bus_index] / 1000.0
        )
    home = _hashes(peer.dispatch, "ev_host_home")
    office = _hashes(peer.dispatch, "ev_host_office")
    # The home host dispatched every tick; its hash changed once, right after the swap.
    assert sorted(home) == list(range(N_TICKS))
    switch = min(t for t, h in home.items() if h == new_sha)
    assert all(h == old_sha for t, h in home.items() if t < switch)
    assert all(h == new_sha for t, h in home.items() if t >= switch)
    assert switch == live_at >= swapped_at  # the tick the host announced, the next it ran
    # The office host swapped by the service, died, and came back for the last ticks.
    office_switch = min(t for t, h in office.items() if h == new_sha)
    assert param_at <= office_switch <= param_at + 3  # from the next tick it ran (peer may lag)
    # ... and the restarted host resumed with the policy that was live when it died.
    assert all(h == (new_sha if t >= office_switch else old_sha) for t, h in office.items())
    # The DSO's view of the outage: one host missing, over one run of ticks after the kill,
    # over before the end. (The test's own subscriber may miss a restarted host's first
    # messages while it discovers the new process, so the outage is read from the DSO.)
    outage = [s.tick for s in peer.states if s.n_ev_missing]
    assert outage and all(s.n_ev_missing in (0, 1) for s in peer.states)
    assert outage == list(range(outage[0], outage[-1] + 1))
    assert outage[0] >= killed_at - 1 and outage[-1] < N_TICKS - 1
    assert all(t in office for t in range(outage[0]))  # it dispatched every tick until killed
    assert max(office) == N_TICKS - 1
    assert "rejoined at tick" in restarted.stdout.read()
    # The run folder: day_ahead.json, ev.csv rows for every dispatched tick, the report.
    run_dir = run.run_dir()
    day = json.loads((run_dir / "day_ahead.json").read_text())
    assert len(day["periods"]) == N_TICKS and len(day["ev_agent_ids"]) == 24  # the horizon
    ev = pd.read_csv(run_dir / "ev.csv")
    assert set(ev["ev_id"]) == set(day["ev_agent_ids"]) and len(ev["ev_id"].unique()) == 24
    assert (ev.groupby("tick")["ev_id"].count() <= 24).all()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["dso"]["n_ticks"] == N_TICKS and "revenue" in summary["ev"]
    for name in ("tso_prices", "tso_commitment", "ev_schedule", "f_v_profile"):
        assert (run_dir / "figures" / f"{name}.png").stat().st_size > 10_000
    # One fleet draw: the environment draws, from the run's resolved scenario, exactly the fleet
    # the TSO scheduled and the hosts ran (ids, stations, buses, limits, plug-in pattern).
    from tso_node.schedules import DayAheadProvider
    from tsodso_core.scenario import load_scenario
    from tsodso_env.env import TsoDsoEvEnv

    resolved = load_scenario(run_dir / "config.yaml")
    env = TsoDsoEvEnv(
        resolved,
        split="test",
        days=[resolved["day"]],
        provider=DayAheadProvider.from_scenario(resolved, cache_dir=tmp_path / "cache"),
    )
    fleet = env.core.fleet
    assert list(fleet.agent_ids) == list(day["ev_agent_ids"])
    first = ev.sort_values("tick").groupby("ev_id").first()
    idx = [fleet.agent_ids.index(a) for a in first.index]
    lim = fleet.limits
    for col, values in (
        ("e_min_kwh", lim.e_min_kwh),
        ("e_max_kwh", lim.e_max_kwh),
        ("p_max_kw", lim.p_max_kw),
        ("s_max_kva", lim.s_max_kva),
        ("bus", np.asarray(fleet.bus)),
    ):
        np.testing.assert_allclose(first[col].to_numpy(), np.asarray(values)[idx], rtol=1e-12)
    plan = fleet.day(resolved["day"])
    for ev_id, rows in ev.groupby("ev_id"):
        i = fleet.agent_ids.index(ev_id)
        ticks = rows["tick"].to_numpy()
        np.testing.assert_array_equal(rows["connected"].to_numpy(), plan.connected[ticks, i])
