"""The one reader of SimBench's year of 15-minute profiles (2016), for stage 1 and stage 2.

The ``simbench`` package ships its profile tables as CSV files in
``simbench/networks/<dataset>/`` (``LoadProfile.csv``: ``<name>_pload`` / ``<name>_qload``
columns; ``RESProfile.csv``: one column per wind/PV profile): 35,136 quarter-hours of 2016
(366 days × 96 ticks, from 00:00 of 1 January). The TSO case reads its EHV demand and renewables
here, the DSO its household, commercial and PV profiles (see ``tso_node.case`` and
``dso_node.profiles`` for how each scales them).

* The package's data is located with ``importlib.util.find_spec`` (``simbench`` itself, which
  pulls in pandapower, is never imported).
* Every CSV is read with pandas (no file stays open), only the columns asked for, and each column
  is cached per process per (dataset, kind, column) as a read-only array.
* Day convention (one for the whole project): a day is a ``datetime.date`` of 2016 (a
  ``datetime`` counts as its date); its 96 values are rows ``k*96 .. k*96+95`` with
  ``k = (day - 2016-01-01).days``, tick 0 = 00:00. A date of another year is an error, never
  mapped onto 2016.
"""

from __future__ import annotations

import datetime as dt
import importlib.util
from collections.abc import Iterable
from pathlib import Path
from typing import Literal

import numpy as np

from tsodso_core.clock import TICKS_PER_DAY

YEAR = 2016
DAYS = 366  # 2016 is a leap year
N_QUARTER_HOURS = DAYS * TICKS_PER_DAY  # 35,136 rows per profile
PROFILE_FILES = {"load": "LoadProfile.csv", "res": "RESProfile.csv"}
LOAD_SUFFIX = "_pload"  # active-power load columns; "_qload" columns are not read

Kind = Literal["load", "res"]


class SimbenchError(ValueError):
    """SimBench's data cannot serve the request (missing package or dataset, unknown profile,
    a day outside 2016); the message names the cause and what to do."""


def complete_dataset(scenario: int = 0) -> str:
    """Name of SimBench's complete data set of ``scenario`` (0 = status quo, 1 and 2 future)."""
    if scenario not in (0, 1, 2):
        raise SimbenchError(f"SimBench scenario {scenario!r} does not exist: use 0, 1 or 2")
    return f"1-complete_data-mixed-all-{scenario}-sw"


_DIRS: dict[str, Path] = {}


def dataset_dir(dataset: str) -> Path:
    """Folder of ``dataset`` (e.g. ``1-complete_data-mixed-all-0-sw``) in the simbench package."""
    if dataset not in _DIRS:
        spec = importlib.util.find_spec("simbench")
        if spec is None or not spec.submodule_search_locations:
            raise SimbenchError("the simbench package is not installed: pip install simbench")
        roots = [Path(loc) / "networks" for loc in spec.submodule_search_locations]
        for root in roots:
            if (root / dataset).is_dir():
                _DIRS[dataset] = root / dataset
                break
        else:
            raise SimbenchError(
                f"no folder {dataset!r} in the simbench package ({roots[0]}); "
                "use e.g. 1-complete_data-mixed-all-0-sw"
            )
    return _DIRS[dataset]


def _file(dataset: str, kind: Kind) -> Path:
    if kind not in PROFILE_FILES:
        raise SimbenchError(f"profile kind {kind!r} is unknown: use 'load' or 'res'")
    path = dataset_dir(dataset) / PROFILE_FILES[kind]
    if not path.is_file():
        raise SimbenchError(f"SimBench {path.name} not found in {path.parent}: reinstall simbench")
    return path


def _csv_column(kind: Kind, name: str) -> str:
    return name + LOAD_SUFFIX if kind == "load" else name


_NAMES: dict[tuple[str, str], tuple[str, ...]] = {}


