"""A disk memo of the EVs' firm-FR offer of a day, beside the day-ahead schedules.

Under ``ev.fr_delivery: firm`` every reset asks what the EVs can hold of the first round's R̃
(``FleetDay.firm_offer_kw``): one LP over the day's 96 ticks × all EVs (and a small MILP per EV
whose LP optimum charges and discharges at once), about 1.4 s at 120 EVs. That doubled a
training iteration under firm FR and made ``tsodso_env.warm`` spend 8 minutes only to ask
which training days were warm. The offer is a function of its inputs alone, so it is stored
once per input and read back after.

The key is a SHA-256 of everything the offer is computed from: the EVs' limits, the day and
the declared day the plan is made on, the energies and tick it starts from, R̃, the horizon,
the draws (``Fleet.firm_offer_days``) and the pools, plus the source of the modules that
compute it (``ev_agents.firm_reserve``, ``ev_agents.dispatch``, ``ev_agents.day_program``) and
the solvers' versions, so that a change of the code or the solver starts a new entry instead of
reading an old answer. Files are ``<cache_dir>/<day>-offer-<key[:24]>.npy``, written to a
temporary name and renamed, so a reader never sees half a file.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import functools
import hashlib
import importlib
import importlib.metadata
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ev_agents.dispatch import FleetDay
from tsodso_core.fleet import DayPlan
from tsodso_core.runfolder import atomic_write_bytes

FORMAT = "firm-offer/1"
CODE_MODULES = ("ev_agents.firm_reserve", "ev_agents.dispatch", "ev_agents.day_program")
SOLVER_DISTRIBUTIONS = ("cvxpy", "clarabel", "pyscipopt")


@functools.cache
def code_digest() -> str:
    """SHA-256 of the offer's code (the modules' source files) and the solvers' versions."""
    h = hashlib.sha256()
    for name in CODE_MODULES:
        h.update(name.encode())
        h.update(Path(importlib.import_module(name).__file__ or "").read_bytes())
    for dist in SOLVER_DISTRIBUTIONS:
        try:
            version = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            version = "absent"
        h.update(f"|{dist}={version}".encode())
    return h.hexdigest()


def _update(h: Any, value: Any) -> None:
    """Feed one input into the hash: arrays by dtype, shape and bytes; dataclasses field by
    field; sequences item by item; scalars, strings and dates by their repr."""
    if isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        h.update(f"nd|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        h.update(f"dc|{type(value).__name__}|".encode())
        for f in dataclasses.fields(value):
            h.update(f"{f.name}=".encode())
            _update(h, getattr(value, f.name))
    elif isinstance(value, list | tuple):
        h.update(f"seq|{len(value)}|".encode())
        for item in value:
            _update(h, item)
    elif value is None or isinstance(value, int | float | str | dt.date | np.generic):
        h.update(f"{type(value).__name__}|{value!r}|".encode())
    else:  # a repr may abbreviate (numpy's does): refuse rather than risk two inputs one key
        raise TypeError(f"offer_key cannot hash a {type(value).__name__}")


def offer_key(
    fleet_day: FleetDay,
    fr_first_kw: np.ndarray,
    n_ticks: int,
    draws: Sequence[DayPlan],
    pools: Sequence[np.ndarray] | None,
) -> str:
    """The memo key of ``fleet_day.firm_offer_kw(fr_first_kw, n_ticks, draws, pools)``."""
    h = hashlib.sha256(f"{FORMAT}|{code_digest()}|".encode())
    for part in (
        fleet_day.limits,
        fleet_day.plan,
        fleet_day.declared,
        fleet_day.plan.n_ticks,
        fleet_day.period_h,
        fleet_day.tick,
        fleet_day.energy_kwh,
        np.asarray(fr_first_kw, dtype=float),
        int(n_ticks),
        list(draws),
        None if pools is None else [np.asarray(p) for p in pools],
    ):
        _update(h, part)
    return h.hexdigest()


def offer_file(cache_dir: Path, day: dt.date, key: str) -> Path:
    return Path(cache_dir) / f"{day.isoformat()}-offer-{key[:24]}.npy"


def load_offer(cache_dir: Path, day: dt.date, key: str) -> np.ndarray | None:
    """The stored offer of ``key`` (None if there is none or it cannot be read)."""
    path = offer_file(cache_dir, day, key)
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError):
        return None


def store_offer(cache_dir: Path, day: dt.date, key: str, offer_kw: np.ndarray) -> None:
    """Write the offer of ``key`` (``runfolder.atomic_write_bytes``); an unwritable cache
    folder is left alone (the offer is then solved again next time)."""
    buf = io.BytesIO()
    np.save(buf, np.asarray(offer_kw, dtype=float), allow_pickle=False)
    with contextlib.suppress(OSError):
        atomic_write_bytes(offer_file(cache_dir, day, key), buf.getvalue())
