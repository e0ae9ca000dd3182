"""Stage 2 grid: the DSO's SOC-relaxed branch-flow OPF per 15-minute tick and its P/Q-LMPs.

Model (paper Sec. III.B.7, eqs. dso obj … pf_dg), all powers in p.u. of the feeder base
S_base = ``feeder.base_mva`` (10 MVA), squared voltages ν and squared currents l in p.u.:

* eq. dso obj: min Σ_g (c^P_g P^dg_g + c^Q_g |Q^dg_g|) + λ^T (P^gd + ε^gd Q^gd), prices in GBP/kWh
  (GBP/kvarh) times S_base in kW gives GBP/h. Added terms: the voltage/ampacity slack penalties
  (:class:`GridSettings`) and a tiny loss tie-break (``loss_tiebreak_gbp_per_kwh``), see below.
* eqs. acpowerbalance / rcpowerbalance at every bus b, written as "supply − outflow + inflow =
  demand" with the demand (local load, EV charging) as the right-hand side; their duals are the
  P-LMPs / Q-LMPs. **Two deliberate differences from the printed equations:**
  (1) the printed balances have no loss term; the branch-flow model the paper cites
  (Baran & Wu; Farivar & Low) delivers P_pb − r_pb l_pb (Q_pb − x_pb l_pb) at the receiving end,
  and we use that form — without it l would be undetermined and the losses unpriced;
  (2) Q^ev is an *injection* (+ = into the grid), consistent with the reward eq. reward dso
  (+λ^Q Q^ev) and the EV interface; the printed rcpowerbalance lists Q^ev with the demand.
* eq. voltage_flow: ν_p = ν_b − 2(r P_bp + x Q_bp) + (r² + x²) l_bp for branch b → p.
* eq. thermal (the SOC relaxation): P_bp² + Q_bp² ≤ l_bp ν_b, a rotated second-order cone.
* eq. vol: v_min² − s^lo_b ≤ ν_b ≤ v_max² + s^hi_b; eq. ampacity: l_bp ≤ l̄_bp (1 + s^amp_bp);
  the slacks s ≥ 0 carry high costs so a tick always solves and violations are reported.
* eqs. acpowerdg, rcpowerdg, pf_dg: P̲ ≤ P^dg ≤ P̄, ‖(P^dg, Q^dg)‖ ≤ S̄, |Q^dg| ≤ P^dg tan(acos δ).
* PV: 0 ≤ P^pv ≤ availability (curtailable), ‖(P^pv, Q^pv)‖ ≤ inverter kVA.
* Root (substation) voltage fixed at ``v_root_pu``.

The relaxation is exact when the objective increases with losses (positive substation price or the
loss tie-break); ``relaxation_gap_pu`` reports max l ν − P² − Q² so a user can see it.

LMPs: with Clarabel's convention (min qᵀx s.t. Ax + s = b, s ∈ K; dual z), ∂cost*/∂b = −z; a
balance row's b is the demand in p.u., so the P-LMP in GBP/kWh = −z / S_base[kW]. A positive
P-LMP is the cost of one more kW of demand at that bus (same for Q in GBP/kvarh).

The fast path (:class:`DistFlowModel`) builds the sparse conic program once per feeder and per tick
only updates b and q (``clarabel.DefaultSolver.update``). :func:`build_cvxpy_problem` states the
same model in cvxpy, independently written, as the reference.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import clarabel
import numpy as np
import scipy.sparse as sp

from .feeder import Feeder, FeederError, load_feeder

# ----------------------------------------------------------------------------- devices


class SetupError(ValueError):
    """A device, setting or scenario entry that the DSO model cannot use."""


def _from_dict(cls: type, d: Mapping[str, Any]) -> Any:
    if not isinstance(d, Mapping):
        raise SetupError(f"{cls.__name__} needs a mapping of its fields, got {type(d).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - set(fields))
    if unknown:
        raise SetupError(
            f"unknown key(s) {', '.join(map(repr, unknown))} for {cls.__name__}: "
            f"allowed keys are {', '.join(fields)}"
        )
    missing = [
        n
        for n, f in fields.items()
        if n not in d
        and f.default is dataclasses.MISSING
        and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise SetupError(f"{cls.__name__} is missing key(s) {', '.join(map(repr, missing))}")
    try:
        return cls(**dict(d))
    except TypeError as e:
        raise SetupError(f"{cls.__name__}: {e}") from None


def _check_number(owner: str, name: str, value: float, lo: float | None = None) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SetupError(f"{owner}.{name} = {value!r} must be a finite number")
    if lo is not None and value < lo:
        raise SetupError(f"{owner}.{name} = {value} must be >= {lo}")


@dataclass(frozen=True)
class PvUnit:
    """A PV plant: ``bus`` (IEEE), installed DC/AC power ``installed_kw``, inverter rating
    ``inverter_kva`` (bounds √(P² + Q²)), SimBench profile name ``profile`` (PV1 … PV8)."""

    bus: int
    installed_kw: float
    inverter_kva: float
    profile: str = "PV1"

    def __post_init__(self) -> None:
        _check_number("PvUnit", "installed_kw", self.installed_kw, 0.0)
        _check_number("PvUnit", "inverter_kva", self.inverter_kva, 0.0)
        if not isinstance(self.profile, str):
            raise SetupError(f"PvUnit.profile = {self.profile!r} must be a SimBench PV name")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PvUnit:
        return _from_dict(cls, d)


@dataclass(frozen=True)
class DgUnit:
    """A dispatchable distributed generator (eqs. acpowerdg, rcpowerdg, pf_dg).

    ``min_power_factor`` is δ^dg (|Q| ≤ P tan(acos δ)); costs c^P in GBP/kWh and c^Q in GBP/kvarh
    (of |Q|) enter eq. dso obj.
    """

    bus: int
    p_min_kw: float
    p_max_kw: float
    s_max_kva: float
    min_power_factor: float
    cost_p_gbp_per_kwh: float
    cost_q_gbp_per_kvarh: float
    name: str = "dg"

    def __post_init__(self) -> None:
        for n in (
            "p_min_kw",
            "p_max_kw",
            "s_max_kva",
            "cost_p_gbp_per_kwh",
            "cost_q_gbp_per_kvarh",
        ):
            _check_number("DgUnit", n, getattr(self, n), 0.0)
        _check_number("DgUnit", "min_power_factor", self.min_power_factor)
        if not 0.0 < self.min_power_factor <= 1.0:
            raise SetupError(f"DgUnit.min_power_factor = {self.min_power_factor} must be in (0, 1]")
        if self.p_min_kw > self.p_max_kw or self.p_min_kw > self.s_max_kva:
            raise SetupError(
                f"DgUnit {self.name}: p_min_kw = {self.p_min_kw} exceeds p_max_kw = "
                f"{self.p_max_kw} or s_max_kva = {self.s_max_kva}: lower p_min_kw"
            )

    @property
    def tan_phi(self) -> float:
        return math.tan(math.acos(self.min_power_factor))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> DgUnit:
        return _from_dict(cls, d)


STATION_KINDS = ("home", "office")


@dataclass(frozen=True)
class ChargingStationGroup:
    """A group of chargers of one kind ("home" | "office") connected at IEEE bus ``bus``."""

    name: str
    kind: str
    bus: int

    def __post_init__(self) -> None:
        if self.kind not in STATION_KINDS:
            raise SetupError(
                f"charging station {self.name!r}: kind {self.kind!r} is unknown, use "
                f"{' or '.join(STATION_KINDS)}"
            )

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ChargingStationGroup:
        return _from_dict(cls, d)


@dataclass(frozen=True)
class GridSettings:
    """Operating limits and model parameters of the DSO OPF.

    * ``v_min_pu`` / ``v_max_pu``: eq. vol limits on |V| (0.95 / 1.05, the paper's Fig. 7 range).
    * ``v_root_pu``: fixed substation voltage (1.0, the cases' slack set point).
    * ``epsilon_gd``: ε^gd of eq. dso obj, the price of substation reactive power relative to
      λ^T. The paper gives no value; 0.05 is an assumption (reactive energy priced at a few per cent
      of active energy, the order of UK DNO excess-reactive-power charges).
    * ``voltage_slack_cost_gbp_per_h``: cost per p.u. of squared-voltage slack (1e5). High enough
      that DG redispatch, PV reactive power and curtailment are always used first: raising ν at the
      end of either feeder by DG costs of the order of 1e4 GBP/h per p.u.
    * ``ampacity_slack_cost_gbp_per_h``: cost per unit of relative overload of l̄ (1e5).
    * ``loss_tiebreak_gbp_per_kwh``: a tiny cost on losses (1e-4) so that l stays on the cone
      (relaxation exact) even when λ^T is 0; it shifts LMPs by at most ~1e-4 × marginal losses.
    * ``voltage_tol_pu`` / ``ampacity_tol_pct``: a violation smaller than this is not counted.
    """

    v_min_pu: float = 0.95
    v_max_pu: float = 1.05
    v_root_pu: float = 1.0
    epsilon_gd: float = 0.05
    voltage_slack_cost_gbp_per_h: float = 1e5
    ampacity_slack_cost_gbp_per_h: float = 1e5
    loss_tiebreak_gbp_per_kwh: float = 1e-4
    voltage_tol_pu: float = 1e-4
    ampacity_tol_pct: float = 0.01

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check_number("GridSettings", f.name, getattr(self, f.name))
        if not 0.0 < self.v_min_pu < self.v_max_pu:
            raise SetupError(
                f"GridSettings: need 0 < v_min_pu < v_max_pu, got {self.v_min_pu}, {self.v_max_pu}"
            )
        if not self.v_root_pu > 0.0:
            raise SetupError(f"GridSettings.v_root_pu = {self.v_root_pu} must be > 0")
        for n in (
            "voltage_slack_cost_gbp_per_h",
            "ampacity_slack_cost_gbp_per_h",
            "loss_tiebreak_gbp_per_kwh",
            "voltage_tol_pu",
            "ampacity_tol_pct",
            "epsilon_gd",
        ):
            _check_number("GridSettings", n, getattr(self, n), 0.0)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> GridSettings:
        return _from_dict(cls, d)


@dataclass(frozen=True)
class DsoSetup:
    """Everything that modifies a feeder for stage 2: devices, stations, settings, load scaling.

    ``load_scale`` multiplies every case load (1 = as cased); ``bus_types`` overrides the SimBench
    load type of the named IEEE buses (see ``profiles``).
    """

    feeder: str
    pv_units: tuple[PvUnit, ...] = ()
    dg_units: tuple[DgUnit, ...] = ()
    stations: tuple[ChargingStationGroup, ...] = ()
    settings: GridSettings = field(default_factory=GridSettings)
    load_scale: float = 1.0
    bus_types: dict[int, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_number("DsoSetup", "load_scale", self.load_scale, 0.0)
        feeder = load_feeder(self.feeder)
        for what, items in (("PV unit", self.pv_units), ("DG", self.dg_units)):
            for u in items:
                _bus(feeder, u.bus, f"{what} bus")
        for s in self.stations:
            _bus(feeder, s.bus, f"charging station {s.name!r} bus")
        for b in self.bus_types:
            _bus(feeder, b, "bus_types bus")
        names = [s.name for s in self.stations]
        if len(set(names)) != len(names):
            raise SetupError(f"charging station names {names} repeat: give each group its own name")

    @property
    def feeder_data(self) -> Feeder:
        return load_feeder(self.feeder)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> DsoSetup:
        """Build from a scenario mapping; lists of devices are lists of mappings."""
        if not isinstance(d, Mapping):
            raise SetupError("DsoSetup needs a mapping")
        allowed = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise SetupError(
                f"unknown key(s) {', '.join(map(repr, unknown))} for DsoSetup: allowed keys are "
                f"{', '.join(sorted(allowed))}"
            )
        if "feeder" not in d:
            raise SetupError("DsoSetup is missing key 'feeder' (ieee33 or ieee69)")
        return cls(
            feeder=d["feeder"],
            pv_units=tuple(PvUnit.from_dict(x) for x in d.get("pv_units", ())),
            dg_units=tuple(DgUnit.from_dict(x) for x in d.get("dg_units", ())),
            stations=tuple(ChargingStationGroup.from_dict(x) for x in d.get("stations", ())),
            settings=GridSettings.from_dict(d.get("settings", {})),
            load_scale=d.get("load_scale", 1.0),
            bus_types={int(k): str(v) for k, v in dict(d.get("bus_types", {})).items()},
        )

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self) | {
            "pv_units": [dataclasses.asdict(u) for u in self.pv_units],
            "dg_units": [dataclasses.asdict(u) for u in self.dg_units],
            "stations": [dataclasses.asdict(s) for s in self.stations],
        }


def _bus(feeder: Feeder, bus: Any, what: str) -> int:
    try:
        return feeder.bus_index(bus, what)
    except FeederError as e:
        raise SetupError(str(e)) from None


def default_setup(name: str) -> DsoSetup:
    """The "modified" feeders of the paper's case studies, with sizes chosen as follows.

    ieee33 (paper Sec. V.A, Fig. 7 discussion): one conventional diesel DG at bus 17 (the paper's
    location), PV near the substation at bus 3 (the paper's midday PV bus) and on three laterals,
    an office charging-station group at bus 3 (midday charging) and a home group at bus 13.
    ieee69 (paper Sec. V.D): eight charging-station groups (six home, two office — the paper's
    CS 8 is a working area) spread over the feeder's laterals, PV on five buses, one diesel DG at
    bus 61 (the feeder's largest load, at the weak end of lateral 53–65).

    Sizes: installed PV ≈ 43 % of the case's peak load (1.6 MWp on ≈3.7–3.8 MW), "high PV
    penetration" as in the paper; inverters 1.1 × kWp so they keep reactive headroom at full
    output. The diesel DG is a 500 kW / 625 kVA genset (rated 0.8 pf, the usual genset rating),
    δ = 0.8; cost 0.25 GBP/kWh ≈ fuel at ~0.9 GBP/litre for ~3.6 kWh_e per litre; c^Q = 0.01
    GBP/kvarh (assumption: wear and extra losses for reactive output). Load profile types follow the
    profiles module's default mapping.
    """
    if name == "ieee33":
        pv = (
            PvUnit(bus=3, installed_kw=500.0, inverter_kva=550.0, profile="PV1"),
            PvUnit(bus=14, installed_kw=300.0, inverter_kva=330.0, profile="PV2"),
            PvUnit(bus=25, installed_kw=400.0, inverter_kva=440.0, profile="PV3"),
            PvUnit(bus=30, installed_kw=400.0, inverter_kva=440.0, profile="PV4"),
        )
        dg = (_diesel(17),)
        cs = (
            ChargingStationGroup(name="office", kind="office", bus=3),
            ChargingStationGroup(name="home", kind="home", bus=13),
        )
    elif name == "ieee69":
        pv = (
            PvUnit(bus=12, installed_kw=300.0, inverter_kva=330.0, profile="PV1"),
            PvUnit(bus=27, installed_kw=300.0, inverter_kva=330.0, profile="PV2"),
            PvUnit(bus=50, installed_kw=400.0, inverter_kva=440.0, profile="PV3"),
            PvUnit(bus=64, installed_kw=400.0, inverter_kva=440.0, profile="PV4"),
            PvUnit(bus=35, installed_kw=200.0, inverter_kva=220.0, profile="PV5"),
        )
        dg = (_diesel(61),)
        cs = (
            ChargingStationGroup(name="cs1", kind="home", bus=11),
            ChargingStationGroup(name="cs2", kind="office", bus=21),
            ChargingStationGroup(name="cs3", kind="home", bus=27),
            ChargingStationGroup(name="cs4", kind="home", bus=35),
            ChargingStationGroup(name="cs5", kind="home", bus=46),
            ChargingStationGroup(name="cs6", kind="home", bus=50),
            ChargingStationGroup(name="cs7", kind="home", bus=65),
            ChargingStationGroup(name="cs8", kind="office", bus=61),
        )
    else:
        raise SetupError(f"no default setup for feeder {name!r}: use ieee33 or ieee69")
    return DsoSetup(feeder=name, pv_units=pv, dg_units=dg, stations=cs)


def _diesel(bus: int) -> DgUnit:
    return DgUnit(
        bus=bus,
        p_min_kw=0.0,
        p_max_kw=500.0,
        s_max_kva=625.0,
        min_power_factor=0.8,
        cost_p_gbp_per_kwh=0.25,
        cost_q_gbp_per_kvarh=0.01,
        name="diesel",
    )


# ----------------------------------------------------------------------------- results


@dataclass(frozen=True, eq=False)
class TickResult:
    """The settled state of one tick (field names mirror tsodso_msgs/GridState).

    Arrays over buses follow ``bus`` (IEEE order); arrays over branches follow
    ``branch_from_bus``/``branch_to_bus`` (oriented away from the substation); flows are the
    sending-end flows. ``cost_gbp_per_h`` is eq. dso obj (DG + substation purchase);
    ``objective_gbp_per_h`` adds slack penalties and the loss tie-break (what the LMPs are the
    derivatives of).
    """

    bus: np.ndarray
    p_lmp_gbp_per_kwh: np.ndarray
    q_lmp_gbp_per_kvarh: np.ndarray
    voltage_pu: np.ndarray
    p_inj_kw: np.ndarray
    q_inj_kvar: np.ndarray
    branch_from_bus: np.ndarray
    branch_to_bus: np.ndarray
    branch_p_kw: np.ndarray
    branch_q_kvar: np.ndarray
    branch_loading_pct: np.ndarray
    losses_kw: float
    substation_p_kw: float
    substation_q_kvar: float
    substation_price_gbp_per_kwh: float
    dg_p_kw: np.ndarray
    dg_q_kvar: np.ndarray
    pv_p_kw: np.ndarray
    pv_q_kvar: np.ndarray
    pv_curtailment_kw: np.ndarray
    relaxation_gap_pu: float
    feasible: bool
    n_voltage_violations: int
    n_ampacity_violations: int
    max_voltage_violation_pu: float
    max_ampacity_violation_pct: float
    solver_status: str
    solve_time_ms: float
    cost_gbp_per_h: float
    objective_gbp_per_h: float
    iterations: int


class DistFlowSolveError(RuntimeError):
    """The conic solver did not reach an optimum (numerical trouble, not infeasibility)."""


# ----------------------------------------------------------------------------- tick inputs


@dataclass(frozen=True, eq=False)
class _TickData:
    load_p_pu: np.ndarray  # demand per bus (load + EV charging), p.u.
    load_q_pu: np.ndarray  # reactive demand per bus (load − EV injection), p.u.
    pv_avail_pu: np.ndarray
    price_gbp_per_kwh: float
    raw_load_p_kw: np.ndarray
    raw_load_q_kvar: np.ndarray
    ev_p_kw: np.ndarray
    ev_q_kvar: np.ndarray
    pv_avail_kw: np.ndarray


class _Layout:
    """Index ranges of the decision vector x."""

    def __init__(self, n: int, m: int, g: int, k: int) -> None:
        pos = 0

        def take(size: int) -> slice:
            nonlocal pos
            s = slice(pos, pos + size)
            pos += size
            return s

        self.pg = pos
        self.qg = pos + 1
        pos += 2
        self.P = take(m)
        self.Q = take(m)
        self.l = take(m)
        self.v = take(n)
        self.pdg = take(g)
        self.qdg = take(g)
        self.tdg = take(g)
        self.ppv = take(k)
        self.qpv = take(k)
        self.sv = take(n)  # one voltage slack per bus serves both limits (only one can bind)
        self.sa = take(m)
        self.size = pos


def _arange(s: slice) -> np.ndarray:
    return np.arange(s.start, s.stop)


class DistFlowModel:
    """The DSO OPF of one feeder, built once; :meth:`solve_tick` updates the data and solves.

    ``pv_units`` and ``dg_units`` fix the devices (their order is the order of ``pv_*``/``dg_*``
    in results). Solver tolerance ``tol`` applies to Clarabel's gap and feasibility criteria.
    """

    def __init__(
        self,
        feeder: Feeder,
        pv_units: Sequence[PvUnit] = (),
        dg_units: Sequence[DgUnit] = (),
        settings: GridSettings | None = None,
        tol: float = 1e-8,
        refinement_steps: int = 1,
    ) -> None:
        self.feeder = feeder
        self.pv_units = tuple(pv_units)
        self.dg_units = tuple(dg_units)
        self.settings = settings or GridSettings()
        self.pv_bus_idx = np.array(
            [_bus(feeder, u.bus, "PV unit bus") for u in self.pv_units], dtype=int
        )
        self.dg_bus_idx = np.array(
            [_bus(feeder, u.bus, "DG bus") for u in self.dg_units], dtype=int
        )
        self.tol = float(tol)
        self.refinement_steps = int(refinement_steps)
        self._build()

    @classmethod
    def from_setup(
        cls, setup: DsoSetup, tol: float = 1e-8, refinement_steps: int = 1
    ) -> DistFlowModel:
        """The model of a :class:`DsoSetup` (its feeder, PV, DG and settings)."""
        return cls(
            setup.feeder_data, setup.pv_units, setup.dg_units, setup.settings, tol, refinement_steps
        )

    # -------------------------------------------------------------- build once
    def _build(self) -> None:
        f, s = self.feeder, self.settings
        n, m, g, k = f.n_bus, f.n_branch, len(self.dg_units), len(self.pv_units)
        L = self.layout = _Layout(n, m, g, k)
        fr, to, r, x = f.branch_from, f.branch_to, f.r_pu, f.x_pu
        sb_kw = f.base_kva
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        vals: list[np.ndarray] = []
        row = 0

        def add(rr: Any, cc: Any, vv: Any) -> None:
            rr, cc, vv = np.broadcast_arrays(np.asarray(rr), np.asarray(cc), np.asarray(vv, float))
            rows.append(rr.ravel())
            cols.append(cc.ravel())
            vals.append(vv.ravel())

        b_const: list[np.ndarray] = []
        br = np.arange(m)
        # --- zero cone: P balance (n), Q balance (n), voltage drop (m), root voltage (1)
        self.row_pbal = row
        for flow, drop, off in ((L.P, r, 0), (L.Q, x, 1)):
            base = row
            add(base + f.root, L.pg + off, 1.0)
            add(base + fr, _arange(flow), -1.0)  # outflow at sending end
            add(base + to, _arange(flow), 1.0)  # inflow at receiving end …
            add(base + to, _arange(L.l), -drop)  # … less the branch's losses
            if off == 0:
                add(base + self.dg_bus_idx, _arange(L.pdg), 1.0)
                add(base + self.pv_bus_idx, _arange(L.ppv), 1.0)
            else:
                add(base + self.dg_bus_idx, _arange(L.qdg), 1.0)
                add(base + self.pv_bus_idx, _arange(L.qpv), 1.0)
            b_const.append(np.zeros(n))  # demand, per tick
            row += n
        self.row_qbal = self.row_pbal + n
        self.row_vdrop = row
        add(row + br, L.v.start + to, 1.0)
        add(row + br, L.v.start + fr, -1.0)
        add(row + br, L.P.start + br, 2.0 * r)
        add(row + br, L.Q.start + br, 2.0 * x)
        add(row + br, L.l.start + br, -(r**2 + x**2))
        b_const.append(np.zeros(m))
        row += m
        add(row, L.v.start + f.root, 1.0)
        b_const.append(np.array([s.v_root_pu**2]))
        row += 1
        n_zero = row
        # --- nonnegative cone (b − A x ≥ 0)
        vmax2, vmin2 = s.v_max_pu**2, s.v_min_pu**2
        bus = np.arange(n)
        add(row + bus, L.v.start + bus, 1.0)  # ν ≤ v̄² + s (eq. vol, upper)
        add(row + bus, L.sv.start + bus, -1.0)
        b_const.append(np.full(n, vmax2))
        row += n
        add(row + bus, L.v.start + bus, -1.0)  # −ν ≤ −v̲² + s (eq. vol, lower)
        add(row + bus, L.sv.start + bus, -1.0)
        b_const.append(np.full(n, -vmin2))
        row += n
        lmax = f.ampacity_pu**2
        add(row + br, L.l.start + br, 1.0)
        add(row + br, L.sa.start + br, -lmax)
        b_const.append(lmax.copy())
        row += m
        for sl_ in (L.sv, L.sa):
            size = sl_.stop - sl_.start
            add(row + np.arange(size), _arange(sl_), -1.0)
            b_const.append(np.zeros(size))
            row += size
        gi = np.arange(g)
        tan = np.array([u.tan_phi for u in self.dg_units])
        pmax = np.array([u.p_max_kw for u in self.dg_units]) / sb_kw
        pmin = np.array([u.p_min_kw for u in self.dg_units]) / sb_kw
        smax_dg = np.array([u.s_max_kva for u in self.dg_units]) / sb_kw
        add(row + gi, L.pdg.start + gi, 1.0)  # P ≤ P̄ (eq. acpowerdg)
        b_const.append(pmax)
        row += g
        add(row + gi, L.pdg.start + gi, -1.0)  # −P ≤ −P̲
        b_const.append(-pmin)
        row += g
        for sign in (1.0, -1.0):  # ±Q ≤ P tan(acos δ) (eq. pf_dg)
            add(row + gi, L.qdg.start + gi, sign)
            add(row + gi, L.pdg.start + gi, -tan)
            b_const.append(np.zeros(g))
            row += g
        for sign in (1.0, -1.0):  # t ≥ ±Q  (t = |Q| in the objective)
            add(row + gi, L.qdg.start + gi, sign)
            add(row + gi, L.tdg.start + gi, -1.0)
            b_const.append(np.zeros(g))
            row += g
        ki = np.arange(k)
        self.row_pv_avail = row
        add(row + ki, L.ppv.start + ki, 1.0)  # P^pv ≤ availability (per tick)
        b_const.append(np.zeros(k))
        row += k
        add(row + ki, L.ppv.start + ki, -1.0)
        b_const.append(np.zeros(k))
        row += k
        n_nonneg = row - n_zero
        # --- second-order cones
        soc_dims: list[int] = []
        for j in range(m):  # eq. thermal: ‖(2P, 2Q, l − ν_from)‖ ≤ l + ν_from
            vf = L.v.start + fr[j]
            add([row, row], [L.l.start + j, vf], [-1.0, -1.0])
            add([row + 1, row + 1], [L.l.start + j, vf], [-1.0, 1.0])
            add(row + 2, L.P.start + j, -2.0)
            add(row + 3, L.Q.start + j, -2.0)
            b_const.append(np.zeros(4))
            soc_dims.append(4)
            row += 4
        for j in range(g):  # eq. rcpowerdg: ‖(P, Q)‖ ≤ S̄
            add(row + 1, L.pdg.start + j, -1.0)
            add(row + 2, L.qdg.start + j, -1.0)
            b_const.append(np.array([smax_dg[j], 0.0, 0.0]))
            soc_dims.append(3)
            row += 3
        for j, u in enumerate(self.pv_units):  # PV inverter: ‖(P, Q)‖ ≤ S_inv
            add(row + 1, L.ppv.start + j, -1.0)
            add(row + 2, L.qpv.start + j, -1.0)
            b_const.append(np.array([u.inverter_kva / sb_kw, 0.0, 0.0]))
            soc_dims.append(3)
            row += 3
        self.n_rows = row
        self.A = sp.csc_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(row, L.size),
        )
        self.A.sum_duplicates()
        self.b0 = np.concatenate(b_const)
        self.cones = [clarabel.ZeroConeT(n_zero), clarabel.NonnegativeConeT(n_nonneg)] + [
            clarabel.SecondOrderConeT(d) for d in soc_dims
        ]
        # --- objective (GBP/h); the substation terms are set per tick
        q = np.zeros(L.size)
        q[_arange(L.pdg)] = [u.cost_p_gbp_per_kwh * sb_kw for u in self.dg_units]
        q[_arange(L.tdg)] = [u.cost_q_gbp_per_kvarh * sb_kw for u in self.dg_units]
        q[_arange(L.l)] = s.loss_tiebreak_gbp_per_kwh * sb_kw * r
        q[_arange(L.sv)] = s.voltage_slack_cost_gbp_per_h
        q[_arange(L.sa)] = s.ampacity_slack_cost_gbp_per_h
        self.q0 = q
        self.P = sp.csc_matrix((L.size, L.size))
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = self.tol
        st.presolve_enable = False  # keeps every row, so data updates stay allowed
        # One refinement step per KKT solve: the default (up to 10 steps to 1e-13) doubles the
        # solve time; with one step LMPs still match a 1e-10 solve to ~1e-3 relative.
        st.iterative_refinement_max_iter = self.refinement_steps
        self._settings = st
        self._solver: Any = None

    # -------------------------------------------------------------- per tick
    def tick_data(
        self,
        load_p_kw: Any,
        load_q_kvar: Any,
        pv_avail_kw: Any = None,
        price_gbp_per_kwh: float = 0.0,
        ev_p_kw: Any = None,
        ev_q_kvar: Any = None,
    ) -> _TickData:
        """Validate one tick's data (shapes, finiteness) and convert it to p.u."""
        f = self.feeder
        lp = f.check_bus_array(load_p_kw, "load_p_kw")
        lq = f.check_bus_array(load_q_kvar, "load_q_kvar")
        ep = f.check_bus_array(0.0 if ev_p_kw is None else ev_p_kw, "ev_p_kw")
        eq = f.check_bus_array(0.0 if ev_q_kvar is None else ev_q_kvar, "ev_q_kvar")
        k = len(self.pv_units)
        pv = np.zeros(k) if pv_avail_kw is None else np.asarray(pv_avail_kw, dtype=float)
        if pv.shape != (k,):
            raise FeederError(
                f"pv_avail_kw has shape {pv.shape}, the model has {k} PV units: give one value per "
                "PV unit in setup order"
            )
        if not np.all(np.isfinite(pv)) or np.any(pv < 0):
            raise FeederError("pv_avail_kw must be finite and >= 0 (kW available per PV unit)")
        price = float(price_gbp_per_kwh)
        if not math.isfinite(price):
            raise FeederError(
                f"price_gbp_per_kwh = {price_gbp_per_kwh} is not finite: give the substation "
                "price λ^T of this tick in GBP/kWh"
            )
        sb = f.base_kva
        return _TickData(
            load_p_pu=(lp + ep) / sb,
            load_q_pu=(lq - eq) / sb,
            pv_avail_pu=pv / sb,
            price_gbp_per_kwh=price,
            raw_load_p_kw=lp,
            raw_load_q_kvar=lq,
            ev_p_kw=ep,
            ev_q_kvar=eq,
            pv_avail_kw=pv,
        )

    def _b_q(self, d: _TickData) -> tuple[np.ndarray, np.ndarray]:
        n, k = self.feeder.n_bus, len(self.pv_units)
        b = self.b0.copy()
        b[self.row_pbal : self.row_pbal + n] = d.load_p_pu
        b[self.row_qbal : self.row_qbal + n] = d.load_q_pu
        b[self.row_pv_avail : self.row_pv_avail + k] = d.pv_avail_pu
        q = self.q0.copy()
        sb = self.feeder.base_kva
        q[self.layout.pg] = d.price_gbp_per_kwh * sb
        q[self.layout.qg] = d.price_gbp_per_kwh * self.settings.epsilon_gd * sb
        return b, q

    def solve_tick(
        self,
        load_p_kw: Any,
        load_q_kvar: Any,
        pv_avail_kw: Any = None,
        price_gbp_per_kwh: float = 0.0,
        ev_p_kw: Any = None,
        ev_q_kvar: Any = None,
    ) -> TickResult:
        """Solve one tick. Loads in kW/kvar per bus (demand +), PV availability per unit (kW),
        substation price λ^T (GBP/kWh), EV P per bus (kW, + = charging) and Q (kvar, + = into
        the grid). ``solve_time_ms`` covers the data update, the solve and the read-out."""
        t0 = time.perf_counter()
        d = self.tick_data(
            load_p_kw, load_q_kvar, pv_avail_kw, price_gbp_per_kwh, ev_p_kw, ev_q_kvar
        )
        b, q = self._b_q(d)
        if self._solver is not None and self._solver.is_data_update_allowed():
            self._solver.update(q=q, b=b)
        else:
            self._solver = clarabel.DefaultSolver(self.P, q, self.A, b, self.cones, self._settings)
        sol = self._solver.solve()
        status = str(sol.status)
        if status not in ("Solved", "AlmostSolved"):
            self._solver = None
            raise DistFlowSolveError(
                f"Clarabel stopped with status {status} on feeder {self.feeder.name}: the data "
                "are badly scaled or extreme (check loads and prices); the slacks make every "
                "finite tick feasible, so this is numerical"
            )
        x = np.asarray(sol.x)
        z = np.asarray(sol.z)
        obj = float(np.dot(q, x))
        n = self.feeder.n_bus
        lam_p = -z[self.row_pbal : self.row_pbal + n] / self.feeder.base_kva
        lam_q = -z[self.row_qbal : self.row_qbal + n] / self.feeder.base_kva
        res = self._result(d, x, lam_p, lam_q, status, obj, int(sol.iterations))
        ms = (time.perf_counter() - t0) * 1000.0
        return dataclasses.replace(res, solve_time_ms=ms)

    def _result(
        self,
        d: _TickData,
        x: np.ndarray,
        lam_p: np.ndarray,
        lam_q: np.ndarray,
        status: str,
        objective: float,
        iterations: int,
    ) -> TickResult:
        """Read a primal solution (in this model's layout) and LMPs into a TickResult."""
        f, s, L = self.feeder, self.settings, self.layout
        sb = f.base_kva
        P, Q, lsq, nu = x[L.P], x[L.Q], x[L.l], x[L.v]
        v = np.sqrt(np.clip(nu, 0.0, None))
        pdg, qdg, ppv, qpv = x[L.pdg], x[L.qdg], x[L.ppv], x[L.qpv]
        p_inj = -(d.raw_load_p_kw + d.ev_p_kw)
        q_inj = -d.raw_load_q_kvar + d.ev_q_kvar
        np.add.at(p_inj, self.dg_bus_idx, pdg * sb)
        np.add.at(q_inj, self.dg_bus_idx, qdg * sb)
        np.add.at(p_inj, self.pv_bus_idx, ppv * sb)
        np.add.at(q_inj, self.pv_bus_idx, qpv * sb)
        loading = 100.0 * np.sqrt(np.clip(lsq, 0.0, None)) / f.ampacity_pu
        v_viol = np.maximum(0.0, np.maximum(v - s.v_max_pu, s.v_min_pu - v))
        a_viol = np.maximum(0.0, loading - 100.0)
        n_v = int(np.sum(v_viol > s.voltage_tol_pu))
        n_a = int(np.sum(a_viol > s.ampacity_tol_pct))
        gap = lsq * nu[f.branch_from] - P**2 - Q**2
        price = d.price_gbp_per_kwh
        cost = float(
            sum(u.cost_p_gbp_per_kwh * pdg[j] * sb for j, u in enumerate(self.dg_units))
            + sum(u.cost_q_gbp_per_kvarh * abs(qdg[j]) * sb for j, u in enumerate(self.dg_units))
            + price * (x[L.pg] + s.epsilon_gd * x[L.qg]) * sb
        )
        return TickResult(
            bus=np.asarray(f.bus_numbers),
            p_lmp_gbp_per_kwh=lam_p,
            q_lmp_gbp_per_kvarh=lam_q,
            voltage_pu=v,
            p_inj_kw=p_inj,
            q_inj_kvar=q_inj,
            branch_from_bus=f.branch_from_bus,
            branch_to_bus=f.branch_to_bus,
            branch_p_kw=P * sb,
            branch_q_kvar=Q * sb,
            branch_loading_pct=loading,
            losses_kw=float(np.dot(f.r_pu, lsq) * sb),
            substation_p_kw=float(x[L.pg] * sb),
            substation_q_kvar=float(x[L.qg] * sb),
            substation_price_gbp_per_kwh=price,
            dg_p_kw=pdg * sb,
            dg_q_kvar=qdg * sb,
            pv_p_kw=ppv * sb,
            pv_q_kvar=qpv * sb,
            pv_curtailment_kw=np.clip(d.pv_avail_kw - ppv * sb, 0.0, None),
            relaxation_gap_pu=float(gap.max()) if len(gap) else 0.0,
            feasible=(n_v == 0 and n_a == 0),
            n_voltage_violations=n_v,
            n_ampacity_violations=n_a,
            max_voltage_violation_pu=float(v_viol.max()),
            max_ampacity_violation_pct=float(a_viol.max()) if len(a_viol) else 0.0,
            solver_status=status,
            solve_time_ms=0.0,
            cost_gbp_per_h=cost,
            objective_gbp_per_h=objective,
            iterations=iterations,
        )


# ----------------------------------------------------------------------------- cvxpy reference


def build_cvxpy_problem(model: DistFlowModel, data: _TickData) -> tuple[Any, dict[str, Any]]:
    """The same OPF as :class:`DistFlowModel` written directly in cvxpy (the reference).

    Returns the problem and a dict of its variables and the balance constraints (``pbal``,
    ``qbal``, lists over buses).
    """
    import cvxpy as cp

    f, s = model.feeder, model.settings
    n, m = f.n_bus, f.n_branch
    sb = f.base_kva
    r, x = f.r_pu, f.x_pu
    pg, qg = cp.Variable(), cp.Variable()
    P, Q, lsq, nu = cp.Variable(m), cp.Variable(m), cp.Variable(m), cp.Variable(n)
    g, k = len(model.dg_units), len(model.pv_units)
    pdg, qdg = cp.Variable(g), cp.Variable(g)
    ppv, qpv = cp.Variable(k), cp.Variable(k)
    sv, sa = cp.Variable(n, nonneg=True), cp.Variable(m, nonneg=True)
    cons: list[Any] = []
    pbal, qbal = [], []
    for i in range(n):
        out_j = np.flatnonzero(f.branch_from == i)
        in_j = np.flatnonzero(f.branch_to == i)
        p_sup: Any = 0.0
        q_sup: Any = 0.0
        if i == f.root:
            p_sup, q_sup = pg, qg
        for j in np.flatnonzero(model.dg_bus_idx == i):
            p_sup, q_sup = p_sup + pdg[j], q_sup + qdg[j]
        for j in np.flatnonzero(model.pv_bus_idx == i):
            p_sup, q_sup = p_sup + ppv[j], q_sup + qpv[j]
        for j in in_j:
            p_sup = p_sup + P[j] - r[j] * lsq[j]
            q_sup = q_sup + Q[j] - x[j] * lsq[j]
        for j in out_j:
            p_sup, q_sup = p_sup - P[j], q_sup - Q[j]
        pbal.append(p_sup == data.load_p_pu[i])
        qbal.append(q_sup == data.load_q_pu[i])
    cons += pbal + qbal
    fr, to = f.branch_from, f.branch_to
    cons.append(
        nu[to]
        == nu[fr] - 2 * (cp.multiply(r, P) + cp.multiply(x, Q)) + cp.multiply(r**2 + x**2, lsq)
    )
    cons.append(nu[f.root] == s.v_root_pu**2)
    for j in range(m):
        cons.append(cp.SOC(lsq[j] + nu[fr[j]], cp.hstack([2 * P[j], 2 * Q[j], lsq[j] - nu[fr[j]]])))
    cons += [nu <= s.v_max_pu**2 + sv, nu >= s.v_min_pu**2 - sv]
    lmax = f.ampacity_pu**2
    cons.append(lsq <= cp.multiply(lmax, 1 + sa))
    dg_cost: Any = 0.0
    for j, u in enumerate(model.dg_units):
        cons += [pdg[j] >= u.p_min_kw / sb, pdg[j] <= u.p_max_kw / sb]
        cons.append(cp.norm(cp.hstack([pdg[j], qdg[j]])) <= u.s_max_kva / sb)
        cons.append(cp.abs(qdg[j]) <= u.tan_phi * pdg[j])
        dg_cost = dg_cost + sb * (
            u.cost_p_gbp_per_kwh * pdg[j] + u.cost_q_gbp_per_kvarh * cp.abs(qdg[j])
        )
    for j, u in enumerate(model.pv_units):
        cons += [ppv[j] >= 0, ppv[j] <= data.pv_avail_pu[j]]
        cons.append(cp.norm(cp.hstack([ppv[j], qpv[j]])) <= u.inverter_kva / sb)
    price = data.price_gbp_per_kwh
    obj = (
        dg_cost
        + price * sb * (pg + s.epsilon_gd * qg)
        + s.voltage_slack_cost_gbp_per_h * cp.sum(sv)
        + s.ampacity_slack_cost_gbp_per_h * cp.sum(sa)
        + s.loss_tiebreak_gbp_per_kwh * sb * (r @ lsq)
    )
    prob = cp.Problem(cp.Minimize(obj), cons)
    handles = dict(
        pg=pg, qg=qg, P=P, Q=Q, l=lsq, v=nu, pdg=pdg, qdg=qdg, ppv=ppv, qpv=qpv,
        sv=sv, sa=sa, pbal=pbal, qbal=qbal,
    )  # fmt: skip
    return prob, handles


def solve_cvxpy_tick(
    model: DistFlowModel,
    load_p_kw: Any,
    load_q_kvar: Any,
    pv_avail_kw: Any = None,
    price_gbp_per_kwh: float = 0.0,
    ev_p_kw: Any = None,
    ev_q_kvar: Any = None,
) -> TickResult:
    """Build the cvxpy problem for this tick from scratch, solve it with Clarabel, read it out.

    This is the reference for the fast path and the "rebuild every tick" baseline of the
    benchmark. ``solve_time_ms`` covers the build, the canonicalisation and the solve.
    """
    import cvxpy as cp

    t0 = time.perf_counter()
    d = model.tick_data(load_p_kw, load_q_kvar, pv_avail_kw, price_gbp_per_kwh, ev_p_kw, ev_q_kvar)
    prob, h = build_cvxpy_problem(model, d)
    tol = model.tol
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol)
    if prob.status not in ("optimal", "optimal_inaccurate"):
        raise DistFlowSolveError(f"cvxpy/Clarabel status {prob.status} on {model.feeder.name}")
    L = model.layout
    x = np.zeros(L.size)
    x[L.pg], x[L.qg] = h["pg"].value, h["qg"].value
    for name in ("P", "Q", "l", "v", "pdg", "qdg", "ppv", "qpv", "sv", "sa"):
        x[getattr(L, name)] = np.atleast_1d(h[name].value)
    x[L.tdg] = np.abs(x[L.qdg])
    sb = model.feeder.base_kva
    # cvxpy's equality duals y enter its Lagrangian as obj + y·(lhs − rhs), so ∂obj*/∂rhs = −y;
    # the balance's right-hand side is the demand, so the LMP is −y / S_base (checked in tests).
    lam_p = -np.array([c.dual_value for c in h["pbal"]], dtype=float) / sb
    lam_q = -np.array([c.dual_value for c in h["qbal"]], dtype=float) / sb
    res = model._result(d, x, lam_p, lam_q, str(prob.status), float(prob.value), 0)
    return dataclasses.replace(res, solve_time_ms=(time.perf_counter() - t0) * 1000.0)
