"""Linear Chebyshev (minimax) fits, exactly, by a revised simplex in numba on sparse rows.

``min_x max_i |b_i - a_i . x|`` for an ``A`` (n, k) with few unknowns (tens to a few
hundred), each row with few non-zeros: the local programs of
:func:`leafsurf.fitting.decimate.decimate_lin` (hundreds of rows) and the prefix programs of
the compact fit's bisection (:func:`leafsurf.fitting.fit._lin_prefix_exact`: a row per scan
point, up to millions). ``A`` is taken by rows (CSR): an iteration costs the non-zeros of
``A`` plus ``k**2`` for the dense basis inverse.

:func:`chebyshev_fit` solves over all the rows given. :func:`chebyshev_rows` solves programs
of many rows by constraint generation: the simplex on a subset (each group's rows of largest
and smallest residual at a starting guess: a LIN fit's triangles), its values checked on all
rows in one pass, the worst violators of each group added, the next round started from the
last round's basis (a basis of the dual stays feasible when rows, the dual's columns, are
added), until no row is violated: the optimum over all rows, certified as below, from a few
hundred of them. A caller that needs only whether the optimum exceeds a threshold stops as
soon as a subset's lower bound does (a subset's optimum is a lower bound of the whole's) or
a subset's values meet it on every row. Measured by ``python benchmarks/bench_compact.py``
(the compact fit alone, before and after).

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
#: consecutive degenerate steps (no gain) before Bland's rule takes over (in phase 1: this
#: many more than the basis size, as driving the artificials out of the basis takes up to one
#: degenerate step each)
_DEGENERATE_RUN = 50
#: in Bland's mode the leaving row is the smallest in Bland's order among those whose pivot
#: is at least this fraction of the largest tied one (measured: pivots of 2e-9 against 1 on a
#: prefix program of a 300,000-point leaf made the basis singular a few steps later)
_BLAND_PIVOT = 1e-3


@njit(cache=True, inline="always")
def _rank(q, n):
    """Bland's order of the columns: +a_0, -a_0, +a_1, ..., then the artificials."""
    if q < n:
        return 2 * q
    if q < 2 * n:
        return 2 * (q - n) + 1
    return q


@njit(cache=True)
def _refactor(indptr, indices, data, k, basis, binv, beta):
    """Recompute ``binv`` (the basis inverse) and ``beta`` from the basis columns, against
    the drift of repeated updates. False if the basis matrix is singular."""
    n = len(indptr) - 1
    m = k + 1
    B = np.zeros((m, m))
    for i in range(m):
        q = basis[i]
        if q < 2 * n:
            sgn = 1.0 if q < n else -1.0
            p = q if q < n else q - n
            for t in range(indptr[p], indptr[p + 1]):
                B[indices[t], i] += sgn * data[t]
            B[k, i] = 1.0
        else:
            B[q - 2 * n, i] = 1.0
    if not _invert(B, binv):
        return False
    for i in range(m):
        beta[i] = max(binv[i, k], 0.0)
    return True


@njit(cache=True)
def _invert(B, out):
    """``out = B^-1`` by Gauss-Jordan elimination with partial pivoting (``B`` is
    overwritten); False if a pivot is exactly zero (singular).

    (Not ``np.linalg.inv``: where BLAS runs on more than one thread, as in a program that
    calls the library without the command line's ``OPENBLAS_NUM_THREADS=1``, OpenBLAS's
    threads on a busy machine of two cores made a simplex iteration over a 200-row basis
    cost 25 ms instead of 2 ms, measured at load 10.)"""
    m = B.shape[0]
    for i in range(m):
        for j in range(m):
            out[i, j] = 1.0 if i == j else 0.0
    for c in range(m):
        r = c
        big = abs(B[c, c])
        for i in range(c + 1, m):
            if abs(B[i, c]) > big:
                big = abs(B[i, c])
                r = i
        if big == 0.0:
            return False
        if r != c:
            for j in range(m):
                B[c, j], B[r, j] = B[r, j], B[c, j]
                out[c, j], out[r, j] = out[r, j], out[c, j]
        piv = B[c, c]
        for j in range(m):
            B[c, j] /= piv
            out[c, j] /= piv
        for i in range(m):
            f = B[i, c]
            if i != c and f != 0.0:
                for j in range(c, m):
                    B[i, j] -= f * B[c, j]
                for j in range(m):
                    out[i, j] -= f * out[c, j]
    return True


