"""The scenario's ``tso`` section, owned here: the stage-1 keys and the case path check.

Imported by the core's scenario loader (``package.xml`` exports this module).
"""

from __future__ import annotations

from pathlib import Path

from tsodso_core.scenario import Field, register_section, section

TSO_SECTION = section(
    "stage 1 transmission system operator",
    enabled=Field(bool, "start the TSO node (day-ahead FC-UC, /tso/day_ahead)", default=False),
    case=Field(
        str,
        "TSO case YAML (modified 6-bus network), relative to the scenario file",
        default="../cases/tso_6bus.yaml",
    ),
    time_limit_s=Field(
        float,
        "wall-clock safety net of the unit commitment (SCIP); an incumbent it returns is flagged "
        "(time_limit_reached) and may differ on another machine or under another load",
        default=600.0,
        min=0.1,
    ),
    mip_gap=Field(
        float, "relative MIP gap at which the commitment stops", default=0.01, min=0.0, max=1.0
    ),
    node_limit=Field(
        int,
        "branch-and-bound nodes (SCIP, over all restarts) at which the commitment stops: the "
        "deterministic stop, the same commitment on any machine",
        default=1000,
        min=1,
    ),
    firm_backup_mw=Field(
        float,
        "under ev.fr_delivery: firm, the units' reserve (MW) the re-plan holds against the EVs "
        "delivering less than their offer: eqs. tso qss and tso nadir must hold with the fleet's "
        "reserve less min(B, its offer) in every period (0: the offer is counted whole)",
        default=0.0,
        min=0.0,
    ),
)


def _finalize(tso: dict, scenario_dir: Path) -> None:
    """Make ``case`` absolute (relative to the scenario file) and check it exists when needed."""
    if not Path(tso["case"]).is_absolute():
        tso["case"] = str((scenario_dir / tso["case"]).resolve())
    if tso["enabled"] and not Path(tso["case"]).is_file():
        raise ValueError(
            f"key 'tso.case': {tso['case']} does not exist; give the "
            "TSO case YAML (config/cases/tso_6bus.yaml) relative to the scenario"
        )


register_section("tso", TSO_SECTION, rank=20, finalize=_finalize)
