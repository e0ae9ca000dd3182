"""The scenario's EV fleet: ``ev`` section + ``dso.stations`` → :class:`ev_agents.fleet.Fleet`.

Importing this module registers the check of ``ev.fleet`` with the scenario schema, so a bad
fleet key is reported with its file and line.
"""

from __future__ import annotations

from typing import Any

from ev_agents.fleet import Fleet, FleetConfig
from tsodso_core.scenario import ITEM_CHECKS


def stations_of(scenario: dict[str, Any]) -> list[dict[str, Any]]:
    """The fleet's station list from the DSO's charging-station groups (kind → type)."""
    return [
        {"name": s["name"], "type": s["kind"], "bus": s["bus"]} for s in scenario["dso"]["stations"]
    ]


def fleet_from_scenario(scenario: dict[str, Any]) -> Fleet:
    """Draw the scenario's fleet (seeded by ``seed``); needs ``ev.n_ev`` ≥ 1 and stations."""
    n_ev = scenario["ev"]["n_ev"]
    if n_ev < 1:
        raise ValueError("ev.n_ev is 0: set ev.n_ev to the number of EV agents to simulate")
    stations = stations_of(scenario)
    if not stations:
        raise ValueError(
            "ev.n_ev > 0 but dso.stations is empty: add charging-station groups "
            "({name, kind: home|office, bus}) for the EVs to plug into"
        )
    return Fleet.from_config(scenario["ev"]["fleet"], stations, n_ev, scenario["seed"])


ITEM_CHECKS["ev.fleet"] = lambda item, parent: FleetConfig.from_dict(item)