#: no basis to start from (:func:`_simplex` then starts with phase 1)
_COLD = np.zeros(0, np.int64)
#: pivots between two refactorisations of the basis inverse: at least this many, and at
#: least a quarter of the basis size (a refactorisation costs the cube of the size, a pivot
#: its square: so that they cost about the same in all)
_REFACTOR = 16


@njit(cache=True, inline="always")
def _in_basis_row(indptr, indices, data, k, q, binv, i):
    """Row ``i`` of ``B^-1`` times the dual's column ``q`` (q < n: (+a_q, 1), else
    (-a_(q-n), 1)): a sparse row ``a`` costs its non-zeros, not ``k``."""
    n = len(indptr) - 1
    p = q if q < n else q - n
    sgn = 1.0 if q < n else -1.0
    s = binv[i, k]
    for t in range(indptr[p], indptr[p + 1]):
        s += binv[i, indices[t]] * sgn * data[t]
    return s


@njit(cache=True)
def _entering(indptr, indices, data, k, q, binv, alpha):
    """alpha = B^-1 (+-a_q, 1): column q of the dual (q < n: +a_q, else -a_(q-n)) in the basis."""
    for i in range(k + 1):
        alpha[i] = _in_basis_row(indptr, indices, data, k, q, binv, i)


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
def _drive_out(indptr, indices, data, k, binv, beta, alpha, basis, in_basis):
    """Pivot the artificials still basic (at zero) out where a real column can replace them;
    where none can, the row is redundant and the artificial stays, at zero."""
    m = k + 1
    ncol = 2 * (len(indptr) - 1)
    for i in range(m):
        if basis[i] < ncol:
            continue
        for q2 in range(ncol):
            if in_basis[q2]:
                continue
            if abs(_in_basis_row(indptr, indices, data, k, q2, binv, i)) > 1e-9:
                _entering(indptr, indices, data, k, q2, binv, alpha)
                _pivot(binv, beta, alpha, i, False)
                basis[i] = q2
                in_basis[q2] = True
                break


