"""The pricing step of stage 1: the SOCP with the commitment fixed, solved with Clarabel.

With the commitment of ``commitment`` fixed, every EV agent modelled exactly and eq. tso nadir as
the exact cone, the FC-UC is convex; its duals give the LMPs (eq. energy bal) and the FR price
lambda^FR (eq. dual_fr), the usual way to price a unit commitment. ``PricingProblem`` can be
re-solved with perturbed demand or a free EV reserve (finite differences of the value function).
"""

from __future__ import annotations

import datetime as dt
import math
import time
from dataclasses import dataclass
from typing import Any

import clarabel
import numpy as np
import scipy.sparse as sp

from tso_node.case import TsoCase
from tso_node.formulation import Index, build
from tso_node.inputs import DayInputs, EvBlock, day_inputs, ev_blocks
from tso_node.model import Model
from tsodso_core.clock import TICK_H
from tsodso_core.ev_forecast import EvFleetForecast


@dataclass(frozen=True)
class PricingProblem:
    """The fixed-commitment SOCP of one day, ready to re-solve with perturbations.

    ``solve(extra_demand_mw, extra_ev_reserve_mw)`` returns the Clarabel solution dict with the
    prices read from it; used by solve_day_ahead and by tests for finite differences of the value
    function.
    """

    case: TsoCase
    inputs: DayInputs
    ev: EvBlock
    commitment_counts: np.ndarray  # (T, n_groups)
    ev_form: str = "compact"  # 'full': the reference formulation (see formulation.add_ev_block)

    def build(
        self,
        extra_demand_mw: np.ndarray | None = None,
        extra_ev_reserve_mw: np.ndarray | None = None,
    ) -> tuple[Model, Index]:
        return build(
            self.case,
            self.inputs,
            self.ev,
            self.commitment_counts,
            extra_demand_mw,
            extra_ev_reserve_mw,
            ev_form=self.ev_form,
        )

    def solve(
        self,
        extra_demand_mw: np.ndarray | None = None,
        extra_ev_reserve_mw: np.ndarray | None = None,
    ) -> dict[str, Any]:
        m, idx = self.build(extra_demand_mw, extra_ev_reserve_mw)
        out = solve_socp(m)
        out["model"], out["index"] = m, idx
        out["lmp_gbp_per_mwh"], out["fr_price_gbp_per_mw_h"] = prices(self.case, idx, out)
        return out


def prices(case: TsoCase, idx: Index, sol: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """LMPs (GBP/MWh) and lambda^FR (GBP/MW/h) from Clarabel's duals.

    Clarabel solves min c'x s.t. Ax + s = b, s in K, so dJ*/db = -z. The LMP is dJ*/d(demand):
    demand is the b of the balance rows, so LMP = -z_bal / dt. An extra free EV reserve e enters
    b as +e in the qss row and (-c, -1/sqrt(Df), -c) in the cone rows (x+y, 2z, x-y), with
    c = T_ev/(4 Df); lambda^FR = -dJ*/de = z_qss - c (z0 + z2) - z1/sqrt(Df). This is eq. dual_fr
    with lambda^na,1 = -z2, lambda^na,2 = -z1, mu^na = z0 (eq. dual fea holds as z in SOC).
    """
    fr = case.frequency
    lmp = -sol["z_eq"][idx.bal_rows] / TICK_H
    zq = sol["z_le"][idx.qss_rows]
    zs = sol["z_soc"][idx.soc_rows]
    c = fr.t_ev_s / (4.0 * fr.max_deviation_hz)
    lam = zq - c * (zs[:, 0] + zs[:, 2]) - zs[:, 1] / math.sqrt(fr.max_deviation_hz)
    return lmp, lam / TICK_H


def pricing_problem(
    case: TsoCase,
    forecast: EvFleetForecast,
    day: dt.date,
    commitment_counts: np.ndarray,
    first_period: int = 0,
    ev_end_at_least_initial: bool = True,
    ev_form: str = "compact",
) -> PricingProblem:
    """The fixed-commitment SOCP (every EV agent exact) for a given commitment (T, n_groups)."""
    inp = day_inputs(case, forecast, day, first_period)
    ev, _ = ev_blocks(
        forecast, inp.T, aggregate=False, end_at_least_initial=ev_end_at_least_initial
    )
    counts = np.asarray(commitment_counts, float)
    if counts.shape != (inp.T, len(case.units)):
        raise ValueError(f"commitment_counts must have shape {(inp.T, len(case.units))}")
    return PricingProblem(case, inp, ev, counts, ev_form)


def solve_socp(m: Model, tol: float = 1e-9) -> dict[str, Any]:
    """The continuous SOCP with Clarabel directly: returns x, duals z per block, status."""
    fixed = np.flatnonzero(m.lb == m.ub)
    lbi = np.flatnonzero(np.isfinite(m.lb) & (m.lb != m.ub))
    ubi = np.flatnonzero(np.isfinite(m.ub) & (m.lb != m.ub))
    n = m.n
    eye = sp.identity(n, format="csr")
    A = sp.vstack(
        [m.A["eq"], eye[fixed], m.A["le"], -eye[lbi], eye[ubi], -m.A["soc"]], format="csc"
    )
    b = np.concatenate([m.b["eq"], m.lb[fixed], m.b["le"], -m.lb[lbi], m.ub[ubi], m.b["soc"]])
    n_zero = m.m["eq"] + fixed.size
    n_nn = m.m["le"] + lbi.size + ubi.size
    cones = [clarabel.ZeroConeT(n_zero), clarabel.NonnegativeConeT(n_nn)]
    cones += [clarabel.SecondOrderConeT(3)] * (m.m["soc"] // 3)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = tol
    settings.tol_gap_rel = tol
    settings.tol_feas = tol
    settings.max_iter = 400
    settings.direct_solve_method = "qdldl"  # measured ~6x faster than faer on this KKT
    settings.max_threads = 1  # measured faster on the shared 2-core machine
    t0 = time.perf_counter()
    solver = clarabel.DefaultSolver(sp.csc_matrix((n, n)), m.c, A, b, cones, settings)
    sol = solver.solve()
    wall = time.perf_counter() - t0
    status = str(sol.status).split(".")[-1]
    z = np.asarray(sol.z)
    return {
        "x": np.asarray(sol.x),
        "status": status,
        "objective": float(sol.obj_val),
        "z_eq": z[: m.m["eq"]],
        "z_le": z[n_zero : n_zero + m.m["le"]],
        "z_soc": z[n_zero + n_nn :],
        "solve_s": wall,
    }


__all__ = ["PricingProblem", "prices", "pricing_problem", "solve_socp"]
