"""Scenario files: schema, validation with line numbers, defaults, the resolved form.

A scenario YAML (``config/scenarios/*.yaml``) says which networks, how many EVs, where,
which day and which seed. :func:`load_scenario` checks every key against :data:`SCHEMA`;
the first problem raises one :class:`ScenarioError` naming the file, line, key and what to
write instead. The resolved scenario (defaults filled in) is what a run writes to
``runs/<name>/config.yaml``.

The core owns the keys every layer reads (``name``, ``seed``, ``day``, ``n_ticks``, ``ev``,
``run``).
Every other section is registered by the package that owns it (:func:`register_section`), and
the items of device lists by :func:`register_item_check`. A package names its registering module
in its ``package.xml`` (``<export><tsodso_scenario module="pkg.module"/></export>``); the core
finds those exports in the source tree and in the built workspace and imports them before the
first scenario is resolved, so a new package adds its section without editing the core.
"""

from __future__ import annotations

import datetime as dt
import importlib
import os
import re
import sys
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from tsodso_core.discovery import RANGES, check_peer
from tsodso_core.fleet import FleetConfig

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
    # Files written before null was allowed here: a number in [low, high) reads as null.
    legacy_none: tuple[float, float] | None = None
    # the dataclass each entry is read into (documented key by key in docs/scenario.md)
    entry: type | None = None


def section(doc: str, **fields: Field) -> Field:
    """A nested mapping of fields (a scenario section), defaulting to all its defaults."""
    return Field(dict, doc, default={}, fields=fields)


