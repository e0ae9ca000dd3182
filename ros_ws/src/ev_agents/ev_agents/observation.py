"""The one observation builder of the EV agents (eq. observation), shared by the environment,
the live EV hosts and the trainer, so a policy sees the same numbers offline and live.

Layout (``OBS_LAYOUT``): the paper's o = [λP, λQ, λFR, R̃, E] (eq. observation), then three
documented extras that the action mapping makes decisive but the paper's observation hides:
``connected`` (0/1), ``hours_to_departure`` (0 if no departure is pending today) and
``energy_needed_kwh`` = [target − E]^+ (the departure guarantee overrides a_p as this nears the
full-power charging time). ``PAPER_OBS_LAYOUT`` is the paper's five features alone.

Day-ahead extras (``ev.observation``, :data:`OBSERVATIONS`; issue 21's ablation): all known in
real time from the day-ahead schedule and the EV's own declaration, none from the future:

* ``time_of_day_sin``/``_cos``: the tick's phase in the day, 2π·t/96;
* ``lmp_t_gbp_per_kwh``: λ^T, the TSO's day-ahead LMP at the feeder's substation, this tick;
* ``window_*`` and ``hours_to_*``: λ^T and λFR over the EV's declared remaining plugged-in
  window, ticks t … t + k − 1 with k = ticks to its pending deadline (the declared departure;
  for a home EV the end of the day), cut at the day's horizon: mean, min and max of λ^T and the
  hours from now to its min (the cheapest energy), mean and max of λFR and the hours to its
  max. 0 for an EV not plugged in; with no deadline pending the window is this tick.
* ``window_hours_cheaper``/``_dearer`` (``ev.observation: rank``): the hours of that window whose
  λ^T is below (above) this tick's. An EV that must still charge h hours before it leaves buys
  at the cheapest hours if it charges now exactly when fewer than h cheaper hours remain, and
  sells when dearer hours are few: the present price's rank in the window, which the window's
  mean, min and max leave to be inferred (issue 21 §2: the energy gap to the oracle).

Grid extras (``ev.observation: grid``): the feeder's state the DSO publishes on
/dso/grid_state, settled at tick t − 1 as λP and λQ are (:func:`grid_features`):

* ``bus_voltage_pu``: the voltage magnitude at the EV's bus;
* ``feeder_voltage_min_pu``: the lowest voltage magnitude on the feeder.

λP jumps only once a voltage limit binds; these show how close the feeder is to it before it
does (issue 21 §4: at 700 EVs the fleet's charge at one tick tips the 69-bus feeder into its
voltage slack). A policy of the ``base`` layout widened to ``grid`` (``network.widen_policy``)
starts from these features' :data:`WIDEN_PRIOR` moments.

Timing (docs/architecture.md, "Model notes"): at tick t, λP and λQ at the EV's bus are those
*settled at tick t − 1* (tick 0: a base solve without EVs); λFR and R̃ are the day-ahead values
of tick t (R̃ shown as 0 while the EV is away); E, connected, hours to departure and energy
needed are the EV's state at t. After the last tick (the terminal observation) nothing is
pending: λFR = R̃ = 0, not connected.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from tsodso_core.clock import TICK_H, TICKS_PER_DAY

OBS_LAYOUT: tuple[str, ...] = (
    "lmp_p_gbp_per_kwh",  # λP at the EV's bus (DSO)
    "lmp_q_gbp_per_kvarh",  # λQ at the EV's bus (DSO)
    "fr_price_gbp_per_kw_h",  # λFR (TSO, eq. dual_fr) per kW per hour
    "fr_scheduled_kw",  # R̃ scheduled to the EV this tick
    "energy_kwh",  # E
    "connected",  # A_{i,t} as 0/1
    "hours_to_departure",  # plugged-in hours left before today's departure, 0 if none
    "energy_needed_kwh",  # [target − E]^+ for the pending departure, 0 if none
)
PAPER_OBS_LAYOUT: tuple[str, ...] = OBS_LAYOUT[:5]
TIME_FEATURES: tuple[str, ...] = ("time_of_day_sin", "time_of_day_cos")
WINDOW_FEATURES: tuple[str, ...] = (
    "window_lmp_t_mean_gbp_per_kwh",
    "window_lmp_t_min_gbp_per_kwh",
    "window_lmp_t_max_gbp_per_kwh",
    "hours_to_lmp_t_min",
    "window_fr_price_mean_gbp_per_kw_h",
    "window_fr_price_max_gbp_per_kw_h",
    "hours_to_fr_price_max",
)
RANK_FEATURES: tuple[str, ...] = ("window_hours_cheaper", "window_hours_dearer")
GRID_FEATURES: tuple[str, ...] = ("bus_voltage_pu", "feeder_voltage_min_pu")
#: ``ev.observation`` → layout: the ablation's steps, each adding to the one before; ``grid``
#: adds the feeder's voltages to ``base``, ``rank`` the present λ^T's rank in the window to
#: ``price``
OBSERVATIONS: dict[str, tuple[str, ...]] = {
    "paper": PAPER_OBS_LAYOUT,
    "base": OBS_LAYOUT,
    "time": OBS_LAYOUT + TIME_FEATURES,
    "price": OBS_LAYOUT + TIME_FEATURES + ("lmp_t_gbp_per_kwh",),
    "window": OBS_LAYOUT + TIME_FEATURES + ("lmp_t_gbp_per_kwh",) + WINDOW_FEATURES,
    "grid": OBS_LAYOUT + GRID_FEATURES,
    "rank": OBS_LAYOUT + TIME_FEATURES + ("lmp_t_gbp_per_kwh",) + RANK_FEATURES,
}
#: (mean, variance) a new feature's observation norm starts from when a trained policy is
#: widened to a layout with it (``ev_agents.network.widen_policy``): the voltages' ±0.05 pu
#: band around 1 pu maps to [−1, 1]; any other feature starts at (0, 1)
WIDEN_PRIOR: dict[str, tuple[float, float]] = {
    "bus_voltage_pu": (1.0, 0.05**2),
    "feeder_voltage_min_pu": (1.0, 0.05**2),
}
ACTION_LAYOUT: tuple[str, ...] = ("a_fr", "a_p", "a_q")

OBS_BOUNDS: dict[str, tuple[float, float]] = {
    "lmp_p_gbp_per_kwh": (-np.inf, np.inf),
    "lmp_q_gbp_per_kvarh": (-np.inf, np.inf),
    "fr_price_gbp_per_kw_h": (-np.inf, np.inf),
    "fr_scheduled_kw": (0.0, np.inf),
    "energy_kwh": (0.0, np.inf),
    "connected": (0.0, 1.0),
    "hours_to_departure": (0.0, TICKS_PER_DAY * TICK_H),
    "energy_needed_kwh": (0.0, np.inf),
    "time_of_day_sin": (-1.0, 1.0),
    "time_of_day_cos": (-1.0, 1.0),
    "lmp_t_gbp_per_kwh": (-np.inf, np.inf),
    "window_lmp_t_mean_gbp_per_kwh": (-np.inf, np.inf),
    "window_lmp_t_min_gbp_per_kwh": (-np.inf, np.inf),
    "window_lmp_t_max_gbp_per_kwh": (-np.inf, np.inf),
    "hours_to_lmp_t_min": (0.0, TICKS_PER_DAY * TICK_H),
    "window_fr_price_mean_gbp_per_kw_h": (-np.inf, np.inf),
    "window_fr_price_max_gbp_per_kw_h": (-np.inf, np.inf),
    "hours_to_fr_price_max": (0.0, TICKS_PER_DAY * TICK_H),
    "window_hours_cheaper": (0.0, TICKS_PER_DAY * TICK_H),
    "window_hours_dearer": (0.0, TICKS_PER_DAY * TICK_H),
    "bus_voltage_pu": (0.0, np.inf),
    "feeder_voltage_min_pu": (0.0, np.inf),
}
DAY_AHEAD_FEATURES = frozenset(
    (*TIME_FEATURES, "lmp_t_gbp_per_kwh", *WINDOW_FEATURES, *RANK_FEATURES)
)


def unknown_features(layout: Sequence[str]) -> list[str]:
    """The names of ``layout`` no host or environment can build (not in ``OBS_BOUNDS``)."""
    return [k for k in layout if k not in OBS_BOUNDS]


def layout_of(name: str) -> tuple[str, ...]:
    """The layout of an ``ev.observation`` name; one clear error for another name."""
    if name not in OBSERVATIONS:
        raise ValueError(f"ev.observation {name!r} is unknown: use one of {list(OBSERVATIONS)}")
    return OBSERVATIONS[name]


def scenario_layout(scenario: Mapping[str, Any]) -> tuple[str, ...]:
    """The layout a policy trained on ``scenario`` observes (its ``ev.observation``)."""
    return layout_of(str((scenario.get("ev") or {}).get("observation", "base")))


def widen_layout(theirs: Sequence[str], ours: Sequence[str]) -> tuple[str, ...]:
    """The features ``ours`` adds after ``theirs`` (a trained policy's layout), which a policy
    of ``theirs`` can be widened by; ValueError unless ``ours`` starts with ``theirs``."""
    theirs, ours = tuple(theirs), tuple(ours)
    if ours[: len(theirs)] != theirs:
        raise ValueError(
            f"layout {list(ours)} does not extend {list(theirs)}: a policy can only be widened "
            "by features after its own"
        )
    return ours[len(theirs) :]


def grid_features(
    voltage_pu_by_bus: Sequence[float], bus_index: np.ndarray
) -> dict[str, np.ndarray | float]:
    """The grid extras (module docstring) from one tick's settled voltages (all feeder buses,
    pu) at the EVs' bus positions ``bus_index`` (n,)."""
    v = np.asarray(voltage_pu_by_bus, dtype=float)
    return {"bus_voltage_pu": v[bus_index], "feeder_voltage_min_pu": float(v.min())}


