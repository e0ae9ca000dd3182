"""Post-fault frequency after the loss of an infeed (verification of eqs. tso rocof, tso nadir).

Swing equation of the aggregated system, without load damping (as in the derivation of eq. tso
nadir by Badesa et al., so the nadir constraint is exact for this model):

    2 H_t / f0 * d(Delta f)/dt = R_gen(t) + R_ev(t) - P^L,

with generator response ramping linearly to its reserve over T^gen and EV response over T^ev.
The right-hand side is piecewise linear in t, so Delta f(t) is piecewise quadratic; it is solved
analytically (no time-stepping error) and sampled on a time grid for the trace.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from tso_node.fcuc import DayAheadResult


@dataclass(frozen=True)
class FrequencyTrace:
    """Frequency after the fault: trace, nadir, time of the nadir and initial RoCoF."""

    time_s: np.ndarray
    frequency_hz: np.ndarray
    nadir_hz: float
    nadir_time_s: float
    rocof_hz_per_s: float  # initial RoCoF magnitude, P^L f0 / (2 H)
    nadir_limit_hz: float | None = None  # f0 - Delta f bar when known
    rocof_limit_hz_per_s: float | None = None

    @property
    def nadir_violation_hz(self) -> float:
        """How far the nadir falls below its limit (0 when secure or no limit given)."""
        if self.nadir_limit_hz is None:
            return 0.0
        return max(0.0, self.nadir_limit_hz - self.nadir_hz)


def _response_integral(t: np.ndarray, reserve_mw: float, t_full_s: float) -> np.ndarray:
    """Integral over [0, t] of a response ramping linearly to reserve_mw over t_full_s (MW*s)."""
    return np.where(
        t <= t_full_s, reserve_mw * t * t / (2.0 * t_full_s), reserve_mw * (t - t_full_s / 2.0)
    )


def _deviation_hz(
    t: np.ndarray,
    inertia_mws: float,
    r_gen: float,
    r_ev: float,
    loss: float,
    f0: float,
    t_gen: float,
    t_ev: float,
) -> np.ndarray:
    energy = _response_integral(t, r_gen, t_gen) + _response_integral(t, r_ev, t_ev) - loss * t
    return f0 / (2.0 * inertia_mws) * energy


def simulate_infeed_loss(
    inertia_mws: float,
    gen_reserve_mw: float,
    ev_reserve_mw: float,
    loss_mw: float,
    f0_hz: float,
    t_gen_s: float,
    t_ev_s: float,
    duration_s: float = 20.0,
    dt_s: float = 0.01,
    nadir_limit_hz: float | None = None,
    rocof_limit_hz_per_s: float | None = None,
) -> FrequencyTrace:
    """Frequency after losing loss_mw at t = 0, given inertia and (delivered) FR reserves.

    The nadir is found exactly: d(Delta f)/dt is nondecreasing and piecewise linear, so the
    nadir is at the first time the response reaches the loss, or at duration_s if it never does
    (frequency keeps falling: no damping in this model).
    """
    if inertia_mws <= 0:
        raise ValueError(f"inertia_mws must be > 0, got {inertia_mws}; the schedule has no inertia")
    for name, val in (
        ("t_gen_s", t_gen_s),
        ("t_ev_s", t_ev_s),
        ("duration_s", duration_s),
        ("dt_s", dt_s),
        ("f0_hz", f0_hz),
    ):
        if val <= 0:
            raise ValueError(f"{name} must be > 0, got {val}")
    if gen_reserve_mw < 0 or ev_reserve_mw < 0 or loss_mw < 0:
        raise ValueError("reserves and loss_mw must be >= 0")
    args = (inertia_mws, gen_reserve_mw, ev_reserve_mw, loss_mw, f0_hz, t_gen_s, t_ev_s)

    # first time response(t) = R_gen min(t/T_gen, 1) + R_ev min(t/T_ev, 1) reaches the loss
    breaks = sorted({0.0, min(t_gen_s, duration_s), min(t_ev_s, duration_s), duration_s})
    t_star = duration_s
    for a, b in itertools.pairwise(breaks):
        mid = 0.5 * (a + b)
        slope = (gen_reserve_mw / t_gen_s if mid < t_gen_s else 0.0) + (
            ev_reserve_mw / t_ev_s if mid < t_ev_s else 0.0
        )
        resp_a = gen_reserve_mw * min(a / t_gen_s, 1.0) + ev_reserve_mw * min(a / t_ev_s, 1.0)
        if resp_a >= loss_mw:
            t_star = a
            break
        if slope > 0 and resp_a + slope * (b - a) >= loss_mw:
            t_star = a + (loss_mw - resp_a) / slope
            break
    nadir_dev = float(_deviation_hz(np.array([t_star]), *args)[0])
    time_s = np.arange(0.0, duration_s + 0.5 * dt_s, dt_s)
    freq = f0_hz + _deviation_hz(time_s, *args)
    return FrequencyTrace(
        time_s=time_s,
        frequency_hz=freq,
        nadir_hz=f0_hz + nadir_dev,
        nadir_time_s=float(t_star),
        rocof_hz_per_s=loss_mw * f0_hz / (2.0 * inertia_mws),
        nadir_limit_hz=nadir_limit_hz,
        rocof_limit_hz_per_s=rocof_limit_hz_per_s,
    )


def simulate_schedule_period(
    result: DayAheadResult,
    period: int,
    loss_mw: float = 0.0,
    ev_delivery_fraction: float = 1.0,
    ev_delivered_kw: np.ndarray | None = None,
    cohort_size: float | None = None,
    duration_s: float = 0.0,
    dt_s: float = 0.01,
) -> FrequencyTrace:
    """Frequency after an infeed loss in one (0-based) period of a day-ahead schedule.

    loss_mw = 0 uses P^L; duration_s = 0 uses 20 s (the SimulateContingency.srv defaults). EV
    response is either the scheduled R~ times ev_delivery_fraction, or the real-time delivered
    per-vehicle kW of every agent (ev_delivered_kw, shape (n_agents,), with cohort_size) from
    stage 2.
    """
    if not 0 <= period < result.n_periods:
        raise ValueError(f"period {period} is outside the schedule (0..{result.n_periods - 1})")
    if ev_delivered_kw is not None:
        if cohort_size is None:
            raise ValueError("ev_delivered_kw needs cohort_size (vehicles per agent)")
        kw = np.asarray(ev_delivered_kw, float)
        if kw.shape != (len(result.ev_agent_ids),):
            raise ValueError(f"ev_delivered_kw must have shape ({len(result.ev_agent_ids)},)")
        ev_mw = float(np.clip(kw, 0.0, None).sum() * cohort_size / 1000.0)
    else:
        if not ev_delivery_fraction >= 0.0:
            raise ValueError("ev_delivery_fraction must be >= 0 (1.0 = all scheduled EV FR)")
        ev_mw = float(result.ev_reserve_mw[period]) * ev_delivery_fraction
    return simulate_infeed_loss(
        inertia_mws=float(result.inertia_mws[period]),
        gen_reserve_mw=float(result.gen_reserve_mw[period].sum()),
        ev_reserve_mw=ev_mw,
        loss_mw=loss_mw if loss_mw > 0 else result.largest_loss_mw,
        f0_hz=result.f0_hz,
        t_gen_s=result.t_gen_s,
        t_ev_s=result.t_ev_s,
        duration_s=duration_s if duration_s > 0 else 20.0,
        dt_s=dt_s,
        nadir_limit_hz=result.f0_hz - result.max_deviation_hz,
        rocof_limit_hz_per_s=result.rocof_limit_hz_per_s,
    )
