"""Scenario files: schema, validation with line numbers, defaults, the resolved form.

A scenario YAML (``config/scenarios/*.yaml``) says which networks, how many EVs, where,
which day and which seed. :func:`load_scenario` checks every key against :data:`SCHEMA`;
the first problem raises one :class:`ScenarioError` naming the file, line, key and what to
write instead. The resolved scenario (defaults filled in) is what a run writes to
``runs/<name>/config.yaml``.

Device lists (``dso.pv_units``, ``dso.dg_units``, ``dso.stations``) are checked by the
domain packages that own them, through hooks their ``scenario_checks`` modules register in
:data:`ITEM_CHECKS`.
"""

from __future__ import annotations

import datetime as dt
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

REQUIRED = object()


class ScenarioError(ValueError):
    """A scenario file or override is invalid; the message names the key, the line and the fix."""


@dataclass(frozen=True)
class Field:
    """One scenario key: its type, default, allowed values and a one-line description."""

    type: type | tuple[type, ...]
    doc: str
    default: Any = REQUIRED
    choices: tuple[Any, ...] | None = None
    min: float | None = None
    max: float | None = None
    fields: Mapping[str, Field] | None = None  # nested mapping
    items: str | None = None  # list of mappings, checked by ITEM_CHECKS[items]


def _section(doc: str, **fields: Field) -> Field:
    return Field(dict, doc, default={}, fields=fields)


SCHEMA: dict[str, Field] = {
    "name": Field(str, "scenario name; run folders are runs/<name>-<timestamp>"),
    "seed": Field(int, "seed of every random draw of the run", default=0, min=0),
    "day": Field(dt.date, "simulated day, YYYY-MM-DD in 2016 (SimBench year); Dec = test days"),
    "n_ticks": Field(int, "15-minute ticks to simulate from midnight", default=96, min=1, max=96),
    "dso": _section(
        "stage 2 distribution grid",
        feeder=Field(str, "distribution feeder", default="ieee33", choices=("ieee33", "ieee69")),
        settings=Field(
            dict,
            "GridSettings: v_min_pu, v_max_pu, v_root_pu, epsilon_gd, slack costs "
            "(see dso_node.distflow.GridSettings)",
            default={},
            items="dso.settings",
        ),
        load_scale=Field(float, "multiplies every case load (1 = as cased)", default=1.0, min=0.0),
        bus_types=Field(
            dict,
            "SimBench load profile per IEEE bus, overriding the default mapping, e.g. {5: G0-A}",
            default={},
            items="dso.bus_types",
        ),
        pv_units=Field(
            list,
            "PV plants: list of {bus, installed_kw, inverter_kva, profile}",
            default=[],
            items="dso.pv_units",
        ),
        dg_units=Field(
            list,
            "conventional DGs: list of {bus, p_min_kw, p_max_kw, s_max_kva, min_power_factor, "
            "cost_p_gbp_per_kwh, cost_q_gbp_per_kvarh, name}",
            default=[],
            items="dso.dg_units",
        ),
        stations=Field(
            list,
            "charging-station groups: list of {name, kind, bus}",
            default=[],
            items="dso.stations",
        ),
        substation_price=_section(
            "price lambda^T the substation buys at (eq. dso obj)",
            source=Field(
                str,
                "constant | csv | tso (LMP of the TSO's connection bus)",
                default="constant",
                choices=("constant", "csv", "tso"),
            ),
            gbp_per_kwh=Field(float, "price when source is constant", default=0.12, min=0.0),
            csv_path=Field(
                str,
                "CSV with columns tick,price_gbp_per_kwh (source: csv), "
                "relative to the scenario file",
                default="",
            ),
        ),
    ),
    "tso": _section(
        "stage 1 transmission system operator",
        enabled=Field(bool, "start the TSO node (day-ahead FC-UC, /tso/day_ahead)", default=False),
        case=Field(
            str,
            "TSO case YAML (modified 6-bus network), relative to the scenario file",
            default="../cases/tso_6bus.yaml",
        ),
        time_limit_s=Field(
            float, "time limit of the unit commitment (SCIP)", default=30.0, min=0.1
        ),
        mip_gap=Field(
            float, "relative MIP gap at which the commitment stops", default=0.01, min=0.0, max=1.0
        ),
    ),
    "ev": _section(
        "the EV fleet (agents on the scenario's charging stations)",
        n_ev=Field(int, "simulated EV agents over dso.stations (0 = none)", default=0, min=0),
        fleet=Field(
            dict,
            "fleet distributions (ev_agents.fleet.FleetConfig keys, e.g. cohort_size: vehicles "
            "each agent stands for at the TSO)",
            default={},
            items="ev.fleet",
        ),
        hosts=Field(
            str,
            "EV host nodes: one per charging-station group, or one per EV (small fleets)",
            default="per_station",
            choices=("per_station", "per_ev"),
        ),
        policy=Field(
            str,
            "live policy of every host: rule:price_following, rule:uncoordinated, or a "
            "checkpoint file inside ev.policy_dir",
            default="rule:price_following",
        ),
        policy_dir=Field(
            str,
            "the only folder checkpoints may be loaded from, relative to the scenario file",
            default="../../policies",
        ),
        kappa_gbp_per_kw_h=Field(
            float,
            "penalty κ per kW of scheduled FR not delivered, per hour (eq. reward dso)",
            default=0.05,
            min=0.0,
        ),
    ),
    "run": _section(
        "how the graph runs",
        pacing=Field(
            str,
            "fast: as fast as computation allows; realtime: paced by real_time_factor",
            default="fast",
            choices=("fast", "realtime"),
        ),
        real_time_factor=Field(
            float,
            "simulated seconds per wall second when pacing is realtime",
            default=60.0,
            min=1e-3,
        ),
        dispatch_deadline_s=Field(
            float, "wall seconds the DSO waits for each host's dispatch", default=5.0, min=0.0
        ),
        tso_wait_s=Field(
            float,
            "wall seconds the DSO waits for /tso/day_ahead (source: tso)",
            default=120.0,
            min=0.0,
        ),
        external_hosts=Field(
            list,
            "names of EV host nodes started outside the launcher whose /ev/dispatch the DSO "
            "waits for every tick",
            default=[],
        ),
        wait_for_subscribers=Field(
            int,
            "subscribers of /dso/grid_state the DSO waits for before tick 0 (e.g. a plotter)",
            default=0,
            min=0,
        ),
        wait_for_subscribers_s=Field(
            float, "longest wait for those subscribers, wall seconds", default=30.0, min=0.0
        ),
        out_dir=Field(
            str, "folder that receives run folders (relative to the repo root)", default="runs"
        ),
    ),
}

