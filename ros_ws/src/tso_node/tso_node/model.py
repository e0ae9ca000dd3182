"""A sparse optimisation model: bounds, integrality, linear rows (= and <=) and 3-dim SOC blocks.

The FC-UC (``formulation.build``) is written into a ``Model``; ``commitment.solve_mip`` hands it
to SCIP, ``pricing.solve_socp`` to Clarabel.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp


class Model:
    """A sparse model: bounds, integrality, linear rows (= and <=) and 3-dim SOC blocks."""

    def __init__(self) -> None:
        self.n = 0
        self._lb: list[np.ndarray] = []
        self._ub: list[np.ndarray] = []
        self._int: list[np.ndarray] = []
        self.c = None  # set by finalize()
        self._c_terms: list[tuple[np.ndarray, np.ndarray]] = []
        self._rows: dict[str, list] = {"eq": [], "le": [], "soc": []}
        self._rhs: dict[str, list] = {"eq": [], "le": [], "soc": []}
        self.m = {"eq": 0, "le": 0, "soc": 0}

    def var(
        self, shape: tuple[int, ...] | int, lb: Any = 0.0, ub: Any = np.inf, integer: bool = False
    ) -> np.ndarray:
        size = int(np.prod(shape))
        idx = np.arange(self.n, self.n + size).reshape(shape)
        self.n += size
        self._lb.append(np.broadcast_to(np.asarray(lb, float), shape).ravel())
        self._ub.append(np.broadcast_to(np.asarray(ub, float), shape).ravel())
        self._int.append(np.full(size, integer))
        return idx

    def cost(self, idx: np.ndarray, coef: Any) -> None:
        idx = np.asarray(idx)
        coef = np.broadcast_to(np.asarray(coef, float), idx.shape)
        self._c_terms.append((idx.ravel(), coef.ravel()))

    def rows(
        self, kind: str, m: int, r: np.ndarray, cols: np.ndarray, vals: np.ndarray, rhs: np.ndarray
    ) -> np.ndarray:
        """Add m rows: sum_k vals*x[cols] (kind 'eq': ==, 'le': <=) rhs; r = local row of each.

        For kind 'soc' the rows are affine s = vals*x + rhs, grouped three by three per cone.
        """
        r, cols = np.asarray(r).ravel(), np.asarray(cols).ravel()
        vals = np.broadcast_to(np.asarray(vals, float), r.shape).ravel()
        start = self.m[kind]
        self._rows[kind].append((r + start, cols, vals))
        self._rhs[kind].append(np.broadcast_to(np.asarray(rhs, float), (m,)).ravel())
        self.m[kind] += m
        return np.arange(start, start + m)

    def finalize(self) -> None:
        self.lb = np.concatenate(self._lb)
        self.ub = np.concatenate(self._ub)
        self.integer = np.concatenate(self._int)
        self.c = np.zeros(self.n)
        for idx, coef in self._c_terms:
            np.add.at(self.c, idx, coef)
        self.A: dict[str, sp.csr_matrix] = {}
        self.b: dict[str, np.ndarray] = {}
        for kind in ("eq", "le", "soc"):
            if self._rows[kind]:
                r = np.concatenate([t[0] for t in self._rows[kind]])
                cc = np.concatenate([t[1] for t in self._rows[kind]])
                v = np.concatenate([t[2] for t in self._rows[kind]])
                self.A[kind] = sp.csr_matrix((v, (r, cc)), shape=(self.m[kind], self.n))
                self.b[kind] = np.concatenate(self._rhs[kind])
            else:
                self.A[kind] = sp.csr_matrix((0, self.n))
                self.b[kind] = np.zeros(0)


__all__ = ["Model"]
