"""The modified 6-bus transmission case of stage 1 (paper Sec. III.A, "modified 6-bus PTN").

The network (buses, reactances, ratings, gencost) is read from ``case6ww.m`` in the installed
``matpower`` package; demand and renewable shapes are SimBench 2016 15-min profiles of the
installed ``simbench`` package, read by ``tsodso_core.simbench`` (days of 2016 only). Every
modification of the case is a key of the case YAML (``config/cases/tso_6bus.yaml``), validated
here; nothing is typed in by hand in the code.
"""

from __future__ import annotations

import copy
import datetime as dt
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tsodso_core import matpower, simbench
from tsodso_core.clock import TICKS_PER_DAY as PERIODS_PER_DAY


class CaseError(ValueError):
    """A malformed transmission case (unknown key, bad type or value, unknown bus)."""


@dataclass(frozen=True)
class Branch:
    """One transmission line of the DC network (eq. power flow range)."""

    from_bus: int  # case numbering (1-based)
    to_bus: int
    x_pu: float  # series reactance on the case base (of the parallel circuits together)
    rating_mw: float  # thermal limit P bar_bp (of the parallel circuits together)


@dataclass(frozen=True)
class UnitGroup:
    """``count`` identical thermal units at one bus, committed by one integer (clustered UC)."""

    name: str
    unit_type: str
    bus: int
    count: int
    p_max_mw: float  # per unit
    p_min_mw: float
    ramp_mw_per_period: float
    inertia_s: float  # H_g on the unit rating
    fr_max_mw: float  # primary response deliverable within t_gen_s, per unit
    marginal_cost_gbp_per_mwh: float  # c^gen_g (after the site cost factor)
    no_load_cost_gbp_per_h: float
    start_up_cost_gbp: float

    @property
    def unit_names(self) -> tuple[str, ...]:
        """Names of the individual units, e.g. CCGT_2_1 .. CCGT_2_5."""
        return tuple(f"{self.name}_{k + 1}" for k in range(self.count))

    @property
    def start_up_ramp_mw(self) -> float:
        """Output reachable in the period a unit starts or stops: max(Pmin, ramp)."""
        return max(self.p_min_mw, self.ramp_mw_per_period)


@dataclass(frozen=True)
class Renewable:
    """A converter-connected wind or PV plant (no inertia, curtailable at zero cost)."""

    name: str
    bus: int
    capacity_mw: float
    simbench_profile: str  # column of SimBench RESProfile.csv (p.u. of capacity)


@dataclass(frozen=True)
class FrequencySecurity:
    """Parameters of eqs. tso inertia, tso rocof, tso qss and tso nadir."""

    largest_loss_mw: float  # P^L
    lost_unit_inertia_s: float  # H^L
    f0_hz: float
    max_deviation_hz: float  # Delta f bar
    rocof_limit_hz_per_s: float
    t_gen_s: float
    t_ev_s: float

    @property
    def min_inertia_mws(self) -> float:
        """Smallest H_t meeting eq. tso rocof: P^L f0 / (2 RoCoF bar)."""
        return self.largest_loss_mw * self.f0_hz / (2.0 * self.rocof_limit_hz_per_s)


@dataclass(frozen=True)
class TsoCase:
    """The resolved transmission case: network, fleet, profiles and frequency parameters."""

    bus_numbers: tuple[int, ...]  # case numbering, in case order
    slack_bus: int
    base_mva: float
    angle_limit_rad: float
    branches: tuple[Branch, ...]
    units: tuple[UnitGroup, ...]
    renewables: tuple[Renewable, ...]
    demand_peak_mw: float
    demand_profile: str  # column (without "_pload") of SimBench LoadProfile.csv
    demand_bus_shares: dict[int, float]  # bus -> share of the system demand
    simbench_dataset: str
    frequency: FrequencySecurity
    ev_bus: int
    ev_p_max_mw: float
    config: dict[str, Any]  # the resolved configuration (for run folders)

    @property
    def bus_names(self) -> tuple[str, ...]:
        return tuple(str(b) for b in self.bus_numbers)

    def bus_index(self, bus: int) -> int:
        """0-based index of a bus in case numbering."""
        return self.bus_numbers.index(bus)

    @property
    def unit_names(self) -> tuple[str, ...]:
        return tuple(name for g in self.units for name in g.unit_names)

    def demand_mw(self, day: dt.date) -> np.ndarray:
        """System demand per period and bus, shape (96, n_buses)."""
        profile = simbench_day_profile(self.simbench_dataset, "load", self.demand_profile, day)
        annual_max = simbench_annual_max(self.simbench_dataset, "load", self.demand_profile)
        total = self.demand_peak_mw * profile / annual_max
        shares = np.array([self.demand_bus_shares.get(b, 0.0) for b in self.bus_numbers])
        return total[:, None] * shares[None, :]

    def renewable_available_mw(self, day: dt.date) -> np.ndarray:
        """Available output of every renewable plant per period, shape (96, n_renewables)."""
        cols = [
            r.capacity_mw
            * np.clip(
                simbench_day_profile(self.simbench_dataset, "res", r.simbench_profile, day),
                0.0,
                1.0,
            )
            for r in self.renewables
        ]
        return np.stack(cols, axis=1) if cols else np.zeros((PERIODS_PER_DAY, 0))


