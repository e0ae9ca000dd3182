"""Which nodes a scenario starts, with which parameters (the plan behind scripts/launch.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tsodso_core.launcher import NodeSpec


def plan_nodes(scenario: dict[str, Any], run_dir: Path, config_path: Path) -> list[NodeSpec]:
    """The scenario's nodes; every node reads the resolved ``config_path`` and ``run_dir``."""
    common = {"use_sim_time": True, "scenario": str(config_path), "run_dir": str(run_dir)}
    run = scenario["run"]
    dso = NodeSpec(
        name="dso_node",
        module="dso_node.node",
        parameters={
            **common,
            "feeder": scenario["dso"]["feeder"],
            "day": scenario["day"].isoformat(),
            "n_ticks": scenario["n_ticks"],
            "pacing": run["pacing"],
            "real_time_factor": run["real_time_factor"],
            "dispatch_deadline_s": run["dispatch_deadline_s"],
            "tso_wait_s": run["tso_wait_s"],
            "wait_for_subscribers": run["wait_for_subscribers"],
            "wait_for_subscribers_s": run["wait_for_subscribers_s"],
            "expected_hosts": ",".join(str(h) for h in run["external_hosts"]),
        },
        required=True,
        ends_run=True,
    )
    nodes = [dso]
    if scenario["tso"]["enabled"]:
        tso = NodeSpec(
            name="tso_node", module="tso_node.node", parameters=dict(common), required=True
        )
        # The DSO joins once the schedule is latched on /tso/day_ahead (tso_node.node.PUBLISHED).
        dso.start_after = ("tso_node", "published /tso/day_ahead")
        nodes.insert(0, tso)
    return nodes