def day_ahead_features(
    tick: int,
    n_ticks: int,
    ticks_to_deadline: np.ndarray,
    connected: np.ndarray,
    lmp_t_gbp_per_kwh: np.ndarray,
    fr_price_gbp_per_kw_h: np.ndarray,
) -> dict[str, np.ndarray | float]:
    """The day-ahead extras of tick ``tick`` (module docstring), per EV (n,) or scalar.

    ``ticks_to_deadline`` (n,): plugged-in ticks to the pending (declared) deadline, inf if
    none; the prices are the day-ahead λ^T and λFR per tick (≥ n_ticks). Vectorised: a (n, W)
    matrix of the window's prices with W the longest window.
    """
    phase = 2.0 * np.pi * tick / TICKS_PER_DAY
    out: dict[str, np.ndarray | float] = {
        "time_of_day_sin": float(np.sin(phase)),
        "time_of_day_cos": float(np.cos(phase)),
    }
    n = connected.shape[0]
    if tick >= n_ticks:  # the terminal observation: nothing lies ahead
        out["lmp_t_gbp_per_kwh"] = 0.0
        out.update({k: np.zeros(n) for k in (*WINDOW_FEATURES, *RANK_FEATURES)})
        return out
    lam_t = np.asarray(lmp_t_gbp_per_kwh, dtype=float)[tick:n_ticks]
    lam_fr = np.asarray(fr_price_gbp_per_kw_h, dtype=float)[tick:n_ticks]
    out["lmp_t_gbp_per_kwh"] = float(lam_t[0])
    k = np.where(np.isfinite(ticks_to_deadline), ticks_to_deadline, 1.0)
    k = np.clip(k, 1, lam_t.shape[0]).astype(int)
    on = np.arange(lam_t.shape[0])[None, :] < k[:, None]  # (n, W): inside the window
    live = connected.astype(bool)

    def summary(prices: np.ndarray) -> tuple[np.ndarray, ...]:
        win = np.broadcast_to(prices, on.shape)
        mean = np.where(on, win, 0.0).sum(1) / k
        lo = np.where(on, win, np.inf)
        hi = np.where(on, win, -np.inf)
        return mean, lo.min(1), hi.max(1), lo.argmin(1) * TICK_H, hi.argmax(1) * TICK_H

    t_mean, t_min, t_max, t_argmin, _ = summary(lam_t)
    f_mean, _, f_max, _, f_argmax = summary(lam_fr)
    vals = (t_mean, t_min, t_max, t_argmin, f_mean, f_max, f_argmax)
    out.update({k_: np.where(live, v, 0.0) for k_, v in zip(WINDOW_FEATURES, vals, strict=True)})
    cheaper = (on & (lam_t[None, :] < lam_t[0])).sum(1) * TICK_H
    dearer = (on & (lam_t[None, :] > lam_t[0])).sum(1) * TICK_H
    ranks = zip(RANK_FEATURES, (cheaper, dearer), strict=True)
    out.update({k_: np.where(live, v, 0.0) for k_, v in ranks})
    return out