def profile_names(dataset: str, kind: Kind) -> tuple[str, ...]:
    """Sorted names of the profiles of ``kind``: load (``H0-A``, ``HS17`` …, without
    ``_pload``) or res (``PV1`` … ``PV8``, ``WP4`` …). Reads only the file's header."""
    key = (dataset, kind)
    if key not in _NAMES:
        import pandas as pd

        header = pd.read_csv(_file(dataset, kind), sep=";", nrows=0).columns
        if kind == "load":
            names = [c.removesuffix(LOAD_SUFFIX) for c in header if c.endswith(LOAD_SUFFIX)]
        else:
            names = [c for c in header if c != "time"]
        _NAMES[key] = tuple(sorted(names))
    return _NAMES[key]


_COLUMNS: dict[tuple[str, str, str], np.ndarray] = {}


def columns(dataset: str, kind: Kind, names: Iterable[str]) -> dict[str, np.ndarray]:
    """Full-year columns (N_QUARTER_HOURS values each) of several profiles, by name.

    The columns not read yet are read in one pass of the file; every column is cached per
    (dataset, kind, column) and returned read-only (the same array on every call).
    """
    names = tuple(dict.fromkeys(names))
    known = profile_names(dataset, kind)
    for name in names:
        if name not in known:
            raise SimbenchError(
                f"SimBench profile {name!r} is not a column of {PROFILE_FILES[kind]}; "
                f"choose one of {list(known)}"
            )
    missing = [n for n in names if (dataset, kind, n) not in _COLUMNS]
    if missing:
        import pandas as pd

        cols = [_csv_column(kind, n) for n in missing]
        df = pd.read_csv(_file(dataset, kind), sep=";", usecols=cols)
        if len(df) != N_QUARTER_HOURS:
            raise SimbenchError(
                f"SimBench {PROFILE_FILES[kind]} has {len(df)} rows, expected "
                f"{N_QUARTER_HOURS} ({DAYS} days of {YEAR} in 15-minute steps): reinstall simbench"
            )
        for name, col in zip(missing, cols, strict=True):
            values = df[col].to_numpy(dtype=float, copy=True)
            values.setflags(write=False)
            _COLUMNS[(dataset, kind, name)] = values
    return {n: _COLUMNS[(dataset, kind, n)] for n in names}


def column(dataset: str, kind: Kind, name: str) -> np.ndarray:
    """One full-year column (read-only, cached), e.g. ``column(ds, "load", "HS17")``."""
    return columns(dataset, kind, (name,))[name]


def annual_max(dataset: str, kind: Kind, name: str) -> float:
    """The largest value of a profile over 2016."""
    return float(column(dataset, kind, name).max())


def check_day(day: dt.date) -> dt.date:
    """``day`` as a date of 2016 (a datetime counts as its date); SimbenchError otherwise."""
    if isinstance(day, dt.datetime):
        day = day.date()
    if not isinstance(day, dt.date):
        raise SimbenchError(
            f"day {day!r} is not a datetime.date: pass e.g. datetime.date({YEAR}, 3, 1)"
        )
    if day.year != YEAR:
        raise SimbenchError(
            f"day {day.isoformat()} is outside the SimBench profile year {YEAR}: "
            f"use a date between {YEAR}-01-01 and {YEAR}-12-31"
        )
    return day


def day_index(day: dt.date) -> int:
    """0-based day of 2016 (0 = 1 January): its ticks are rows day_index*96 .. +95."""
    return (check_day(day) - dt.date(YEAR, 1, 1)).days


def day_values(dataset: str, kind: Kind, name: str, day: dt.date) -> np.ndarray:
    """The 96 values (ticks 00:00 .. 23:45) of one profile on one day of 2016 (read-only)."""
    k = day_index(day)
    return column(dataset, kind, name)[k * TICKS_PER_DAY : (k + 1) * TICKS_PER_DAY]


def clear_cache() -> None:
    """Forget every cached column, header and folder (tests; a reinstalled package)."""
    _COLUMNS.clear()
    _NAMES.clear()
    _DIRS.clear()


__all__ = [
    "DAYS",
    "N_QUARTER_HOURS",
    "PROFILE_FILES",
    "YEAR",
    "SimbenchError",
    "annual_max",
    "check_day",
    "clear_cache",
    "column",
    "columns",
    "complete_dataset",
    "day_index",
    "day_values",
    "profile_names",
]
