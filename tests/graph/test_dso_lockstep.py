"""The DSO's lockstep with EV hosts and its TSO price source, against test-side peers over DDS.

The test process plays the TSO (a latched /tso/day_ahead) and one external EV host that answers
/clock with an /ev/dispatch for ticks 0-2 and then goes silent, as a crashed host would. Neither
signs (run.security: off here; signatures are tests/graph/test_signed_graph.py's).
"""

from __future__ import annotations

import calendar
import csv

import numpy as np
import pytest
from graphutil import REPO, wait_until

pytestmark = [pytest.mark.graph, pytest.mark.full]
SCENARIO = REPO / "config" / "scenarios" / "ieee33_dso_only.yaml"
DAY_START_S = calendar.timegm((2016, 12, 7, 0, 0, 0))
LMP = 40.0 + 0.5 * np.arange(96)[:, None] + np.arange(6)[None, :]  # GBP/MWh [period x bus]


@pytest.fixture
def peers(ros_domain: int):
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from tsodso_msgs.msg import DayAheadSchedule, EvDispatch, GridState

    rclpy.init()
    node = rclpy.create_node("lockstep_peers")
    reliable = QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
    )
    latched = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    sched = DayAheadSchedule(
        scenario="test",
        day="2016-12-07",
        period_s=900.0,
        n_periods=96,
        bus_names=[str(b) for b in range(1, 7)],
        dso_bus_index=3,
    )
    sched.lmp_gbp_per_mwh = LMP.ravel()
    node.create_publisher(DayAheadSchedule, "/tso/day_ahead", latched).publish(sched)

    def on_clock(msg: Clock) -> None:
        tick = (msg.clock.sec - DAY_START_S) // 900
        if tick <= 2:
            dispatch_pub.publish(
                EvDispatch(
                    tick=tick,
                    host="fake_host",
                    policy_sha256="none",
                    ev_id=["ev1", "ev2"],
                    bus=[13, 13],
                    connected=[True, True],
                    p_kw=[30.0, 20.0],
                    q_kvar=[5.0, 0.0],
                    fr_kw=[0.0, 0.0],
                    fr_scheduled_kw=[0.0, 0.0],
                    energy_kwh=[20.0, 30.0],
                )
            )

    states: list = []
    node.create_subscription(Clock, "/clock", on_clock, reliable)
    node.create_subscription(GridState, "/dso/grid_state", states.append, reliable)
    # Announced last, as a real host does: the DSO starts once it sees this publisher.
    dispatch_pub = node.create_publisher(EvDispatch, "/ev/dispatch", reliable)
    yield node, states
    node.destroy_node()
    rclpy.try_shutdown()


def test_lockstep_with_a_host_that_dies_and_tso_prices(launch, peers) -> None:
    import rclpy

    node, states = peers
    run = launch(
        str(SCENARIO),
        "--ticks",
        "5",
        "--set",
        "dso.substation_price.source=tso",
        "--set",
        "run.external_hosts=[fake_host]",
        "--set",
        "run.dispatch_deadline_s=1.0",
        "--set",
        "run.wait_for_subscribers=1",
        "--set",
        "run.security=off",  # the test's TSO and host sign nothing (tests/graph/test_signed_graph)
    )
    assert wait_until(
        lambda: len(states) >= 5 or run.proc.poll() is not None,
        120,
        lambda: rclpy.spin_once(node, timeout_sec=0.05),
    ), run.output
    # The run may end just before this peer has taken the last state off the wire.
    wait_until(lambda: len(states) >= 5, 5, lambda: rclpy.spin_once(node, timeout_sec=0.05))
    assert run.wait(60) == 0, run.output
    assert [s.tick for s in states] == [0, 1, 2, 3, 4]
    for s in states:
        assert s.substation_price_gbp_per_kwh == pytest.approx(LMP[s.tick, 3] / 1000.0)
        assert s.p_lmp_gbp_per_kwh[0] == pytest.approx(LMP[s.tick, 3] / 1000.0, rel=1e-3)
    assert [s.n_ev_missing for s in states] == [0, 0, 0, 1, 1]
    assert "no dispatch from host 'fake_host'" in run.output
    with (run.run_dir() / "ticks.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r["bus"] == "13"]
    assert [float(r["ev_p_kw"]) for r in rows] == [50.0, 50.0, 50.0, 0.0, 0.0]
    assert [float(r["ev_q_kvar"]) for r in rows] == [5.0, 5.0, 5.0, 0.0, 0.0]
