"""Small linear Chebyshev (minimax) fits, exactly, by a dense revised simplex in numba.

``min_x max_i |b_i - a_i . x|`` for a dense ``A`` (n, k) with few unknowns (tens) and tens to
hundreds of rows: the local programs of :func:`leafsurf.fitting.decimate.decimate_lin`.
Measured on the 486 programs of soybean_ando_1's LIN fit at 1 % (median 501 rows, 18
unknowns, 50 simplex iterations): 0.3-0.4 s for all of them here, 7.8 s through HiGHS
(:func:`scipy.optimize.linprog`, most of it set-up), at load 6. Programs of hundreds of
unknowns (the compact fit's global ones) are slower here than in HiGHS: 0.5-10 s against
0.1-0.4 s.

The program solved is the dual of the minimax problem, in standard form (Cheney, *Introduction
to approximation theory*, ch. 2; the simplex on it is the exchange algorithm of Stiefel):

``maximise b . (u - v)  subject to  A^T (u - v) = 0,  sum(u + v) = 1,  u, v >= 0``

whose simplex multipliers are ``(x, e)``: the primal values and the minimax error. Each
iteration brings in the point of largest violation ``|b_i - a_i . x| - e`` (Dantzig's rule),
Bland's rule after a run of degenerate steps (no cycling); phase 1 starts from artificial
columns, and an artificial left in the basis at zero marks a redundant row (a rank-deficient
``A``, e.g. an unknown no row depends on: its value is then whatever the basis gives, and
does not change the error).

What comes back is certified: ``upper = max |b - A x|`` for the returned ``x`` (a feasible
error), and ``lower = b . (u - v) - 2 |A^T (u - v)|_1 max|x|`` (from the dual weights: a
lower bound on the optimum, the last term the rounding of ``A^T (u - v) = 0``, for an
optimum within twice ``max|x|``). At an optimal basis both equal the optimum to rounding
(the gap was at most 6e-9 of the threshold on soybean_ando_1's programs, measured); a caller
that must not be wrong refuses on ``lower`` and accepts on ``upper``.

Units: those of ``b`` (heights, any scale: the program is solved on ``b / max|b|``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["chebyshev_fit"]

#: simplex iterations allowed, per row and unknown of the program (past the cap the caller
#: falls back to HiGHS; soybean_ando_1's local programs took at most 95 for 500-700 rows and
#: unknowns, measured)
MAX_ITERATIONS_PER_ROW = 20
#: consecutive degenerate steps (no gain) before Bland's rule takes over
_DEGENERATE_RUN = 50


@njit(cache=True, inline="always")
def _rank(q, n):
    """Bland's order of the columns: +a_0, -a_0, +a_1, ..., then the artificials."""
    if q < n:
        return 2 * q
    if q < 2 * n:
        return 2 * (q - n) + 1
    return q


@njit(cache=True)
def _refactor(A, basis, binv, beta):
    """Recompute ``binv`` (the basis inverse) and ``beta`` from the basis columns, against
    the drift of repeated updates. False if the basis matrix is singular."""
    n, k = A.shape
    m = k + 1
    B = np.zeros((m, m))
    for i in range(m):
        q = basis[i]
        if q < 2 * n:
            sgn = 1.0 if q < n else -1.0
            p = q if q < n else q - n
            for j in range(k):
                B[j, i] = sgn * A[p, j]
            B[k, i] = 1.0
        else:
            B[q - 2 * n, i] = 1.0
    if abs(np.linalg.det(B)) == 0.0:
        return False
    inv = np.linalg.inv(B)
    for i in range(m):
        for j in range(m):
            binv[i, j] = inv[i, j]
        beta[i] = max(inv[i, k], 0.0)
    return True


#: pivots between two refactorisations of the basis inverse
_REFACTOR = 16


@njit(cache=True)
def _entering(A, q, n, k, binv, col, alpha):
    """alpha = B^-1 (+-a_q, 1): column q of the dual (q < n: +a_q, else -a_(q-n)) in the basis."""
    p = q if q < n else q - n
    sgn = 1.0 if q < n else -1.0
    for j in range(k):
        col[j] = sgn * A[p, j]
    col[k] = 1.0
    m = k + 1
    for i in range(m):
        s = 0.0
        for j in range(m):
            s += binv[i, j] * col[j]
        alpha[i] = s


