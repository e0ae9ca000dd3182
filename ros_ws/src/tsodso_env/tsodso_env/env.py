"""The stage-2 POMG of the EV fleet as a PettingZoo ParallelEnv (paper Sec. III.B).

One episode is one day of 15-minute ticks (``scenario["n_ticks"]``, 96 for a full day). Agents
are the scenario's EVs (``Fleet.agent_ids``); every agent stays in ``agents`` for the whole
episode: a disconnected EV is marked by the ``connected`` feature of its observation and its
action has no effect (P = Q = R = 0, reward 0).

Reset: pick a day of the split (train: January–November, test: December; ``dso_node.profiles``)
with the env's seeded generator, or the day in ``options={"day": date}``; draw the fleet's
mobility of that day (``Fleet.day``: deterministic per day, so the day's TSO schedule can be
cached), get the day-ahead schedule from the ``DayAheadProvider`` (λ^T, λ^FR, R̃; solved once per
day and cached on disk), and build the DSO's day (``DsoDay``: feeder, SimBench profiles, DistFlow).

Per tick t (``VectorEnvCore.step_arrays``, all EVs at once, no per-agent Python loops):

1. map the actions a = [a_fr, a_p, a_q] (eq. action) to feasible P, Q, R with the fleet's
   vectorised mapping (``FleetDay.dispatch``; eqs. tran_meesc, tran_meesd, limits under eq.
   action), R̃ = the TSO's reserve of the EV for tick t;
2. sum P and Q per distribution bus and solve the DSO's DistFlow OPF of tick t in-process
   (``DsoDay.solve_tick``) at the substation price λ^T_t of the TSO schedule (eq. dso obj);
3. reward each EV with the settled P/Q-LMPs at its bus and λ^FR_t (eq. reward dso):
   r = (λFR·R − κ(R̃ − R) − λP·P + λQ·Q)·Δt in GBP for one vehicle;
4. advance the energies (eq. ev storage soc) and observe tick t+1.

Observation: ``ev_agents.observation.observe`` (eq. observation and the documented extras of
``OBS_LAYOUT``), the function the live EV hosts call too: λP, λQ at the EV's bus are the prices
*settled at tick t − 1* (at tick 0 from a solve of tick 0 without EV injections), and so are the
voltages of the ``grid`` layout; λ^FR_t and R̃_t
are day-ahead values of tick t; the terminal observation has λ^FR = R̃ = 0.

The fleet is ``tsodso_core.fleet.fleet_from_scenario`` of the scenario (with the ``n_ev`` and
``fleet_cfg`` arguments written into its ``ev`` section first): the same draw as the TSO node's
and the EV hosts' for the same scenario and seed. The day-ahead schedule comes from
``tso_node.schedules.DayAheadProvider.from_scenario``, the TSO node's own solve path.

The environment can be deep-copied and pickled at any time (vector-env wrappers copy it into
worker processes): the DSO's solver objects are dropped and rebuilt on unpickling.

The episode ends after ``n_ticks`` ticks: ``terminations`` are True at the end of a full day (the
day is the POMG's horizon), ``truncations`` True when the scenario stops earlier (n_ticks < 96).

Scaling: each agent's kW are ONE vehicle's. ``cohort_size`` (vehicles per agent) scales what the
TSO sees only (``EvFleetForecast``); the feeder sees the agents' own kW, summed per bus.
"""

from __future__ import annotations

import datetime as dt
import logging
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, Literal

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from dso_node.day import DsoDay, substation_prices
from dso_node.distflow import TickResult
from dso_node.feeder import load_feeder
from dso_node.profiles import days_of_split, split_of
from ev_agents.dispatch import (
    ACTION_DIM,
    ACTION_HIGH,
    ACTION_LOW,
    ActionError,
    Dispatch,
    FleetDay,
    RewardBreakdown,
    reward,
)
from ev_agents.firm_reserve import FR_DELIVERY_MODES
from ev_agents.observation import (
    OBS_BOUNDS,
    OBS_LAYOUT,
    grid_features,
    observe,
    scenario_layout,
    unknown_features,
)
from tso_node.schedules import DayAheadProvider, DayInfeasibleError, DaySchedule
from tsodso_core.clock import TICK_H, TICKS_PER_DAY
from tsodso_core.fleet import HOME, Fleet, FleetConfig, FleetConfigError, fleet_from_scenario
from tsodso_core.scenario import firm_pool_margin, firm_pooled
from tsodso_env import offer_cache

