"""Linear programs solved by HiGHS, through its own Python interface (highspy).

:func:`linprog` takes a subset of :func:`scipy.optimize.linprog`'s arguments and builds the
model that ``linprog(..., method='highs' | 'highs-ds' | 'highs-ipm')`` hands to HiGHS: the
inequality rows first (``-inf <= A_ub x <= b_ub``), then the equality rows, the matrix in
compressed columns, presolve on, the dual simplex as the simplex strategy, the iteration limit
on both the simplex and the interior point method; the status codes are scipy's, including its
check that an optimal solution satisfies the constraints (within ``sqrt(1e-9) * 10``). With
the HiGHS that scipy bundles (1.12.0 in scipy 1.17) the answers are scipy's to the bit; a
newer one may differ at rounding level. Measured with highspy 1.16.1 on the 17 fits of
``benchmarks/bench_fit.py``: the same selected points on all, every minimax program's values
to the bit, the least-absolute-error dual of sugarbeet_ando_2 and _4 within 1e-13.

Why not scipy's: a LIN fit solves 12-57 programs of a few hundred to a few thousand rows (the
decimation keeps HiGHS's values of every vertex removal it accepts), and scipy's input
checks, option set-up and result object are a fifth of their time; and importing
:mod:`scipy.optimize` is a part of the command's start-up that highspy is not
(``python benchmarks/bench_highs.py``: the same programs 1.19-1.39x faster, the imports
0.050 s against 0.006 s).
"""

from __future__ import annotations

from typing import NamedTuple

import highspy
import numpy as np
import scipy.sparse as sp

__all__ = ["LPResult", "free_then_box", "linprog"]

#: scipy's tolerance for its check of an optimal solution (``sqrt(tol) * 10``, tol 1e-9)
_CHECK_TOL = np.sqrt(1e-9) * 10


class LPResult(NamedTuple):
    """A solved program: ``status`` as :func:`scipy.optimize.linprog` numbers it (0 optimal,
    1 iteration limit, 2 infeasible, 3 unbounded, 4 anything else); ``x`` the unknowns and
    ``eq_marginals`` the equality rows' prices (d objective / d b_eq), None unless optimal."""

    status: int
    x: np.ndarray | None
    eq_marginals: np.ndarray | None


def free_then_box(free: int, boxed: int, upper: float) -> np.ndarray:
    """``(free + boxed, 2)`` bounds: ``free`` unknowns unbounded, then ``boxed`` ones in
    ``[0, upper]`` (``upper`` may be inf)."""
    return np.vstack([np.tile([-np.inf, np.inf], (free, 1)),
                      np.tile([0.0, upper], (boxed, 1))])


def _status(model_status) -> int:
    """scipy's status number of a HiGHS model status."""
    s = highspy.HighsModelStatus
    return {s.kOptimal: 0, s.kTimeLimit: 1, s.kIterationLimit: 1, s.kInfeasible: 2,
            s.kModelError: 2, s.kUnbounded: 3}.get(model_status, 4)


def _stacked(A_ub, A_eq, n: int):
    """The constraint matrix in compressed columns, the inequality rows first, as scipy
    builds it (through coordinates: sorted, duplicates summed), and the two row counts. A
    single block already in that form (float, sorted, no duplicates) is passed as it is:
    the same arrays."""
    if A_eq is None and sp.issparse(A_ub) and A_ub.format == "csc" and A_ub.dtype == float \
            and A_ub.has_canonical_format:
        return A_ub, A_ub.shape[0], 0
    parts = [sp.coo_array((0, n) if a is None else a, dtype=float) for a in (A_ub, A_eq)]
    return sp.csc_array(sp.vstack(parts)), parts[0].shape[0], parts[1].shape[0]


def linprog(c, A_ub=None, b_ub=None, A_eq=None, b_eq=None, *, bounds, solver=None,
            max_iterations: int | None = None) -> LPResult:
    """Minimise ``c @ x`` subject to ``A_ub @ x <= b_ub``, ``A_eq @ x == b_eq`` and
    ``bounds[:, 0] <= x <= bounds[:, 1]``, by HiGHS.

    Parameters
    ----------
    c : (n,) float
        Costs.
    A_ub, A_eq : (m_ub, n), (m_eq, n) sparse, optional
        Constraint matrices (at least one).
    b_ub, b_eq : (m_ub,), (m_eq,) float, optional
        Their right-hand sides.
    bounds : (n, 2) float
        Lower and upper bound of each unknown, +-inf for none.
    solver : {None, 'simplex', 'ipm'}
        HiGHS's choice (``method='highs'``), its dual simplex (``'highs-ds'``) or its
        interior point method with crossover (``'highs-ipm'``).
    max_iterations : int, optional
        Iterations the solver may take (a count, so the answer does not depend on the load).

    Returns
    -------
    LPResult
    """
    c = np.array(c, dtype=float)
    n = len(c)
    A, n_ub, n_eq = _stacked(A_ub, A_eq, n)
    b_ub = np.zeros(0) if b_ub is None else np.asarray(b_ub, float)
    b_eq = np.zeros(0) if b_eq is None else np.asarray(b_eq, float)
    lhs = np.concatenate([np.full(n_ub, -highspy.kHighsInf), b_eq])    # (kHighsInf: inf)
    rhs = np.concatenate([b_ub, b_eq])
    bounds = np.asarray(bounds, float).reshape(n, 2)

    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = n, n_ub + n_eq
    lp.col_cost_ = c
    lp.col_lower_ = np.ascontiguousarray(bounds[:, 0])
    lp.col_upper_ = np.ascontiguousarray(bounds[:, 1])
    lp.row_lower_, lp.row_upper_ = lhs, rhs
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = n, n_ub + n_eq
    lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = (A.indptr, A.indices,
                                                                     A.data)
    h = highspy.Highs()
    for key, value in (("output_flag", False), ("log_to_console", False),
                       ("presolve", "on"), ("highs_debug_level", 0),
                       ("simplex_strategy", 1)):       # (1: the dual simplex)
        h.setOptionValue(key, value)
    if solver is not None:
        h.setOptionValue("solver", solver)
    if max_iterations is not None:
        h.setOptionValue("simplex_iteration_limit", int(max_iterations))
        h.setOptionValue("ipm_iteration_limit", int(max_iterations))
    h.passModel(lp)
    h.run()
    status = _status(h.getModelStatus())
    if status != 0:
        return LPResult(status, None, None)
    sol = h.getSolution()
    x = np.array(sol.col_value)
    row = np.array(sol.row_value)
    # scipy's check of an optimal solution: within the bounds and the rows
    ok = (np.all((x >= bounds[:, 0] - _CHECK_TOL) & (x <= bounds[:, 1] + _CHECK_TOL))
          and not np.any(rhs[:n_ub] - row[:n_ub] < -_CHECK_TOL)
          and not np.any(np.abs(rhs[n_ub:] - row[n_ub:]) > _CHECK_TOL)
          and not np.isnan(x).any())
    if not ok:
        return LPResult(4, None, None)
    return LPResult(0, x, np.array(sol.row_dual)[n_ub:])
