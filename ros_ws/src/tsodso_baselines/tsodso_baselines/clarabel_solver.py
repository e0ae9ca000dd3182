"""Clarabel through cvxpy with a cheaper first compilation of parametrised (DPP) programs.

cvxpy's ``ConicSolver.format_constraints`` reorders the rows of the program's parameter tensor
into the solver's cone layout (each SOC's t row ahead of its x rows; Zero rows negated) by
multiplying the tensor, reshaped to (rows, (variables + 1)·(parameters + 1)), with a
block-diagonal 0/±1 matrix. For ADMM's DSO Z-update (120 EVs, 5 feeder cases: about 1e5
variables, 385 parameters: √ρ and the targets of every tick and group) that reshaped tensor has
about 4e7 columns, and scipy's sparse products and CSR/CSC conversions cost time and memory in
the number of columns: about 20 s of the first solve, of every re-plan of ``admm-mpc``.

The restructuring matrix is a signed permutation (one ±1 per row and column), so
:class:`Clarabel` applies it as one, to the tensor's non-zeros: row r of a constraint block goes
to its cone-layout row with its sign, the entries kept in the order and with the explicit zeros
of cvxpy's product (which drops explicit zeros of SOC rows and keeps those of Zero and NonNeg
rows). The tensor, hence every P, q, A, b handed to Clarabel and Clarabel's iterates, is the
same to the bit (``tests/tsodso_baselines/test_clarabel_solver.py`` compares the tensors and
the solutions with cvxpy's own ``CLARABEL``; it fails, rather than the answers drifting, if a
cvxpy release changes its product). Programs with other cones use cvxpy's own code.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from cvxpy.constraints import SOC, NonNeg, Zero
from cvxpy.reductions.dcp2cone.cone_matrix_stuffing import ParamConeProg
from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import CLARABEL
from cvxpy.reductions.solvers.conic_solvers.conic_solver import ConicSolver


def _row_layout(constraints: list) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(cone-layout row of every tensor row, its sign, its constraint's number), or None when a
    constraint is neither Zero, NonNeg nor SOC (then cvxpy's own formatting is used)."""
    dest, sign, block = [], [], []
    offset = 0
    for i, c in enumerate(constraints):
        height = sum(arg.size for arg in c.args)
        if type(c) is Zero or type(c) is NonNeg:
            dest.append(offset + np.arange(height, dtype=np.int64))
            sign.append(np.full(height, -1.0 if type(c) is Zero else 1.0))
        elif type(c) is SOC:
            assert c.axis == 0, "SOC must be lowered to axis == 0"
            # cvxpy's t and X spacing matrices (ConicSolver.format_constraints), read as maps
            x_dim = c.args[1].shape[0] if c.args[1].shape else 1
            n_cones = c.args[0].size
            t_spacer = ConicSolver.get_spacing_matrix(
                shape=(height, n_cones), spacing=x_dim, streak=1, num_blocks=n_cones, offset=0
            )
            x_spacer = ConicSolver.get_spacing_matrix(
                shape=(height, c.args[1].size),
                spacing=1,
                streak=x_dim,
                num_blocks=n_cones,
                offset=1,
            )
            m = sp.hstack([t_spacer, x_spacer]).tocoo()
            d = np.full(height, -1, dtype=np.int64)
            d[m.col] = m.row
            if m.nnz != height or not np.all(m.data == 1.0) or np.unique(d).size != height:
                return None  # not a permutation: leave it to cvxpy
            dest.append(offset + d)
            sign.append(np.ones(height))
        else:
            return None
        block.append(np.full(height, i, dtype=np.int64))
        offset += height
    if not dest:
        return None
    return np.concatenate(dest), np.concatenate(sign), np.concatenate(block)


def restructure(problem: ParamConeProg) -> sp.coo_array | None:
    """The tensor ``format_constraints`` makes from ``problem.A``, by a signed permutation of
    its rows (module docstring); None when the program has cones this does not handle.

    The entries come in the order of cvxpy's product: constraint by constraint; in a Zero or
    NonNeg block by row, then column, of the reshaped tensor; in an SOC block (scipy's CSC
    product) by column, then by the tensor's row, last first.
    """
    layout = _row_layout(problem.constraints)
    if layout is None:
        return None
    dest, sign, block = layout
    n_rows = np.int64(dest.size)
    is_soc = np.array([type(c) is SOC for c in problem.constraints])
    tensor = problem.A.tocoo()
    # every entry's place in the (n_rows, (n_x + 1)·(n_param + 1)) Fortran-order reshape
    flat = tensor.row.astype(np.int64) + tensor.col.astype(np.int64) * np.int64(tensor.shape[0])
    col, row_in = np.divmod(flat, n_rows)
    data = tensor.data
    soc = is_soc[block[row_in]]
    keep = ~(soc & (data == 0))  # scipy's product stores no zeros; -I and I keep theirs
    row_in, col, data, soc = row_in[keep], col[keep], data[keep], soc[keep]
    row = dest[row_in]
    first = np.where(soc, col, row)
    second = np.where(soc, -row_in, col)
    order = np.lexsort((second, first, block[row_in]))
    row, col = row[order], col[order]
    data = data[order] * sign[row_in[order]]
    # back to the tensor's shape (n_rows·(n_x + 1), n_param + 1), Fortran order
    height = n_rows * (np.int64(problem.x.size) + 1)
    out_col, out_row = np.divmod(row + col * n_rows, height)
    return sp.coo_array((data, (out_row, out_col)), shape=(int(height), problem.A.shape[1]))


class Clarabel(CLARABEL):
    """cvxpy's Clarabel interface with :func:`restructure` in place of its tensor product."""

    def name(self) -> str:
        return "TSODSO_CLARABEL"

    @classmethod
    def format_constraints(cls, problem: ParamConeProg, exp_cone_order: list) -> ParamConeProg:
        restructured = restructure(problem)
        if restructured is None:
            return super().format_constraints(problem, exp_cone_order)
        return ParamConeProg(
            problem.q,
            problem.x,
            restructured,
            problem.variables,
            problem.var_id_to_col,
            problem.constraints,
            problem.parameters,
            problem.param_id_to_col,
            P=problem.P,
            formatted=True,
            lower_bounds=problem.lower_bounds,
            upper_bounds=problem.upper_bounds,
            lb_tensor=problem.lb_tensor,
            ub_tensor=problem.ub_tensor,
            dir_cones=problem.dir_cones,
        )


#: the instance every program of this package solves with (``day_problem.solve``)
CLARABEL_SOLVER = Clarabel()
