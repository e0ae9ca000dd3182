"""Per-EV reference implementations (plain Python loops) of the vectorised EV code.

They exist only to cross-check the production paths: ``map_actions_reference`` against
``ev_agents.dispatch.map_actions``, and ``ReferenceEnvCore`` (one EV at a time: mapping,
aggregation per bus, reward, observation) against ``tsodso_env.env.VectorEnvCore``.
"""

from __future__ import annotations

import math

import numpy as np

from ev_agents.dispatch import ActionError, Dispatch, RewardBreakdown
from tsodso_core.clock import TICK_H
from tsodso_core.fleet import EvLimits
from tsodso_env.env import TsoDsoEvEnv, VectorEnvCore


def map_actions_reference(
    actions: np.ndarray,
    energy_kwh: np.ndarray,
    fr_scheduled_kw: np.ndarray,
    connected: np.ndarray,
    ticks_to_departure: np.ndarray,
    departure_target_kwh: np.ndarray,
    limits: EvLimits,
    period_h: float = TICK_H,
) -> Dispatch:
    """The same mapping as ``map_actions``, one EV at a time in plain Python (test reference)."""
    n = limits.n
    out = {k: np.zeros(n) for k in ("p", "q", "r", "rs", "must")}
    for i in range(n):
        a_fr, a_p, a_q = (float(v) for v in actions[i])
        if math.isnan(a_fr) or math.isnan(a_p) or math.isnan(a_q):
            raise ActionError(f"action of EV {i} contains NaN")
        a_fr = min(max(a_fr, 0.0), 1.0)
        a_p = min(max(a_p, -1.0), 1.0)
        a_q = min(max(a_q, -1.0), 1.0)
        out["rs"][i] = float(fr_scheduled_kw[i])  # due even while away (κ applies)
        if not connected[i]:
            continue
        pmax, smax = float(limits.p_max_kw[i]), float(limits.s_max_kva[i])
        eta, e = float(limits.efficiency[i]), float(energy_kwh[i])
        emin, emax = float(limits.e_min_kwh[i]), float(limits.e_max_kwh[i])
        ceil = max(min(pmax, (emax - e) / (eta * period_h)), 0.0)
        floor = min(max(-pmax, (emin - e) * eta / period_h), 0.0)
        k, target = float(ticks_to_departure[i]), float(departure_target_kwh[i])
        gap = target - (k - 1.0) * pmax * eta * period_h - e
        dep = min(gap / (eta * period_h) if gap > 0.0 else gap * eta / period_h, ceil)
        rs = float(fr_scheduled_kw[i])
        r = min(a_fr * rs, ceil - floor)
        p_raw = a_p * pmax if a_p >= 0.0 else a_p * (pmax - r)
        p_raw = min(max(p_raw, r - pmax), pmax)
        p = min(max(p_raw, max(r + floor, dep)), ceil)
        q = a_q * math.sqrt(max(smax * smax - p * p, 0.0))
        for key, val in (("p", p), ("q", q), ("r", r), ("rs", rs), ("must", max(dep, 0.0))):
            out[key][i] = val
    p = out["p"]
    return Dispatch(
        p_kw=p,
        p_charge_kw=np.maximum(p, 0.0),
        p_discharge_kw=np.minimum(p, 0.0),
        q_kvar=out["q"],
        fr_kw=out["r"],
        fr_scheduled_kw=out["rs"],
        p_must_kw=out["must"],
        connected=np.asarray(connected, dtype=bool).copy(),
    )


class ReferenceEnvCore(VectorEnvCore):
    """``VectorEnvCore`` with its mapping, reward and observation done one EV at a time."""

    def _dispatch(
        self, a: np.ndarray, r_sched: np.ndarray
    ) -> tuple[Dispatch, np.ndarray, np.ndarray]:
        fd = self.fleet_day
        assert fd is not None
        t = fd.tick
        d = map_actions_reference(
            a,
            fd.energy_kwh,
            r_sched,
            fd.plan.connected[t],
            fd.plan.ticks_to_departure[t],
            fd.plan.pending_target_kwh[t],
            fd.limits,
            fd.period_h,
        )
        ev_p, ev_q = np.zeros(self.n_bus), np.zeros(self.n_bus)
        for i in range(self.n):
            b = int(self.bus_index[i])
            ev_p[b] += float(d.p_kw[i])
            ev_q[b] += float(d.q_kvar[i])
        return d, ev_p, ev_q

    def _reward(self, d: Dispatch, lp: np.ndarray, lq: np.ndarray, lfr: float) -> RewardBreakdown:
        n, k, dt_h = self.n, self.kappa_gbp_per_kw_h, TICK_H
        parts = {name: np.zeros(n) for name in ("total", "fr", "pen", "p", "q")}
        for i in range(n):
            r, rs = float(d.fr_kw[i]), float(d.fr_scheduled_kw[i])
            p, q = float(d.p_kw[i]), float(d.q_kvar[i])
            parts["fr"][i] = lfr * r * dt_h
            parts["pen"][i] = k * (rs - r) * dt_h
            parts["p"][i] = float(lp[i]) * p * dt_h
            parts["q"][i] = float(lq[i]) * q * dt_h
            parts["total"][i] = (
                lfr * r - k * (rs - r) - float(lp[i]) * p + float(lq[i]) * q
            ) * dt_h
        return RewardBreakdown(parts["total"], parts["fr"], parts["pen"], parts["p"], parts["q"])

    def _observe(self) -> np.ndarray:
        fd = self.fleet_day
        assert fd is not None and self.schedule is not None
        t, plan = fd.tick, fd.plan
        rows = []
        for i in range(self.n):
            e = float(fd.energy_kwh[i])
            if t < plan.n_ticks:
                conn = bool(plan.connected[t, i])
                ttd = float(plan.ticks_to_departure[t, i])
                pending = np.isfinite(ttd)
                hours = ttd * fd.period_h if pending else 0.0
                need = max(float(plan.pending_target_kwh[t, i]) - e, 0.0) if pending else 0.0
            else:
                conn, hours, need = False, 0.0, 0.0
            in_horizon = t < self.n_ticks
            lfr = float(self.schedule.fr_price_gbp_per_kw_h[t]) if in_horizon else 0.0
            rs = float(self.schedule.fr_scheduled_kw[t, i]) if in_horizon and conn else 0.0
            feats = {
                "lmp_p_gbp_per_kwh": float(self._lmp_p[i]),
                "lmp_q_gbp_per_kvarh": float(self._lmp_q[i]),
                "fr_price_gbp_per_kw_h": lfr,
                "fr_scheduled_kw": rs,
                "energy_kwh": e,
                "connected": float(conn),
                "hours_to_departure": hours,
                "energy_needed_kwh": need,
            }
            rows.append([feats[k] for k in self.obs_layout])
        return np.array(rows, dtype=float).reshape(self.n, self.obs_dim)


def as_reference(env: TsoDsoEvEnv) -> TsoDsoEvEnv:
    """Switch an env's core to the per-EV reference paths (same state, same solver)."""
    env.core.__class__ = ReferenceEnvCore
    return env