@njit(cache=True)
def _pivot(binv, beta, alpha, row, clamp):
    """Pivot the basis inverse and the basic values on ``row`` (column ``alpha``); with
    ``clamp``, basic values that rounding pushed below 0 are set to 0."""
    m = len(beta)
    piv = alpha[row]
    for j in range(m):
        binv[row, j] /= piv
    beta[row] /= piv
    for i in range(m):
        if i != row and alpha[i] != 0.0:
            f = alpha[i]
            for j in range(m):
                binv[i, j] -= f * binv[row, j]
            beta[i] -= f * beta[row]
            if clamp and beta[i] < 0.0:
                beta[i] = 0.0


@njit(cache=True)
def _simplex(A, b, max_iter):
    """Dual of min max |b - A x| in standard form; returns (status, x, e, w_signed).

    status 0: optimal; 1: iteration cap; 2: numerical trouble (no pivot)."""
    n, k = A.shape
    m = k + 1
    ncol = 2 * n
    # basis: entries < ncol are real columns (j < n: +a_j, else -a_{j-n}), ncol + i artificial i
    basis = np.empty(m, np.int64)
    binv = np.eye(m)
    beta = np.zeros(m)                          # basic variables' values
    beta[k] = 1.0                               # d = (0, ..., 0, 1): artificials start at d
    for i in range(m):
        basis[i] = ncol + i
    in_basis = np.zeros(ncol, np.bool_)
    y = np.zeros(m)
    yk = np.zeros(k)
    col = np.empty(m)
    alpha = np.empty(m)
    tol_rc = 1e-12
    tol_piv = 1e-11
    status = 1
    it = 0
    pivots = 0
    for phase in (1, 2):
        degenerate = 0
        while it < max_iter:
            it += 1
            # multipliers y = c_B B^-1 (phase 1: -1 on artificials; phase 2: b or -b)
            for j in range(m):
                s = 0.0
                for i in range(m):
                    bi = basis[i]
                    if bi >= ncol:
                        ci = -1.0 if phase == 1 else 0.0
                    elif phase == 1:
                        ci = 0.0
                    elif bi < n:
                        ci = b[bi]
                    else:
                        ci = -b[bi - n]
                    s += ci * binv[i, j]
                y[j] = s
            # pricing: reduced cost of +a_p is cp - y.(a_p, 1), of -a_p: -cp - y.(-a_p, 1)
            best = tol_rc
            q = -1
            bland = degenerate >= _DEGENERATE_RUN
            yk[:] = y[:k]
            ax = A @ yk                             # (BLAS)
            for p in range(n):
                ya = ax[p]
                if phase == 1:
                    r_plus = -ya - y[k]
                    r_minus = ya - y[k]
                else:
                    r = b[p] - ya
                    r_plus = r - y[k]
                    r_minus = -r - y[k]
                if r_plus > best and not in_basis[p]:
                    q = p
                    if bland:
                        break
                    best = r_plus
                if r_minus > best and not in_basis[n + p]:
                    q = n + p
                    if bland:
                        break
                    best = r_minus
            if q < 0:
                status = 0
                break
            # the entering column in the basis: alpha = B^-1 (+-a_q, 1)
            _entering(A, q, n, k, binv, col, alpha)
            # ratio test, two passes (Harris): the smallest ratio with room 1e-12, then among
            # the rows within it the largest pivot (a stable one), or in Bland's mode the
            # smallest column in Bland's order
            big = 0.0
            for i in range(m):
                big = max(big, alpha[i])
            tol_a = max(tol_piv, 1e-9 * big)
            r_max = np.inf
            for i in range(m):
                if alpha[i] > tol_a:
                    r_max = min(r_max, (beta[i] + 1e-12) / alpha[i])
            lv = -1
            r_best = np.inf
            for i in range(m):
                if alpha[i] > tol_a and beta[i] / alpha[i] <= r_max:
                    if lv < 0:
                        lv = i
                    elif bland:
                        if _rank(basis[i], n) < _rank(basis[lv], n):
                            lv = i
                    elif alpha[i] > alpha[lv]:
                        lv = i
            if lv >= 0:
                r_best = beta[lv] / alpha[lv]
            if lv < 0:                          # unbounded dual: cannot happen (sum w = 1)
                status = 2
                break
            degenerate = degenerate + 1 if r_best <= 1e-15 else 0
            _pivot(binv, beta, alpha, lv, True)
            old = basis[lv]
            if old < ncol:
                in_basis[old] = False
            basis[lv] = q
            in_basis[q] = True
            pivots += 1
            if pivots % _REFACTOR == 0:
                if not _refactor(A, basis, binv, beta):
                    status = 2
                    break
        if status != 0:
            break
        if phase == 1:
            infeas = 0.0
            for i in range(m):
                if basis[i] >= ncol:
                    infeas += beta[i]
            if infeas > 1e-9:
                status = 2
                break
            # drive the artificials still basic (at zero) out where a real column can replace
            # them; where none can, the row is redundant and the artificial stays, at zero
            for i in range(m):
                if basis[i] < ncol:
                    continue
                for q2 in range(ncol):
                    if in_basis[q2]:
                        continue
                    p = q2 if q2 < n else q2 - n
                    sgn = 1.0 if q2 < n else -1.0
                    s = binv[i, k]
                    for j in range(k):
                        s += binv[i, j] * sgn * A[p, j]
                    if abs(s) > 1e-9:
                        _entering(A, q2, n, k, binv, col, alpha)
                        _pivot(binv, beta, alpha, i, False)
                        basis[i] = q2
                        in_basis[q2] = True
                        break
            status = 1
    if status == 0:                             # the final basis, accurately
        if _refactor(A, basis, binv, beta):
            for j in range(m):
                s = 0.0
                for i in range(m):
                    bi = basis[i]
                    if bi < n:
                        s += b[bi] * binv[i, j]
                    elif bi < ncol:
                        s -= b[bi - n] * binv[i, j]
                y[j] = s
        else:
            status = 2
    # the dual weights (signed, per row) and the multipliers of the final basis
    w = np.zeros(n)
    for i in range(m):
        bi = basis[i]
        if bi < n:
            w[bi] += beta[i]
        elif bi < ncol:
            w[bi - n] -= beta[i]
    return status, y[:k].copy(), y[k], w, basis, it