# Hooks that check the items of list/mapping fields owned by domain packages:
# name -> callable(item, parent) raising ValueError with a clear message; ``parent`` is the
# resolved mapping around the list so far (e.g. the dso section with its feeder).
ITEM_CHECKS: dict[str, Callable[[Any, dict], None]] = {}
# Modules whose import registers their hooks (each package checks the items it owns).
CHECK_MODULES = ("dso_node.scenario_checks", "ev_agents.scenario_fleet")


def _type_name(t: type | tuple[type, ...]) -> str:
    names = {
        int: "an integer",
        float: "a number",
        str: "a string",
        bool: "true/false",
        dict: "a mapping",
        list: "a list",
        dt.date: "a date (YYYY-MM-DD)",
    }
    if isinstance(t, tuple):
        return " or ".join(names.get(x, x.__name__) for x in t)
    return names.get(t, t.__name__)


def _line_index(text: str) -> dict[tuple[str, ...], int]:
    """Map each key path of a YAML document to its 1-based line number."""
    lines: dict[tuple[str, ...], int] = {}

    def walk(node: yaml.Node, path: tuple[str, ...]) -> None:
        if isinstance(node, yaml.MappingNode):
            for key_node, value_node in node.value:
                sub = (*path, str(key_node.value))
                lines[sub] = key_node.start_mark.line + 1
                walk(value_node, sub)
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                sub = (*path, str(i))
                lines[sub] = item.start_mark.line + 1
                walk(item, sub)

    root = yaml.compose(text)
    if root is not None:
        walk(root, ())
    return lines


@dataclass
class _Ctx:
    source: str
    lines: dict[tuple[str, ...], int] = field(default_factory=dict)

    def fail(self, path: tuple[str, ...], problem: str, fix: str) -> ScenarioError:
        key = ".".join(path) or "(top level)"
        probe = path
        while probe and probe not in self.lines:
            probe = probe[:-1]
        where = f"{self.source}, line {self.lines[probe]}" if probe in self.lines else self.source
        return ScenarioError(f"{where}: key '{key}': {problem}; {fix}")


def _coerce(value: Any, spec: Field, path: tuple[str, ...], ctx: _Ctx) -> Any:
    if spec.type is dt.date and isinstance(value, str):
        try:
            value = dt.date.fromisoformat(value)
        except ValueError:
            raise ctx.fail(path, f"'{value}' is not a date", "write it as YYYY-MM-DD") from None
    if spec.type is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if isinstance(value, bool) and spec.type is not bool:
        raise ctx.fail(path, f"{value!r} is a boolean", f"write {_type_name(spec.type)}")
    if isinstance(value, dt.datetime) or not isinstance(value, spec.type):
        raise ctx.fail(
            path,
            f"{value!r} is not {_type_name(spec.type)}",
            f"write {_type_name(spec.type)} ({spec.doc})",
        )
    if spec.choices is not None and value not in spec.choices:
        raise ctx.fail(path, f"{value!r} is not allowed", f"use one of {list(spec.choices)}")
    if spec.min is not None and value < spec.min:
        raise ctx.fail(path, f"{value} is below the minimum {spec.min}", "use a larger value")
    if spec.max is not None and value > spec.max:
        raise ctx.fail(path, f"{value} is above the maximum {spec.max}", "use a smaller value")
    return value


