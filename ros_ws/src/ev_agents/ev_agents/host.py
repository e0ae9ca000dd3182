"""One EV host: the EVs of some charging-station groups, acting with one live policy per tick.

Pure (no rclpy). It calls the same fleet draw (``tsodso_core.fleet.fleet_from_scenario``),
observation builder (``ev_agents.observation.observe``), action mapping and reward
(``ev_agents.dispatch``) as the environment (``tsodso_env.env.VectorEnvCore``), so a policy
trained offline behaves the same in the live graph: at tick t an EV observes the P/Q-LMPs of its
bus settled at tick t−1 (at tick 0: a base solve of tick 0 without EVs), λ^FR and R̃ of tick t
(eq. observation); its reward uses the LMPs settled at tick t (eq. reward dso).
"""

from __future__ import annotations

import datetime as dt
import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dso_node.day import DsoDay, substation_prices
from ev_agents.checkpoint import PolicyFileError, load_any_policy, policy_sha256
from ev_agents.dispatch import TARGET_TOL_KWH, Dispatch, FleetDay, RewardBreakdown, reward
from ev_agents.network import DayNoise
from ev_agents.observation import (
    OBS_LAYOUT,
    OBSERVATIONS,
    grid_features,
    observe,
    unknown_features,
)
from ev_agents.rules import make_rule_policy
from tsodso_core.clock import TICK_H, tick_time
from tsodso_core.fleet import HOME, fleet_from_scenario
from tsodso_core.scenario import firm_fr, firm_pool_margin, firm_pooled

RULE_PREFIX = "rule:"
EV_COLUMNS = (
    "tick",
    "time",
    "ev_id",
    "station",
    "bus",
    "connected",
    "energy_kwh",
    "e_min_kwh",
    "e_max_kwh",
    "p_max_kw",
    "s_max_kva",
    "p_kw",
    "q_kvar",
    "fr_kw",
    "fr_scheduled_kw",
    "p_lmp_gbp_per_kwh",
    "q_lmp_gbp_per_kvarh",
    "fr_price_gbp_per_kw_h",
    "reward_gbp",
    "fr_revenue_gbp",
    "penalty_gbp",
    "p_cost_gbp",
    "q_revenue_gbp",
    "host",
    "policy_sha256",
    # 1: the DSO settled this host's dispatch; 0: it did not have it by its deadline (host
    # down, link cut), settled the EVs idle (P = Q = R = 0, reward 0) and so does the host
    "dispatch_settled",
)
# hosts/<host>.timing.csv: per settled tick, time.monotonic() seconds (shared with the DSO's
# timing.csv on one machine) when /clock reached the callback, the policy had decided,
# /ev/dispatch was published, /dso/grid_state reached the callback, and the tick was settled and
# written (ev.csv, host state)
HOST_TIMING_COLUMNS = (
    "tick",
    "clock_received_s",
    "decided_s",
    "published_s",
    "state_received_s",
    "settled_s",
)


class PolicyRefusedError(ValueError):
    """A policy file that may not or cannot run in this host; the old policy stays live."""


@dataclass(frozen=True)
class HostSchedule:
    """The day-ahead signals of this host's EVs: λ^FR per kW (T,) and R̃ per EV (T, n)."""

    fr_price_gbp_per_kw_h: np.ndarray
    fr_scheduled_kw: np.ndarray

    @classmethod
    def none(cls, n_ticks: int, n: int) -> HostSchedule:
        """Without a TSO there is no FR market: λ^FR = 0 and nothing scheduled."""
        return cls(np.zeros(n_ticks), np.zeros((n_ticks, n)))

    @classmethod
    def from_message(
        cls,
        agent_ids: Sequence[str],
        n_periods: int,
        fr_price_gbp_per_mw_h: Sequence[float],
        ev_reserve_kw: Sequence[float],
        my_ids: Sequence[str],
    ) -> HostSchedule:
        """Pick this host's agents out of a ``DayAheadSchedule``'s flattened fields."""
        reserve = np.asarray(ev_reserve_kw, dtype=float).reshape(n_periods, len(agent_ids))
        col = {a: j for j, a in enumerate(agent_ids)}
        missing = [a for a in my_ids if a not in col]
        if missing:
            raise ValueError(
                f"the TSO schedule has no reserve for EVs {missing[:5]}: TSO and "
                "host were started from different fleets (same scenario needed)"
            )
        return cls(
            np.asarray(fr_price_gbp_per_mw_h, dtype=float) / 1000.0,
            reserve[:, [col[a] for a in my_ids]],
        )


def rule_sha256(name: str) -> str:
    """Hash standing for a built-in rule policy (no file): sha256 of ``rule:<name>``."""
    return hashlib.sha256(f"{RULE_PREFIX}{name}".encode()).hexdigest()