@njit(cache=True)
def _simplex(indptr, indices, data, k, b, max_iter, basis0):
    """Dual of min max |b - A x| in standard form, ``A`` (n, k) given by its CSR arrays;
    returns (status, x, e, w_signed, basis, iterations).

    ``basis0``: a feasible basis to start phase 2 from (the final basis of the same program
    on fewer rows, renumbered: a dual basis stays feasible when columns, the primal's rows,
    are added), or an empty array (phase 1 from the artificial basis).

    status 0: optimal; 1: iteration cap; 2: numerical trouble (no pivot)."""
    n = len(indptr) - 1
    m = k + 1
    ncol = 2 * n
    # basis: entries < ncol are real columns (j < n: +a_j, else -a_{j-n}), ncol + i artificial i
    basis = np.empty(m, np.int64)
    binv = np.eye(m)
    beta = np.zeros(m)                          # basic variables' values
    in_basis = np.zeros(ncol, np.bool_)
    y = np.zeros(m)
    alpha = np.empty(m)
    warm = False
    if basis0.shape[0] == m:
        for i in range(m):
            basis[i] = basis0[i]
            if basis[i] < ncol:
                in_basis[basis[i]] = True
        if _refactor(indptr, indices, data, k, basis, binv, beta):
            warm = True
            for i in range(m):
                if binv[i, k] < -1e-9:          # (not feasible after all: start cold)
                    warm = False
        if not warm:
            for i in range(ncol):
                in_basis[i] = False
    if not warm:
        for i in range(m):
            basis[i] = ncol + i
            beta[i] = 0.0
            for j in range(m):
                binv[i, j] = 1.0 if i == j else 0.0
        beta[k] = 1.0                           # d = (0, ..., 0, 1): artificials start at d
    else:
        _drive_out(indptr, indices, data, k, binv, beta, alpha, basis, in_basis)
    tol_rc = 1e-12
    tol_piv = 1e-11
    status = 1
    it = 0
    pivots = 0
    refactor = max(_REFACTOR, m // 4)
    phase = 2 if warm else 1
    while phase <= 2:
        degenerate = 0
        while it < max_iter:
            it += 1
            # multipliers y = c_B B^-1 (phase 1: -1 on artificials; phase 2: b or -b)
            for j in range(m):
                y[j] = 0.0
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
                if ci != 0.0:
                    for j in range(m):
                        y[j] += ci * binv[i, j]
            # pricing: reduced cost of +a_p is cp - y.(a_p, 1), of -a_p: -cp - y.(-a_p, 1)
            best = tol_rc
            q = -1
            bland = degenerate >= _DEGENERATE_RUN + (m if phase == 1 else 0)
            for p in range(n):
                ya = 0.0
                for t in range(indptr[p], indptr[p + 1]):
                    ya += data[t] * y[indices[t]]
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
            _entering(indptr, indices, data, k, q, binv, alpha)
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
            top = 0.0
            for i in range(m):
                if alpha[i] > tol_a and beta[i] / alpha[i] <= r_max:
                    top = max(top, alpha[i])
            for i in range(m):
                if alpha[i] > tol_a and beta[i] / alpha[i] <= r_max:
                    if lv < 0:
                        lv = i
                    elif bland:
                        # (Bland's smallest column, among the pivots not far below the
                        # largest one: a tiny pivot makes the basis nearly singular)
                        if alpha[i] >= _BLAND_PIVOT * top and (
                                alpha[lv] < _BLAND_PIVOT * top
                                or _rank(basis[i], n) < _rank(basis[lv], n)):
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
            if pivots % refactor == 0:
                if not _refactor(indptr, indices, data, k, basis, binv, beta):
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
            _drive_out(indptr, indices, data, k, binv, beta, alpha, basis, in_basis)
            status = 1
        phase += 1
    if status == 0:                             # the final basis, accurately
        if _refactor(indptr, indices, data, k, basis, binv, beta):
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


def _csr(A) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """(indptr, indices, data, n, k) of ``A``: a dense array's non-zeros by row, or a scipy
    sparse matrix's CSR arrays."""
    if hasattr(A, "tocsr"):
        A = A.tocsr()
        return (A.indptr.astype(np.int64), A.indices.astype(np.int64),
                np.asarray(A.data, np.float64), *A.shape)
    A = np.asarray(A, dtype=np.float64)
    if A.ndim != 2:
        raise ValueError(f"A: expected a 2-D array, got shape {A.shape}")
    rows, cols = np.nonzero(A)
    indptr = np.zeros(A.shape[0] + 1, np.int64)
    np.cumsum(np.bincount(rows, minlength=A.shape[0]), out=indptr[1:])
    return indptr, cols.astype(np.int64), A[rows, cols], *A.shape


def chebyshev_fit(A, b: np.ndarray, *, max_iterations: int | None = None
                  ) -> tuple[np.ndarray, float, float] | None:
    """The minimax fit ``min_x max |b - A x|``, with bounds.

    Parameters
    ----------
    A : (n, k) float, dense or scipy sparse
        The linear map, n >= 1 rows. Each simplex iteration costs the non-zeros of ``A``
        plus ``k**2``: a LIN design matrix (three per row) of thousands of rows and a few
        hundred unknowns is solved in tens of milliseconds.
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
    indptr, indices, data, n, k = _csr(A)
    b = np.ascontiguousarray(b, dtype=np.float64)
    scale = float(np.max(np.abs(b), initial=0.0))
    if not np.isfinite(scale):
        return None
    if scale == 0.0:
        return np.zeros(k), 0.0, 0.0
    if k == 0:
        return np.zeros(0), scale, scale
    cap = MAX_ITERATIONS_PER_ROW * (n + k) if max_iterations is None else int(max_iterations)
    status, x, _, w, _, _ = _simplex(indptr, indices, data, k, b / scale, cap, _COLD)
    if status != 0 or not np.all(np.isfinite(x)):
        return None
    x = x * scale
    upper = float(np.abs(b - A @ x).max())
    g = float(np.abs(A.T @ w).sum())
    lower = float(b @ w) - g * float(np.abs(x).max(initial=0.0)) * 2.0
    return x, upper, min(lower, upper)


# --------------------------------------------------------------------------------------
# programs of many rows: solved on the rows that can bind, found by constraint generation
# --------------------------------------------------------------------------------------

#: rounds of constraint generation before :func:`chebyshev_rows` gives up (None: the caller
#: then uses a general solver); each round adds, per group of rows, the worst violator of
#: each sign (measured: 3-12 rounds on the compact fit's programs)
MAX_ROUNDS = 200


@njit(cache=True)
def _subset_csr(cols, w, rows):
    """CSR arrays (indptr, indices, data) of the rows ``rows`` of the fixed-width sparse
    matrix (``cols`` (n, r) column per entry, -1 for none; ``w`` (n, r) its weight; zero
    weights dropped)."""
    r = cols.shape[1]
    indptr = np.zeros(len(rows) + 1, np.int64)
    for i in range(len(rows)):
        c = 0
        for j in range(r):
            if cols[rows[i], j] >= 0 and w[rows[i], j] != 0.0:
                c += 1
        indptr[i + 1] = indptr[i] + c
    indices = np.empty(indptr[-1], np.int64)
    data = np.empty(indptr[-1])
    t = 0
    for i in range(len(rows)):
        for j in range(r):
            if cols[rows[i], j] >= 0 and w[rows[i], j] != 0.0:
                indices[t] = cols[rows[i], j]
                data[t] = w[rows[i], j]
                t += 1
    return indptr, indices, data


@njit(cache=True)
def _row_residuals(cols, w, b, x, out):
    """``out = b - W x`` for the fixed-width sparse ``W`` (see :func:`_subset_csr`)."""
    for i in range(len(b)):
        s = b[i]
        for j in range(cols.shape[1]):
            c = cols[i, j]
            if c >= 0:
                s -= w[i, j] * x[c]
        out[i] = s


@njit(cache=True)
def _violators(r, group, ngroups, level, chosen):
    """Per group of rows, the row not yet chosen of largest ``r`` above ``level`` and the one
    of smallest ``r`` below ``-level``: marked chosen, and returned (by group)."""
    hi = np.full(ngroups, -1, np.int64)
    lo = np.full(ngroups, -1, np.int64)
    for i in range(len(r)):
        if chosen[i]:
            continue
        g = group[i]
        if r[i] > level and (hi[g] < 0 or r[i] > r[hi[g]]):
            hi[g] = i
        if r[i] < -level and (lo[g] < 0 or r[i] < r[lo[g]]):
            lo[g] = i
    out = np.empty(2 * ngroups, np.int64)
    added = 0
    for g in range(ngroups):
        for i in (hi[g], lo[g]):
            if i >= 0:
                chosen[i] = True
                out[added] = i
                added += 1
    return out[:added]


@njit(cache=True)
def _renumber(basis, n_old, n_new):
    """A basis of the dual on ``n_old`` rows as a basis on ``n_new`` rows (the first
    ``n_old`` the same, in the same order)."""
    out = basis.copy()
    for i in range(len(basis)):
        q = basis[i]
        if q >= 2 * n_old:
            out[i] = q + 2 * (n_new - n_old)
        elif q >= n_old:
            out[i] = q + (n_new - n_old)
    return out


@njit(cache=True)
def _lower_bound(indptr, indices, data, k, b, x, w):
    """The dual weights' certified lower bound on the optimum (see the module docstring):
    ``b . w - 2 |A^T w|_1 max|x|``, for the rows of the CSR arrays."""
    g = np.zeros(k)
    bw = 0.0
    for i in range(len(indptr) - 1):
        bw += b[i] * w[i]
        for t in range(indptr[i], indptr[i + 1]):
            g[indices[t]] += data[t] * w[i]
    gs = 0.0
    for j in range(k):
        gs += abs(g[j])
    xm = 0.0
    for j in range(k):
        xm = max(xm, abs(x[j]))
    return bw - 2.0 * gs * xm


def chebyshev_rows(cols, weights, b: np.ndarray, k: int, *, group=None, x0=None,
                   refuse_above: float = np.inf, accept_below: float = -np.inf,
                   max_rounds: int = MAX_ROUNDS):
    """The minimax fit ``min_x max_i |b_i - sum_j weights[i, j] x[cols[i, j]]|`` of many
    rows, by constraint generation: the simplex of :func:`chebyshev_fit` on a subset of the
    rows, its values checked on all rows, the worst violators added, until none is left
    (the optimum over all rows: a row that no solution violates cannot change it).

    Parameters
    ----------
    cols : (n, r) int
        Each row's unknowns (-1: none), r a few (a LIN design matrix: 3).
    weights : (n, r) float
        Their coefficients.
    b : (n,) float
        Targets, any units.
    k : int
        Number of unknowns.
    group : (n,) int, optional
        A group per row (a LIN fit: the point's triangle): each round adds, per group, the
        row of largest and of smallest residual beyond the subset's error. Default: one.
    x0 : (k,) float, optional
        Values whose per-group extreme rows start the subset (default zeros).
    refuse_above, accept_below : float
        Stop early, with the subset's answer, once its certified lower bound exceeds
        ``refuse_above`` (the optimum over all rows can only be larger) or its values'
        error over all rows is within ``accept_below`` (``x0``'s, before any solve: then
        ``rounds`` is 0 and ``lower`` 0).

    Returns
    -------
    (x, upper, lower, rounds) or None
        As :func:`chebyshev_fit`: ``upper = max |b - W x|`` over all rows (inf when stopped
        by ``refuse_above`` before the check), ``lower`` a certified lower bound on the
        optimum over all rows; None if the simplex did not finish or the rounds ran out.
    """
    cols = np.ascontiguousarray(cols, np.int64)
    w = np.ascontiguousarray(weights, np.float64)
    b = np.ascontiguousarray(b, np.float64)
    n = len(b)
    if n == 0 or k == 0:
        return None
    group = np.zeros(n, np.int64) if group is None else np.ascontiguousarray(group, np.int64)
    x0 = np.zeros(k) if x0 is None else np.ascontiguousarray(x0, np.float64)
    status, x, upper, lower, rounds = _generate(cols, w, b, int(k), group, x0,
                                                float(refuse_above), float(accept_below),
                                                int(max_rounds))
    if status != 0:
        return None
    return x, upper, lower, rounds


@njit(cache=True)
def _generate(cols, w, b, k, group, x0, refuse_above, accept_below, max_rounds):
    """:func:`chebyshev_rows`'s rounds, in one compiled call (the decimation asks hundreds
    of small programs a fit: per-call overhead would cost more than their simplex):
    (status 0 or 1: failed, x, upper, lower, rounds)."""
    n = len(b)
    ngroups = 0
    for i in range(n):
        ngroups = max(ngroups, group[i] + 1)
    r = np.empty(n)
    _row_residuals(cols, w, b, x0, r)
    upper = 0.0
    for i in range(n):
        upper = max(upper, abs(r[i]))
    if upper <= accept_below:                  # the start meets it already: no solve
        return 0, x0.copy(), upper, 0.0, 0
    chosen = np.zeros(n, np.bool_)
    rows = _violators(r, group, ngroups, 0.0, chosen)
    if len(rows) == 0:
        rows = np.zeros(1, np.int64)
        chosen[0] = True
    basis = _COLD
    n_old = 0
    x = np.zeros(k)
    for rounds in range(1, max_rounds + 1):
        # (the rows in the order they came: the last round's basis is this round's start)
        indptr, indices, data = _subset_csr(cols, w, rows)
        bs = np.empty(len(rows))
        scale = 0.0
        for i in range(len(rows)):
            bs[i] = b[rows[i]]
            scale = max(scale, abs(bs[i]))
        if scale == 0.0:
            x = np.zeros(k)
            lower = 0.0
        else:
            start = _renumber(basis, n_old, len(rows)) if len(basis) else _COLD
            status, xs, _, wd, basis, _ = _simplex(indptr, indices, data, k, bs / scale,
                                                   MAX_ITERATIONS_PER_ROW * (len(rows) + k),
                                                   start)
            if status != 0:
                return 1, x, np.inf, -np.inf, rounds
            for j in range(k):
                if not np.isfinite(xs[j]):
                    return 1, x, np.inf, -np.inf, rounds
            x = xs * scale
            lower = _lower_bound(indptr, indices, data, k, bs, x, wd)
        n_old = len(rows)
        if lower > refuse_above:
            return 0, x, np.inf, lower, rounds
        _row_residuals(cols, w, b, x, r)
        upper = 0.0
        for i in range(n):
            upper = max(upper, abs(r[i]))
        level = 0.0
        for i in range(len(rows)):
            level = max(level, abs(r[rows[i]]))
        if upper <= accept_below or upper <= level:
            return 0, x, upper, min(lower, upper), rounds
        rows = np.concatenate((rows, _violators(r, group, ngroups, level, chosen)))
    return 1, x, np.inf, -np.inf, max_rounds