Split = Literal["train", "test"]
REWARD_PARTS = ("fr_revenue_gbp", "penalty_gbp", "p_cost_gbp", "q_revenue_gbp")

LOG = logging.getLogger(__name__)


class EnvConfigError(ValueError):
    """The environment cannot be built from the given scenario/arguments; says why and how."""


def _check_scenario(scenario: Any) -> None:
    if not isinstance(scenario, Mapping):
        raise EnvConfigError("scenario must be a resolved scenario dict (load_scenario(path))")
    missing = [k for k in ("seed", "n_ticks", "dso") if k not in scenario]
    if missing:
        raise EnvConfigError(
            f"scenario lacks {missing}; pass the result of tsodso_core.scenario.load_scenario"
        )
    stations = scenario["dso"].get("stations") or []
    if not stations:
        raise EnvConfigError(
            "scenario has no dso.stations: add charging-station groups {name, kind, bus}"
        )


def scenario_for_env(
    scenario: Mapping[str, Any],
    fleet_cfg: Mapping[str, Any] | FleetConfig | None = None,
    n_ev: int | None = None,
    kappa_gbp_per_kw_h: float | None = None,
) -> dict[str, Any]:
    """The scenario with the env's overrides written into its ``ev`` section.

    ``n_ev`` replaces ``ev.n_ev``, ``fleet_cfg`` replaces ``ev.fleet`` and ``kappa_gbp_per_kw_h``
    replaces ``ev.kappa_gbp_per_kw_h``. Writing them into the scenario (instead of drawing
    another way) keeps one fleet draw for the env and the live graph.
    """
    _check_scenario(scenario)
    out = dict(scenario)
    ev = dict(out.get("ev") or {})
    if n_ev is not None:
        ev["n_ev"] = int(n_ev)
    if fleet_cfg is not None:
        ev["fleet"] = fleet_cfg.to_dict() if isinstance(fleet_cfg, FleetConfig) else dict(fleet_cfg)
    if kappa_gbp_per_kw_h is not None:
        ev["kappa_gbp_per_kw_h"] = float(kappa_gbp_per_kw_h)
    out["ev"] = ev
    return out


def scenario_obs_layout(scenario: Mapping[str, Any]) -> tuple[str, ...]:
    """The layout of the scenario's ``ev.observation`` (default ``base``: ``OBS_LAYOUT``)."""
    try:
        return scenario_layout(scenario)
    except ValueError as exc:
        raise EnvConfigError(str(exc)) from None


def fleet_for_env(scenario: Mapping[str, Any]) -> Fleet:
    """``fleet_from_scenario``, with its errors as ``EnvConfigError``."""
    try:
        return fleet_from_scenario(scenario)
    except (FleetConfigError, KeyError) as exc:
        raise EnvConfigError(f"the scenario's fleet cannot be drawn: {exc}") from None


def _grid_info(res: TickResult) -> dict[str, Any]:
    """The tick's voltages and feasibility (references to the result's arrays, no copies)."""
    return {
        "voltage_pu": res.voltage_pu,
        "voltage_min_pu": float(res.voltage_pu.min()),
        "voltage_max_pu": float(res.voltage_pu.max()),
        "feasible": bool(res.feasible),
        "n_voltage_violations": int(res.n_voltage_violations),
        "n_ampacity_violations": int(res.n_ampacity_violations),
        "substation_price_gbp_per_kwh": float(res.substation_price_gbp_per_kwh),
        "losses_kw": float(res.losses_kw),
        "relaxation_gap_pu": float(res.relaxation_gap_pu),  # > 0: SOC relaxation not tight
    }


