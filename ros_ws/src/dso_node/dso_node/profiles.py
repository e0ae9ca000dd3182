"""Demand and PV profiles of one day from the SimBench year (2016, 15-minute resolution).

Source: the ``simbench`` package ships its profile tables as CSV files in
``simbench/networks/1-complete_data-mixed-all-<scenario>-sw/`` (``LoadProfile.csv``,
``RESProfile.csv``): 35,136 quarter-hours of 2016 (366 days × 96), read by
``tsodso_core.simbench`` (the reader and day convention the TSO case uses too). Scenario 0 is
SimBench's status-quo scenario (1 and 2 are its future scenarios). The paper used Ausgrid data; we
use SimBench because it is maintained, installable and open.

Mapping and scaling (documented defaults, each overridable):

* Load: SimBench load profiles (``<type>_pload``) are normalised to an annual peak of 1. Each bus's
  nominal case load is taken as its peak: ``P_b(t) = load_scale · P_b^case · profile_type(b)(t)``,
  and Q follows the case's power factor, ``Q_b(t) = load_scale · Q_b^case · profile_type(b)(t)``.
* Bus types (:func:`default_bus_types`): buses whose nominal load is at least
  ``COMMERCIAL_THRESHOLD_KW`` are commercial (larger single connections) and get the SimBench
  general-business profile ``G0-A``; the other loaded buses are residential and get the household
  profiles ``H0-A``, ``H0-B``, ``H0-C`` in turn in IEEE bus order (some diversity between buses,
  fully deterministic). Pass ``bus_types={bus: "G1-A", ...}`` to override any bus.
* PV: SimBench's ``PV1`` … ``PV8`` are relative to the installed power (annual maxima ≈0.6, which is
  realistic for German PV), so availability = profile × installed kW.
"""

from __future__ import annotations

import calendar
import datetime as dt
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

from tsodso_core import simbench
from tsodso_core.clock import TICK_S, TICKS_PER_DAY

from .feeder import Feeder, FeederError

YEAR = simbench.YEAR
N_QUARTER_HOURS = simbench.N_QUARTER_HOURS

RESIDENTIAL_TYPES: tuple[str, ...] = ("H0-A", "H0-B", "H0-C")
COMMERCIAL_TYPE = "G0-A"
#: Buses with a nominal load of at least this many kW are commercial by default (reasoning: in both
#: Baran–Wu feeders these are the few large single loads, e.g. 33-bus buses 7, 8, 24, 25, 30-32).
COMMERCIAL_THRESHOLD_KW = 150.0


class ProfileError(ValueError):
    """A day, profile name or mapping that SimBench's profiles cannot serve."""


class _PvLike(Protocol):
    bus: int
    installed_kw: float
    profile: str


_TABLES: dict[tuple[str, int], dict[str, np.ndarray]] = {}


def _simbench(fn: Any, *args: Any) -> Any:
    """Call a ``tsodso_core.simbench`` reader; its SimbenchError becomes a ProfileError."""
    try:
        return fn(*args)
    except simbench.SimbenchError as exc:
        raise ProfileError(str(exc)) from None


def simbench_profile_dir(scenario: int = 0) -> Path:
    """Folder of the SimBench profile CSVs of ``scenario`` (0, 1 or 2) inside the package."""
    return _simbench(simbench.dataset_dir, _simbench(simbench.complete_dataset, scenario))


def _table(kind: Literal["load", "res"], scenario: int) -> dict[str, np.ndarray]:
    """Every profile column of ``kind`` by name (read-only), read once per (kind, scenario)."""
    key = (kind, scenario)
    if key not in _TABLES:
        dataset = _simbench(simbench.complete_dataset, scenario)
        names = _simbench(simbench.profile_names, dataset, kind)
        _TABLES[key] = _simbench(simbench.columns, dataset, kind, names)
    return _TABLES[key]


def load_profile_names(scenario: int = 0) -> tuple[str, ...]:
    """Names of SimBench load profiles (e.g. ``H0-A``, ``G0-A``)."""
    dataset = _simbench(simbench.complete_dataset, scenario)
    return _simbench(simbench.profile_names, dataset, "load")


def pv_profile_names(scenario: int = 0) -> tuple[str, ...]:
    """Names of SimBench PV profiles (``PV1`` … ``PV8``)."""
    dataset = _simbench(simbench.complete_dataset, scenario)
    return tuple(n for n in _simbench(simbench.profile_names, dataset, "res") if n.startswith("PV"))


def _check_day(day: dt.date) -> dt.date:
    """``day`` as a date of 2016 (the day convention of ``tsodso_core.simbench``)."""
    return _simbench(simbench.check_day, day)


def split_of(day: dt.date) -> Literal["train", "test"]:
    """ "train" for January–November, "test" for December (the paper's split; paper used Ausgrid
    data, we use SimBench 2016)."""
    return "test" if _check_day(day).month == 12 else "train"


def days_of_split(split: Literal["train", "test"]) -> list[dt.date]:
    """All 2016 days of ``split`` in calendar order."""
    if split not in ("train", "test"):
        raise ProfileError(f"split {split!r} is unknown: use 'train' or 'test'")
    start = dt.date(YEAR, 1, 1)
    days = [start + dt.timedelta(days=k) for k in range(simbench.DAYS)]
    return [d for d in days if split_of(d) == split]


MONTHS = tuple(calendar.month_name[m].lower() for m in range(1, 13))  # --days by month name


