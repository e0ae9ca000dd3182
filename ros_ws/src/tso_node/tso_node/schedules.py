"""Stage-1 day-ahead schedules for stage 2, cached on disk (paper Sec. III.A → III.B).

The TSO's frequency-constrained unit commitment (``tso_node.fcuc.solve_day_ahead``) takes seconds
to a minute per day, while a training run visits each day many times. ``DayAheadProvider`` solves
a day once and keeps the result as JSON (the content of ``day_ahead.json``, from
``DayAheadResult.to_json_dict``) under a cache folder, named by a SHA-256 key of everything the
schedule depends on:

* the TSO case as loaded (YAML content after overrides) and the bytes of the TSO model code
  (every module of ``tso_node`` but the node, figures and this cache), so a changed model never
  serves a stale schedule;
* the EV fleet forecast of the day (every array of ``EvFleetForecast``), i.e. the fleet's
  configuration, size, seed and the day's mobility;
* the day, the window (first period, number of periods) and the solver options.

What stage 2 reads from a schedule (``DaySchedule``), per 15-minute tick t:

* ``substation_price_gbp_per_kwh[t]``: λ^T, the LMP of the transmission bus the DSO connects to
  (``dso_bus_index``), GBP/MWh / 1000 (eq. dso obj);
* ``fr_price_gbp_per_kw_h[t]``: λ^FR (eq. dual_fr), GBP per MW of reserve per hour / 1000;
* ``fr_scheduled_kw[t, i]``: R̃ of agent i, kW of one vehicle (eq. ev pfr_limit_2).

The day-ahead MIP has a time limit, so on a loaded machine it can return a different incumbent;
the cache pins the first schedule computed for a key, which keeps repeated episodes of a day
consistent.

With firm FR (``ev.fr_delivery: firm``) the EVs offer the reserve they can hold, R̂, and the TSO
re-plans with it (``tso_node.firm_replan``): ``replanned_schedule`` keys that second round by the
first round's key, the offer and the re-planning code, and caches it beside the first.

This is the one day-ahead solve path: the TSO node (``DayAheadProvider.result``, the full
``DayAheadResult``) and the environment (``DayAheadProvider.schedule``) share its retry of a
commitment time-out (once, with four times the limit), its cache and its ``DayInfeasibleError``
on a day the TSO proves infeasible.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import hashlib
import json
import logging
import math
import os
import time
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from tso_node import firm_replan
from tso_node.case import load_tso_case
from tso_node.fcuc import (
    CommitmentTimeoutError,
    DayAheadResult,
    SecurityInfeasibleError,
    solve_day_ahead,
)
from tsodso_core import simbench
from tsodso_core.ev_forecast import EvFleetForecast
from tsodso_core.runfolder import atomic_write_bytes

LOG = logging.getLogger(__name__)

CACHE_FORMAT = "tsodso-day-ahead-cache"
CACHE_VERSION = 2  # 2: the full DayAheadResult is stored beside the day_ahead.json content
CASE_RELATIVE_PATH = Path("config") / "cases" / "tso_6bus.yaml"
# Modules of tso_node that do not change a first-round schedule (everything else is hashed into
# the key); firm_replan.py changes only a re-planned one, whose key hashes it (replan_key).
NOT_MODEL_CODE = (
    "node.py",
    "figures.py",
    "schedules.py",
    "day_ahead.py",
    "scenario_section.py",
    "firm_replan.py",
)
REPLAN_FORMAT = "tsodso-day-ahead-replan-cache"


class ScheduleError(ValueError):
    """A day-ahead schedule (or its cache file) cannot serve stage 2; the message says why."""


class DayInfeasibleError(ScheduleError):
    """The TSO proved a day's security constraints infeasible (remembered next to the cache)."""


def repo_root() -> Path:
    """The tsodso checkout: ``$TSODSO_ROOT`` (set by scripts/env.sh) or this file's checkout."""
    env = os.environ.get("TSODSO_ROOT")
    if env and (Path(env) / CASE_RELATIVE_PATH).is_file():
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / CASE_RELATIVE_PATH).is_file():
            return parent
    raise ScheduleError(
        "cannot find the tsodso checkout (config/cases/tso_6bus.yaml): source scripts/env.sh "
        "or set TSODSO_ROOT, or pass case_path= explicitly"
    )