SCHEMA: dict[str, Field] = {
    "name": Field(str, "scenario name; run folders are runs/<name>-<timestamp>"),
    "seed": Field(int, "seed of every random draw of the run", default=0, min=0),
    "day": Field(dt.date, "simulated day, YYYY-MM-DD in 2016 (SimBench year); Dec = test days"),
    "n_ticks": Field(int, "15-minute ticks to simulate from midnight", default=96, min=1, max=96),
    "ev": section(
        "the EV fleet (agents on the scenario's charging stations)",
        n_ev=Field(int, "simulated EV agents over dso.stations (0 = none)", default=0, min=0),
        fleet=Field(
            dict,
            "fleet distributions (tsodso_core.fleet.FleetConfig keys, e.g. cohort_size: vehicles "
            "each agent stands for at the TSO)",
            default={},
            items="ev.fleet",
            entry=FleetConfig,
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
        observation=Field(
            str,
            "what a policy trained on this scenario observes (the EV agents' observation "
            "layouts): paper (the paper's five features), base (those and connected, hours "
            "to departure, energy needed), time (base and the time of day), price (time and the "
            "day-ahead λT of the tick), window (price and λT, λFR summaries over the EV's "
            "declared remaining window), grid (base and the voltages settled last tick at the "
            "EV's bus and the feeder's lowest), rank (price and the hours of the declared "
            "remaining window whose λT is below and above this tick's). A trained policy keeps "
            "its own: hosts and evaluations observe what its file names",
            default="base",
            choices=("paper", "base", "time", "price", "window", "grid", "rank"),
        ),
        action_seed=Field(
            (int, type(None)),
            "null: live EV hosts act with a policy's mean action; a seed: with its sampled "
            "actions u = mean + std·ε, EV k's ε its own stream of the day (docs/evaluation.md), "
            "as scripts/evaluate POLICY@sample:SEED does offline (reports/learning-69bus: the "
            "mean of a policy shared by 700 EVs can move them all at the same tick). Rules act "
            "as they are",
            default=None,
            min=0,
        ),
        action_noise_scale=Field(
            float,
            "with ev.action_seed: the sampled actions' std as a multiple of the policy's, "
            "u = mean + scale·std·ε (1: the Gaussian the policy was trained with; 0: its mean "
            "again; scripts/evaluate POLICY@sample:SEED:SCALE offline)",
            default=1.0,
            min=0.0,
        ),
        kappa_gbp_per_kw_h=Field(
            float,
            "penalty κ per kW of scheduled FR not delivered, per hour (eq. reward dso)",
            default=0.05,
            min=0.0,
        ),
        fr_delivery=Field(
            str,
            "priced: an FR shortfall costs κ (the paper's reward); firm: real-time TSO-FR "
            "coordination, the EVs offer the most of the TSO's R̃ they can hold, the TSO "
            "re-plans with the offers, and every EV holds the re-plan (docs/architecture.md, "
            "Model notes)",
            default="priced",
            choices=("priced", "firm"),
        ),
        firm_pool=Field(
            str,
            "firm FR: who answers for an award: ev (each EV its own R̃', offered and held per "
            "EV) or host (each EV host its EVs' total: it offers the least total they can hold "
            "over the declared day and the firm_offer_draws, and its EVs plugged in share the "
            "award, re-dispatched whenever the day departs from what was known)",
            default="ev",
            choices=("ev", "host"),
        ),
        firm_pool_margin=Field(
            float,
            "firm FR with firm_pool host: a host plans its EVs' energies so that they could hold "
            "this share more than the award at every later tick, to cover EVs that leave earlier "
            "than declared (each tick it holds the award itself)",
            default=0.0,
            min=0.0,
        ),
        forecast=Field(
            str,
            "what day-ahead planners know of tomorrow's EVs: declared (each driver's declared "
            "arrival, departure and need; the day then deviates by errors fitted on ACN-Data, "
            "docs/forecast.md) or perfect (the realised sessions: an upper reference)",
            default="declared",
            choices=("perfect", "declared"),
        ),
        declarations=section(
            "how realised sessions deviate from the declared ones (ev.forecast: declared)",
            model=Field(
                str,
                "fitted error file written by scripts/fit-forecast, relative to the scenario "
                "file ('' = the bundled config/forecast/acn_declaration_errors.yaml)",
                default="",
            ),
            site=Field(
                str,
                "ACN-Data site whose fitted departure and energy errors the drivers follow",
                default="jpl",
                choices=("caltech", "jpl"),
            ),
            arrival_error_sd_h=Field(
                float,
                "sd of realised − declared arrival, hours, truncated at ±3 sd (assumed: ACN "
                "declarations are made at plug-in, so the data has no arrival error)",
                default=0.5,
                min=0.0,
            ),
            firm_offer_draws=Field(
                int,
                "firm FR: the EVs offer the least reserve they can hold over their declared day "
                "and this many draws of how it could go (Fleet.scenario_days); 0 = on the "
                "declarations alone",
                default=0,
                min=0,
            ),
            presence_min_share=Field(
                float,
                "the TSO counts on an EV (its charging and its reserve R̃) at a tick only where "
                "it is plugged in in at least this share of presence_draws scenario days, so "
                "less R̃ falls on EVs that have left (κ); 0 = every declared tick "
                "(tsodso_core.fleet.likely_presence); 0.6 chosen on the November training "
                "days (reports/presence)",
                default=0.6,
                min=0.0,
                max=1.0,
            ),
            presence_draws=Field(
                int,
                "scenario days (Fleet.scenario_days) that presence_min_share is counted over",
                default=20,
                min=1,
            ),
        ),
    ),
    "run": section(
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
        wait_for_nodes=Field(
            list,
            "names of nodes outside the run (e.g. a plotter) that the DSO waits for, subscribed "
            "to /clock and /dso/grid_state and matched, before tick 0 (by name: unlike a count, "
            "the run's own recorder and hosts do not stand in for them)",
            default=[],
        ),
        wait_for_subscribers_s=Field(
            float,
            "longest wait for those subscribers and nodes, wall seconds",
            default=30.0,
            min=0.0,
        ),
        out_dir=Field(
            str, "folder that receives run folders (relative to the repo root)", default="runs"
        ),
        security=Field(
            str,
            "signed: every dispatch, reserve offer, upload and settlement carries its sender's "
            "Ed25519 signature for this run, and the receivers reject the rest "
            "(docs/security.md); off: names only, as any participant can copy them",
            default="signed",
            choices=("signed", "off"),
        ),
        keystore=Field(
            str,
            "run.security signed: folder made by `scripts/keys init` (public/ of every party, "
            "private/ of this machine's; relative to the scenario file); '' = the launcher makes "
            "one in the run folder (a run on one machine only)",
            default="",
        ),
        discovery=section(
            "DDS discovery of the nodes the launcher starts (the environment's "
            "ROS_AUTOMATIC_DISCOVERY_RANGE / ROS_STATIC_PEERS win over these)",
            range=Field(
                str,
                "ROS_AUTOMATIC_DISCOVERY_RANGE: subnet (multicast), localhost, off, "
                "system_default; '' = leave it to the environment (ROS default: subnet)",
                default="",
                choices=("", *RANGES),
            ),
            static_peers=Field(
                list,
                "ROS_STATIC_PEERS: addresses of the other machines, reached by unicast "
                "(for networks without multicast; use with range localhost)",
                default=[],
                items="run.discovery.static_peers",
            ),
        ),
    ),
}

# Hooks that check the items of list/mapping fields owned by domain packages:
# name -> callable(item, parent) raising ValueError with a clear message; ``parent`` is the
# resolved mapping around the list so far (e.g. the dso section with its feeder).
ITEM_CHECKS: dict[str, Callable[[Any, dict], None]] = {}
# Sections registered by their owners: name -> (rank in the resolved file, field, finalize).
# ``finalize(section, scenario_dir)`` makes the section's paths absolute after resolution.
_SECTIONS: dict[str, tuple[int, Field, Callable[[dict, Path], None] | None]] = {}
_CORE_RANK = {"name": 0, "seed": 1, "day": 2, "n_ticks": 3, "ev": 30, "run": 40}
EXPORT_TAG = "tsodso_scenario"
_owners_loaded = False


def register_section(
    name: str,
    section: Field,
    rank: int = 50,
    finalize: Callable[[dict, Path], None] | None = None,
) -> None:
    """Add a top-level section owned by a domain package (idempotent for the same name)."""
    if name in SCHEMA:
        raise ValueError(f"scenario key {name!r} belongs to the core; pick another section name")
    _SECTIONS[name] = (rank, section, finalize)


def register_item_check(name: str, check: Callable[[Any, dict], None]) -> None:
    """Check the items of the list/mapping field whose ``items`` is ``name``."""
    ITEM_CHECKS[name] = check


def exported_modules(tag: str = EXPORT_TAG) -> list[str]:
    """Modules named by ``<export><tag module=.../></export>`` in the workspace's package.xml files.

    Looks in every ``sys.path`` entry that holds a ``package.xml`` (source folders) and in
    ``share/<pkg>/package.xml`` of every ``AMENT_PREFIX_PATH`` prefix (the built workspace).
    """
    files: list[Path] = [Path(e) / "package.xml" for e in sys.path if e]
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        files += sorted(Path(prefix, "share").glob("*/package.xml"))
    modules: list[str] = []
    for f in files:
        try:
            root = ET.parse(f).getroot()
        except (OSError, ET.ParseError):
            continue
        for el in root.iterfind(f"export/{tag}"):
            mod = el.get("module")
            if mod and mod not in modules:
                modules.append(mod)
    return modules


def load_section_owners() -> list[str]:
    """Import every exported scenario module once (each registers its sections and checks)."""
    global _owners_loaded
    modules = exported_modules()
    if not _owners_loaded:
        for mod in modules:
            importlib.import_module(mod)
        _owners_loaded = True
    return modules


def full_schema() -> dict[str, Field]:
    """The core keys and every registered section, in the order of the resolved file."""
    load_section_owners()
    merged = {k: (_CORE_RANK.get(k, 45), f) for k, f in SCHEMA.items()}
    merged.update({k: (rank, f) for k, (rank, f, _) in _SECTIONS.items()})
    return {k: f for k, (_, f) in sorted(merged.items(), key=lambda kv: kv[1][0])}


def _type_name(t: type | tuple[type, ...]) -> str:
    names = {
        int: "an integer",
        float: "a number",
        str: "a string",
        bool: "true/false",
        dict: "a mapping",
        list: "a list",
        dt.date: "a date (YYYY-MM-DD)",
        type(None): "null",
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


#: a number with an exponent that YAML 1.1 (PyYAML) leaves a string: 1e-4, 5E3, 1.5e4
_EXPONENT_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def _types(t: type | tuple[type, ...]) -> tuple[type, ...]:
    return t if isinstance(t, tuple) else (t,)


def _coerce(value: Any, spec: Field, path: tuple[str, ...], ctx: _Ctx) -> Any:
    allowed = _types(spec.type)
    if (
        spec.legacy_none is not None
        and isinstance(value, int | float)
        and not isinstance(value, bool)
        and spec.legacy_none[0] <= value < spec.legacy_none[1]
    ):
        value = None
    if value is None and type(None) in allowed:
        return None
    if spec.type is dt.date and isinstance(value, str):
        try:
            value = dt.date.fromisoformat(value)
        except ValueError:
            raise ctx.fail(path, f"'{value}' is not a date", "write it as YYYY-MM-DD") from None
    if float in allowed and isinstance(value, str) and _EXPONENT_NUMBER.fullmatch(value.strip()):
        value = float(value)
    if float in allowed and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if value is False and spec.type is str and "off" in (spec.choices or ()):
        value = "off"  # YAML 1.1 reads a bare `off` as false: the option the user spelled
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
            raise ctx.fail(sub, str(exc), "see the scenario reference, docs/scenario.md") from None


def resolve_scenario(raw: Any, source: str = "<scenario>", text: str | None = None) -> dict:
    """Validate a parsed scenario mapping and fill defaults (``text`` gives line numbers)."""
    schema = full_schema()
    if not _SECTIONS:
        raise ScenarioError(
            "no package registered its scenario sections (dso, tso, ...): the workspace is "
            "neither built nor on sys.path; run scripts/bootstrap and source scripts/env.sh"
        )
    ctx = _Ctx(source, _line_index(text) if text else {})
    return _resolve(raw, schema, (), ctx)


class _NoDatesLoader(yaml.SafeLoader):
    """SafeLoader that leaves dates as strings, so a bad date is a scenario error with its line."""


_NoDatesLoader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag != "tag:yaml.org,2002:timestamp"]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
}