def chebyshev_fit(A: np.ndarray, b: np.ndarray, *, max_iterations: int | None = None
                  ) -> tuple[np.ndarray, float, float] | None:
    """The minimax fit ``min_x max |b - A x|`` of a small dense program, with bounds.

    Parameters
    ----------
    A : (n, k) float
        The linear map (dense), n >= 1 rows.
    b : (n,) float
        Targets, any units.
    max_iterations : int, optional
        Simplex iterations allowed (default ``MAX_ITERATIONS_PER_ROW * (n + k)``).

    Returns
    -------
    (x, upper, lower) or None
        ``x`` (k,): the values; ``upper = max |b - A x|``; ``lower``: a lower bound on the
        optimum (see the module's docstring), both in the units of ``b``. None if the simplex
        did not finish (iteration cap, or no pivot: the caller should use a general solver).
    """
    A = np.ascontiguousarray(A, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    n, k = A.shape
    scale = float(np.max(np.abs(b), initial=0.0))
    if not np.isfinite(scale):
        return None
    if scale == 0.0:
        return np.zeros(k), 0.0, 0.0
    if k == 0:
        return np.zeros(0), scale, scale
    cap = MAX_ITERATIONS_PER_ROW * (n + k) if max_iterations is None else int(max_iterations)
    status, x, _, w, _, _ = _simplex(A, b / scale, cap)
    if status != 0 or not np.all(np.isfinite(x)):
        return None
    x = x * scale
    upper = float(np.abs(b - A @ x).max())
    g = float(np.abs(A.T @ w).sum())
    lower = float(b @ w) - g * float(np.abs(x).max(initial=0.0)) * 2.0
    return x, upper, min(lower, upper)