def build_observations(
    features: Mapping[str, np.ndarray | float], n: int, layout: Sequence[str] = OBS_LAYOUT
) -> np.ndarray:
    """Stack named per-EV features (arrays (n,) or scalars) into obs (n, len(layout))."""
    missing = [k for k in layout if k not in features]
    if missing:
        raise ValueError(f"observation features {missing} missing; layout is {list(layout)}")
    cols = []
    for k in layout:
        v = np.asarray(features[k], dtype=float)
        if v.ndim == 0:
            v = np.full(n, float(v))
        if v.shape != (n,):
            raise ValueError(f"observation feature {k!r} must have shape ({n},), got {v.shape}")
        cols.append(v)
    return np.stack(cols, axis=1) if cols else np.zeros((n, 0))


def observe(
    fleet_day: Any,
    fr_price_gbp_per_kw_h: np.ndarray,
    fr_scheduled_kw: np.ndarray,
    lmp_p_gbp_per_kwh: np.ndarray,
    lmp_q_gbp_per_kvarh: np.ndarray,
    n_ticks: int,
    layout: Sequence[str] = OBS_LAYOUT,
    lmp_t_gbp_per_kwh: np.ndarray | None = None,
    grid: Mapping[str, np.ndarray | float] | None = None,
) -> np.ndarray:
    """o_t of every EV of ``fleet_day`` (a ``FleetDay``) at its current tick, shape (n, d).

    ``fr_price_gbp_per_kw_h`` (≥ n_ticks,) and ``fr_scheduled_kw`` (≥ n_ticks, n) are the
    day-ahead λFR and R̃; the LMPs (n,) are those at each EV's bus settled at the previous tick;
    ``lmp_t_gbp_per_kwh`` (≥ n_ticks,) the day-ahead λ^T, needed by the day-ahead extras;
    ``grid`` the grid extras of the previous tick (:func:`grid_features`), needed by those.
    At ``tick == n_ticks`` this is the terminal observation.
    """
    t, n = fleet_day.tick, fleet_day.plan.n
    if t < fleet_day.plan.n_ticks:
        feats: dict[str, Any] = fleet_day.features()
    else:  # after the last tick of the day: nothing pending, nobody plugged in
        zeros = np.zeros(n)
        feats = {
            "energy_kwh": fleet_day.energy_kwh.copy(),
            "connected": zeros,
            "hours_to_departure": zeros,
            "energy_needed_kwh": zeros,
        }
    if t < n_ticks:
        feats["fr_price_gbp_per_kw_h"] = float(fr_price_gbp_per_kw_h[t])
        feats["fr_scheduled_kw"] = np.asarray(fr_scheduled_kw[t]) * feats["connected"]
    else:
        feats["fr_price_gbp_per_kw_h"] = 0.0
        feats["fr_scheduled_kw"] = np.zeros(n)
    feats["lmp_p_gbp_per_kwh"] = lmp_p_gbp_per_kwh
    feats["lmp_q_gbp_per_kvarh"] = lmp_q_gbp_per_kvarh
    if set(GRID_FEATURES).intersection(layout):
        if grid is None:
            raise ValueError(
                f"observation layout {list(layout)} needs the settled voltages: pass grid"
            )
        feats.update(grid)
    if DAY_AHEAD_FEATURES.intersection(layout):
        if lmp_t_gbp_per_kwh is None:
            raise ValueError(
                f"observation layout {list(layout)} needs the day-ahead λ^T: pass lmp_t_gbp_per_kwh"
            )
        if t < fleet_day.plan.n_ticks:
            ttd = fleet_day.plan.ticks_to_departure[t]
        else:
            ttd = np.full(n, np.inf)
        feats.update(
            day_ahead_features(
                t, n_ticks, ttd, feats["connected"], lmp_t_gbp_per_kwh, fr_price_gbp_per_kw_h
            )
        )
    return build_observations(feats, n, layout)


def check_obs(obs: np.ndarray, obs_dim: int) -> np.ndarray:
    """Observations as float32 (n, obs_dim), finite; anything else raises naming the problem."""
    a = np.asarray(obs, dtype=np.float32)
    if a.ndim != 2 or a.shape[1] != obs_dim:
        raise ValueError(f"obs must have shape (n, {obs_dim}), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError("obs contains NaN or inf; check the observation features")
    return a