def default_case_path() -> Path:
    """``config/cases/tso_6bus.yaml`` of the checkout (the modified 6-bus transmission case)."""
    return repo_root() / CASE_RELATIVE_PATH


def default_cache_dir() -> Path:
    """``$TSODSO_CACHE_DIR``, else ``$XDG_CACHE_HOME/tsodso/day_ahead``, else ~/.cache/…."""
    env = os.environ.get("TSODSO_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tsodso" / "day_ahead"


# --------------------------------------------------------------------------------------------
# the schedule stage 2 needs


@dataclass(frozen=True, eq=False)
class DaySchedule:
    """One day's stage-1 outcome in the form stage 2 uses; arrays over ticks of the window."""

    day: dt.date
    first_period: int
    n_periods: int
    agent_ids: tuple[str, ...]
    bus_names: tuple[str, ...]
    dso_bus_index: int
    lmp_gbp_per_mwh: np.ndarray  # (T, n_buses) transmission LMPs
    substation_price_gbp_per_kwh: np.ndarray  # (T,) λ^T at the DSO's bus
    fr_price_gbp_per_kw_h: np.ndarray  # (T,) λ^FR per kW of reserve per hour
    fr_scheduled_kw: np.ndarray  # (T, n_agents) R̃ of one vehicle of each agent
    day_ahead: dict[str, Any]  # the day_ahead.json content (DayAheadResult.to_json_dict)
    cache_key: str = ""
    cache_path: Path | None = None

    @classmethod
    def from_json_dict(
        cls,
        d: Mapping[str, Any],
        agent_ids: Sequence[str] | None = None,
        cache_key: str = "",
        cache_path: Path | None = None,
    ) -> DaySchedule:
        """Arrays back from ``DayAheadResult.to_json_dict`` content, checked.

        ``agent_ids`` orders R̃ by the caller's agents (each must be in the schedule); default:
        the schedule's own order.
        """
        return _schedule_from_json(d, agent_ids, cache_key, cache_path)


def _require(d: Mapping[str, Any], keys: Sequence[str], where: str) -> None:
    missing = [k for k in keys if k not in d]
    if missing:
        raise ScheduleError(f"{where} lacks key(s) {missing}; it is not a day_ahead.json")


def _finite(a: np.ndarray, what: str) -> np.ndarray:
    if not np.isfinite(a).all():
        raise ScheduleError(f"day-ahead schedule: {what} contains NaN or inf")
    return a


def _schedule_from_json(
    d: Mapping[str, Any],
    agent_ids: Sequence[str] | None,
    cache_key: str,
    cache_path: Path | None,
) -> DaySchedule:
    where = str(cache_path) if cache_path else "day-ahead schedule"
    if not isinstance(d, Mapping):
        raise ScheduleError(f"{where} must be a mapping (day_ahead.json content)")
    _require(
        d,
        (
            "day",
            "n_periods",
            "first_period",
            "bus_names",
            "dso_bus_index",
            "ev_agent_ids",
            "periods",
        ),
        where,
    )
    buses = tuple(str(b) for b in d["bus_names"])
    own_ids = tuple(str(a) for a in d["ev_agent_ids"])
    periods = d["periods"]
    T = int(d["n_periods"])
    if not isinstance(periods, list) or len(periods) != T or T < 1:
        raise ScheduleError(f"{where}: 'periods' must list n_periods = {T} periods")
    bus_idx = int(d["dso_bus_index"])
    if not 0 <= bus_idx < len(buses):
        raise ScheduleError(f"{where}: dso_bus_index {bus_idx} is not one of {len(buses)} buses")
    ids = own_ids if agent_ids is None else tuple(agent_ids)
    missing = sorted(set(ids) - set(own_ids))
    if missing:
        raise ScheduleError(
            f"{where}: no FR reserve for agent(s) {missing[:5]}; the schedule was solved for "
            "another fleet, re-solve it for this one"
        )
    lmp = np.empty((T, len(buses)))
    fr = np.empty(T)
    rr = np.empty((T, len(ids)))
    for t, p in enumerate(periods):
        _require(p, ("lmp_gbp_per_mwh", "fr_price_gbp_per_mw_h", "ev_reserve_kw"), f"{where}[{t}]")
        lmp[t] = [float(p["lmp_gbp_per_mwh"][b]) for b in buses]
        fr[t] = float(p["fr_price_gbp_per_mw_h"])
        res = p["ev_reserve_kw"]
        rr[t] = [float(res[a]) for a in ids]
    _finite(lmp, "lmp_gbp_per_mwh")
    _finite(fr, "fr_price_gbp_per_mw_h")
    _finite(rr, "ev_reserve_kw")
    if (rr < 0).any():
        raise ScheduleError(f"{where}: ev_reserve_kw must be >= 0 (R̃ is upward reserve)")
    return DaySchedule(
        day=dt.date.fromisoformat(str(d["day"])),
        first_period=int(d["first_period"]),
        n_periods=T,
        agent_ids=ids,
        bus_names=buses,
        dso_bus_index=bus_idx,
        lmp_gbp_per_mwh=lmp,
        substation_price_gbp_per_kwh=lmp[:, bus_idx] / 1000.0,
        fr_price_gbp_per_kw_h=fr / 1000.0,
        fr_scheduled_kw=rr,
        day_ahead=dict(d),
        cache_key=cache_key,
        cache_path=cache_path,
    )


# --------------------------------------------------------------------------------------------
# hashing


def _hash_array(h: Any, name: str, a: Any) -> None:
    arr = np.ascontiguousarray(np.asarray(a))
    h.update(f"{name}|{arr.dtype.str}|{arr.shape}|".encode())
    h.update(arr.tobytes())


def forecast_window(
    forecast: EvFleetForecast, n_periods: int | None = None, first_period: int = 0
) -> EvFleetForecast:
    """The forecast's periods [first_period, first_period + n_periods) (the TSO's horizon).

    ``e_init_kwh`` stays the energy at period 0 of the forecast, so ``first_period`` > 0 is only
    valid for a forecast that already starts there; the env always uses first_period = 0.
    """
    T = forecast.n_periods
    n = T - first_period if n_periods is None else int(n_periods)
    if first_period < 0 or n < 1 or first_period + n > T:
        raise ScheduleError(
            f"window of {n} periods from {first_period} does not fit the forecast's {T} periods"
        )
    if first_period == 0 and n == T:
        return forecast
    sl = slice(first_period, first_period + n)
    return dataclasses.replace(
        forecast,
        connected=forecast.connected[sl],
        travel_energy_kwh=forecast.travel_energy_kwh[sl],
        departure_energy_kwh=forecast.departure_energy_kwh[sl],
    )


def forecast_digest(forecast: EvFleetForecast) -> str:
    """SHA-256 of every field of the forecast (agents, limits, plug-in pattern, energies)."""
    h = hashlib.sha256()
    for f in dataclasses.fields(forecast):
        v = getattr(forecast, f.name)
        if isinstance(v, np.ndarray):
            _hash_array(h, f.name, v)
        else:
            h.update(f"{f.name}|{json.dumps(v, default=str)}|".encode())
    return h.hexdigest()


def _tso_code_digest() -> str:
    """SHA-256 of the model code: tso_node's model modules and the SimBench reader they use."""
    h = hashlib.sha256()
    files = [
        p for p in Path(__file__).resolve().parent.glob("*.py") if p.name not in NOT_MODEL_CODE
    ]
    files.append(Path(simbench.__file__).resolve())
    for p in sorted(files):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def result_to_plain(result: DayAheadResult) -> dict[str, Any]:
    """Every field of a ``DayAheadResult`` as JSON (arrays with dtype and shape)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(result):
        v = getattr(result, f.name)
        if isinstance(v, np.ndarray):
            v = {"__ndarray__": v.dtype.str, "shape": list(v.shape), "data": v.ravel().tolist()}
        elif isinstance(v, tuple):
            v = list(v)
        elif isinstance(v, np.generic):
            v = v.item()
        out[f.name] = v
    return out


def result_from_plain(d: Mapping[str, Any]) -> DayAheadResult:
    """The inverse of :func:`result_to_plain`."""
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(DayAheadResult):
        if f.name not in d:
            raise ScheduleError(f"cached day-ahead result lacks {f.name!r}")
        v = d[f.name]
        if isinstance(v, dict) and "__ndarray__" in v:
            v = np.asarray(v["data"], dtype=np.dtype(v["__ndarray__"])).reshape(v["shape"])
        elif isinstance(v, list):
            v = tuple(v)
        kw[f.name] = v
    return DayAheadResult(**kw)


# --------------------------------------------------------------------------------------------
# the provider


class DayAheadProvider:
    """Day-ahead schedules of the modified 6-bus TSO case, solved once per day and cached on disk.

    ``schedule(forecast, day, n_periods)`` returns a ``DaySchedule``; a key seen before in this
    process comes from memory, one seen by any process before from ``cache_dir``, otherwise the
    FC-UC is solved (``tso_node.fcuc.solve_day_ahead``) and written there atomically. Counters
    ``n_solves``, ``n_disk_loads`` and ``n_memory_hits`` say which happened.

    ``ev_end_at_least_initial`` is passed to the TSO. It defaults to False: the fleet's office
    EVs drive home in the evening and have no end-of-day target (ev_agents.fleet), so the TSO's
    "every agent ends at least at its initial energy" is infeasible for many of them; the fleet's
    own end-of-day target of home EVs is enforced in stage 2 by the action mapping.
    """

    def __init__(
        self,
        case_path: str | os.PathLike[str] | None = None,
        cache_dir: str | os.PathLike[str] | None = None,
        case_overrides: Mapping[str, Any] | None = None,
        time_limit_s: float = 600.0,
        mip_gap: float = 1e-3,
        node_limit: int | None = 1000,
        ev_model_in_commitment: str = "aggregate",
        ev_end_at_least_initial: bool = False,
        memory_cache_size: int = 4,
        firm_backup_mw: float = 0.0,
    ) -> None:
        self.case_path = Path(case_path) if case_path is not None else default_case_path()
        if not self.case_path.is_file():
            raise ScheduleError(
                f"TSO case file {self.case_path} does not exist; pass config/cases/tso_6bus.yaml"
            )
        if not (time_limit_s > 0 and 0 <= mip_gap < 1):
            raise ScheduleError("need time_limit_s > 0 and 0 <= mip_gap < 1 (SCIP limits)")
        if node_limit is not None and int(node_limit) < 1:
            raise ScheduleError("need node_limit >= 1 or None (SCIP's branch-and-bound nodes)")
        if memory_cache_size < 0:
            raise ScheduleError("memory_cache_size must be >= 0 (schedules kept in memory)")
        if not (math.isfinite(firm_backup_mw) and firm_backup_mw >= 0):
            raise ScheduleError(
                f"firm_backup_mw = {firm_backup_mw} must be finite and >= 0 (MW of unit reserve "
                "the firm re-plan holds against the EVs' shortfall; 0: none)"
            )
        # the second round only: it is in the re-plan's key, not in the first round's
        self.firm_backup_mw = float(firm_backup_mw)
        self.case_overrides = dict(case_overrides or {})
        self.case = load_tso_case(self.case_path, self.case_overrides or None)  # validates
        self.cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self.solver_options: dict[str, Any] = {
            "time_limit_s": float(time_limit_s),
            "mip_gap": float(mip_gap),
            "node_limit": None if node_limit is None else int(node_limit),
            "ev_model_in_commitment": str(ev_model_in_commitment),
            "ev_end_at_least_initial": bool(ev_end_at_least_initial),
        }
        raw = yaml.safe_load(self.case_path.read_text())
        self._case_digest = hashlib.sha256(
            json.dumps(
                {"case": raw, "overrides": self.case_overrides, "code": _tso_code_digest()},
                sort_keys=True,
                default=str,
            ).encode()
        ).hexdigest()
        self._memory: OrderedDict[str, DayAheadResult] = OrderedDict()
        self._schedules: dict[str, tuple[DayAheadResult, DaySchedule]] = {}
        self._memory_size = int(memory_cache_size)
        self.n_solves = 0
        self.n_disk_loads = 0
        self.n_memory_hits = 0
        self.n_replans = 0
        self._replans: dict[str, tuple[DayAheadResult, dict]] = {}

    @classmethod
    def from_scenario(
        cls, scenario: Mapping[str, Any], cache_dir: str | os.PathLike[str] | None = None, **kw: Any
    ) -> DayAheadProvider:
        """The provider of a resolved scenario's ``tso`` section (case, SCIP limits)."""
        tso = scenario.get("tso") or {}
        opts = {"time_limit_s": float(tso.get("time_limit_s", 600.0))}
        opts["mip_gap"] = float(tso.get("mip_gap", 0.01))
        opts["node_limit"] = int(tso.get("node_limit", 1000))
        opts["firm_backup_mw"] = float(tso.get("firm_backup_mw", 0.0))
        opts.update(kw)
        return cls(case_path=tso.get("case") or None, cache_dir=cache_dir, **opts)

    # ---------------------------------------------------------------- keys and paths
    def key(
        self,
        forecast: EvFleetForecast,
        day: dt.date,
        n_periods: int | None = None,
        first_period: int = 0,
    ) -> str:
        """The cache key (hex SHA-256) of a day's schedule for this case and fleet forecast."""
        fc = forecast_window(forecast, n_periods, first_period)
        payload = {
            "format": CACHE_FORMAT,
            "version": CACHE_VERSION,
            "case": self._case_digest,
            "forecast": forecast_digest(fc),
            "day": _check_day(day).isoformat(),
            "first_period": int(first_period),
            "n_periods": fc.n_periods,
            "solver": self.solver_options,
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()

    def cache_file(self, key: str, day: dt.date) -> Path:
        """Where the schedule of ``key`` lives: ``<cache_dir>/<day>-<key[:24]>.json``."""
        return self.cache_dir / f"{_check_day(day).isoformat()}-{key[:24]}.json"

    # ---------------------------------------------------------------- the schedule
    def schedule(
        self,
        forecast: EvFleetForecast,
        day: dt.date,
        n_periods: int | None = None,
        first_period: int = 0,
    ) -> DaySchedule:
        """The day-ahead schedule of ``day`` for ``forecast`` over ``n_periods`` periods."""
        day = _check_day(day)
        fc = forecast_window(forecast, n_periods, first_period)
        key = self.key(forecast, day, n_periods, first_period)
        result = self._result(fc, day, first_period, key)
        memo = self._schedules.get(key)
        if memo is not None and memo[0] is result and memo[1].agent_ids == fc.agent_ids:
            return memo[1]  # the same result as last time: its schedule, without re-reading it
        path = self.cache_file(key, day)
        stored = path if path.is_file() else None  # None: the cache could not be written
        sched = DaySchedule.from_json_dict(result.to_json_dict(), fc.agent_ids, key, stored)
        self._schedules = {k: v for k, v in self._schedules.items() if k in self._memory}
        self._schedules[key] = (result, sched)
        return sched

    def result(
        self,
        forecast: EvFleetForecast,
        day: dt.date,
        n_periods: int | None = None,
        first_period: int = 0,
    ) -> DayAheadResult:
        """The full ``DayAheadResult`` of ``day`` (memory, then disk, then a solve)."""
        day = _check_day(day)
        fc = forecast_window(forecast, n_periods, first_period)
        return self._result(fc, day, first_period, self.key(forecast, day, n_periods, first_period))

    # ---------------------------------------------------------------- the firm re-plan
    def replan_key(self, first_key: str, offer_kw: np.ndarray) -> str:
        """The cache key of the re-plan of the schedule ``first_key`` with offer R̂ (floored)."""
        h = hashlib.sha256()
        h.update(f"{REPLAN_FORMAT}|{CACHE_VERSION}|{first_key}|".encode())
        h.update(Path(firm_replan.__file__).resolve().read_bytes())
        _hash_array(h, "offer_kw", firm_replan.floor_offer_kw(offer_kw))
        h.update(f"|firm_backup_mw={self.firm_backup_mw!r}".encode())
        return h.hexdigest()

    def _replan_file(self, day: dt.date, key: str) -> Path:
        return self.cache_dir / f"{day.isoformat()}-replan-{key[:24]}.json"

    def replan_cached(
        self,
        forecast: EvFleetForecast,
        day: dt.date,
        offer_kw: np.ndarray,
        n_periods: int | None = None,
    ) -> bool:
        """Whether the re-plan of ``day`` with offer R̂ is on disk (its first round must be:
        a missing one raises, as :meth:`replanned_result` would solve it). Solves nothing."""
        day = _check_day(day)
        first_key = self.key(forecast, day, n_periods)
        key = self.replan_key(first_key, firm_replan.floor_offer_kw(offer_kw))
        return key in self._replans or self._replan_file(day, key).is_file()

    def replanned_result(
        self,
        forecast: EvFleetForecast,
        day: dt.date,
        offer_kw: np.ndarray,
        n_periods: int | None = None,
    ) -> tuple[DayAheadResult, dict[str, Any], str, Path]:
        """The re-plan of ``day`` with the EVs' firm offer R̂ (n_periods, n_agents), kW per
        vehicle: its result, its report (``firm_replan.replan_day_ahead``), key and cache file."""
        day = _check_day(day)
        fc = forecast_window(forecast, n_periods)
        first_key = self.key(forecast, day, n_periods)
        first = self._result(fc, day, 0, first_key)
        offer = firm_replan.floor_offer_kw(offer_kw)
        key = self.replan_key(first_key, offer)
        path = self._replan_file(day, key)
        memo = self._replans.get(key)
        if memo is None:
            memo = self._load_replan(path, key)
            if memo is None:
                memo = self._replan_and_store(fc, day, first, offer, key, path)
            self._replans = {key: memo}  # one re-plan in memory: an env resets day by day
        return memo[0], memo[1], key, path

    def replanned_schedule(
        self,
        forecast: EvFleetForecast,
        day: dt.date,
        offer_kw: np.ndarray,
        n_periods: int | None = None,
    ) -> DaySchedule:
        """The ``DaySchedule`` of :meth:`replanned_result`; its ``day_ahead`` has a
        ``firm_replan`` entry: re-committed or not, and per period the fleet's offer, the
        shortfall it left against the first round and the reserve the TSO took (MW)."""
        result, report, key, path = self.replanned_result(forecast, day, offer_kw, n_periods)
        d = {**result.to_json_dict(), "firm_replan": report}
        ids = forecast.agent_ids
        return DaySchedule.from_json_dict(d, ids, key, path if path.is_file() else None)

    def _load_replan(self, path: Path, key: str) -> tuple[DayAheadResult, dict] | None:
        if not path.is_file():
            return None
        try:
            blob = json.loads(path.read_text())
            if blob.get("format") != REPLAN_FORMAT or blob.get("key") != key:
                raise ScheduleError("not the re-plan cache file of this key")
            return result_from_plain(blob["result"]), dict(blob["firm_replan"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            LOG.warning("ignoring unusable re-plan cache file %s (%s); re-solving", path, exc)
            return None

    def _replan_and_store(
        self,
        fc: EvFleetForecast,
        day: dt.date,
        first: DayAheadResult,
        offer: np.ndarray,
        key: str,
        path: Path,
    ) -> tuple[DayAheadResult, dict]:
        opts = {k: v for k, v in self.solver_options.items() if k != "ev_model_in_commitment"}
        try:
            result, report = firm_replan.replan_day_ahead(
                self.case, fc, day, first, offer, backup_mw=self.firm_backup_mw, **opts
            )
        except SecurityInfeasibleError as exc:
            raise DayInfeasibleError(f"the firm re-plan of {day} is infeasible: {exc}") from exc
        self.n_replans += 1
        blob = {
            "format": REPLAN_FORMAT,
            "key": key,
            "firm_replan": report,
            "result": result_to_plain(result),
        }
        try:
            atomic_write_bytes(path, json.dumps(blob).encode())
        except OSError as exc:  # keep the re-planned schedule; only the cache is lost
            LOG.warning("cannot write the re-plan cache %s (%s)", path, exc)
        return result, report

    def _result(
        self, fc: EvFleetForecast, day: dt.date, first_period: int, key: str
    ) -> DayAheadResult:
        """``result`` for a windowed forecast whose cache key is known."""
        if key in self._memory:
            self._memory.move_to_end(key)
            self.n_memory_hits += 1
            return self._memory[key]
        path = self.cache_file(key, day)
        marker = path.with_suffix(".infeasible")
        if marker.exists():
            raise DayInfeasibleError(marker.read_text())
        result = self._load(path, key)
        if result is not None:
            self.n_disk_loads += 1
        else:
            result = self._solve_and_store(fc, day, first_period, key, path)
        if self._memory_size:
            self._memory[key] = result
            while len(self._memory) > self._memory_size:
                self._memory.popitem(last=False)
        return result

    def _load(self, path: Path, key: str) -> DayAheadResult | None:
        if not path.is_file():
            return None
        try:
            blob = json.loads(path.read_text())
            if blob.get("format") != CACHE_FORMAT or blob.get("version") != CACHE_VERSION:
                raise ScheduleError("not a current tsodso day-ahead cache file")
            if blob.get("key") != key:
                raise ScheduleError("its key differs from the requested one")
            return result_from_plain(blob["result"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            LOG.warning("ignoring unusable day-ahead cache file %s (%s); re-solving", path, exc)
            return None

    def _solve(self, fc: EvFleetForecast, day: dt.date, first_period: int) -> DayAheadResult:
        """Solve; a commitment stopped without an incumbent is retried once with four times
        the limits (time and nodes)."""
        try:
            return solve_day_ahead(
                self.case, fc, day, first_period=first_period, **self.solver_options
            )
        except CommitmentTimeoutError:
            # No incumbent yet is a matter of time, not of the day: try once, 4x longer.
            nodes = self.solver_options["node_limit"]
            longer = {
                **self.solver_options,
                "time_limit_s": 4.0 * self.solver_options["time_limit_s"],
                "node_limit": None if nodes is None else 4 * nodes,
            }
            LOG.warning(
                "no commitment for %s within %s s; retrying with %s s",
                day,
                self.solver_options["time_limit_s"],
                longer["time_limit_s"],
            )
            return solve_day_ahead(self.case, fc, day, first_period=first_period, **longer)

    def _solve_and_store(
        self, fc: EvFleetForecast, day: dt.date, first_period: int, key: str, path: Path
    ) -> DayAheadResult:
        LOG.info(
            "solving the day-ahead FC-UC of %s (%d periods, %d agents); cache miss",
            day,
            fc.n_periods,
            fc.n_agents,
        )
        t0 = time.perf_counter()
        try:
            result = self._solve(fc, day, first_period)
        except SecurityInfeasibleError as exc:
            message = f"the day-ahead FC-UC of {day} is infeasible: {exc}"
            # remembered, so a training loop does not solve this day again
            with contextlib.suppress(OSError):
                atomic_write_bytes(path.with_suffix(".infeasible"), message.encode())
            raise DayInfeasibleError(message) from exc
        except Exception as exc:
            exc.add_note(f"while solving the day-ahead schedule of {day}")
            raise
        self.n_solves += 1
        LOG.info("day-ahead of %s solved in %.1f s", day, time.perf_counter() - t0)
        blob = {
            "format": CACHE_FORMAT,
            "version": CACHE_VERSION,
            "key": key,
            "inputs": {
                "day": day.isoformat(),
                "first_period": first_period,
                "n_periods": fc.n_periods,
                "n_agents": fc.n_agents,
                "case_path": str(self.case_path),
                "case_overrides": self.case_overrides,
                "solver": self.solver_options,
            },
            "day_ahead": result.to_json_dict(),
            "result": result_to_plain(result),
        }
        try:
            atomic_write_bytes(path, json.dumps(blob).encode())
        except OSError as exc:  # keep the solved schedule; only the cache is lost
            LOG.warning(
                "cannot write the day-ahead cache %s (%s); the schedule is used but will be "
                "solved again next time: pass cache_dir= a writable folder or set "
                "TSODSO_CACHE_DIR",
                path,
                exc,
            )
        return result


def _check_day(day: Any) -> dt.date:
    if isinstance(day, dt.datetime) or not isinstance(day, dt.date):
        raise ScheduleError(f"day must be a datetime.date, got {day!r}")
    return day
