"""The scenario's EV fleet: ``ev`` section + ``dso.stations`` → :class:`ev_agents.fleet.Fleet`.

Importing this module registers the check of ``ev.fleet`` with the scenario schema, so a bad
fleet key is reported with its file and line.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ev_agents.fleet import Fleet, FleetConfig
from tsodso_core.scenario import ITEM_CHECKS


def stations_from_scenario(scenario: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The fleet's station list from ``dso.stations`` ({name, kind, bus} → {name, type, bus})."""
    out = []
    for s in scenario["dso"]["stations"]:
        st = {"name": s["name"], "type": s.get("kind", s.get("type")), "bus": s["bus"]}
        if s.get("n_ev") is not None:
            st["n_ev"] = s["n_ev"]
        out.append(st)
    return out


def fleet_from_scenario(scenario: Mapping[str, Any]) -> Fleet:
    """Draw the scenario's fleet (seeded by ``seed``); needs ``ev.n_ev`` ≥ 1 and stations."""
    n_ev = scenario["ev"]["n_ev"]
    if n_ev < 1:
        raise ValueError("ev.n_ev is 0: set ev.n_ev to the number of EV agents to simulate")
    stations = stations_from_scenario(scenario)
    if not stations:
        raise ValueError(
            "ev.n_ev > 0 but dso.stations is empty: add charging-station groups "
            "({name, kind: home|office, bus}) for the EVs to plug into"
        )
    return Fleet.from_config(scenario["ev"]["fleet"], stations, n_ev, scenario["seed"])


ITEM_CHECKS["ev.fleet"] = lambda item, parent: FleetConfig.from_dict(item)