# ----------------------------------------------------------------------------- data readers


def matpower_case_path(name: str) -> Path:
    """Path of a MATPOWER case file shipped in the installed ``matpower`` package."""
    try:
        return matpower.case_path(name)
    except matpower.MatpowerCaseError as exc:
        raise CaseError(f"network.matpower_case: {exc}") from None


def read_matpower_case(name: str) -> dict[str, Any]:
    """``baseMVA`` and the bus/gen/branch/gencost matrices of a MATPOWER case file."""
    try:
        mpc = matpower.read_case(name)
        return {"baseMVA": mpc["baseMVA"]} | {
            key: matpower.matrix(mpc, name, key) for key in ("bus", "gen", "branch", "gencost")
        }
    except matpower.MatpowerCaseError as exc:
        raise CaseError(f"network.matpower_case: {exc}") from None


def _simbench(fn: Any, *args: Any, where: str = "") -> Any:
    """Call a ``tsodso_core.simbench`` reader; its SimbenchError becomes a CaseError."""
    try:
        return fn(*args)
    except simbench.SimbenchError as exc:
        raise CaseError(f"{where}{exc}") from None


def simbench_annual_max(dataset: str, kind: simbench.Kind, column: str) -> float:
    """The largest value over 2016 of a SimBench profile (see ``tsodso_core.simbench``)."""
    return _simbench(simbench.annual_max, dataset, kind, column)


def simbench_day_profile(
    dataset: str, kind: simbench.Kind, column: str, day: dt.date
) -> np.ndarray:
    """The 96 values of one day of 2016 (the day convention of ``tsodso_core.simbench``)."""
    return _simbench(simbench.day_values, dataset, kind, column, day)


# ----------------------------------------------------------------------------- loading

_SCHEMA: dict[str, Any] = {
    "network": {
        "matpower_case": str,
        "parallel_circuits": float,
        "angle_limit_rad": float,
        "slack_bus": int,
    },
    "demand": {"peak_mw": float, "simbench_profile": str, "bus_shares": (str, dict)},
    "simbench": {"dataset": str},
    "frequency": {
        "largest_loss_mw": float,
        "lost_unit_inertia_s": float,
        "f0_hz": float,
        "max_deviation_hz": float,
        "rocof_limit_hz_per_s": float,
        "t_gen_s": float,
        "t_ev_s": float,
    },
    "ev_aggregator": {"bus": int, "p_max_mw": float},
    "unit_types": dict,
    "units": list,
    "site_cost_factor": (str, float),
    "renewables": list,
}
_UNIT_TYPE_KEYS = {
    "p_max_mw": float,
    "p_min_mw": float,
    "ramp_mw_per_period": float,
    "inertia_s": float,
    "fr_max_mw": float,
    "marginal_cost_gbp_per_mwh": float,
    "no_load_cost_gbp_per_h": float,
    "start_up_cost_gbp": float,
}
_UNIT_KEYS = {"name": str, "type": str, "bus": int, "count": int}
_RES_KEYS = {"name": str, "bus": int, "capacity_mw": float, "simbench_profile": str}


def _check_type(where: str, value: Any, typ: Any) -> Any:
    """Check (and coerce int -> float) one value against the schema type."""
    types = typ if isinstance(typ, tuple) else (typ,)
    if float in types and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, bool) or not isinstance(value, types):
        names = " or ".join(t.__name__ for t in types)
        raise CaseError(f"{where}: expected {names}, got {type(value).__name__} {value!r}")
    return value


