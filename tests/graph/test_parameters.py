"""Parameters fixed at start are read-only and ranged (tsodso_core.ros.declare_parameters).

In one process, on plain rclpy nodes: the nodes' own tables are declared as their nodes declare
them, and rclpy itself refuses a set of a read-only or out-of-range value with the reason.
"""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.graph, pytest.mark.fast]


@pytest.fixture
def make_node(ros_domain: int):
    import rclpy

    rclpy.init()
    nodes = []

    def make(name: str):
        nodes.append(rclpy.create_node(name))
        return nodes[-1]

    yield make
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown()


def _tables():
    from dso_node.node import PARAMETERS as DSO
    from ev_agents.node import LIVE_PARAMETERS
    from ev_agents.node import PARAMETERS as HOST
    from lapg_trainer.node import PARAMETERS as TRAINER
    from tso_node.node import PARAMETERS as TSO

    return {"dso_node": (DSO, ()), "tso_node": (TSO, ()), "ev_host": (HOST, LIVE_PARAMETERS)}, {
        "lapg_trainer": (TRAINER, ())
    }


def test_node_tables_are_read_only_but_the_live_policy(make_node) -> None:
    from rclpy.parameter import Parameter

    from tsodso_core.ros import declare_parameters

    runs, trains = _tables()
    for name, (table, live) in {**runs, **trains}.items():
        node = make_node(name)
        values = declare_parameters(node, table, live=live)
        assert set(values) == set(table)
        for pname in table:
            assert node.describe_parameter(pname).read_only == (pname not in live), (name, pname)
    assert runs["ev_host"][1] == ("policy_path",)
    dso = make_node("dso_check")
    declare_parameters(dso, runs["dso_node"][0])
    [result] = dso.set_parameters([Parameter("n_ticks", value=5)])
    assert not result.successful and "read-only" in result.reason
    assert dso.get_parameter("n_ticks").value == 0
    described = dso.describe_parameter("n_ticks").integer_range[0]
    assert (described.from_value, described.to_value) == (0, 96)


def test_live_parameter_keeps_its_range_and_bad_starts_are_one_clear_error(make_node) -> None:
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter import Parameter

    from tsodso_core.ros import Bounds, declare_parameters

    table = {
        "gain": (ParameterType.PARAMETER_DOUBLE, 1.0, "a live gain", Bounds(0.0, 2.0)),
        "count": (ParameterType.PARAMETER_INTEGER, 3, "a fixed count", Bounds(1)),
        "label": (ParameterType.PARAMETER_STRING, "a", "a fixed label"),
    }
    node = make_node("ranged")
    assert declare_parameters(node, table, live=["gain"]) == {"gain": 1.0, "count": 3, "label": "a"}
    [ok] = node.set_parameters([Parameter("gain", value=1.5)])
    [high] = node.set_parameters([Parameter("gain", value=2.5)])
    [fixed] = node.set_parameters([Parameter("label", value="b")])
    assert ok.successful and node.get_parameter("gain").value == 1.5
    assert not high.successful and "out of range" in high.reason
    assert not fixed.successful and "read-only" in fixed.reason
    with pytest.raises(ValueError, match=r"live parameters \[.gian.\]"):
        declare_parameters(make_node("typo"), table, live=["gian"])
    import rclpy

    overridden = rclpy.create_node("too_small", parameter_overrides=[Parameter("count", value=0)])
    try:
        with pytest.raises(ValueError, match=r"count of too_small is refused.*from 1 to any"):
            declare_parameters(overridden, table)
    finally:
        overridden.destroy_node()
    with pytest.raises(TypeError, match="integer and double parameters only"):
        declare_parameters(
            make_node("bad_bounds"),
            {"s": (ParameterType.PARAMETER_STRING, "", "text", Bounds(0))},
        )


def test_a_hanging_dds_teardown_ends_the_process_with_its_code(tmp_path) -> None:
    """tsodso_core.ros.exit_if_shutdown_hangs: a node whose teardown never returns (Fast DDS's
    participant deadlock, simulated by a sleep) still exits, with the code it was leaving with
    and one warning line; a teardown that returns in time is not cut short."""
    import subprocess
    import sys

    script = (
        "import sys, time\n"
        "from tsodso_core.ros import exit_if_shutdown_hangs\n"
        "exit_if_shutdown_hangs('ev_host', 3, grace_s=float(sys.argv[1]))\n"
        "time.sleep(float(sys.argv[2]))\n"
        "sys.exit(0)\n"
    )
    hung = subprocess.run(
        [sys.executable, "-c", script, "0.5", "60"], capture_output=True, text=True, timeout=30
    )
    assert hung.returncode == 3
    assert "ev_host: warning: the DDS teardown did not finish in 0.5 s" in hung.stderr
    quick = subprocess.run(
        [sys.executable, "-c", script, "30", "0.1"], capture_output=True, text=True, timeout=30
    )
    assert quick.returncode == 0 and quick.stderr == ""