def parse_days(text: str, split: str) -> list[dt.date]:
    """``--days`` of the CLIs (``scripts/evaluate``, ``tsodso_env.warm``): a month's name
    (``december``: its 31 test days; ``november`` … on the training split) or comma-separated
    days YYYY-MM-DD, all of ``split`` (``all``: either); ProfileError naming the cause else.

    The test split is where methods are reported; the training split is where a policy, a seed
    or a setting may be chosen. A day of the other split is refused."""
    splits = ("train", "test") if split == "all" else (split,)
    pool = sorted(d for s in splits for d in days_of_split(s))
    month = text.strip().lower()
    if month in MONTHS:
        days = [d for d in pool if d.month == MONTHS.index(month) + 1]
        if not days:
            other = "test" if split == "train" else "train"
            raise ProfileError(
                f"{month} has no {split} days (it is in the {other} split: pass --split {other})"
            )
        return days
    allowed = set(pool)
    out = []
    for tok in text.split(","):
        try:
            day = dt.date.fromisoformat(tok.strip())
        except ValueError:
            raise ProfileError(f"day {tok!r} is not YYYY-MM-DD (or use --days december)") from None
        if day not in allowed:
            raise ProfileError(
                f"{day} is not a test day: evaluation runs on December 2016 only (training "
                "days are January-November: choose among policies on them with --split train)"
                if split == "test"
                else f"{day} is not a training day: --split train takes January-November 2016"
            )
        out.append(day)
    return list(dict.fromkeys(out))


def default_bus_types(
    feeder: Feeder, commercial_threshold_kw: float = COMMERCIAL_THRESHOLD_KW
) -> dict[int, str]:
    """Default SimBench load type per loaded IEEE bus (see the module docstring)."""
    types: dict[int, str] = {}
    k = 0
    for i, b in enumerate(feeder.bus_numbers):
        if feeder.load_p_kw[i] == 0.0 and feeder.load_q_kvar[i] == 0.0:
            continue
        if feeder.load_p_kw[i] >= commercial_threshold_kw:
            types[b] = COMMERCIAL_TYPE
        else:
            types[b] = RESIDENTIAL_TYPES[k % len(RESIDENTIAL_TYPES)]
            k += 1
    return types


@dataclass(frozen=True, eq=False)
class DayProfiles:
    """One day of demand and PV availability, 96 quarter-hours starting at 00:00.

    ``load_p_kw`` and ``load_q_kvar`` have shape (96, n_bus) in IEEE bus order; ``pv_avail_kw``
    has shape (96, n_pv) in the order of the PV units given. ``time_s`` is seconds after midnight.
    """

    day: dt.date
    split: Literal["train", "test"]
    bus_numbers: tuple[int, ...]
    bus_types: dict[int, str]
    time_s: np.ndarray
    load_p_kw: np.ndarray
    load_q_kvar: np.ndarray
    pv_avail_kw: np.ndarray


def day_profiles(
    feeder: Feeder,
    day: dt.date,
    pv_units: Sequence[_PvLike] = (),
    bus_types: Mapping[int, str] | None = None,
    load_scale: float = 1.0,
    scenario: int = 0,
) -> DayProfiles:
    """Demand of every bus and availability of every PV unit on ``day`` (see module docstring).

    ``bus_types`` overrides the default type of the buses it names (IEEE numbers).
    ``load_scale`` multiplies every case load (a documented scenario modification; 1 = as cased).
    """
    day = _check_day(day)
    if not (np.isfinite(load_scale) and load_scale >= 0):
        raise ProfileError(f"load_scale = {load_scale} must be a finite number >= 0")
    loads = _table("load", scenario)
    types = default_bus_types(feeder)
    for b, t in (bus_types or {}).items():
        try:
            feeder.bus_index(b, "bus_types bus")
        except FeederError as e:
            raise ProfileError(str(e)) from None
        types[int(b)] = t
    for b, t in types.items():
        if t not in loads:
            raise ProfileError(
                f"load profile {t!r} (bus {b}) is not a SimBench load profile: use one of "
                f"{', '.join(sorted(n for n in loads if n[:1] in 'HGL'))}"
            )
    dataset = _simbench(simbench.complete_dataset, scenario)
    shape = np.zeros((TICKS_PER_DAY, feeder.n_bus))
    p = shape.copy()
    q = shape.copy()
    for b, t in types.items():
        i = feeder.bus_index(b)
        prof = simbench.day_values(dataset, "load", t, day)  # cached by _table
        p[:, i] = load_scale * feeder.load_p_kw[i] * prof
        q[:, i] = load_scale * feeder.load_q_kvar[i] * prof
    res = _table("res", scenario)
    pv = np.zeros((TICKS_PER_DAY, len(pv_units)))
    for k, unit in enumerate(pv_units):
        try:
            feeder.bus_index(unit.bus, "PV bus")
        except FeederError as e:
            raise ProfileError(str(e)) from None
        if unit.profile not in res or not unit.profile.startswith("PV"):
            raise ProfileError(
                f"PV profile {unit.profile!r} is not a SimBench PV profile: use one of "
                f"{', '.join(pv_profile_names(scenario))}"
            )
        avail = simbench.day_values(dataset, "res", unit.profile, day)
        pv[:, k] = np.clip(avail, 0.0, None) * float(unit.installed_kw)
    return DayProfiles(
        day=day,
        split=split_of(day),
        bus_numbers=feeder.bus_numbers,
        bus_types=dict(sorted(types.items())),
        time_s=np.arange(TICKS_PER_DAY, dtype=float) * TICK_S,
        load_p_kw=p,
        load_q_kvar=q,
        pv_avail_kw=pv,
    )