def _check_mapping(where: str, data: Any, schema: dict[str, Any]) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise CaseError(f"{where}: expected a mapping, got {type(data).__name__}")
    unknown = sorted(set(data) - set(schema))
    if unknown:
        raise CaseError(f"{where}: unknown key(s) {unknown}; allowed keys are {sorted(schema)}")
    missing = sorted(set(schema) - set(data))
    if missing:
        raise CaseError(f"{where}: missing key(s) {missing}")
    out = {}
    for key, typ in schema.items():
        sub = f"{where}.{key}" if where else key
        out[key] = (
            _check_mapping(sub, data[key], typ)
            if isinstance(typ, dict)
            else _check_type(sub, data[key], typ)
        )
    return out


def _merge(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """Deep-merge overrides (nested dicts or dotted keys like 'frequency.t_gen_s')."""
    out = copy.deepcopy(base)
    for key, value in overrides.items():
        parts = key.split(".")
        node = out
        for p in parts[:-1]:
            if p not in node or not isinstance(node[p], dict):
                raise CaseError(f"override {key!r}: {p!r} is not a section of the case")
            node = node[p]
        leaf = parts[-1]
        if isinstance(value, dict) and isinstance(node.get(leaf), dict):
            node[leaf] = _merge(node[leaf], value)
        else:
            node[leaf] = copy.deepcopy(value)
    return out


def load_tso_case(
    path_or_dict: str | Path | dict[str, Any], overrides: dict[str, Any] | None = None
) -> TsoCase:
    """Load, override and validate the transmission case; raise CaseError on bad input."""
    if isinstance(path_or_dict, dict):
        raw = copy.deepcopy(path_or_dict)
    else:
        import yaml

        path = Path(path_or_dict)
        if not path.exists():
            raise CaseError(f"case file {path} does not exist; pass config/cases/tso_6bus.yaml")
        raw = yaml.safe_load(path.read_text())
    if overrides:
        raw = _merge(raw, overrides)
    cfg = _check_mapping("", raw, _SCHEMA)

    net = cfg["network"]
    mpc = read_matpower_case(net["matpower_case"])
    bus_numbers = tuple(int(b) for b in mpc["bus"][:, 0])

    def check_bus(where: str, bus: int) -> int:
        if bus not in bus_numbers:
            raise CaseError(f"{where}: unknown bus {bus}; the case has buses {list(bus_numbers)}")
        return bus

    for key in ("parallel_circuits", "angle_limit_rad"):
        if net[key] <= 0:
            raise CaseError(f"network.{key} must be > 0, got {net[key]}")
    check_bus("network.slack_bus", net["slack_bus"])
    branches = []
    for row in mpc["branch"]:
        if row[10] == 0:  # out of service
            continue
        if row[5] <= 0:
            raise CaseError(f"{net['matpower_case']}: branch {row[:2]} has no rateA")
        n_par = net["parallel_circuits"]  # each case line stands for n identical circuits
        branches.append(
            Branch(int(row[0]), int(row[1]), float(row[3]) / n_par, float(row[5]) * n_par)
        )

    dem = cfg["demand"]
    if dem["peak_mw"] <= 0:
        raise CaseError(f"demand.peak_mw must be > 0, got {dem['peak_mw']}")
    if dem["bus_shares"] == "from_case":
        pd_mw = mpc["bus"][:, 2]
        shares = {b: float(p / pd_mw.sum()) for b, p in zip(bus_numbers, pd_mw, strict=True) if p}
    elif isinstance(dem["bus_shares"], dict):
        shares = {
            check_bus("demand.bus_shares", int(b)): float(
                _check_type("demand.bus_shares", v, float)
            )
            for b, v in dem["bus_shares"].items()
        }
        total = sum(shares.values())
        if total <= 0 or min(shares.values()) < 0:
            raise CaseError("demand.bus_shares must be >= 0 with a positive sum")
        shares = {b: v / total for b, v in shares.items()}
    else:
        raise CaseError("demand.bus_shares must be 'from_case' or a mapping bus -> share")

    fr = cfg["frequency"]
    for key, value in fr.items():
        if value <= 0:
            raise CaseError(f"frequency.{key} must be > 0, got {value}")
    if fr["max_deviation_hz"] >= fr["f0_hz"]:
        raise CaseError("frequency.max_deviation_hz must be smaller than f0_hz")
    freq = FrequencySecurity(**fr)

    # site cost factors from the case's linear gencost coefficients
    gen_buses = [int(b) for b in mpc["gen"][:, 0]]
    if cfg["site_cost_factor"] == "from_case":
        c1 = mpc["gencost"][:, -2]  # polynomial model: ... c1 c0
        site_factor = {b: float(c / c1.mean()) for b, c in zip(gen_buses, c1, strict=True)}
    elif isinstance(cfg["site_cost_factor"], float):
        site_factor = dict.fromkeys(gen_buses, cfg["site_cost_factor"])
    else:
        raise CaseError("site_cost_factor must be 'from_case' or a number")

    types: dict[str, dict[str, float]] = {}
    for tname, tdata in cfg["unit_types"].items():
        t = _check_mapping(f"unit_types.{tname}", tdata, _UNIT_TYPE_KEYS)
        if t["p_max_mw"] <= 0 or not 0 <= t["p_min_mw"] <= t["p_max_mw"]:
            raise CaseError(f"unit_types.{tname}: need 0 <= p_min_mw <= p_max_mw, p_max_mw > 0")
        for key in _UNIT_TYPE_KEYS:
            if key not in ("p_max_mw", "p_min_mw") and t[key] < 0:
                raise CaseError(f"unit_types.{tname}.{key} must be >= 0, got {t[key]}")
        types[tname] = t
    units = []
    names: set[str] = set()
    for k, udata in enumerate(cfg["units"]):
        u = _check_mapping(f"units[{k}]", udata, _UNIT_KEYS)
        if u["type"] not in types:
            raise CaseError(f"units[{k}].type {u['type']!r} is not one of {sorted(types)}")
        check_bus(f"units[{k}].bus", u["bus"])
        if u["bus"] not in site_factor:
            raise CaseError(
                f"units[{k}].bus {u['bus']} is not a generator site of the case "
                f"(sites: {sorted(site_factor)}); put thermal units at a site"
            )
        if u["count"] < 1:
            raise CaseError(f"units[{k}].count must be >= 1, got {u['count']}")
        if u["name"] in names:
            raise CaseError(f"units[{k}].name {u['name']!r} is used twice")
        names.add(u["name"])
        t = dict(types[u["type"]])
        t["marginal_cost_gbp_per_mwh"] *= site_factor[u["bus"]]
        units.append(
            UnitGroup(name=u["name"], unit_type=u["type"], bus=u["bus"], count=u["count"], **t)
        )
    if not units:
        raise CaseError("units: the case needs at least one thermal unit group")
    largest = max(g.p_max_mw for g in units)
    if largest > freq.largest_loss_mw + 1e-9:
        raise CaseError(
            f"a thermal unit of {largest} MW exceeds frequency.largest_loss_mw "
            f"({freq.largest_loss_mw} MW); the largest infeed loss must cover the largest unit"
        )

    dataset = cfg["simbench"]["dataset"]
    _simbench(simbench.dataset_dir, dataset, where="simbench.dataset: ")
    renewables = []
    for k, rdata in enumerate(cfg["renewables"]):
        r = _check_mapping(f"renewables[{k}]", rdata, _RES_KEYS)
        check_bus(f"renewables[{k}].bus", r["bus"])
        if r["capacity_mw"] < 0:
            raise CaseError(f"renewables[{k}].capacity_mw must be >= 0")
        _simbench(simbench.column, dataset, "res", r["simbench_profile"])
        renewables.append(Renewable(**r))
    _simbench(simbench.column, dataset, "load", dem["simbench_profile"])

    eva = cfg["ev_aggregator"]
    check_bus("ev_aggregator.bus", eva["bus"])
    if eva["p_max_mw"] < 0:
        raise CaseError("ev_aggregator.p_max_mw must be >= 0")

    return TsoCase(
        bus_numbers=bus_numbers,
        slack_bus=net["slack_bus"],
        base_mva=mpc["baseMVA"],
        angle_limit_rad=net["angle_limit_rad"],
        branches=tuple(branches),
        units=tuple(units),
        renewables=tuple(renewables),
        demand_peak_mw=dem["peak_mw"],
        demand_profile=dem["simbench_profile"],
        demand_bus_shares=shares,
        simbench_dataset=dataset,
        frequency=freq,
        ev_bus=eva["bus"],
        ev_p_max_mw=eva["p_max_mw"],
        config=raw,
    )
