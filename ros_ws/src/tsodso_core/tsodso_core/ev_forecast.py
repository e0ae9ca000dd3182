"""The EV fleet's day, as stage 1 (TSO) needs it: the interface between ev_agents and tso_node.

Each simulated EV *agent* stands for a cohort of ``cohort_size`` identical vehicles, so the TSO sees
``cohort_size`` times the agents' power and reserve (MW = cohort_size * kW / 1000). Per-agent
quantities (kW, kWh) are those of ONE vehicle; both stages use the same scaling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EvFleetForecast:
    """Per-agent limits and the day's plug-in pattern (paper eqs. ev model charge … ev storage soc).

    Arrays over agents have shape (n_agents,); arrays over the day (n_periods, n_agents).
    """

    agent_ids: tuple[str, ...]
    station: tuple[str, ...]  # charging-station group of each agent
    bus: np.ndarray  # IEEE distribution bus of each agent's station (1-based)
    p_max_kw: np.ndarray  # charger power limit P̄^ev
    e_min_kwh: np.ndarray  # E̲^ev
    e_max_kwh: np.ndarray  # Ē^ev
    e_init_kwh: np.ndarray  # energy at the start of the day
    efficiency: np.ndarray  # η^ev (charge and discharge)
    connected: np.ndarray  # A_{i,t} (bool)
    travel_energy_kwh: np.ndarray  # E^rd_{i,t}: energy used while away during period t
    departure_energy_kwh: np.ndarray  # energy each agent needs at each departure (0 where none)
    cohort_size: float  # vehicles each agent stands for
    period_h: float = 0.25

    def __post_init__(self) -> None:
        n = len(self.agent_ids)
        for name in ("bus", "p_max_kw", "e_min_kwh", "e_max_kwh", "e_init_kwh", "efficiency"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"EvFleetForecast.{name} must have shape ({n},) (one per agent)")
        for name in ("connected", "travel_energy_kwh", "departure_energy_kwh"):
            shape = np.shape(getattr(self, name))
            if len(shape) != 2 or shape[1] != n:
                raise ValueError(
                    f"EvFleetForecast.{name} must have shape (n_periods, {n}), got {shape}"
                )
        if self.cohort_size <= 0:
            raise ValueError("EvFleetForecast.cohort_size must be > 0 (vehicles per agent)")

    @property
    def n_agents(self) -> int:
        return len(self.agent_ids)

    @property
    def n_periods(self) -> int:
        return int(np.shape(self.connected)[0])

    def kw_to_tso_mw(self, per_agent_kw: np.ndarray) -> np.ndarray:
        """Scale per-agent kW (last axis = agents) to the fleet's MW as the TSO sees it."""
        return np.asarray(per_agent_kw).sum(axis=-1) * self.cohort_size / 1000.0