class VectorEnvCore:
    """The POMG on arrays: ``reset_arrays`` → obs (n, d); ``step_arrays(actions (n, 3))``.

    All EVs are mapped, aggregated and rewarded at once with numpy (no per-agent loops).
    """

    def __init__(
        self,
        scenario: Mapping[str, Any],
        fleet: Fleet,
        provider: DayAheadProvider,
        split: Split = "train",
        kappa_gbp_per_kw_h: float = 0.05,
        days: Sequence[dt.date] | None = None,
        obs_layout: Sequence[str] = OBS_LAYOUT,
        substation_price: Literal["tso", "scenario"] = "tso",
    ) -> None:
        _check_scenario(scenario)
        if split not in ("train", "test"):
            raise EnvConfigError(f"split {split!r} is unknown: use 'train' or 'test'")
        kappa = float(kappa_gbp_per_kw_h)
        if not np.isfinite(kappa) or kappa < 0:
            raise EnvConfigError("kappa_gbp_per_kw_h must be a finite number >= 0")
        if substation_price not in ("tso", "scenario"):
            raise EnvConfigError("substation_price must be 'tso' (TSO LMP) or 'scenario'")
        unknown = unknown_features(obs_layout)
        if unknown or not obs_layout:
            raise EnvConfigError(
                f"obs_layout names unknown features {unknown}; use names of {list(OBS_BOUNDS)}"
            )
        self.scenario = dict(scenario)
        self.fleet = fleet
        self.provider = provider
        self.split: Split = split
        self.kappa_gbp_per_kw_h = kappa
        self.obs_layout = tuple(obs_layout)
        self.substation_price = substation_price
        self.n_ticks = int(scenario["n_ticks"])
        self.fr_delivery = str((scenario.get("ev") or {}).get("fr_delivery", "priced"))
        if self.fr_delivery not in FR_DELIVERY_MODES:
            raise EnvConfigError(
                f"ev.fr_delivery {self.fr_delivery!r} is unknown: use one of {FR_DELIVERY_MODES}"
            )
        if not 1 <= self.n_ticks <= TICKS_PER_DAY:
            raise EnvConfigError(f"n_ticks = {self.n_ticks} must be in 1..{TICKS_PER_DAY}")
        self.days = self._check_days(days)
        feeder = load_feeder(scenario["dso"]["feeder"])
        try:
            self.bus_index = np.array([feeder.bus_index(int(b)) for b in fleet.bus], dtype=int)
        except ValueError as exc:
            raise EnvConfigError(
                f"an EV station bus is not on feeder {feeder.name}: {exc}; fix dso.stations"
            ) from None
        self.n_bus = feeder.n_bus
        self._rng = np.random.default_rng(int(scenario["seed"]))
        self.infeasible_days: set[dt.date] = set()
        self.dso: DsoDay | None = None
        self.fleet_day: FleetDay | None = None
        self.schedule: DaySchedule | None = None
        self.firm_offer_kw: np.ndarray | None = None  # firm FR: FirmReserve.offer_kw of the day
        self.day: dt.date | None = None
        self.last_result: TickResult | None = None
        self.last_dispatch: Dispatch | None = None
        self._price: np.ndarray = np.zeros(self.n_ticks)
        self._lmp_p = np.zeros(fleet.n)
        self._lmp_q = np.zeros(fleet.n)
        self._grid: dict[str, np.ndarray | float] | None = None  # voltages settled at t − 1

    # ---------------------------------------------------------------- properties
    @property
    def n(self) -> int:
        return self.fleet.n

    @property
    def agent_ids(self) -> tuple[str, ...]:
        return self.fleet.agent_ids

    @property
    def obs_dim(self) -> int:
        return len(self.obs_layout)

    @property
    def tick(self) -> int:
        """The tick the next ``step_arrays`` settles (0 after reset)."""
        if self.fleet_day is None:
            raise RuntimeError("the environment has not been reset; call reset first")
        return self.fleet_day.tick

    @property
    def substation_price_gbp_per_kwh(self) -> np.ndarray:
        """The day's substation price per tick, GBP/kWh (the DSO's root-bus price)."""
        return self._price

    @property
    def done(self) -> bool:
        return self.fleet_day is not None and self.fleet_day.tick >= self.n_ticks

    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of one agent's observation vector in ``obs_layout`` order."""
        low = np.array([OBS_BOUNDS[k][0] for k in self.obs_layout])
        high = np.array([OBS_BOUNDS[k][1] for k in self.obs_layout])
        return low, high

    # ---------------------------------------------------------------- days
    def _check_days(self, days: Sequence[dt.date] | None) -> tuple[dt.date, ...]:
        if days is None:
            return tuple(days_of_split(self.split))
        out = tuple(days)
        if not out:
            raise EnvConfigError("days must list at least one day")
        for d in out:
            self._check_day_in_split(d)
        return out

    def _check_day_in_split(self, day: Any) -> dt.date:
        if isinstance(day, str):
            try:
                day = dt.date.fromisoformat(day)
            except ValueError:
                raise EnvConfigError(f"day {day!r} is not a date; write YYYY-MM-DD") from None
        if isinstance(day, dt.datetime) or not isinstance(day, dt.date):
            raise EnvConfigError(f"day must be a datetime.date or YYYY-MM-DD, got {day!r}")
        try:
            day_split = split_of(day)
        except ValueError as exc:
            raise EnvConfigError(f"day {day}: {exc}") from None
        if day_split != self.split:
            raise EnvConfigError(
                f"day {day} belongs to the {day_split} split, this env serves {self.split} days "
                "(train: January–November, test: December); build the env with "
                f"split={day_split!r}"
            )
        return day

    def warm_cache(self, days: Sequence[dt.date] | None = None) -> int:
        """Solve (or load) the day-ahead schedule of each day, and under firm FR its re-plan
        with the EVs' offers; returns how many solves (commitments and re-plans) it took."""
        p = self.provider
        before = p.n_solves + p.n_replans
        for d in self._check_days(days) if days is not None else self.days:
            schedule = p.schedule(self.fleet.day_ahead(d), d, self.n_ticks)
            if self.fr_delivery == "firm":
                offer = self.firm_offer(d, schedule)
                p.replanned_schedule(self.fleet.day_ahead(d), d, offer, self.n_ticks)
        return p.n_solves + p.n_replans - before

    def firm_offer(
        self,
        day: dt.date,
        schedule: DaySchedule,
        fleet_day: FleetDay | None = None,
        pools: list[np.ndarray] | None = None,
    ) -> np.ndarray:
        """Firm FR: what the EVs offer against the first round's R̃ (``FleetDay.firm_offer_kw``),
        from the declarations' draws (``Fleet.firm_offer_days``), per EV or per host pool
        (``pools``: :meth:`firm_pools` when not given); solved once per input and read back
        from the provider's cache folder after (``tsodso_env.offer_cache``)."""
        if fleet_day is None:
            fleet_day = FleetDay(
                self.fleet.limits, self.fleet.day(day), declared=self.fleet.declared_day(day)
            )
        draws = self.fleet.firm_offer_days(day)
        if pools is None:
            pools = self.firm_pools()
        key = offer_cache.offer_key(fleet_day, schedule.fr_scheduled_kw, self.n_ticks, draws, pools)
        offer = offer_cache.load_offer(self.provider.cache_dir, day, key)
        if offer is None:
            offer = fleet_day.firm_offer_kw(schedule.fr_scheduled_kw, self.n_ticks, draws, pools)
            offer_cache.store_offer(self.provider.cache_dir, day, key, offer)
        return offer

    def firm_pools(self) -> list[np.ndarray] | None:
        """The EVs each EV host answers for together under ``ev.firm_pool: host`` (the hosts
        of ``ev.hosts``: a station group each, or one EV each); None: per EV."""
        if not firm_pooled(self.scenario):
            return None
        if (self.scenario.get("ev") or {}).get("hosts", "per_station") == "per_ev":
            return [np.array([i]) for i in range(self.fleet.n)]
        return [
            np.flatnonzero(self.fleet.station_index == k)
            for k in range(len(self.fleet.stations))
            if (self.fleet.station_index == k).any()
        ]

    # ---------------------------------------------------------------- reset
    def reset_arrays(
        self, seed: int | None = None, day: dt.date | str | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a day; returns obs (n, obs_dim) and an info dict (day, grid of the base solve).

        ``seed`` reseeds the env's generator (it picks the day); ``day`` forces the day.
        """
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
                raise EnvConfigError(f"seed must be an integer >= 0, got {seed!r}")
            self._rng = np.random.default_rng(int(seed))
        if day is None:
            day, plan, schedule = self._draw_feasible_day()
        else:
            day = self._check_day_in_split(day)
            plan = self.fleet.day(day)
            schedule = self.provider.schedule(self.fleet.day_ahead(day), day, self.n_ticks)
        if schedule.agent_ids != self.agent_ids or schedule.n_periods < self.n_ticks:
            raise RuntimeError("the provider returned a schedule for other agents or horizon")
        fleet_day = FleetDay(self.fleet.limits, plan, declared=self.fleet.declared_day(day))
        if self.fr_delivery == "firm":  # the EVs offer, the TSO re-plans, the EVs hold that
            pools = self.firm_pools()
            offer = self.firm_offer(day, schedule, fleet_day, pools)
            forecast = self.fleet.day_ahead(day)
            schedule = self.provider.replanned_schedule(forecast, day, offer, self.n_ticks)
            home = self.fleet.station_type == HOME
            margin = firm_pool_margin(self.scenario)
            fleet_day.hold_firm(schedule.fr_scheduled_kw, self.n_ticks, pools, home, margin)
            self.firm_offer_kw = offer
        dso = DsoDay({**self.scenario, "day": day})
        price = None
        if self.substation_price == "scenario":
            price = substation_prices(dso.scenario, self.n_ticks)
        self._price = schedule.substation_price_gbp_per_kwh if price is None else price
        self.day, self.schedule, self.dso = day, schedule, dso
        self.fleet_day = fleet_day
        base = dso.solve_tick(0, float(self._price[0]))
        self._lmp_p = base.p_lmp_gbp_per_kwh[self.bus_index]
        self._lmp_q = base.q_lmp_gbp_per_kvarh[self.bus_index]
        self._grid = grid_features(base.voltage_pu, self.bus_index)
        self.last_result, self.last_dispatch = base, None
        info = {"day": day.isoformat(), "tick": 0, "grid": _grid_info(base)}
        return self._observe(), info

    # ---------------------------------------------------------------- step
    def _draw_feasible_day(self) -> tuple[dt.date, Any, DaySchedule]:
        """Draw a day of the split whose day-ahead problem is feasible.

        Days the TSO proves infeasible (its security constraints cannot all be met with this
        case and fleet) are skipped with a warning and remembered in ``infeasible_days``.
        """
        candidates = [d for d in self.days if d not in self.infeasible_days]
        while candidates:
            day = candidates[int(self._rng.integers(len(candidates)))]
            plan = self.fleet.day(day)
            try:
                return (
                    day,
                    plan,
                    self.provider.schedule(self.fleet.day_ahead(day), day, self.n_ticks),
                )
            except DayInfeasibleError as exc:
                LOG.warning("skipping %s: %s", day, exc)
                self.infeasible_days.add(day)
                candidates.remove(day)
        raise EnvConfigError(
            f"every day of the environment's {len(self.days)} days is "
            "infeasible for the TSO: relax the case's frequency limits"
        )

    def check_actions(self, actions: Any) -> np.ndarray:
        """Actions as float (n, 3); wrong shape or NaN raise ActionError naming the agents."""
        try:
            a = np.asarray(actions, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ActionError(
                f"actions must be numbers of shape ({self.n}, {ACTION_DIM}): {exc}"
            ) from None
        if a.shape != (self.n, ACTION_DIM):
            raise ActionError(
                f"actions must have shape ({self.n}, {ACTION_DIM}) = (EVs, [a_fr, a_p, a_q]), "
                f"got {a.shape}"
            )
        nan_rows = np.flatnonzero(np.isnan(a).any(axis=1))
        if nan_rows.size:
            ids = [self.agent_ids[i] for i in nan_rows[:5]]
            raise ActionError(
                f"actions of {ids} contain NaN ({nan_rows.size} agents); fix the policy output"
            )
        return a

    def step_arrays(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, bool, dict[str, Any]]:
        """Settle the current tick; returns obs (n, d), rewards (n,) in GBP, done, info."""
        if self.fleet_day is None or self.schedule is None or self.dso is None:
            raise RuntimeError("the environment has not been reset; call reset first")
        if self.done:
            raise RuntimeError(f"the day is over after {self.n_ticks} ticks; call reset")
        a = self.check_actions(actions)
        t = self.fleet_day.tick
        r_sched = self.schedule.fr_scheduled_kw[t]
        lfr = float(self.schedule.fr_price_gbp_per_kw_h[t])
        d, ev_p, ev_q = self._dispatch(a, r_sched)
        res = self.dso.solve_tick(t, float(self._price[t]), ev_p, ev_q)
        lp = res.p_lmp_gbp_per_kwh[self.bus_index]
        lq = res.q_lmp_gbp_per_kvarh[self.bus_index]
        rw = self._reward(d, lp, lq, lfr)
        self.fleet_day.advance(d)
        self._lmp_p, self._lmp_q = lp, lq
        self._grid = grid_features(res.voltage_pu, self.bus_index)
        self.last_result, self.last_dispatch = res, d
        done = self.done
        info: dict[str, Any] = {
            "day": self.day.isoformat() if self.day else "",
            "tick": t,
            "reward": {"total_gbp": rw.total_gbp, **{k: getattr(rw, k) for k in REWARD_PARTS}},
            "dispatch": {
                "p_kw": d.p_kw,
                "q_kvar": d.q_kvar,
                "fr_kw": d.fr_kw,
                "fr_scheduled_kw": d.fr_scheduled_kw,
                "p_must_kw": d.p_must_kw,
                "connected": d.connected,
            },
            "lmp_p_gbp_per_kwh": lp,
            "lmp_q_gbp_per_kvarh": lq,
            "fr_price_gbp_per_kw_h": lfr,
            "ev_voltage_pu": res.voltage_pu[self.bus_index],
            "grid": _grid_info(res),
        }
        if done:
            info["end_of_day"] = self.end_of_day()
        return self._observe(), rw.total_gbp, done, info

    # ---------------------------------------------------------------- the contracts
    def _dispatch(
        self, a: np.ndarray, r_sched: np.ndarray
    ) -> tuple[Dispatch, np.ndarray, np.ndarray]:
        """Map all actions (eq. action) and sum P, Q per feeder bus."""
        assert self.fleet_day is not None
        d = self.fleet_day.dispatch(a, r_sched)
        ev_p = np.bincount(self.bus_index, weights=d.p_kw, minlength=self.n_bus)
        ev_q = np.bincount(self.bus_index, weights=d.q_kvar, minlength=self.n_bus)
        return d, ev_p, ev_q

    def _reward(self, d: Dispatch, lp: np.ndarray, lq: np.ndarray, lfr: float) -> RewardBreakdown:
        """Eq. reward dso at the settled prices (``ev_agents.dispatch.reward``, as the hosts)."""
        return reward(d, lp, lq, lfr, self.kappa_gbp_per_kw_h, TICK_H)

    def _observe(self) -> np.ndarray:
        assert self.fleet_day is not None and self.schedule is not None
        return observe(
            self.fleet_day,
            self.schedule.fr_price_gbp_per_kw_h,
            self.schedule.fr_scheduled_kw,
            self._lmp_p,
            self._lmp_q,
            self.n_ticks,
            self.obs_layout,
            self._price,
            self._grid,
        )

    def end_of_day(self) -> dict[str, Any]:
        """The day's end results: user satisfaction and the end-of-day targets met."""
        fd = self.fleet_day
        assert fd is not None
        departed = fd.departed()
        met = fd.end_target_met()
        has_target = np.isfinite(fd.plan.end_target_kwh)
        short = fd.departure_shortfall_kwh()
        return {
            "user_satisfaction": fd.user_satisfaction(),
            "n_departures": int(departed.sum()),
            "n_departures_short": int((short > 0).sum()),
            "energy_short_kwh": float(short.sum()),
            "travel_unserved_kwh": float(fd.travel_unserved_kwh.sum()),
            "end_target_met": met,
            "n_end_targets": int(has_target.sum()),
            "n_end_targets_met": int(met.sum()),
        }

    # ---------------------------------------------------------------- copy and pickle
    def __getstate__(self) -> dict[str, Any]:
        """Everything but the DSO's solver objects, which cannot be pickled (rebuilt on load)."""
        state = dict(self.__dict__)
        state["dso"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if self.day is not None:
            self.dso = DsoDay({**self.scenario, "day": self.day})
            # The solver keeps what its first solve set up (Clarabel updates data in place), so
            # the copy repeats the reset's base solve first: then it steps bit for bit as the
            # original does.
            self.dso.solve_tick(0, float(self._price[0]))


class TsoDsoEvEnv(ParallelEnv):
    """PettingZoo ParallelEnv of the stage-2 POMG; a thin dict wrapper over ``VectorEnvCore``.

    Arguments beyond the scenario override its ``ev``/``tso`` sections: ``fleet_cfg``
    (FleetConfig keys), ``n_ev``, ``kappa_gbp_per_kw_h``, ``provider`` (default: the scenario's
    TSO case or config/cases/tso_6bus.yaml, cache in ~/.cache/tsodso/day_ahead), ``split``,
    ``days`` (a subset of the split's days to draw from), ``obs_layout`` (None: the
    scenario's ``ev.observation``),
    ``substation_price`` ("tso": λ^T from the TSO schedule; "scenario": dso.substation_price).

    ``reset(seed, options)``: ``options["day"]`` (date or YYYY-MM-DD) forces the day; other
    option keys are ignored. Infos per agent: the tick, the reward's parts, P/Q/R, the voltage at
    the EV's bus and ``grid`` (one dict shared by all agents: bus voltages, feasibility); at the
    last step also ``end_of_day``: user satisfaction, departures, end-of-day targets and whether
    this EV met its own. ``render_mode`` is None (nothing is rendered).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "tsodso_ev_v0",
        "render_modes": [],
        "is_parallelizable": True,
    }
    render_mode: str | None = None  # no rendering (the run folder's figures are the view)

    def __init__(
        self,
        scenario: Mapping[str, Any],
        fleet_cfg: Mapping[str, Any] | FleetConfig | None = None,
        n_ev: int | None = None,
        kappa_gbp_per_kw_h: float | None = None,
        provider: DayAheadProvider | None = None,
        split: Split = "train",
        days: Sequence[dt.date] | None = None,
        obs_layout: Sequence[str] | None = None,
        substation_price: Literal["tso", "scenario"] = "tso",
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise EnvConfigError(
                f"render_mode {render_mode!r} is not supported: this env does not render (use "
                "render_mode=None; a run folder's figures/ are drawn by tsodso_bringup.report)"
            )
        scenario = scenario_for_env(scenario, fleet_cfg, n_ev, kappa_gbp_per_kw_h)
        if obs_layout is None:
            obs_layout = scenario_obs_layout(scenario)
        fleet = fleet_for_env(scenario)
        if provider is None:
            provider = DayAheadProvider.from_scenario(scenario)
        self.core = VectorEnvCore(
            scenario,
            fleet,
            provider,
            split=split,
            kappa_gbp_per_kw_h=float(scenario["ev"].get("kappa_gbp_per_kw_h", 0.05)),
            days=days,
            obs_layout=obs_layout,
            substation_price=substation_price,
        )
        self.possible_agents: list[str] = list(fleet.agent_ids)
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        low, high = self.core.observation_bounds()
        self._obs_spaces = {
            a: gymnasium.spaces.Box(low, high, dtype=np.float64) for a in self.possible_agents
        }
        self._act_spaces = {
            a: gymnasium.spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float64)
            for a in self.possible_agents
        }

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._obs_spaces[self._known(agent)]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._act_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self._index:
            raise KeyError(f"unknown agent {agent!r}; agents are ev0000 .. (possible_agents)")
        return agent

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        day = (options or {}).get("day")
        obs, info = self.core.reset_arrays(seed=seed, day=day)
        self.agents = list(self.possible_agents)
        common = {"day": info["day"], "tick": 0, "grid": info["grid"]}
        return dict(zip(self.agents, obs, strict=True)), {a: common for a in self.agents}

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        if not self.agents:
            raise RuntimeError("no live agents: the day is over (or not started); call reset")
        arr = self._stack_actions(actions)
        obs, rewards, done, info = self.core.step_arrays(arr)
        agents = self.possible_agents
        full_day = self.core.n_ticks == TICKS_PER_DAY
        terminations = dict.fromkeys(agents, done and full_day)
        truncations = dict.fromkeys(agents, done and not full_day)
        infos = self._agent_infos(info)
        if done:  # the day's end results, in every agent's info of the last step
            end = info["end_of_day"]
            met = end["end_target_met"].tolist()
            common = {k: v for k, v in end.items() if k != "end_target_met"}
            for i, a in enumerate(agents):
                infos[a]["end_of_day"] = {**common, "end_target_met": met[i]}
        obs_d = dict(zip(agents, obs, strict=True))
        rew_d = dict(zip(agents, rewards.tolist(), strict=True))
        if done:
            self.agents = []
        return obs_d, rew_d, terminations, truncations, infos

    def _stack_actions(self, actions: Mapping[str, Any]) -> np.ndarray:
        if not isinstance(actions, Mapping):
            raise ActionError("actions must be a dict {agent id: [a_fr, a_p, a_q]}")
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self._index]
        if missing or unknown:
            raise ActionError(
                f"actions must name every live agent exactly: missing {missing[:5]} "
                f"({len(missing)}), unknown {unknown[:5]} ({len(unknown)})"
            )
        try:
            arr = np.array([actions[a] for a in self.possible_agents], dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape != (len(self.possible_agents), ACTION_DIM):
            for a in self.possible_agents:
                shape = np.shape(actions[a])
                if shape != (ACTION_DIM,):
                    raise ActionError(
                        f"action of {a} must have shape ({ACTION_DIM},) = [a_fr, a_p, a_q], "
                        f"got {shape}"
                    ) from None
            raise ActionError("actions must be numbers [a_fr, a_p, a_q] for every agent")
        return arr

    def _agent_infos(self, info: dict[str, Any]) -> dict[str, dict[str, Any]]:
        rw, d = info["reward"], info["dispatch"]
        cols = {k: rw[k].tolist() for k in REWARD_PARTS}
        p, q, r = d["p_kw"].tolist(), d["q_kvar"].tolist(), d["fr_kw"].tolist()
        conn = d["connected"].tolist()
        volt = info["ev_voltage_pu"].tolist()
        tick, grid = info["tick"], info["grid"]
        fr, pen, pc, qr = (cols[k] for k in REWARD_PARTS)
        return {
            a: {
                "tick": tick,
                "fr_revenue_gbp": fr[i],
                "penalty_gbp": pen[i],
                "p_cost_gbp": pc[i],
                "q_revenue_gbp": qr[i],
                "p_kw": p[i],
                "q_kvar": q[i],
                "fr_kw": r[i],
                "connected": conn[i],
                "voltage_pu": volt[i],
                "grid": grid,
            }
            for i, a in enumerate(self.possible_agents)
        }

    def render(self) -> None:
        return None

    def close(self) -> None:
        return None