def load_checked_policy(
    spec: str, policy_dir: Path, agent_ids: Sequence[str] | None = None
) -> tuple[Any, str]:
    """A policy from ``rule:<name>`` or a checkpoint inside ``policy_dir``, with its hash.

    The checkpoint is one shared network (``save_policy``) or one network per EV
    (``save_policy_set``, independent PPO), which must hold every EV of ``agent_ids`` and acts
    for them in that order.
    """
    if spec.startswith(RULE_PREFIX):
        name = spec[len(RULE_PREFIX) :]
        try:
            return make_rule_policy(name), rule_sha256(name)
        except ValueError as exc:
            raise PolicyRefusedError(str(exc)) from None
    root = policy_dir.resolve()
    path = Path(spec)
    path = (path if path.is_absolute() else root / path).resolve()
    if not path.is_relative_to(root):
        raise PolicyRefusedError(
            f"{spec} is outside the policy directory {root}: copy the "
            "checkpoint into it (only files there may be loaded)"
        )
    if not path.is_file():
        raise PolicyRefusedError(f"{path} does not exist: give a checkpoint file in {root}")
    try:
        policy = load_any_policy(path, agent_ids=agent_ids)
    except PolicyFileError as exc:
        raise PolicyRefusedError(str(exc)) from None
    unknown = unknown_features(policy.obs_layout)
    if unknown:
        raise PolicyRefusedError(
            f"{path} observes {unknown}, which this host cannot build: use a policy of one of "
            f"the layouts of ev_agents.observation.OBSERVATIONS ({list(OBSERVATIONS)})"
        )
    return policy, policy_sha256(path)


