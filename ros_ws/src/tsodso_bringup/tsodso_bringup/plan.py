"""Which nodes a scenario starts, with which parameters (the plan behind scripts/launch.py).

This is launch code: it sits above every package (as a ROS bringup package does) and may import
them all; the supervisor that runs the plan (``supervisor``), the launcher (``launch``) and the
run report (``report``) live beside it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ev_agents.host import PolicyRefusedError, load_checked_policy
from tsodso_bringup.progress import RECORDER_SUBSCRIBED, SCHEDULE_LATCHED
from tsodso_bringup.supervisor import NodeSpec
from tsodso_core.fleet import fleet_from_scenario
from tsodso_core.scenario import firm_fr


class PlanError(ValueError):
    """The scenario cannot be launched as it stands; the message says why and what to change."""


def check_plan(scenario: dict[str, Any], mode: str = "run") -> None:
    """Check what would make nodes fail after start: the EV hosts' starting policy, and in
    train mode the TSO, the fleet and the algorithm the live trainer needs."""
    if mode == "train":
        if not scenario["tso"]["enabled"]:
            raise PlanError("--mode train needs the TSO: set tso.enabled: true")
        if scenario["ev"]["n_ev"] < 1:
            raise PlanError("--mode train needs EV agents: set ev.n_ev")
        train = scenario["train"]
        if train["algo"] not in ("la-dppo", "dppo") or train["epochs"] != 1:
            raise PlanError(
                "key 'train.algo': the live graph trains la-dppo or dppo with train.epochs = 1 "
                "(independent PPO trains offline: scripts/train --algo ppo)"
            )
        if firm_fr(scenario):
            raise PlanError(
                "key 'ev.fr_delivery': the live graph trains with priced FR (with firm FR the "
                "TSO re-plans each day with the hosts' offers, which the trainer's per-iteration "
                "/tso/solve_day_ahead does not wait for); set ev.fr_delivery=priced, or train "
                "firm FR offline (scripts/train --set ev.fr_delivery=firm)"
            )
    ev = scenario["ev"]
    if ev["n_ev"] == 0:
        return
    try:
        ids = fleet_from_scenario(scenario).agent_ids
        load_checked_policy(str(ev["policy"]), Path(ev["policy_dir"]), ids)
    except PolicyRefusedError as exc:
        raise PlanError(
            f"key 'ev.policy': the EV hosts' starting policy {ev['policy']!r} cannot be loaded: "
            f"{exc}"
        ) from None


def host_names(scenario: dict[str, Any]) -> list[str]:
    """Names of the EV host nodes the scenario plans (``ev.hosts``), in launch order."""
    if scenario["ev"]["n_ev"] == 0:
        return []
    if scenario["ev"]["hosts"] == "per_station":
        return [f"ev_host_{s['name']}" for s in scenario["dso"]["stations"]]
    return [f"ev_host_{e}" for e in fleet_from_scenario(scenario).agent_ids]


def plan_nodes(
    scenario: dict[str, Any],
    run_dir: Path,
    config_path: Path,
    mode: str = "run",
    only_host: str | None = None,
    record: bool = False,
    keystore: str = "",
) -> list[NodeSpec]:
    """The scenario's nodes; every node reads the resolved ``config_path`` and ``run_dir``.

    ``mode="train"``: the same TSO, DSO and hosts, with the DSO running the day of every
    iteration, learning hosts (``lapg_trainer.edge_node``) and the ``lapg_trainer`` node, which
    ends the run. Per-day files (ticks.csv, ev.csv, day_ahead.json) are not written then.

    A planned host named in ``run.external_hosts`` is not started: it runs on another machine
    and the DSO waits for it as for the others. ``only_host`` plans that one host alone (the
    other machine's side, from the same scenario): required, and in run mode ending the run
    when it exits after the day's last tick.

    ``record``: the run's graph is recorded into ``run_dir/graph.mcap`` by a recorder node
    that starts first; every other node starts once it subscribes (see :func:`with_recorder`).
    Only run mode on the DSO's side records: a training run (many days, and θ on /lapg/policy
    each iteration) and a lone ``only_host`` do not.

    ``keystore`` (run.security: signed) is the folder every signing node reads its key from.
    """
    train = mode == "train"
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
            "wait_for_nodes": ",".join(run["wait_for_nodes"]),
            "keystore": keystore,
        },
        required=True,
        ends_run=not train,
    )
    dso.parameters["train_mode"] = train
    host_common = {**common, "run_dir": ""} if train else dict(common)
    host_common["keystore"] = keystore
    module = "lapg_trainer.edge_node" if train else "ev_agents.node"
    planned = _ev_hosts(scenario, host_common, module)
    if only_host is not None:
        [spec] = [h for h in planned if h.name == only_host] or [None]
        if spec is None:
            raise PlanError(
                f"--host {only_host}: the scenario plans no such EV host; use one of "
                f"{[h.name for h in planned][:8]} (the same scenario and --set overrides as "
                "the DSO's side)"
            )
        spec.required, spec.ends_run = True, not train
        return [spec]
    external = [str(h) for h in run["external_hosts"]]
    nodes = [dso, *(h for h in planned if h.name not in external)]
    # The DSO waits each tick for the launched hosts and for any started outside the launcher.
    hosts = [h.name for h in planned] + [h for h in external if h not in host_names(scenario)]
    dso.parameters["expected_hosts"] = ",".join(hosts)
    dso.parameters["host_groups"] = json.dumps(host_groups(scenario, planned))
    if train:
        nodes.append(
            NodeSpec(
                name="lapg_trainer",
                module="lapg_trainer.node",
                # wall-clock timers: the trainer paces the episodes, /clock follows it
                parameters={
                    **common,
                    "use_sim_time": False,
                    "expected_hosts": ",".join(hosts),
                    "upload_deadline_s": float(scenario["train"]["upload_deadline_s"]),
                    "host_groups": dso.parameters["host_groups"],
                    "keystore": keystore,
                },
                required=True,
                ends_run=True,
            )
        )
    if scenario["tso"]["enabled"]:
        tso_params = {**common, "run_dir": ""} if train else dict(common)
        tso_params |= {"keystore": keystore, "host_groups": dso.parameters["host_groups"]}
        tso = NodeSpec(
            name="tso_node", module="tso_node.node", parameters=tso_params, required=True
        )
        # The DSO joins once the launcher's monitor sees the final schedule latched on
        # /tso/day_ahead (tsodso_bringup.progress.releases_the_dso).
        dso.start_after = SCHEDULE_LATCHED
        nodes.insert(0, tso)
    if record and not train:
        # Tick 0 waits until the DSO's /clock and /dso/grid_state writers have matched the
        # recorder's readers, so graph.mcap holds every tick from the first /clock on.
        waited = [n for n in (RECORDER_NODE, *run["wait_for_nodes"]) if n]
        dso.parameters["wait_for_nodes"] = ",".join(dict.fromkeys(waited))
        return with_recorder(nodes, run_dir)
    return nodes


RECORDER_NODE = "recorder"


def with_recorder(nodes: list[NodeSpec], run_dir: Path) -> list[NodeSpec]:
    """The nodes with the recorder first; each node that waited for nothing now waits until the
    launcher's monitor sees the recorder subscribed to every run topic on the graph (the DSO
    still waits for the TSO, which waits for the recorder), so the record has every tick from
    /clock of tick 0 on."""
    recorder = NodeSpec(
        name=RECORDER_NODE,
        module="tsodso_bringup.record_node",
        parameters={"use_sim_time": False, "run_dir": str(run_dir)},  # wall-time stamps
        required=True,  # a run folder promises its graph.mcap
    )
    for spec in nodes:
        if spec.start_after is None:
            spec.start_after = RECORDER_SUBSCRIBED
    return [recorder, *nodes]


def signing_parties(nodes: list[NodeSpec]) -> list[str]:
    """The parties a local run's keystore needs: every node given a keystore, and the operator
    (who may swap a host's live policy)."""
    from tsodso_core.signing import OPERATOR

    return [n.name for n in nodes if "keystore" in n.parameters] + [OPERATOR]


def host_groups(scenario: dict[str, Any], hosts: list[NodeSpec]) -> dict[str, dict[str, int]]:
    """Per planned host, its EVs and their IEEE buses: what the DSO lets it dispatch."""
    if not hosts:
        return {}
    fleet = fleet_from_scenario(scenario)
    out = {}
    for spec in hosts:
        stations = [s for s in spec.parameters["stations"].split(",") if s]
        only = set(filter(None, spec.parameters.get("ev_ids", "").split(",")))
        idx = [i for s in stations for i in fleet.station_indices(s).tolist()]
        out[spec.name] = {
            fleet.agent_ids[i]: int(fleet.bus[i])
            for i in sorted(idx)
            if not only or fleet.agent_ids[i] in only
        }
    return out


def _ev_hosts(
    scenario: dict[str, Any], common: dict[str, Any], module: str = "ev_agents.node"
) -> list[NodeSpec]:
    """EV host nodes: one per charging-station group (or per EV); optional, so a dead host
    leaves the run going (the DSO treats its EVs as idle until it rejoins)."""
    ev = scenario["ev"]
    if ev["n_ev"] == 0:
        return []
    base = {**common, "policy_path": ev["policy"], "policy_dir": ev["policy_dir"]}
    finishes = module == "ev_agents.node"  # a run-mode host exits after the day's last tick
    stations = [s["name"] for s in scenario["dso"]["stations"]]
    if ev["hosts"] == "per_station":
        return [
            NodeSpec(
                name=f"ev_host_{s}",
                module=module,
                parameters={**base, "stations": s},
                required=False,
                finishes_itself=finishes,
            )
            for s in stations
        ]
    fleet = fleet_from_scenario(scenario)
    return [
        NodeSpec(
            name=f"ev_host_{ev_id}",
            module=module,
            parameters={**base, "stations": ",".join(stations), "ev_ids": ev_id},
            required=False,
            finishes_itself=finishes,
        )
        for ev_id in fleet.agent_ids
    ]