def _yaml_load(text: str) -> Any:
    return yaml.load(text, Loader=_NoDatesLoader)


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
        raw = _yaml_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not valid YAML ({exc}); fix the syntax there") from None
    if raw is None:
        raw = {}
    for dotted, value in (overrides or {}).items():
        _set_dotted(raw, dotted, value, str(path))
    resolved = resolve_scenario(raw, str(path), text)
    # Paths are relative to the scenario file, made absolute so the resolved copy works anywhere.
    ev = resolved["ev"]
    if not Path(ev["policy_dir"]).is_absolute():
        ev["policy_dir"] = str((path.parent / ev["policy_dir"]).resolve())
    model = ev["declarations"]["model"]
    if model and not Path(model).is_absolute():
        ev["declarations"]["model"] = str((path.parent / model).resolve())
    keystore = resolved["run"]["keystore"]
    if keystore and not Path(keystore).is_absolute():
        resolved["run"]["keystore"] = str((path.parent / keystore).resolve())
    for name, (_, _, finalize) in _SECTIONS.items():
        if finalize is not None:
            try:
                finalize(resolved[name], path.parent)
            except ValueError as exc:
                raise ScenarioError(f"{path}: {exc}") from None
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


def firm_fr(scenario: Mapping[str, Any]) -> bool:
    """Does the scenario hold FR firm (``ev.fr_delivery: firm``; the default is ``priced``)?"""
    return (scenario.get("ev") or {}).get("fr_delivery", "priced") == "firm"


def firm_pooled(scenario: Mapping[str, Any]) -> bool:
    """Does each EV host answer for its EVs' firm FR together (``ev.firm_pool: host``)?"""
    return firm_fr(scenario) and (scenario.get("ev") or {}).get("firm_pool", "ev") == "host"


def firm_pool_margin(scenario: Mapping[str, Any]) -> float:
    """``ev.firm_pool_margin``: the share a host plans to be able to hold above its award."""
    return float((scenario.get("ev") or {}).get("firm_pool_margin", 0.0))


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
    try:
        return key.strip(), _yaml_load(value)
    except yaml.YAMLError:
        return key.strip(), value  # not YAML: the schema check says what the key expects


register_item_check("ev.fleet", lambda item, parent: FleetConfig.from_dict(item))
register_item_check("run.discovery.static_peers", check_peer)