def _resolve(raw: Any, schema: Mapping[str, Field], path: tuple[str, ...], ctx: _Ctx) -> dict:
    if not isinstance(raw, dict):
        raise ctx.fail(path, f"{raw!r} is not a mapping", "write 'key: value' lines")
    for key in raw:
        if key not in schema:
            raise ctx.fail(
                (*path, str(key)), "unknown key", f"remove it or use one of {sorted(schema)}"
            )
    out: dict[str, Any] = {}
    for key, spec in schema.items():
        sub = (*path, key)
        if key not in raw:
            if spec.default is REQUIRED:
                raise ctx.fail(sub, "missing", f"add it ({spec.doc})")
            value = spec.default
            if spec.fields is not None:
                value = _resolve({}, spec.fields, sub, ctx)
            out[key] = value
            continue
        value = _coerce(raw[key], spec, sub, ctx)
        if spec.fields is not None:
            value = _resolve(value, spec.fields, sub, ctx)
        if spec.items is not None and spec.items in ITEM_CHECKS:
            _check_items(value, spec.items, sub, ctx, out)
        out[key] = value
    return out


def _check_items(value: Any, hook: str, path: tuple[str, ...], ctx: _Ctx, parent: dict) -> None:
    check = ITEM_CHECKS[hook]
    items = list(enumerate(value)) if isinstance(value, list) else [(None, value)]
    for i, item in items:
        sub = path if i is None else (*path, str(i))
        try:
            check(item, parent)
        except (ValueError, TypeError) as exc:
            raise ctx.fail(sub, str(exc), "see the scenario reference in README.md") from None


def resolve_scenario(raw: Any, source: str = "<scenario>", text: str | None = None) -> dict:
    """Validate a parsed scenario mapping and fill defaults (``text`` gives line numbers)."""
    for module in CHECK_MODULES:
        importlib.import_module(module)
    ctx = _Ctx(source, _line_index(text) if text else {})
    return _resolve(raw, SCHEMA, (), ctx)


def load_scenario(path: str | Path, overrides: Mapping[str, Any] | None = None) -> dict:
    """Read, validate and resolve a scenario YAML; ``overrides`` maps dotted keys to values."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(
            f"scenario file {path} does not exist: pass a file from "
            "config/scenarios/ or the path of your own scenario YAML"
        )
    text = path.read_text()
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not valid YAML ({exc}); fix the syntax there") from None
    if raw is None:
        raw = {}
    for dotted, value in (overrides or {}).items():
        _set_dotted(raw, dotted, value, str(path))
    resolved = resolve_scenario(raw, str(path), text)
    tso = resolved["tso"]
    if not Path(tso["case"]).is_absolute():
        tso["case"] = str((path.parent / tso["case"]).resolve())
    if tso["enabled"] and not Path(tso["case"]).is_file():
        raise ScenarioError(
            f"{path}: key 'tso.case': {tso['case']} does not exist; give the "
            "TSO case YAML (config/cases/tso_6bus.yaml) relative to the scenario"
        )
    ev = resolved["ev"]
    if not Path(ev["policy_dir"]).is_absolute():
        ev["policy_dir"] = str((path.parent / ev["policy_dir"]).resolve())
    price = resolved["dso"]["substation_price"]
    if price["csv_path"] and not Path(price["csv_path"]).is_absolute():
        # Relative to the scenario file, made absolute so the resolved copy works from anywhere.
        price["csv_path"] = str((path.parent / price["csv_path"]).resolve())
    return resolved


def _set_dotted(raw: Any, dotted: str, value: Any, source: str) -> None:
    if not isinstance(raw, dict):
        raise ScenarioError(f"{source}: the top level must be a mapping of keys")
    keys = dotted.split(".")
    node = raw
    for key in keys[:-1]:
        node = node.setdefault(key, {})
        if not isinstance(node, dict):
            raise ScenarioError(f"override '{dotted}': '{key}' is not a mapping in {source}")
    node[keys[-1]] = value


def dump_scenario(resolved: Mapping[str, Any]) -> str:
    """YAML text of a resolved scenario (dates as ISO strings), for the run folder's config.yaml."""

    def plain(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, list):
            return [plain(v) for v in value]
        if isinstance(value, dt.date):
            return value.isoformat()
        return value

    return yaml.safe_dump(plain(dict(resolved)), sort_keys=False)


def parse_override(text: str) -> tuple[str, Any]:
    """Parse a command-line override ``key.sub=value`` (the value as YAML: 3, 0.5, ieee69)."""
    if "=" not in text:
        raise ScenarioError(f"override '{text}' has no '=': write it as key.sub=value")
    key, value = text.split("=", 1)
    return key.strip(), yaml.safe_load(value)