class EvHost:
    """The EVs of the given stations for one day, stepped tick by tick by the node."""

    def __init__(
        self,
        scenario: dict[str, Any],
        stations: Sequence[str],
        host_name: str,
        ev_ids: Sequence[str] = (),
    ) -> None:
        self.scenario = scenario
        self.host = host_name
        self.day: dt.date = scenario["day"]
        self.n_ticks: int = scenario["n_ticks"]
        fleet = fleet_from_scenario(scenario)
        idx = (
            np.concatenate([fleet.station_indices(s) for s in stations])
            if stations
            else np.arange(fleet.n)
        )
        if ev_ids:
            unknown = sorted(set(ev_ids) - {fleet.agent_ids[i] for i in idx})
            if unknown:
                raise ValueError(f"EVs {unknown[:5]} are not at stations {list(stations)}")
            idx = np.array([i for i in idx if fleet.agent_ids[i] in set(ev_ids)], dtype=int)
        self.idx = np.sort(idx)
        self.ev_ids = [fleet.agent_ids[i] for i in self.idx]
        self.station = [fleet.stations[fleet.station_index[i]].name for i in self.idx]
        self.bus = np.asarray(fleet.bus)[self.idx].astype(int)
        self.limits = fleet.limits.select(self.idx)
        self._fleet = fleet
        self.fleet_day = FleetDay(
            self.limits,
            fleet.day(self.day).select(self.idx),
            declared=fleet.declared_day(self.day).select(self.idx),
        )
        self.kappa = float(scenario["ev"]["kappa_gbp_per_kw_h"])
        self.schedule = HostSchedule.none(self.n_ticks, len(self.idx))
        self._dso = DsoDay(scenario)
        self._bus_index = np.array([self._dso.feeder.bus_index(int(b)) for b in self.bus])
        self._lmp_p = self._lmp_q = np.zeros(len(self.idx))
        self._grid: dict[str, Any] | None = None  # the voltages settled at t − 1 (grid layout)
        self._lmp_t: np.ndarray | None = None  # the day-ahead λ^T per tick (start)
        self.pending: Dispatch | None = None
        self._noise: DayNoise | None = None  # the day's ε of ev.action_seed, drawn once

    @property
    def n(self) -> int:
        return len(self.idx)

    def firm_offer_kw(self, first_round: HostSchedule) -> np.ndarray:
        """Firm FR: the offer (n_ticks, n) for a first-round schedule from the current tick,
        what this host's EVs can hold (``FirmReserve.offer_kw``); the TSO re-plans with it
        (nothing is held yet)."""
        r_first = first_round.fr_scheduled_kw
        scenarios = [d.select(self.idx) for d in self._fleet.firm_offer_days(self.day)]
        return self.fleet_day.firm_offer_kw(r_first, self.n_ticks, scenarios, self._firm_pools())

    def _firm_pools(self) -> list[np.ndarray] | None:
        """``ev.firm_pool: host``: this host answers for all its EVs together; None: per EV."""
        return [np.arange(self.n)] if firm_pooled(self.scenario) else None

    def set_schedule(self, schedule: HostSchedule) -> None:
        """Take the TSO's day-ahead signals; with ``ev.fr_delivery: firm`` hold R̃ from now on."""
        self.schedule = schedule
        if firm_fr(self.scenario) and not self.fleet_day.done:
            home = self._fleet.station_type[self.idx] == HOME
            margin = firm_pool_margin(self.scenario)
            pools = self._firm_pools()
            self.fleet_day.hold_firm(schedule.fr_scheduled_kw, self.n_ticks, pools, home, margin)

    @property
    def tick(self) -> int:
        return self.fleet_day.tick

    def start(self, day_prices_gbp_per_kwh: np.ndarray | None) -> None:
        """Observe tick 0 from a base solve without EVs (as the environment does).

        ``day_prices_gbp_per_kwh``: the day-ahead λ^T per tick (the TSO's LMP at the feeder's
        substation; None: the scenario's ``dso.substation_price``), which observations with
        the day-ahead extras show."""
        if day_prices_gbp_per_kwh is None:
            day_prices_gbp_per_kwh = substation_prices(self.scenario, self.n_ticks)
        self._lmp_t = np.asarray(day_prices_gbp_per_kwh, dtype=float)
        base = self._dso.solve_tick(0, float(self._lmp_t[0]))
        self.observe_grid(base.p_lmp_gbp_per_kwh, base.q_lmp_gbp_per_kvarh, base.voltage_pu)

    def observe_grid(
        self,
        p_lmp_by_bus: Sequence[float],
        q_lmp_by_bus: Sequence[float],
        voltage_pu_by_bus: Sequence[float] | None = None,
    ) -> None:
        """Remember the settled LMPs (arrays over all feeder buses) at this host's EV buses, and
        the grid extras of the settled voltages where given (else the last ones stay)."""
        self._lmp_p = np.asarray(p_lmp_by_bus, dtype=float)[self._bus_index]
        self._lmp_q = np.asarray(q_lmp_by_bus, dtype=float)[self._bus_index]
        if voltage_pu_by_bus is not None:
            self._grid = grid_features(voltage_pu_by_bus, self._bus_index)

    def observations(self, layout: Sequence[str] = OBS_LAYOUT) -> np.ndarray:
        """o_t of every EV in ``layout`` (a policy's ``obs_layout``), shape (n, len(layout))."""
        return observe(
            self.fleet_day,
            self.schedule.fr_price_gbp_per_kw_h,
            self.schedule.fr_scheduled_kw,
            self._lmp_p,
            self._lmp_q,
            self.n_ticks,
            layout,
            self._lmp_t,
            self._grid,
        )

    def act(self, policy: Any, generator: Any = None) -> Dispatch:
        """Map the live policy's actions for the current tick; kept until :meth:`settle`.

        With ``ev.action_seed`` a learned policy's sampled actions (each EV's ε its own stream
        of the day, :func:`ev_agents.network.action_noise`, as offline; its std times
        ``ev.action_noise_scale``); else its mean."""
        obs = self.observations(policy.obs_layout)
        seed = self.scenario["ev"].get("action_seed")
        if seed is not None and hasattr(policy, "mean_std"):
            if self._noise is None:
                scale = float(self.scenario["ev"].get("action_noise_scale", 1.0))
                self._noise = DayNoise(
                    int(seed), self.day.toordinal(), self.idx, self.n_ticks, scale
                )
            actions = self._noise.actions(policy, obs, self.tick)
        else:
            actions = policy.act(obs, deterministic=True, generator=generator)
        self.pending = self.fleet_day.dispatch(actions, self.schedule.fr_scheduled_kw[self.tick])
        return self.pending

    def settle(
        self,
        p_lmp_by_bus: Sequence[float],
        q_lmp_by_bus: Sequence[float],
        voltage_pu_by_bus: Sequence[float] | None = None,
    ) -> tuple[Dispatch, RewardBreakdown, np.ndarray]:
        """The DSO settled the tick: reward at the settled LMPs, advance energy (the voltages,
        all buses, are observed for the grid layout).

        Returns the dispatch, its reward and the energy at the start of the settled tick.
        """
        if self.pending is None:
            raise RuntimeError("settle() without act() for this tick")
        t, d = self.tick, self.pending
        self.observe_grid(p_lmp_by_bus, q_lmp_by_bus, voltage_pu_by_bus)
        rw = reward(
            d,
            self._lmp_p,
            self._lmp_q,
            float(self.schedule.fr_price_gbp_per_kw_h[t]),
            self.kappa,
            TICK_H,
        )
        energy = self.fleet_day.energy_kwh.copy()
        self.fleet_day.advance(d)
        self.pending = None
        return d, rw, energy

    def settle_idle(
        self,
        p_lmp_by_bus: Sequence[float] | None = None,
        q_lmp_by_bus: Sequence[float] | None = None,
        voltage_pu_by_bus: Sequence[float] | None = None,
    ) -> tuple[Dispatch, RewardBreakdown, np.ndarray]:
        """The DSO settled the current tick without this host's dispatch: the EVs were idle
        (P = Q = R = 0; travel still consumes), whatever the host had dispatched.

        With the tick's settled LMPs they are observed (and written); without (the settlement
        never reached this host) the last observed LMPs stay the observation and the rows'
        prices are written empty (``rows(..., prices_known=False)``). Returns as :meth:`settle`.
        """
        zeros = np.zeros(self.n)
        idle = Dispatch(
            zeros, zeros, zeros, zeros, zeros, zeros, zeros, self.fleet_day.connected.copy()
        )
        if p_lmp_by_bus is not None and q_lmp_by_bus is not None:
            self.observe_grid(p_lmp_by_bus, q_lmp_by_bus, voltage_pu_by_bus)
        rw = reward(idle, 0.0, 0.0, 0.0, self.kappa, TICK_H)  # nothing held, nothing owed
        energy = self.fleet_day.energy_kwh.copy()
        self.fleet_day.advance(idle)
        self.pending = None
        return idle, rw, energy

    def idle_until(self, tick: int) -> list[tuple[int, Dispatch, RewardBreakdown, np.ndarray]]:
        """Settle idle every tick before ``tick`` (see :meth:`settle_idle`, prices unknown).

        Used when the host rejoins (a restart, a link that came back) and the settlements of
        the ticks it missed never reached it: the DSO treated its EVs as idle meanwhile.
        Returns (tick, dispatch, reward, energy) per tick skipped, for ev.csv.
        """
        skipped = []
        while self.tick < min(tick, self.n_ticks):
            t = self.tick
            skipped.append((t, *self.settle_idle()))
        self.pending = None
        return skipped

    def rows(
        self,
        tick: int,
        d: Dispatch,
        rw: RewardBreakdown,
        energy: np.ndarray,
        policy_sha: str,
        dispatch_settled: bool = True,
        prices_known: bool = True,
    ) -> list[list[Any]]:
        """Rows of ev.csv for a settled tick (one per EV); ``prices_known=False``: the tick's
        settlement never reached the host, its LMPs are written as NaN (empty)."""
        when = tick_time(self.day, tick).isoformat()
        lim = self.limits
        lmp_p = self._lmp_p if prices_known else np.full(self.n, np.nan)
        lmp_q = self._lmp_q if prices_known else np.full(self.n, np.nan)
        lfr = float(self.schedule.fr_price_gbp_per_kw_h[tick])
        return [
            [
                tick,
                when,
                self.ev_ids[i],
                self.station[i],
                int(self.bus[i]),
                int(d.connected[i]),
                energy[i],
                lim.e_min_kwh[i],
                lim.e_max_kwh[i],
                lim.p_max_kw[i],
                lim.s_max_kva[i],
                d.p_kw[i],
                d.q_kvar[i],
                d.fr_kw[i],
                d.fr_scheduled_kw[i],
                lmp_p[i],
                lmp_q[i],
                lfr,
                rw.total_gbp[i],
                rw.fr_revenue_gbp[i],
                rw.penalty_gbp[i],
                rw.p_cost_gbp[i],
                rw.q_revenue_gbp[i],
                self.host,
                policy_sha,
                int(dispatch_settled),
            ]
            for i in range(self.n)
        ]

    # --- persistence: a restarted host resumes where the dead one stopped ---------------------
    def state(self) -> dict[str, Any]:
        fd = self.fleet_day
        departed = fd.departed()
        met = departed & (
            fd.energy_at_departure_kwh >= fd.plan.departure_target_kwh - TARGET_TOL_KWH
        )
        return {
            "n_departures": int(departed.sum()),
            "n_departures_met": int(met.sum()),
            "host": self.host,
            "day": self.day.isoformat(),
            "tick": fd.tick,
            "ev_ids": self.ev_ids,
            "energy_kwh": fd.energy_kwh.tolist(),
            "energy_at_departure_kwh": [
                None if np.isnan(x) else float(x) for x in fd.energy_at_departure_kwh
            ],
            "user_satisfaction": fd.user_satisfaction(),
        }

    def restore(self, state: dict[str, Any]) -> None:
        if state.get("ev_ids") != self.ev_ids or state.get("day") != self.day.isoformat():
            raise ValueError("the saved host state is for other EVs or another day")
        fd = self.fleet_day
        fd.tick = int(state["tick"])
        fd.energy_kwh = np.asarray(state["energy_kwh"], dtype=float)
        fd.energy_at_departure_kwh = np.array(
            [np.nan if x is None else x for x in state["energy_at_departure_kwh"]], dtype=float
        )
