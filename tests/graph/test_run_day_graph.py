"""Episode control through the graph: a DSO in train mode runs only the days asked on /dso/run_day.

A real dso_node process in train mode; the test process plays the trainer (the /dso/run_day
client) and the TSO (a /tso/solve_day_ahead service answering a schedule of the asked day, signed
with the TSO's key as run.security: signed asks), and listens to /clock and /dso/grid_state.
Before any request the DSO runs nothing; malformed and out-of-order requests are refused with
their cause and run nothing; an accepted request runs exactly that day; the final request (no
day) ends the DSO.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from graphutil import REPO, wait_until

pytestmark = [pytest.mark.graph, pytest.mark.full]
SCENARIO = REPO / "config" / "scenarios" / "ieee33_train.yaml"
N_TICKS = 3
LMP = 40.0 + 0.5 * np.arange(96)[:, None] + np.arange(6)[None, :]  # GBP/MWh [period x bus]
DSO_BUS_INDEX = 3


def _start_dso(tmp_path: Path) -> subprocess.Popen:
    params = {
        "dso_node": {
            "ros__parameters": {
                "use_sim_time": True,
                "scenario": str(SCENARIO),
                "run_dir": "",
                "n_ticks": N_TICKS,
                "train_mode": True,
                "keystore": str(tmp_path / "keys"),
            }
        }
    }
    path = tmp_path / "dso_node.params.yaml"
    path.write_text(yaml.safe_dump(params))
    cmd = [sys.executable, "-u", "-m", "dso_node.node", "--ros-args", "-r", "__node:=dso_node"]
    return subprocess.Popen(
        [*cmd, "--params-file", str(path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


@pytest.fixture
def peer(ros_domain: int, tmp_path: Path):
    """The trainer's client, the TSO's service and listeners of the DSO's streams."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from tsodso_core.signed import DAY_AHEAD, seal
    from tsodso_core.signing import Signer, init_keystore, new_run_id
    from tsodso_msgs.msg import DayAheadSchedule, GridState
    from tsodso_msgs.srv import RunDay, SolveDayAhead

    init_keystore(tmp_path / "keys", ["dso_node", "tso_node"])
    tso_key = Signer.from_keystore(tmp_path / "keys", "tso_node")
    rclpy.init()
    node = rclpy.create_node("run_day_peer")
    reliable = QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
    )
    seen: dict[str, list] = {"clock": [], "states": [], "tso_days": []}

    def solve(req, res):
        seen["tso_days"].append(req.day)
        res.success, res.message = True, "solved"
        res.schedule = DayAheadSchedule(
            scenario="test",
            day=req.day,
            period_s=900.0,
            n_periods=96,
            bus_names=[str(b) for b in range(1, 7)],
            dso_bus_index=DSO_BUS_INDEX,
        )
        res.schedule.lmp_gbp_per_mwh = LMP.ravel()
        seal(res.schedule, tso_key, DAY_AHEAD, new_run_id(), 1)
        return res

    node.create_service(SolveDayAhead, "/tso/solve_day_ahead", solve)
    node.create_subscription(Clock, "/clock", seen["clock"].append, reliable)
    node.create_subscription(GridState, "/dso/grid_state", seen["states"].append, reliable)
    client = node.create_client(RunDay, "/dso/run_day")
    yield node, client, seen
    node.destroy_node()
    rclpy.try_shutdown()


def test_train_mode_dso_runs_only_the_days_it_is_asked(peer, tmp_path: Path) -> None:
    import rclpy

    from tsodso_msgs.srv import RunDay

    node, client, seen = peer

    def spin() -> None:
        rclpy.spin_once(node, timeout_sec=0.05)

    def ask(iteration: int, n_iterations: int, day: str) -> RunDay.Response:
        req = RunDay.Request(
            iteration=iteration, n_iterations=n_iterations, day=day, policy_sha256="ab" * 32
        )
        future = client.call_async(req)
        assert wait_until(future.done, 30, spin), f"no answer to {req}"
        return future.result()

    dso = _start_dso(tmp_path)
    try:
        assert wait_until(lambda: client.service_is_ready() or dso.poll() is not None, 120, spin), (
            "the DSO never served /dso/run_day"
        )
        assert dso.poll() is None, dso.communicate()[0]
        # Asked nothing: no day, no clock, no day-ahead request (spin a while to be sure).
        wait_until(lambda: False, 3.0, spin)
        assert seen == {"clock": [], "states": [], "tso_days": []}

        # Malformed: refused with the cause, nothing runs.
        res = ask(0, 2, "2016-02-30")
        assert not res.accepted and "'2016-02-30' of iteration 0 is not an ISO date" in res.reason
        res = ask(5, 2, "2016-03-02")
        assert not res.accepted and "iteration 5 is outside 0..2" in res.reason
        wait_until(lambda: False, 1.0, spin)
        assert seen == {"clock": [], "states": [], "tso_days": []}

        # Accepted: exactly that day runs (the first request may be any k: a resumed trainer).
        res = ask(1, 2, "2016-03-02")
        assert res.accepted and res.reason == "accepted", res.reason
        assert wait_until(lambda: len(seen["states"]) >= N_TICKS, 120, spin), "no day ran"
        wait_until(lambda: False, 1.0, spin)  # nothing more comes
        states = seen["states"]
        assert [s.tick for s in states] == list(range(N_TICKS))
        assert all(s.time_iso.startswith("2016-03-02T") for s in states)
        assert seen["tso_days"] == ["2016-03-02"]
        for s in states:
            assert s.substation_price_gbp_per_kwh == pytest.approx(
                LMP[s.tick, DSO_BUS_INDEX] / 1000.0
            )

        # Out of order: the same iteration again, or one from before; nothing runs.
        res = ask(1, 2, "2016-03-02")
        assert not res.accepted and "out of order: iteration 1 after 1" in res.reason
        res = ask(0, 2, "2016-06-07")
        assert not res.accepted and "the next day this DSO runs is iteration 2's" in res.reason
        wait_until(lambda: False, 1.0, spin)
        assert len(seen["states"]) == N_TICKS and seen["tso_days"] == ["2016-03-02"]

        # The final request (iteration == n_iterations, no day) ends the DSO cleanly.
        res = ask(2, 2, "")
        assert res.accepted, res.reason
        end = time.monotonic() + 60
        while dso.poll() is None and time.monotonic() < end:
            spin()
        out = dso.communicate(timeout=30)[0]
        assert dso.returncode == 0, out
        assert "refused iteration 5: iteration 5 is outside 0..2" in out
        assert "training over after 2 iterations" in out
        assert len(seen["states"]) == N_TICKS
    finally:
        if dso.poll() is None:
            dso.kill()
            dso.wait(20)
