"""The EV fleet: per-vehicle technical parameters and each day's mobility (paper Sec. III.A, III.B).

A fleet of ``n_ev`` simulated EV agents is spread over charging-station groups of two types:

* ``home``: the EV is plugged in at midnight (it arrived the evening before), leaves in the
  morning, is away during the day and plugs in again in the evening until midnight.
* ``office``: the EV is away (at home) at midnight, arrives in the morning, leaves in the
  evening and is away until midnight.

So every EV has exactly one departure and one arrival per day. Days are independent episodes
(as in the paper, Sec. V.A.3): the energy at the start of each day is drawn afresh.

Per-EV parameters (battery, E̲/Ē, P̄, S̄, η) are drawn once per scenario from the seeded
generator; mobility (arrival, departure, initial energy, trip energy) once per day. While away, the
energy falls by the trip energy spread evenly over the away ticks (eq. ev storage soc, A=0). The
energy target at a departure is E̲ + the trip energy of the trip that follows + a margin, so an EV
that leaves at its target never drops below E̲ on the road.

Each agent stands for ``cohort_size`` identical vehicles (see ``tsodso_core.ev_forecast``); all kW
and kWh here are ONE vehicle's.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from tsodso_core.clock import TICK_H, TICKS_PER_DAY
from tsodso_core.ev_forecast import EvFleetForecast
from tsodso_core.typed_mapping import from_mapping

STATION_TYPES = ("home", "office")
HOME, OFFICE = 0, 1  # codes of STATION_TYPES in Fleet.station_type


class FleetConfigError(ValueError):
    """A fleet/mobility configuration or station list is malformed."""


# --------------------------------------------------------------------------------------------
# distributions


@dataclass(frozen=True)
class TruncNormal:
    """Normal(mean, std) truncated to [low, high]; std = 0 gives the constant ``mean``."""

    mean: float
    std: float
    low: float
    high: float

    def __post_init__(self) -> None:
        vals = (self.mean, self.std, self.low, self.high)
        if not all(np.isfinite(v) for v in vals):
            raise FleetConfigError(f"truncated normal {self} has a non-finite parameter")
        if self.std < 0 or self.low > self.high:
            raise FleetConfigError(f"truncated normal {self}: need std >= 0 and low <= high")
        if self.std == 0 and not self.low <= self.mean <= self.high:
            raise FleetConfigError(f"truncated normal {self}: with std = 0, mean must be in bounds")

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        if self.std == 0 or self.low == self.high:
            return np.full(size, float(np.clip(self.mean, self.low, self.high)))
        a = (self.low - self.mean) / self.std
        b = (self.high - self.mean) / self.std
        out = stats.truncnorm.rvs(a, b, loc=self.mean, scale=self.std, size=size, random_state=rng)
        return np.clip(np.asarray(out, dtype=float), self.low, self.high)


@dataclass(frozen=True)
class Uniform:
    """Uniform on [low, high]."""

    low: float
    high: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.low) and np.isfinite(self.high)) or self.low > self.high:
            raise FleetConfigError(f"uniform {self}: need finite low <= high")

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        return rng.uniform(self.low, self.high, size=size)


@dataclass(frozen=True)
class Choice:
    """A discrete choice among ``values`` with ``probabilities`` (summing to 1)."""

    values: tuple[float, ...]
    probabilities: tuple[float, ...]

    def __post_init__(self) -> None:
        p = np.asarray(self.probabilities, dtype=float)
        if len(self.values) == 0 or len(self.values) != len(self.probabilities):
            raise FleetConfigError(f"choice {self}: values and probabilities must match in length")
        if np.any(p < 0) or abs(p.sum() - 1.0) > 1e-9:
            raise FleetConfigError(f"choice {self}: probabilities must be >= 0 and sum to 1")

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        return rng.choice(np.asarray(self.values, dtype=float), size=size, p=self.probabilities)


# --------------------------------------------------------------------------------------------
# configuration


@dataclass(frozen=True)
class MobilityConfig:
    """Daily mobility of one station type; times in hours after midnight, energies per vehicle.

    - ``arrival_h``: when the EV plugs in (home: in the evening; office: in the morning), h.
    - ``departure_h``: when it leaves (home: in the morning; office: in the evening), h.
    - ``initial_soc``: state of charge (fraction of battery capacity) when the EV's first
      plugged-in period of the day starts (home: midnight; office: arrival).
    - ``trip_kwh``: energy used in one away period (home: the day out; office: one commute each
      way), kWh.
    """

    arrival_h: TruncNormal
    departure_h: TruncNormal
    initial_soc: TruncNormal
    trip_kwh: TruncNormal


def _home_default() -> MobilityConfig:
    # Residential charging: back from work in the evening (UK NTS peak 17:00-19:00), leave for the
    # morning commute (07:00-08:00); arriving half full after a day of driving; a day out uses
    # ~10 kWh (~60 km at 0.17 kWh/km, about twice the UK average daily mileage of a commuter car).
    return MobilityConfig(
        arrival_h=TruncNormal(18.5, 1.5, 15.0, 23.0),
        departure_h=TruncNormal(7.5, 1.0, 5.0, 10.0),
        initial_soc=TruncNormal(0.45, 0.15, 0.15, 0.85),
        trip_kwh=TruncNormal(10.0, 4.0, 2.0, 25.0),
    )


def _office_default() -> MobilityConfig:
    # Workplace charging: arrive 07:30-09:30, leave 16:30-18:30; one commute ~5 kWh (~30 km).
    return MobilityConfig(
        arrival_h=TruncNormal(8.5, 1.0, 6.5, 11.0),
        departure_h=TruncNormal(17.5, 1.0, 15.0, 20.0),
        initial_soc=TruncNormal(0.5, 0.15, 0.2, 0.85),
        trip_kwh=TruncNormal(5.0, 2.0, 1.0, 15.0),
    )


@dataclass(frozen=True)
class FleetConfig:
    """Distributions of the per-EV parameters (drawn once per scenario) and of daily mobility.

    Defaults describe a 2020s UK passenger-BEV fleet:
    - ``battery_kwh``: 25-100 kWh around 50 kWh (Leaf 40, Model 3 57-75, ID.3 58 kWh).
    - ``soc_min``/``soc_max``: E̲ = 10 %, Ē = 90 % of capacity (battery-health limits).
    - ``charger_kw``: mostly 7.4 kW single-phase wallboxes, some 3.7 kW and 11 kW three-phase.
    - ``s_over_p``: inverter apparent-power rating S̄ = P̄ · U(1.0, 1.2) (V2G inverters are
      commonly oversized a little so they can give reactive power at full active power).
    - ``efficiency``: η per direction 0.90-0.95 (charger + battery).
    - ``target_margin_kwh``: kept above the next trip's energy at departure (range anxiety).
    - ``home_end_of_day_target``: home EVs (plugged in at midnight) must end the day with the
      energy they started it with, as far as the evening's plugged-in time allows. Days are
      independent episodes, so without it a policy could sell the battery's initial energy
      every evening for free; with it, V2G is arbitrage within the day. Not in the paper.
    - ``cohort_size``: vehicles each agent stands for (TSO scaling, see ``EvFleetForecast``).
    - ``home`` / ``office``: daily mobility of the EVs of each station type (below).
    """

    battery_kwh: TruncNormal = TruncNormal(50.0, 15.0, 25.0, 100.0)
    soc_min: float = 0.1
    soc_max: float = 0.9
    charger_kw: Choice = Choice((3.7, 7.4, 11.0), (0.15, 0.7, 0.15))
    s_over_p: Uniform = Uniform(1.0, 1.2)
    efficiency: Uniform = Uniform(0.90, 0.95)
    target_margin_kwh: float = 2.0
    home_end_of_day_target: bool = True
    cohort_size: float = 1.0
    home: MobilityConfig = field(default_factory=_home_default)
    office: MobilityConfig = field(default_factory=_office_default)

    def __post_init__(self) -> None:
        if not 0.0 <= self.soc_min < self.soc_max <= 1.0:
            raise FleetConfigError(
                f"need 0 <= soc_min < soc_max <= 1, got {self.soc_min}, {self.soc_max}"
            )
        if self.battery_kwh.low <= 0:
            raise FleetConfigError("battery_kwh.low must be > 0 kWh")
        if min(self.charger_kw.values) <= 0:
            raise FleetConfigError("charger_kw values must be > 0 kW")
        if self.s_over_p.low < 1.0:
            raise FleetConfigError("s_over_p.low must be >= 1 (apparent-power limit S̄ >= P̄)")
        if not 0.0 < self.efficiency.low <= self.efficiency.high <= 1.0:
            raise FleetConfigError("efficiency must lie in (0, 1]")
        if self.target_margin_kwh < 0 or self.cohort_size <= 0:
            raise FleetConfigError("need target_margin_kwh >= 0 and cohort_size > 0")
        usable_min = self.battery_kwh.low * (self.soc_max - self.soc_min)
        if usable_min <= self.target_margin_kwh:
            raise FleetConfigError(
                f"the smallest battery's usable energy ({usable_min:.2f} kWh) must exceed "
                f"target_margin_kwh ({self.target_margin_kwh}); raise battery_kwh.low or lower "
                "the margin"
            )
        for name in ("home", "office"):
            m: MobilityConfig = getattr(self, name)
            if m.trip_kwh.low < 0:
                raise FleetConfigError(f"{name}.trip_kwh.low must be >= 0 kWh")
            if m.initial_soc.low < 0 or m.initial_soc.high > 1:
                raise FleetConfigError(f"{name}.initial_soc bounds must lie in [0, 1]")
        h, o = self.home, self.office
        # Home: [0, dep) plugged, away, [arr, 24) plugged; at least one away tick is guaranteed
        # when every departure precedes every arrival.
        if not (h.departure_h.low >= 0.0 and h.departure_h.high < h.arrival_h.low):
            raise FleetConfigError(
                "home mobility: need 0 <= departure_h.low and departure_h.high < arrival_h.low "
                "(home EVs leave in the morning and come back later the same day)"
            )
        if h.arrival_h.high > 24.0:
            raise FleetConfigError("home mobility: arrival_h.high must be <= 24 h")
        # Office: away, [arr, dep) plugged, away; a 0.5 h gap guarantees >= 1 plugged-in tick.
        if not (
            o.arrival_h.low > 0.0
            and o.arrival_h.high + 2 * TICK_H <= o.departure_h.low
            and o.departure_h.high < 24.0
        ):
            raise FleetConfigError(
                "office mobility: need 0 < arrival_h.low, arrival_h.high + 0.5 h <= "
                "departure_h.low and departure_h.high < 24 h (office EVs arrive in the morning "
                "and leave the same evening)"
            )

    @classmethod
    def from_dict(cls, cfg: Mapping[str, Any] | None) -> FleetConfig:
        """Build from a (YAML) dict; every key optional (the rest keep their defaults, nested
        distributions too), unknown keys rejected (``tsodso_core.typed_mapping``)."""
        cfg = {} if cfg is None else cfg
        return from_mapping(cls, cfg, FleetConfigError, "fleet config", base=cls())


def _reject_unknown(cfg: Mapping[str, Any], allowed: Sequence[str], where: str) -> None:
    unknown = sorted(set(cfg) - set(allowed))
    if unknown:
        raise FleetConfigError(f"unknown key(s) {unknown} in {where}; allowed: {sorted(allowed)}")


@dataclass(frozen=True)
class Station:
    """A charging-station group: name, type (home/office), IEEE distribution bus (1-based)."""

    name: str
    type: str
    bus: int
    n_ev: int | None = None  # optional explicit number of EVs at this group


def _parse_stations(stations: Sequence[Mapping[str, Any]]) -> tuple[Station, ...]:
    if isinstance(stations, Mapping | str) or not isinstance(stations, Sequence) or not stations:
        raise FleetConfigError("stations must be a non-empty list of {name, type, bus} mappings")
    out: list[Station] = []
    for i, s in enumerate(stations):
        if not isinstance(s, Mapping):
            raise FleetConfigError(f"station #{i} must be a mapping, got {s!r}")
        _reject_unknown(s, ("name", "type", "bus", "n_ev"), f"station #{i}")
        missing = [k for k in ("name", "type", "bus") if k not in s]
        if missing:
            raise FleetConfigError(f"station #{i} lacks key(s) {missing}")
        name, typ, bus = s["name"], s["type"], s["bus"]
        if not isinstance(name, str) or not name:
            raise FleetConfigError(f"station #{i}: name must be a non-empty string")
        if typ not in STATION_TYPES:
            raise FleetConfigError(f"station {name!r}: type must be one of {STATION_TYPES}")
        if isinstance(bus, bool) or not isinstance(bus, int) or bus < 1:
            raise FleetConfigError(f"station {name!r}: bus must be an IEEE bus number >= 1")
        n = s.get("n_ev")
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 0):
            raise FleetConfigError(f"station {name!r}: n_ev must be an integer >= 0")
        out.append(Station(name, typ, bus, n))
    names = [s.name for s in out]
    if len(set(names)) != len(names):
        raise FleetConfigError(f"station names must be unique, got {names}")
    return tuple(out)


def _split_evs(stations: tuple[Station, ...], n_ev: int) -> np.ndarray:
    """Station index of each EV: explicit ``n_ev`` per station, or an even contiguous split."""
    given = [s.n_ev for s in stations]
    if all(g is None for g in given):
        counts = [len(c) for c in np.array_split(np.arange(n_ev), len(stations))]
    elif all(g is not None for g in given):
        counts = [int(g) for g in given]  # type: ignore[arg-type]
        if sum(counts) != n_ev:
            raise FleetConfigError(f"stations' n_ev sum to {sum(counts)}, but n_ev = {n_ev}")
    else:
        raise FleetConfigError("give n_ev for every station or for none (then split evenly)")
    return np.repeat(np.arange(len(stations)), counts)


# --------------------------------------------------------------------------------------------
# per-EV limits and the day plan


@dataclass(frozen=True)
class EvLimits:
    """Per-EV technical limits, arrays of shape (n,) (one vehicle each)."""

    p_max_kw: np.ndarray  # P̄ charger power
    s_max_kva: np.ndarray  # S̄ apparent-power limit (>= P̄)
    efficiency: np.ndarray  # η, charge and discharge
    e_min_kwh: np.ndarray  # E̲
    e_max_kwh: np.ndarray  # Ē

    @property
    def n(self) -> int:
        return int(self.p_max_kw.shape[0])

    def select(self, idx: np.ndarray | Sequence[int]) -> EvLimits:
        """The limits of a subset of EVs (e.g. one host's station group)."""
        idx = np.asarray(idx, dtype=int)
        return EvLimits(*(getattr(self, f.name)[idx] for f in dataclasses.fields(self)))


@dataclass(frozen=True)
class DayPlan:
    """One day's mobility of every EV; arrays over ticks are (TICKS_PER_DAY, n).

    ``departure_tick`` is the first tick the EV is away after its single departure of the day;
    its energy at the start of that tick must be >= ``departure_target_kwh``.
    Deadlines: while plugged in before that departure, ``ticks_to_departure[t]`` =
    departure_tick - t and ``pending_target_kwh[t]`` = the departure target. Home EVs plugged in
    in the evening have the end-of-day deadline (tick TICKS_PER_DAY, target ``end_target_kwh``)
    when ``home_end_of_day_target`` is on; otherwise (and while away) ticks_to_departure = inf.

    A *realised* day of ``ev.forecast: declared`` (``Fleet.day``) has the physics of what really
    happens (``connected``, ``travel_energy_kwh``, ``departure_tick``, ``departure_target_kwh``:
    the real need) but the deadlines a plugged-in EV knows, its driver's declaration:
    ``ticks_to_departure`` counts to the *declared* departure (at least 1 while the EV stays on
    past it) and ``pending_target_kwh`` is the *declared* target. So the observation and the
    action mapping, which read only those two and the present, act on declared values.
    """

    day_index: int
    date: dt.date | None
    connected: np.ndarray  # A_{i,t}
    arrival_tick: np.ndarray  # (n,)
    departure_tick: np.ndarray  # (n,)
    travel_energy_kwh: np.ndarray  # E^rd_{i,t}, zero while plugged in
    departure_target_kwh: np.ndarray  # (n,)
    e_init_kwh: np.ndarray  # (n,) energy at the start of tick 0
    ticks_to_departure: np.ndarray  # (TICKS_PER_DAY, n) float, ticks to the next deadline
    pending_target_kwh: np.ndarray  # (TICKS_PER_DAY, n) energy due at that deadline (0 if none)
    end_target_kwh: np.ndarray  # (n,) energy due at the end of the day (nan if none)
    n_repaired: int  # EVs whose initial energy/trip was adjusted so the target is reachable
    # What the driver declared (ev.forecast: declared); equal to departure_tick and
    # departure_target_kwh when the day is its own declaration (perfect, or a declared day).
    declared_departure_tick: np.ndarray | None = None  # (n,)
    declared_target_kwh: np.ndarray | None = None  # (n,)

    @property
    def n(self) -> int:
        return int(self.e_init_kwh.shape[0])

    @property
    def n_ticks(self) -> int:
        return int(self.connected.shape[0])

    def select(self, idx: np.ndarray | Sequence[int]) -> DayPlan:
        """The plan of a subset of EVs."""
        idx = np.asarray(idx, dtype=int)
        return dataclasses.replace(
            self,
            connected=self.connected[:, idx],
            arrival_tick=self.arrival_tick[idx],
            departure_tick=self.departure_tick[idx],
            travel_energy_kwh=self.travel_energy_kwh[:, idx],
            departure_target_kwh=self.departure_target_kwh[idx],
            e_init_kwh=self.e_init_kwh[idx],
            ticks_to_departure=self.ticks_to_departure[:, idx],
            pending_target_kwh=self.pending_target_kwh[:, idx],
            end_target_kwh=self.end_target_kwh[idx],
            declared_departure_tick=_pick(self.declared_departure_tick, idx),
            declared_target_kwh=_pick(self.declared_target_kwh, idx),
        )


def _pick(a: np.ndarray | None, idx: np.ndarray) -> np.ndarray | None:
    return None if a is None else a[idx]


@dataclass(frozen=True)
class Fleet:
    """The scenario's EVs: station of each EV and its technical limits (drawn once)."""

    config: FleetConfig
    stations: tuple[Station, ...]
    seed: int
    agent_ids: tuple[str, ...]
    station_index: np.ndarray  # (n,) index into ``stations``
    station_type: np.ndarray  # (n,) HOME or OFFICE
    bus: np.ndarray  # (n,) IEEE bus (1-based)
    capacity_kwh: np.ndarray
    limits: EvLimits
    #: None: ev.forecast perfect (each day is its own declaration); else how days deviate
    uncertainty: Uncertainty | None = None
    #: day ordinal -> presence share over the scenario draws (``day_ahead``): every reset of a
    #: training day would draw the 20 days again (30 ms at 120 EVs, 180 at 700). Not a field
    #: of ``dataclasses.replace``: a fleet with another seed starts with its own.
    _presence_share: dict[int, np.ndarray] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    @property
    def n(self) -> int:
        return len(self.agent_ids)

    @property
    def forecast_kind(self) -> str:
        """``perfect`` or ``declared`` (scenario key ``ev.forecast``)."""
        return "perfect" if self.uncertainty is None else "declared"

    @classmethod
    def from_config(
        cls,
        cfg: Mapping[str, Any] | None,
        stations: Sequence[Mapping[str, Any]],
        n_ev: int,
        seed: int,
        uncertainty: Uncertainty | None = None,
    ) -> Fleet:
        """Draw the fleet's per-EV parameters from ``cfg`` (see FleetConfig) with ``seed``;
        ``uncertainty`` None keeps every day equal to its declaration (ev.forecast: perfect)."""
        config = cfg if isinstance(cfg, FleetConfig) else FleetConfig.from_dict(cfg)
        st = _parse_stations(stations)
        if isinstance(n_ev, bool) or not isinstance(n_ev, int | np.integer) or n_ev < 1:
            raise FleetConfigError(f"n_ev must be an integer >= 1, got {n_ev!r}")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise FleetConfigError(f"seed must be an integer >= 0, got {seed!r}")
        n = int(n_ev)
        station_index = _split_evs(st, n)
        rng = np.random.default_rng([int(seed), 0])  # stream 0: scenario parameters
        cap = config.battery_kwh.sample(rng, n)
        p_max = config.charger_kw.sample(rng, n)
        s_max = p_max * config.s_over_p.sample(rng, n)
        eta = config.efficiency.sample(rng, n)
        limits = EvLimits(
            p_max_kw=p_max,
            s_max_kva=s_max,
            efficiency=eta,
            e_min_kwh=cap * config.soc_min,
            e_max_kwh=cap * config.soc_max,
        )
        types = np.array([STATION_TYPES.index(st[k].type) for k in station_index], dtype=int)
        return cls(
            config=config,
            stations=st,
            seed=int(seed),
            agent_ids=tuple(f"ev{i:04d}" for i in range(n)),
            station_index=station_index,
            station_type=types,
            bus=np.array([st[k].bus for k in station_index], dtype=int),
            capacity_kwh=cap,
            limits=limits,
            uncertainty=uncertainty,
        )

    def station_indices(self, name: str) -> np.ndarray:
        """Indices of the EVs at the station group ``name``."""
        names = [s.name for s in self.stations]
        if name not in names:
            raise FleetConfigError(f"unknown station {name!r}; stations are {names}")
        return np.flatnonzero(self.station_index == names.index(name))

    def day(self, day: int | dt.date, rng: np.random.Generator | None = None) -> DayPlan:
        """The day as it really happens (an index or a date): the declared day itself under
        ``perfect``, its realisation (``_realise``) under ``declared``.

        Without ``rng`` the draws come from generators seeded by (fleet seed, stream, day
        ordinal): stream 1 the declared sessions, stream 3 their realisation, so the same day
        always gives the same plan, and the declarations do not depend on the realisation.
        """
        day_index, date = _day_key(day)
        if self.uncertainty is None:
            return self._declared(day_index, date, rng)[1]
        return self.realise(day, np.random.default_rng([self.seed, 3, day_index]), rng)

    def realise(
        self,
        day: int | dt.date,
        rng: np.random.Generator,
        declared_rng: np.random.Generator | None = None,
    ) -> DayPlan:
        """One realisation, drawn with ``rng``, of the declared day (``ev.forecast: declared``;
        ``day`` draws it with stream 3). Also for scenario generation: the same declarations,
        other draws of what really happens."""
        if self.uncertainty is None:
            raise FleetConfigError("realise needs ev.forecast: declared (an Uncertainty)")
        sessions, plan = self._declared(*_day_key(day), declared_rng)
        return _realise(self, sessions, plan, self.uncertainty, rng)

    def scenario_days(self, day: int | dt.date, n: int) -> list[DayPlan]:
        """``n`` draws of how the declared day could really go: day-ahead scenario generation
        (ADMM's). The realisation model of ``realise`` with generators seeded by (fleet seed,
        stream 4, day ordinal, draw), so no draw is the realised day's (stream 3). Under
        ``perfect`` the one scenario is the day itself."""
        if self.uncertainty is None:
            return [self.declared_day(day)]
        day_index, date = _day_key(day)
        sessions, plan = self._declared(day_index, date, None)
        return [
            _realise(
                self,
                sessions,
                plan,
                self.uncertainty,
                np.random.default_rng([self.seed, 4, day_index, j]),
            )
            for j in range(int(n))
        ]

    def firm_offer_days(self, day: int | dt.date) -> list[DayPlan]:
        """The scenario days a firm-FR offer must hold under besides the declared one
        (``ev.declarations.firm_offer_draws`` of ``scenario_days``; none under ``perfect``)."""
        if self.uncertainty is None or self.uncertainty.firm_offer_draws == 0:
            return []
        return self.scenario_days(day, self.uncertainty.firm_offer_draws)

    def declared_day(self, day: int | dt.date, rng: np.random.Generator | None = None) -> DayPlan:
        """The day as its drivers declared it the day before: what day-ahead planners may know
        (the realised day under ``perfect``)."""
        return self._declared(*_day_key(day), rng)[1]

    def day_ahead(self, day: int | dt.date) -> EvFleetForecast:
        """The TSO's (and every day-ahead planner's) view of the day: the declared sessions,
        with ``ev.declarations.presence_min_share`` q > 0 counted on only where likely
        (:func:`likely_presence`)."""
        fc = self.forecast(self.declared_day(day))
        unc = self.uncertainty
        if unc is None or unc.presence_min_share <= 0:
            return fc
        key = _day_key(day)[0]
        share = self._presence_share.get(key)
        if share is None:
            draws = self.scenario_days(day, unc.presence_draws)
            share = np.mean([d.connected for d in draws], axis=0)
            share.setflags(write=False)
            self._presence_share[key] = share
        return likely_presence(fc, share, unc.presence_min_share)

    def _declared(
        self, day_index: int, date: dt.date | None, rng: np.random.Generator | None
    ) -> tuple[Sessions, DayPlan]:
        if rng is None:
            rng = np.random.default_rng([self.seed, 1, day_index])
        plan, sessions = _plan_from_sessions(self, _draw_sessions(self, rng), day_index, date)
        return sessions, plan

    def forecast(self, day: DayPlan | int | dt.date) -> EvFleetForecast:
        """A plan in the TSO's format (``EvFleetForecast``). Given a date: its declared day
        (``day_ahead``); given a DayPlan: that plan, e.g. the realised one for the oracle."""
        plan = day if isinstance(day, DayPlan) else self.declared_day(day)
        if plan.n != self.n:
            raise ValueError(f"the plan has {plan.n} EVs but the fleet has {self.n}")
        dep_energy = np.zeros_like(plan.travel_energy_kwh)
        dep_ok = plan.departure_tick < plan.n_ticks
        cols = np.flatnonzero(dep_ok)
        dep_energy[plan.departure_tick[cols], cols] = plan.departure_target_kwh[cols]
        return EvFleetForecast(
            agent_ids=self.agent_ids,
            station=tuple(self.stations[k].name for k in self.station_index),
            bus=self.bus.copy(),
            p_max_kw=self.limits.p_max_kw.copy(),
            e_min_kwh=self.limits.e_min_kwh.copy(),
            e_max_kwh=self.limits.e_max_kwh.copy(),
            e_init_kwh=plan.e_init_kwh.copy(),
            efficiency=self.limits.efficiency.copy(),
            connected=plan.connected.copy(),
            travel_energy_kwh=plan.travel_energy_kwh.copy(),
            departure_energy_kwh=dep_energy,
            cohort_size=self.config.cohort_size,
            period_h=TICK_H,
        )


@dataclass(frozen=True)
class Sessions:
    """One day's sessions of every EV (n,): times in hours after midnight, energies in kWh."""

    arrival_h: np.ndarray
    departure_h: np.ndarray
    initial_soc: np.ndarray
    trip1_kwh: np.ndarray  # home: the day out; office: the morning commute
    trip2_kwh: np.ndarray  # office: the evening commute; home: unused


def _draw_sessions(fleet: Fleet, rng: np.random.Generator) -> Sessions:
    """The drivers' sessions of a day from the fleet's mobility distributions."""
    cfg, n = fleet.config, fleet.n
    arr_h, dep_h, soc0, trip1, trip2 = (np.empty(n) for _ in range(5))
    for code, mob in ((HOME, cfg.home), (OFFICE, cfg.office)):
        m = fleet.station_type == code
        k = int(m.sum())
        arr_h[m] = mob.arrival_h.sample(rng, k)
        dep_h[m] = mob.departure_h.sample(rng, k)
        soc0[m] = mob.initial_soc.sample(rng, k)
        trip1[m] = mob.trip_kwh.sample(rng, k)
        trip2[m] = mob.trip_kwh.sample(rng, k)  # office: evening commute; home: unused
    return Sessions(arr_h, dep_h, soc0, trip1, trip2)


def _day_key(day: int | dt.date) -> tuple[int, dt.date | None]:
    if isinstance(day, dt.date):
        return day.toordinal(), day
    if isinstance(day, int | np.integer) and not isinstance(day, bool):
        return int(day), None
    raise FleetConfigError(f"day must be an int index or a datetime.date, got {day!r}")


def _plan_from_sessions(
    fleet: Fleet, sessions: Sessions, day_index: int, date: dt.date | None
) -> tuple[DayPlan, Sessions]:
    """The DayPlan of ``sessions`` and the sessions as repaired (trips shortened where the
    office stay is too short to recharge the evening commute)."""
    cfg, lim, n, T = fleet.config, fleet.limits, fleet.n, TICKS_PER_DAY
    home = fleet.station_type == HOME
    arr_h, dep_h, soc0 = sessions.arrival_h, sessions.departure_h, sessions.initial_soc
    # Plugged in from the first full tick after arriving; away from the tick containing departure.
    arr_t, dep_t = _arrival_tick(arr_h), _departure_tick(dep_h)
    usable = lim.e_max_kwh - lim.e_min_kwh
    trip_cap = usable - cfg.target_margin_kwh  # > 0 by FleetConfig validation
    trip1 = np.minimum(sessions.trip1_kwh, trip_cap)
    trip2 = np.minimum(sessions.trip2_kwh, trip_cap)
    # Trip after the departure: home = the day out (trip1); office = the evening commute (trip2).
    next_trip = np.where(home, trip1, trip2)
    target = np.minimum(lim.e_min_kwh + next_trip + cfg.target_margin_kwh, lim.e_max_kwh)
    n_conn = np.where(home, dep_t, dep_t - arr_t)  # plugged-in ticks before the departure
    reach = n_conn * lim.p_max_kw * lim.efficiency * TICK_H  # energy full charging can add
    e_first = np.clip(soc0 * fleet.capacity_kwh, lim.e_min_kwh, lim.e_max_kwh)
    # Office: the morning commute (trip1) was driven before arrival, so E0 = E_arr + trip1 <= Ē.
    upper = np.where(home, lim.e_max_kwh, lim.e_max_kwh - trip1)
    lower = np.maximum(lim.e_min_kwh, target - reach)
    short = lower > upper + 1e-12  # office stay too short to recharge the evening commute
    target = np.where(short, upper + reach, target)
    lower = np.where(short, upper, lower)
    # ... and then takes a correspondingly shorter evening trip, so it still never drops below E̲.
    trip2 = np.where(short, target - lim.e_min_kwh - cfg.target_margin_kwh, trip2)
    repaired = short | (e_first < lower - 1e-12) | (e_first > upper + 1e-12)
    e_first = np.clip(e_first, lower, upper)
    # Arrival energy of home EVs follows from the day's driving; evening trip of office EVs too.
    e_init = np.where(home, e_first, e_first + trip1)
    conn, travel = _presence(home, arr_t, dep_t, trip1, trip2)
    t = np.arange(T)[:, None]
    before_dep = conn & (t < dep_t)
    ttd = np.where(before_dep, (dep_t - t).astype(float), np.inf)
    pending = np.where(before_dep, target, 0.0)
    end_target = np.full(n, np.nan)
    if cfg.home_end_of_day_target:
        # Reachable whatever the policy did: the EV arrives with at least target - trip1.
        end_target = _end_target(fleet, home, e_init, target - trip1, arr_t)
        evening = home[None, :] & conn & (t >= arr_t)
        ttd = np.where(evening, (T - t).astype(float), ttd)
        pending = np.where(evening, end_target, pending)
    plan = DayPlan(
        day_index=day_index,
        date=date,
        connected=conn,
        arrival_tick=arr_t,
        departure_tick=dep_t,
        travel_energy_kwh=travel,
        departure_target_kwh=target,
        e_init_kwh=e_init,
        ticks_to_departure=ttd,
        pending_target_kwh=pending,
        end_target_kwh=end_target,
        n_repaired=int(repaired.sum()),
        declared_departure_tick=dep_t.copy(),
        declared_target_kwh=target.copy(),
    )
    return plan, dataclasses.replace(sessions, trip1_kwh=trip1, trip2_kwh=trip2)


def _arrival_tick(arrival_h: np.ndarray) -> np.ndarray:
    return np.ceil(arrival_h / TICK_H - 1e-9).astype(int)


def _departure_tick(departure_h: np.ndarray) -> np.ndarray:
    return np.floor(departure_h / TICK_H + 1e-9).astype(int)


def _presence(
    home: np.ndarray, arr_t: np.ndarray, dep_t: np.ndarray, trip1: np.ndarray, trip2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A_{i,t} and the trip energy spread evenly over each trip's away ticks, (T, n) each."""
    t = np.arange(TICKS_PER_DAY)[:, None]
    conn = np.where(home, (t < dep_t) | (t >= arr_t), (t >= arr_t) & (t < dep_t))
    travel = np.zeros(conn.shape)
    # Home: away [dep, arr) uses trip1. Office: away [0, arr) uses trip1, [dep, T) uses trip2.
    away1 = np.where(home, (t >= dep_t) & (t < arr_t), t < arr_t)
    away2 = ~home & (t >= dep_t)
    travel += np.where(away1, trip1 / np.maximum(away1.sum(axis=0), 1), 0.0)
    travel += np.where(away2, trip2 / np.maximum(away2.sum(axis=0), 1), 0.0)
    return conn, travel


def _end_target(
    fleet: Fleet, home: np.ndarray, e_init: np.ndarray, arrive_kwh: np.ndarray, arr_t: np.ndarray
) -> np.ndarray:
    """Home EVs' end-of-day target: E_init, or what full charging from ``arrive_kwh`` reaches."""
    lim = fleet.limits
    reach_evening = (TICKS_PER_DAY - arr_t) * lim.p_max_kw * lim.efficiency * TICK_H
    return np.where(home, np.minimum(e_init, arrive_kwh + reach_evening), np.nan)


# --------------------------------------------------------------------------------------------
# realised sessions: how the day deviates from the drivers' declarations (ev.forecast: declared)


#: ``ev.declarations.presence_min_share`` where a scenario does not say (chosen on the November
#: training days: reports/presence/)
PRESENCE_MIN_SHARE = 0.6


@dataclass(frozen=True)
class Uncertainty:
    """How a realised day deviates from its declared sessions.

    ``departure``: the declared-stay tables of the departure error and the energy ratio fitted on
    ACN-Data (``tsodso_core.declaration_sampler``, site ``site``); ``arrival_error_h``: realised −
    declared arrival (h), an assumption (ACN drivers declare at plug-in, so the data has no
    arrival error).
    """

    departure: Any  # declaration_sampler.SiteDeclarationModel with the declared-stay tables
    site: str
    arrival_error_h: TruncNormal
    #: firm FR: the offer holds over the declared day and this many scenario days
    #: (``ev.declarations.firm_offer_draws``; 0: the declared day alone)
    firm_offer_draws: int = 0
    #: the TSO counts on an EV at a tick only where it is plugged in in at least this share of
    #: ``presence_draws`` scenario days (``ev.declarations.presence_min_share``; 0: every
    #: declared tick, :func:`likely_presence`)
    presence_min_share: float = PRESENCE_MIN_SHARE
    presence_draws: int = 20


def likely_presence(
    forecast: EvFleetForecast, share: np.ndarray, min_share: float
) -> EvFleetForecast:
    """The declared forecast with each EV counted on only at ticks where it is plugged in in
    at least ``min_share`` of the scenario days (``share``: (T, n), their mean of A_{i,t}).

    Why: the TSO schedules R̃ wherever its forecast has an EV plugged in, and an EV that has
    left earlier (or arrives later) than declared owes κ on it (``ev_agents.dispatch``): on
    December that was 3,175 GBP of the month's penalty for every method. At a tick where the
    EV is there with probability p, R̃ earns p·λ^FR and costs (1 − p)·κ. A tick left out is one
    where the TSO expects the EV neither to charge nor to hold reserve (parked, no travel), as
    far as the day ahead is concerned; in real time a present EV still charges and holds what
    its R̃ asks (none there).

    An EV whose declared energies the shorter window could not meet (the TSO's need > reach
    check, :func:`_energy_feasible`) keeps its declared window, so the day-ahead problem stays
    feasible. Only the declarations and draws from them enter: nothing of the realised day.
    """
    if not 0.0 < min_share <= 1.0:
        raise FleetConfigError(
            f"ev.declarations.presence_min_share = {min_share} must be in (0, 1] (0 turns the "
            "presence filter off)"
        )
    likely = forecast.connected & (np.asarray(share) >= min_share)
    trial = dataclasses.replace(forecast, connected=likely)
    keep = _energy_feasible(trial)
    connected = np.where(keep[None, :], likely, forecast.connected)
    return dataclasses.replace(forecast, connected=connected)


def _energy_feasible(fc: EvFleetForecast, tol_kwh: float = 1e-6) -> np.ndarray:
    """(n,) whether each EV's energies are feasible on ``fc``'s plug-in pattern: the TSO's check
    (``tso_node.inputs.agent_energy_bounds`` with no end-of-day condition, the provider's
    default): the energy needed later, charging at full power whenever plugged in, must not
    exceed the energy reachable. (Repeated here, not imported: the core is below tso_node, and
    that module is part of the TSO model whose code keys the day-ahead cache.)"""
    A = np.asarray(fc.connected, bool)
    T = A.shape[0]
    gain = fc.efficiency * A * fc.p_max_kw * fc.period_h - np.where(A, 0.0, fc.travel_energy_kwh)
    dep = np.asarray(fc.departure_energy_kwh, float)
    lo = np.empty((T + 1, fc.n_agents))
    hi = np.empty((T + 1, fc.n_agents))
    lo[T] = fc.e_min_kwh
    for t in range(T - 1, -1, -1):
        floor = np.maximum(fc.e_min_kwh, dep[t]) if t > 0 else fc.e_init_kwh
        lo[t] = np.maximum(floor, lo[t + 1] - gain[t])
    hi[0] = fc.e_init_kwh
    for t in range(T):
        hi[t + 1] = np.minimum(fc.e_max_kwh, hi[t] + gain[t])
    return ~(lo > hi + tol_kwh).any(axis=0)


#: realised − declared arrival (h) where ``ev.declarations.arrival_error_sd_h`` does not say:
#: an assumption, truncated at ±3 sd (no data: ACN declarations are made at plug-in).
ARRIVAL_ERROR_SD_H = 0.5
MIN_OFFICE_STAY_H = 2 * TICK_H  # FleetConfig's guarantee of >= 1 plugged-in tick
MIN_AWAY_H = 2 * TICK_H  # home: at least one away tick between the morning and the evening


def _realise(
    fleet: Fleet,
    declared: Sessions,
    plan: DayPlan,
    unc: Uncertainty,
    rng: np.random.Generator,
) -> DayPlan:
    """The day as it really happens, given the declared sessions and their plan.

    Home EVs leave at declared + e (e from the table of the declared stay since the evening
    before, taken as 24 h − today's declared arrival + the declared departure), then arrive at
    declared + the arrival error, at least MIN_AWAY_H after leaving. Office EVs arrive at declared
    + the arrival error and leave at declared + e (the declared stay counted from the real
    arrival, as ACN drivers declare at plug-in), at least MIN_OFFICE_STAY_H later and before
    midnight. Energy: the real need from plug-in to the departure target is the declared need ×
    r. Nothing is repaired: a driver who leaves before the target is reached leaves short.
    """
    from tsodso_core.declaration_sampler import draw_realisations

    cfg, lim, T = fleet.config, fleet.limits, TICKS_PER_DAY
    home = fleet.station_type == HOME
    last_h = (T - 1) * TICK_H
    arrival_error = unc.arrival_error_h.sample(rng, fleet.n)
    e_plugin = np.where(home, plan.e_init_kwh, plan.e_init_kwh - declared.trip1_kwh)
    need_kwh = np.maximum(plan.departure_target_kwh - e_plugin, 0.0)
    # the stay the driver declares: home since the evening before, office since the real arrival
    latest_h = np.minimum(last_h, declared.departure_h) - MIN_OFFICE_STAY_H
    office_arrival_h = np.clip(declared.arrival_h + arrival_error, TICK_H, latest_h)
    plug_in_h = np.where(home, declared.arrival_h - 24.0, office_arrival_h)
    max_departure_h = np.where(home, declared.arrival_h + arrival_error - MIN_AWAY_H, last_h)
    real = draw_realisations(
        unc.departure,
        plug_in_h,
        declared.departure_h,
        need_kwh,
        rng,
        min_stay_h=MIN_OFFICE_STAY_H,
        max_departure_h=max_departure_h,
    )
    dep_h = np.where(home, np.maximum(real.departure_h, TICK_H), real.departure_h)
    arr_h = np.where(
        home,
        np.clip(declared.arrival_h + arrival_error, dep_h + MIN_AWAY_H, T * TICK_H),
        office_arrival_h,
    )
    arr_t, dep_t = _arrival_tick(arr_h), _departure_tick(dep_h)
    target = np.where(need_kwh > 0, e_plugin + real.energy_kwh, plan.departure_target_kwh)
    target = np.clip(target, lim.e_min_kwh, lim.e_max_kwh)
    next_trip = np.maximum(target - lim.e_min_kwh - cfg.target_margin_kwh, 0.0)
    trip1 = np.where(home, next_trip, declared.trip1_kwh)
    trip2 = np.where(home, declared.trip2_kwh, next_trip)
    conn, travel = _presence(home, arr_t, dep_t, trip1, trip2)
    t = np.arange(T)[:, None]
    before_dep = conn & (t < dep_t)
    declared_left = plan.departure_tick
    ttd = np.where(before_dep, np.maximum(declared_left - t, 1).astype(float), np.inf)
    pending = np.where(before_dep, plan.departure_target_kwh, 0.0)
    end_target = np.full(fleet.n, np.nan)
    if cfg.home_end_of_day_target:
        # known at the evening arrival: the arrival energy, at worst the declared target − trip
        arrive = np.maximum(plan.departure_target_kwh - trip1, lim.e_min_kwh)
        end_target = _end_target(fleet, home, plan.e_init_kwh, arrive, arr_t)
        evening = home[None, :] & conn & (t >= arr_t)
        ttd = np.where(evening, (T - t).astype(float), ttd)
        pending = np.where(evening, end_target, pending)
    return dataclasses.replace(
        plan,
        connected=conn,
        arrival_tick=arr_t,
        departure_tick=dep_t,
        travel_energy_kwh=travel,
        departure_target_kwh=target,
        ticks_to_departure=ttd,
        pending_target_kwh=pending,
        end_target_kwh=end_target,
        declared_departure_tick=plan.departure_tick.copy(),
        declared_target_kwh=plan.departure_target_kwh.copy(),
    )


def plan_known_at(real: DayPlan, declared: DayPlan, tick: int, home: np.ndarray) -> DayPlan:
    """The day as a real-time planner knows it at the start of ``tick`` (admm-mpc's model).

    Reads of ``real`` only the presence of ticks 0 .. ``tick`` (who has arrived, who has left);
    everything later comes from ``declared``: an EV plugged in now leaves at its declared
    departure (next tick if that has passed), one not yet back arrives at its declared arrival
    (next tick if that has passed), and the trips use the declared energies spread over the
    ticks still away. Deadlines and targets are the declared ones, as the action mapping's.
    Ticks before ``tick`` are kept as they were (the program starts at ``tick``).
    """
    T = real.n_ticks
    seen = real.connected[: tick + 1]
    now = seen[-1]
    ever_away = ~seen.all(axis=0)
    ever_in = seen.any(axis=0)
    nxt = tick + 1
    dep_d, arr_d = declared.departure_tick, declared.arrival_tick
    # home: plugged in at midnight; left = has been away; back = left and plugged in now
    h_left, h_back = ever_away, ever_away & now
    h_dep = np.where(h_left, _first(~seen), np.maximum(dep_d, nxt))
    h_arr = np.where(h_back, _last_start(seen), np.maximum(arr_d, np.maximum(h_dep, tick) + 1))
    # office: away at midnight; arrived = has been plugged in; left = arrived and away now
    o_in, o_left = ever_in, ever_in & ~now
    o_arr = np.where(o_in, _first(seen), np.maximum(arr_d, nxt))
    o_dep = np.where(o_left, _last_end(seen), np.maximum(dep_d, np.maximum(o_arr, tick) + 1))
    arr_t, dep_t = np.where(home, h_arr, o_arr), np.where(home, h_dep, o_dep)
    t = np.arange(T)[:, None]
    conn = np.where(home, (t < dep_t) | (t >= arr_t), (t >= arr_t) & (t < dep_t))
    conn[: tick + 1] = seen
    travel = _declared_travel_over(declared, conn, home, tick)
    before_dep = conn & (t < dep_t)
    ttd = np.where(before_dep, np.maximum(dep_d - t, 1).astype(float), np.inf)
    pending = np.where(before_dep, declared.departure_target_kwh, 0.0)
    evening = home[None, :] & conn & (t >= arr_t)
    has_end = np.isfinite(declared.end_target_kwh)
    end_target = np.where(h_back, real.end_target_kwh, declared.end_target_kwh)
    ttd = np.where(evening & has_end, (T - t).astype(float), ttd)
    pending = np.where(evening & has_end, end_target, pending)
    return dataclasses.replace(
        declared,
        connected=conn,
        arrival_tick=arr_t,
        departure_tick=dep_t,
        travel_energy_kwh=travel,
        ticks_to_departure=ttd,
        pending_target_kwh=pending,
        end_target_kwh=end_target,
    )


def _first(mask: np.ndarray) -> np.ndarray:
    """Index of the first True per column (the column's length if none)."""
    return np.where(mask.any(axis=0), np.argmax(mask, axis=0), mask.shape[0])


def _last_start(seen: np.ndarray) -> np.ndarray:
    """Start of the run of True that ends the column (plugged in now since then)."""
    away = ~seen[::-1]
    return seen.shape[0] - _first(away)


def _last_end(seen: np.ndarray) -> np.ndarray:
    """First tick after the last True of each column (the departure of an EV that left)."""
    rev = seen[::-1]
    return seen.shape[0] - _first(rev)


def _declared_travel_over(
    declared: DayPlan, conn: np.ndarray, home: np.ndarray, tick: int
) -> np.ndarray:
    """Each declared trip's energy spread over the ticks the EV is now believed away for it
    (the part still to drive from ``tick`` on, pro rata for a trip under way)."""
    T = conn.shape[0]
    t = np.arange(T)[:, None]
    d_away = ~declared.connected
    d_dep, d_arr = declared.departure_tick, declared.arrival_tick
    morning = ~home[None, :] & (t < d_arr)  # office: the morning commute
    trip_a = np.where(home, (d_away & (t >= d_dep) & (t < d_arr)), morning).astype(float)
    trip_a = (declared.travel_energy_kwh * trip_a).sum(axis=0)  # home day out / office morning
    trip_b = (declared.travel_energy_kwh * (~home[None, :] & d_away & (t >= d_dep))).sum(axis=0)
    away = ~conn
    first_in = _first(conn)
    leg_a = away & np.where(home, t >= _first(~conn), t < first_in)
    leg_b = away & ~home[None, :] & (t >= first_in)
    out = np.zeros(conn.shape)
    for leg, trip in ((leg_a, trip_a), (leg_b, trip_b)):
        out += np.where(leg, trip / np.maximum(leg.sum(axis=0), 1), 0.0)
    out[:tick] = declared.travel_energy_kwh[:tick]
    return out


# --------------------------------------------------------------------------------------------
# the scenario's fleet: the one draw the TSO node, the EV hosts, the launcher and the env share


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
    """Draw the scenario's fleet: ``ev.n_ev`` agents over ``dso.stations``, ``ev.fleet``
    distributions, seeded by ``seed``. Every component that needs the fleet calls this."""
    n_ev = int(scenario["ev"]["n_ev"])
    if n_ev < 1:
        raise FleetConfigError("ev.n_ev is 0: set ev.n_ev to the number of EV agents to simulate")
    stations = stations_from_scenario(scenario)
    if not stations:
        raise FleetConfigError(
            "ev.n_ev > 0 but dso.stations is empty: add charging-station groups "
            "({name, kind: home|office, bus}) for the EVs to plug into"
        )
    return Fleet.from_config(
        scenario["ev"]["fleet"],
        stations,
        n_ev,
        int(scenario["seed"]),
        uncertainty_from_scenario(scenario),
    )


DECLARATION_MODEL = Path("config/forecast/acn_declaration_errors.yaml")


def uncertainty_from_scenario(scenario: Mapping[str, Any]) -> Uncertainty | None:
    """``ev.forecast`` and ``ev.declarations`` as an :class:`Uncertainty` (None: perfect)."""
    ev = scenario["ev"]
    kind = ev.get("forecast", "perfect")
    if kind == "perfect":
        return None
    if kind != "declared":
        raise FleetConfigError(f"ev.forecast must be perfect or declared, got {kind!r}")
    from tsodso_core.declaration_sampler import load_declaration_model

    decl = ev.get("declarations") or {}
    path = Path(decl.get("model") or _bundled(DECLARATION_MODEL))
    site = decl.get("site", "jpl")
    models = load_declaration_model(path)
    if site not in models:
        raise FleetConfigError(
            f"ev.declarations.site {site!r} is not in {path} (sites: {sorted(models)}); "
            "pick one of those or refit with scripts/fit-forecast"
        )
    sd = float(decl.get("arrival_error_sd_h", ARRIVAL_ERROR_SD_H))
    draws = int(decl.get("firm_offer_draws", 0))
    return Uncertainty(
        models[site],
        site,
        TruncNormal(0.0, sd, -3.0 * sd, 3.0 * sd),
        draws,
        float(decl.get("presence_min_share", PRESENCE_MIN_SHARE)),
        int(decl.get("presence_draws", 20)),
    )


def _bundled(relative: Path) -> Path:
    """``relative`` in the tsodso checkout ($TSODSO_ROOT, else this file's checkout)."""
    roots = [Path(os.environ["TSODSO_ROOT"])] if os.environ.get("TSODSO_ROOT") else []
    roots += list(Path(__file__).resolve().parents)
    for root in roots:
        if (root / relative).is_file():
            return root / relative
    raise FleetConfigError(
        f"cannot find {relative} in the tsodso checkout: source scripts/env.sh (TSODSO_ROOT) "
        "or set ev.declarations.model to the file"
    )
