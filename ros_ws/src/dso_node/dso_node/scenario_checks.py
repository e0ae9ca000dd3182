"""Scenario hooks: check the dso section's device entries against the chosen feeder.

Registered in :data:`tsodso_core.scenario.ITEM_CHECKS` on import, so a PV unit on a bus the
feeder lacks, an unknown DG key or a bad load-profile name is reported with its file and line.
"""

from __future__ import annotations

from typing import Any

from dso_node.distflow import ChargingStationGroup, DgUnit, GridSettings, PvUnit
from dso_node.feeder import load_feeder
from dso_node.profiles import load_profile_names
from tsodso_core.scenario import ITEM_CHECKS


def _on_feeder(bus: Any, what: str, parent: dict) -> None:
    load_feeder(parent["feeder"]).bus_index(bus, what)


def _pv(item: Any, parent: dict) -> None:
    unit = PvUnit.from_dict(item)
    _on_feeder(unit.bus, "PV bus", parent)


def _dg(item: Any, parent: dict) -> None:
    unit = DgUnit.from_dict(item)
    _on_feeder(unit.bus, "DG bus", parent)


def _station(item: Any, parent: dict) -> None:
    st = ChargingStationGroup.from_dict(item)
    _on_feeder(st.bus, f"charging station {st.name!r} bus", parent)


def _bus_types(item: Any, parent: dict) -> None:
    names = set(load_profile_names())
    for bus, profile in dict(item).items():
        _on_feeder(bus, "bus in bus_types", parent)
        if profile not in names:
            raise ValueError(
                f"bus {bus}: {profile!r} is not a SimBench load profile (e.g. "
                "H0-A household, G0-A commercial)"
            )


ITEM_CHECKS.update(
    {
        "dso.settings": lambda item, parent: GridSettings.from_dict(item),
        "dso.pv_units": _pv,
        "dso.dg_units": _dg,
        "dso.stations": _station,
        "dso.bus_types": _bus_types,
    }
)
