"""numba kernels of the denoiser (:mod:`leafsurf.fitting.denoise`): radius searches over a
grid of cells, the multiscale weighted quadratic fits of its moving-least-squares surface,
the minimum / kernel-mean fields of per-point values, and the k-nearest-neighbour medians of
its local noise.

Every kernel works on points sorted by grid cell (:func:`_build_grid`): ``px, py, pz, pw``
are the sorted coordinates, heights and weights, ``cell_start`` the first sorted index of
each cell (``nx * ny + 1``), ``(x0, y0)`` the grid's corner and ``cell`` its side, in the
height-field frame's units (scan units).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

#: grid cells per kernel radius: the radius searches of the numba kernels visit the cells that
#: meet the query's disc, about ``pi (1 + 0.7 / _GRID_SUBDIV)^2 R^2`` of area instead of the
#: ``9 R^2`` of a 3 x 3 block of cells of side R
_GRID_SUBDIV = 4
#: queries per work item of the parallel kernels (each item has its own buffers)
_QUERY_CHUNK = 64
#: fastmath flags of the accumulation loops: sums may be reassociated (and so vectorized;
#: the order of a sum changes its rounding only) and multiply-adds fused; no other licence
#: (NaN and infinity keep their meaning)
_SUM_FLAGS = {"reassoc", "contract"}


@numba.njit(cache=True, inline="always")
def _exp_quarter(y: float) -> float:
    """``exp(y)`` for ``-1/4 <= y <= 0``, as arithmetic that vectorizes: the Taylor polynomial
    of degree 12 (remainder below ``0.25^13 / 13! = 2e-18``), in Horner form."""
    p = 1.0 / 479001600.0
    p = p * y + 1.0 / 39916800.0
    p = p * y + 1.0 / 3628800.0
    p = p * y + 1.0 / 362880.0
    p = p * y + 1.0 / 40320.0
    p = p * y + 1.0 / 5040.0
    p = p * y + 1.0 / 720.0
    p = p * y + 1.0 / 120.0
    p = p * y + 1.0 / 24.0
    p = p * y + 1.0 / 6.0
    p = p * y + 0.5
    p = p * y + 1.0
    return p * y + 1.0


@numba.njit(cache=True)
def _squarings(xmin: float) -> int:
    """The number ``s`` of squarings with ``exp(x) = exp(x / 2^s)^(2^s)`` and ``|x| / 2^s <= 1/4``
    for every ``xmin <= x <= 0``."""
    s = 0
    a = -xmin
    while a > 0.25:
        a *= 0.5
        s += 1
    return s


@numba.njit(cache=True)
def _exp_neg(x: float, s: int) -> float:
    """``exp(x)`` for ``-2^s / 4 <= x <= 0`` as :func:`_kernel_weights` computes it (relative
    error a few ``2^s`` ulp)."""
    e = _exp_quarter(x * 0.5 ** s)
    for _ in range(s):
        e *= e
    return e


@numba.njit(cache=True, fastmath=_SUM_FLAGS)
def _kernel_moments(n, dxs, dys, z, pw, ihh, cut2, ec, s, w, S, Z):
    """The kernel weights of ``n`` neighbours and their weighted moments.

    ``w[:n] = pw * (exp(-t^2/2) - ec)`` for ``t^2 = d^2 / h^2 < cut2``, else 0 (``d^2 = dx^2 +
    dy^2``, ``ihh = 1 / h^2``, ``ec = exp(-cut2 / 2)`` as :func:`_exp_neg` computes it with
    ``s`` squarings): the robust weights times the truncated Gaussian ``(exp(-t^2/2) - ec) /
    (1 - ec)`` *times* ``1 - ec`` (a constant factor of all the weights changes no fit: the
    caller divides the inverse normal matrix by it). Then ``S[k] = sum_j w_j mu_k(j)``
    (k < 15) and ``Z[k] = sum_j w_j z_j mu_k(j)`` (k < 6), ``mu`` = 1, dx, dy, dx^2, dx dy,
    dy^2, dx^3, dx^2 dy, dx dy^2, dy^3, dx^4, dx^3 dy, dx^2 dy^2, dx dy^3, dy^4 (by degree,
    then the power of dy).

    Innermost loops without calls or branches, so that they vectorize; the sums in loops of
    6, 6 and 9 (more spill the vector registers). (This machine's vector units, not memory,
    bound them: the weights' normalisation in the loop had become a division there, and the
    support test a masked load.)"""
    a = -0.5 * ihh * 0.5 ** s
    for j in range(n):
        x = dxs[j]
        y = dys[j]
        w[j] = _exp_quarter((x * x + y * y) * a)
    for _ in range(s):
        for j in range(n):
            w[j] *= w[j]
    s0 = s1 = s2 = s3 = s4 = s5 = 0.0
    for j in range(n):
        x = dxs[j]
        y = dys[j]
        inside = (x * x + y * y) * ihh < cut2
        wj = (pw[j] * (w[j] - ec)) * inside
        w[j] = wj
        wx = wj * x
        wy = wj * y
        s0 += wj
        s1 += wx
        s2 += wy
        s3 += wx * x
        s4 += wx * y
        s5 += wy * y
    z0 = z1 = z2 = z3 = z4 = z5 = 0.0
    for j in range(n):
        x = dxs[j]
        y = dys[j]
        wz = w[j] * z[j]
        wzx = wz * x
        wzy = wz * y
        z0 += wz
        z1 += wzx
        z2 += wzy
        z3 += wzx * x
        z4 += wzx * y
        z5 += wzy * y
    s6 = s7 = s8 = s9 = s10 = s11 = s12 = s13 = s14 = 0.0
    for j in range(n):
        wj = w[j]
        x = dxs[j]
        y = dys[j]
        xx = x * x
        xy = x * y
        yy = y * y
        wxx = wj * xx
        wxy = wj * xy
        wyy = wj * yy
        s6 += wxx * x
        s7 += wxx * y
        s8 += wxy * y
        s9 += wyy * y
        s10 += wxx * xx
        s11 += wxx * xy
        s12 += wxx * yy
        s13 += wxy * yy
        s14 += wyy * yy
    S[0] = s0
    S[1] = s1
    S[2] = s2
    S[3] = s3
    S[4] = s4
    S[5] = s5
    S[6] = s6
    S[7] = s7
    S[8] = s8
    S[9] = s9
    S[10] = s10
    S[11] = s11
    S[12] = s12
    S[13] = s13
    S[14] = s14
    Z[0] = z0
    Z[1] = z1
    Z[2] = z2
    Z[3] = z3
    Z[4] = z4
    Z[5] = z5


@numba.njit(cache=True, fastmath=_SUM_FLAGS)
def _lnorm2(n, w, dxs, dys, g):
    """``sum_j l_j^2``, ``l_j = w_j (g0 + g1 dx + g2 dy + g3 dx^2 + g4 dx dy + g5 dy^2)``: the
    squared norm of the equivalent kernel of the fit's constant term when ``g`` is the first
    column of the inverse normal matrix (in unscaled coordinates)."""
    g0, g1, g2, g3, g4, g5 = g[0], g[1], g[2], g[3], g[4], g[5]
    s = 0.0
    for j in range(n):
        dx = dxs[j]
        dy = dys[j]
        l = w[j] * (g0 + dx * (g1 + g3 * dx + g4 * dy) + dy * (g2 + g5 * dy))
        s += l * l
    return s


@numba.njit(cache=True, inline="always")
def _column_rows(ix, xq, yq, R, x0, y0, cell, ny):
    """The rows ``lo:hi`` of grid column ``ix`` whose cells meet the disc of radius ``R``
    around ``(xq, yq)`` (``hi <= lo`` if none)."""
    cx = x0 + ix * cell
    dx = max(cx - xq, 0.0, xq - (cx + cell))
    if dx >= R:
        return 0, 0
    hy = np.sqrt(R * R - dx * dx)
    lo = int(np.floor((yq - hy - y0) / cell))
    hi = int(np.floor((yq + hy - y0) / cell)) + 1
    return max(lo, 0), min(hi, ny)


@numba.njit(cache=True, inline="always")
def _disc_columns(xq, R, x0, cell, nx):
    """The grid columns ``ix0:ix1`` that meet ``[xq - R, xq + R]``."""
    ix0 = int(np.floor((xq - R - x0) / cell))
    ix1 = int(np.floor((xq + R - x0) / cell)) + 1
    return max(ix0, 0), min(ix1, nx)


@numba.njit(cache=True)
def _disc_count(xq, yq, R, cell_start, x0, y0, cell, nx, ny):
    """Number of points in the grid cells that meet the disc of radius ``R``."""
    ix0, ix1 = _disc_columns(xq, R, x0, cell, nx)
    n = 0
    for ix in range(ix0, ix1):
        lo, hi = _column_rows(ix, xq, yq, R, x0, y0, cell, ny)
        if hi > lo:
            n += cell_start[ix * ny + hi] - cell_start[ix * ny + lo]
    return n


#: bins of the squared distance from a cell's centre that a run's neighbours are sorted into
#: (:func:`_gather_run`): a query's support ends within one bin of the prefix it visits
_RING_BINS = 128
#: runs of queries per work item of :func:`_mls_multiscale` (each item has its own buffers)
_RUN_CHUNK = 4


@numba.njit(cache=True)
def _gather_run(xc, yc, Ru, px, py, pz, pw, cell_start, x0, y0, cell, nx, ny, T, tb, ends, B):
    """The points of positive weight within ``Ru`` of ``(xc, yc)`` into the rows of ``B``
    (0 dx, 1 dy from the centre, 2 z, 3 weight), sorted by the bin of their squared distance
    (``_RING_BINS`` equal bins over ``[0, Ru^2)``; grid order within a bin); ``ends[b]`` is
    where bin ``b - 1`` ends (``ends[0] = 0``). ``T``, ``tb``: room for the candidates. Their
    number.

    First every point of the cells that meet the disc is written to the next free place of
    ``T`` and the count advanced only if it is taken (no branch on the data; the loops run
    over slices, whose indices are known to be non-negative: numba's wrap-around of negative
    indices otherwise costs a compare and a select on every load), then a counting sort."""
    Ru2 = Ru * Ru
    to_bin = _RING_BINS / Ru2
    tx = T[0]
    ty = T[1]
    tz = T[2]
    tw = T[3]
    n = 0
    R = Ru * (1.0 + 1e-12)                    # (a cell at the disc's rim is not missed)
    ix0, ix1 = _disc_columns(xc, R, x0, cell, nx)
    for ix in range(ix0, ix1):
        lo, hi = _column_rows(ix, xc, yc, R, x0, y0, cell, ny)
        if hi <= lo:
            continue
        j0 = cell_start[ix * ny + lo]
        j1 = cell_start[ix * ny + hi]
        ax = px[j0:j1]
        ay = py[j0:j1]
        az = pz[j0:j1]
        aw = pw[j0:j1]
        for t in range(j1 - j0):
            dx = ax[t] - xc
            dy = ay[t] - yc
            d2 = dx * dx + dy * dy
            wj = aw[t]
            tx[n] = dx
            ty[n] = dy
            tz[n] = az[t]
            tw[n] = wj
            tb[n] = min(int(d2 * to_bin), _RING_BINS - 1)
            n += (d2 < Ru2) & (wj > 0.0)
    for b in range(_RING_BINS + 1):
        ends[b] = 0
    for j in range(n):
        ends[tb[j] + 1] += 1
    for b in range(_RING_BINS):
        ends[b + 1] += ends[b]                # ends[b]: where bin b starts
    bx = B[0]
    by = B[1]
    bz = B[2]
    bw = B[3]
    for j in range(n):
        b = tb[j]
        k = ends[b]
        bx[k] = tx[j]
        by[k] = ty[j]
        bz[k] = tz[j]
        bw[k] = tw[j]
        ends[b] = k + 1                       # ends[b]: where bin b ends
    for b in range(_RING_BINS, 0, -1):
        ends[b] = ends[b - 1]
    ends[0] = 0
    return n


@numba.njit(cache=True)
def _query_runs(qx, qy, order, x0, y0, cell, nx, ny):
    """The runs of consecutive queries (``qx[r], qy[r]``, ``r`` in ``order``) in one grid cell:
    their starts in ``order`` ((nr + 1,) int, the last ``len(order)``) and each run's cell
    (``ix * ny + iy``; -1 for a query outside the grid, a run of its own)."""
    nq = order.size
    key = np.empty(nq, np.int64)
    for q in range(nq):
        r = order[q]
        fx = np.floor((qx[r] - x0) / cell)
        fy = np.floor((qy[r] - y0) / cell)
        if fx >= 0 and fx < nx and fy >= 0 and fy < ny:
            key[q] = int(fx) * ny + int(fy)
        else:
            key[q] = -1 - q
    nr = 0
    for q in range(nq):
        nr += q == 0 or key[q] != key[q - 1]
    starts = np.empty(nr + 1, np.int64)
    cells = np.empty(nr, np.int64)
    k = 0
    for q in range(nq):
        if q == 0 or key[q] != key[q - 1]:
            starts[k] = q
            cells[k] = max(key[q], -1)
            k += 1
    starts[nr] = nq
    return starts, cells


@numba.njit(cache=True)
def _ici_pick(est, lnorm2, noise, gamma, atol):
    """Intersection-of-confidence-intervals choice among one query's fits (scales small to
    large): :func:`leafsurf.fitting.denoise._ici_select` of the row ``est``, ``noise *
    sqrt(lnorm2)``, operation for operation (the same picks, bit for bit). -1 if none."""
    lo_max = -np.inf
    hi_min = np.inf
    pick = -1
    for m in range(est.size):
        e = est[m]
        sd = noise * np.sqrt(lnorm2[m])
        valid = np.isfinite(e) and np.isfinite(sd)
        if valid:
            lo_max = max(lo_max, e - gamma * sd)
            hi_min = min(hi_min, e + gamma * sd)
        if not lo_max <= hi_min + atol:
            break
        if valid:
            pick = m
    return pick


@numba.njit(cache=True)
def _solve_scale(h, S, Z, cvec, gvec, rtol):
    """The fit of scale ``h`` from its moments ``S, Z`` (:func:`_kernel_moments`): the normal
    matrix of the basis in ``(u, v) = (dx, dy) / h``, read off the moments divided by
    ``h^(i+j)``, Cholesky-factored, solved for the coefficients ``cvec`` and the inverse's
    first column ``gvec``; False where rank deficient (a pivot at most ``rtol`` times the
    largest diagonal entry; both right-hand sides, ``b`` and ``e_0``, in the same sweeps).
    Written out in scalars: loops over 6 x 6 arrays took twice as long (330 and 160 ns)."""
    i1 = 1.0 / h
    i2 = i1 * i1
    i3 = i2 * i1
    i4 = i2 * i2
    a00 = S[0]
    a10 = S[1] * i1
    a11 = S[3] * i2
    a20 = S[2] * i1
    a21 = S[4] * i2
    a22 = S[5] * i2
    a30 = S[3] * i2
    a31 = S[6] * i3
    a32 = S[7] * i3
    a33 = S[10] * i4
    a40 = S[4] * i2
    a41 = S[7] * i3
    a42 = S[8] * i3
    a43 = S[11] * i4
    a44 = S[12] * i4
    a50 = S[5] * i2
    a51 = S[8] * i3
    a52 = S[9] * i3
    a53 = S[12] * i4
    a54 = S[13] * i4
    a55 = S[14] * i4
    b0 = Z[0]
    b1 = Z[1] * i1
    b2 = Z[2] * i1
    b3 = Z[3] * i2
    b4 = Z[4] * i2
    b5 = Z[5] * i2
    dmax = max(a00, a11, a22, a33, a44, a55)
    if not dmax > 0.0:
        return False
    lim = rtol * dmax
    s = a00
    if s <= lim:
        return False
    r0 = 1.0 / np.sqrt(s)
    l10 = (a10) * r0
    l20 = (a20) * r0
    l30 = (a30) * r0
    l40 = (a40) * r0
    l50 = (a50) * r0
    s = a11 - l10 * l10
    if s <= lim:
        return False
    r1 = 1.0 / np.sqrt(s)
    l21 = (a21 - l20 * l10) * r1
    l31 = (a31 - l30 * l10) * r1
    l41 = (a41 - l40 * l10) * r1
    l51 = (a51 - l50 * l10) * r1
    s = a22 - l20 * l20 - l21 * l21
    if s <= lim:
        return False
    r2 = 1.0 / np.sqrt(s)
    l32 = (a32 - l30 * l20 - l31 * l21) * r2
    l42 = (a42 - l40 * l20 - l41 * l21) * r2
    l52 = (a52 - l50 * l20 - l51 * l21) * r2
    s = a33 - l30 * l30 - l31 * l31 - l32 * l32
    if s <= lim:
        return False
    r3 = 1.0 / np.sqrt(s)
    l43 = (a43 - l40 * l30 - l41 * l31 - l42 * l32) * r3
    l53 = (a53 - l50 * l30 - l51 * l31 - l52 * l32) * r3
    s = a44 - l40 * l40 - l41 * l41 - l42 * l42 - l43 * l43
    if s <= lim:
        return False
    r4 = 1.0 / np.sqrt(s)
    l54 = (a54 - l50 * l40 - l51 * l41 - l52 * l42 - l53 * l43) * r4
    s = a55 - l50 * l50 - l51 * l51 - l52 * l52 - l53 * l53 - l54 * l54
    if s <= lim:
        return False
    r5 = 1.0 / np.sqrt(s)
    y0 = (b0) * r0
    y1 = (b1 - l10 * y0) * r1
    y2 = (b2 - l20 * y0 - l21 * y1) * r2
    y3 = (b3 - l30 * y0 - l31 * y1 - l32 * y2) * r3
    y4 = (b4 - l40 * y0 - l41 * y1 - l42 * y2 - l43 * y3) * r4
    y5 = (b5 - l50 * y0 - l51 * y1 - l52 * y2 - l53 * y3 - l54 * y4) * r5
    t0 = r0
    t1 = (-l10 * t0) * r1
    t2 = (-l20 * t0 - l21 * t1) * r2
    t3 = (-l30 * t0 - l31 * t1 - l32 * t2) * r3
    t4 = (-l40 * t0 - l41 * t1 - l42 * t2 - l43 * t3) * r4
    t5 = (-l50 * t0 - l51 * t1 - l52 * t2 - l53 * t3 - l54 * t4) * r5
    x5 = (y5) * r5
    x4 = (y4 - l54 * x5) * r4
    x3 = (y3 - l43 * x4 - l53 * x5) * r3
    x2 = (y2 - l32 * x3 - l42 * x4 - l52 * x5) * r2
    x1 = (y1 - l21 * x2 - l31 * x3 - l41 * x4 - l51 * x5) * r1
    x0 = (y0 - l10 * x1 - l20 * x2 - l30 * x3 - l40 * x4 - l50 * x5) * r0
    g5 = (t5) * r5
    g4 = (t4 - l54 * g5) * r4
    g3 = (t3 - l43 * g4 - l53 * g5) * r3
    g2 = (t2 - l32 * g3 - l42 * g4 - l52 * g5) * r2
    g1 = (t1 - l21 * g2 - l31 * g3 - l41 * g4 - l51 * g5) * r1
    g0 = (t0 - l10 * g1 - l20 * g2 - l30 * g3 - l40 * g4 - l50 * g5) * r0
    cvec[0] = x0
    cvec[1] = x1
    cvec[2] = x2
    cvec[3] = x3
    cvec[4] = x4
    cvec[5] = x5
    gvec[0] = g0
    gvec[1] = g1
    gvec[2] = g2
    gvec[3] = g3
    gvec[4] = g4
    gvec[5] = g5
    return True



@numba.njit(parallel=True, cache=True)
def _mls_multiscale(qx, qy, order, px, py, pz, pw, cell_start, x0, y0, cell, nx, ny,
                    scales, cut, rtol, out, noise, gamma, atol, pick):
    """Weighted local quadratic fits at several bandwidths for query locations, and their ICI
    choice of bandwidth.

    Points ``px, py, pz`` (robust weights ``pw``) are sorted by grid cell (square cells of
    side ``cell``, ``cell_start`` the CSR offsets, ``nx * ny`` cells with the origin at
    ``x0, y0``, row ``iy`` of column ``ix`` at ``ix * ny + iy``). The queries are
    ``(qx[r], qy[r])`` for ``r`` in ``order``, visited in that order (best by grid cell: see
    below); ``scales`` is (1, M), the same bandwidths for every query, or (len(qx), M), a
    row per query. For each query and scale ``h``, the model ``z = c0 + c1 u + c2 v + c3 u^2
    + c4 uv + c5 v^2``, ``(u, v) = (x - qx, y - qy) / h``, is fitted with weights ``pw_j *
    K(|d_j| / h)`` (:func:`_kernel_moments`; support ``cut * h``).

    The normal equations of a quadratic need only the weighted moments ``sum w dx^i dy^j``
    of degree <= 4 (15 of them; the 21 entries of the 6x6 matrix share them). Consecutive
    queries in one grid cell (a run) share their neighbours: those within the largest
    support of any of them are gathered once, sorted by their distance from the cell's
    centre (:func:`_gather_run`). A query at ``delta`` from the centre then takes, for each
    scale, the prefix of them within ``cut * h + |delta|`` of the centre (its support and a
    thin rim of points outside it, whose kernel weight is 0): no search or compaction per
    query or per scale, for a third more points summed (the default scales on the synthetic
    leaves of 10^5 and 10^6 points: 1,540 and 1,570 a query instead of their supports'
    1,160 and 1,180, measured). The variance of the estimate is the squared norm of its
    equivalent kernel, ``sum_j (w_j phi_j . A^-1 e_0)^2``.

    Writes, at row ``r`` of each (len(qx), M) plane of ``out`` (NaN where a fit is rank
    deficient; the rows of queries not in ``order`` are left as they are): ``out[0]`` =
    ``c0``, ``out[1]``, ``out[2]`` = ``c1 / h``, ``c2 / h``, ``out[3]`` = ``(A^-1)_00`` (the
    self-influence of a data point at the query is ``pw_i`` times it) and, if ``out`` has a
    fifth plane, ``out[4]`` = the variance of ``c0`` per unit noise variance, ``sum_j
    l_j^2`` of the equivalent kernel ``c0 = sum_j l_j z_j``.

    ``noise``: empty, or the noise RMS per query ((len(qx),) or (1,) for all, scan units):
    then ``pick[r]`` is the ICI choice (:func:`_ici_pick`, ``gamma``, ``atol``) among the
    query's scales, which must then be increasing.
    """
    M = scales.shape[1]
    per_query = scales.shape[0] > 1
    ici = noise.size > 0
    lnorm = out.shape[0] > 4
    variance = ici or lnorm
    cut2 = cut * cut
    s = _squarings(-0.5 * cut2)
    ec = _exp_neg(-0.5 * cut2, s)
    norm = 1.0 - ec                            # the kernel weights' factor (_kernel_moments)
    starts, cells = _query_runs(qx, qy, order, x0, y0, cell, nx, ny)
    nr = cells.size
    for ch in numba.prange((nr + _RUN_CHUNK - 1) // _RUN_CHUNK):
        cap = 0
        T = np.empty((4, 1))
        tb = np.empty(1, np.int64)
        B = np.empty((4, 1))
        Q = np.empty((3, 1))                   # a query's dx, dy and kernel weights
        ends = np.empty(_RING_BINS + 1, np.int64)
        S = np.empty(15)
        Z = np.empty(6)
        hs = np.empty(M)
        om = np.empty(M, np.int64)
        qe = np.empty(M)
        ql = np.empty(M)
        cvec = np.empty(6)
        gvec = np.empty(6)
        gsc = np.empty(6)
        for run in range(ch * _RUN_CHUNK, min(nr, (ch + 1) * _RUN_CHUNK)):
            q0 = starts[run]
            q1 = starts[run + 1]
            if cells[run] >= 0:                # the centre of the run's cell
                ixc = cells[run] // ny
                xc = x0 + (ixc + 0.5) * cell
                yc = y0 + (cells[run] - ixc * ny + 0.5) * cell
            else:                              # a query outside the grid, alone
                xc = qx[order[q0]]
                yc = qy[order[q0]]
            Ru = 0.0                           # the run's neighbours: within Ru of the centre
            for q in range(q0, q1):
                r = order[q]
                row = r if per_query else 0
                hmax = 0.0
                for m in range(M):
                    hmax = max(hmax, scales[row, m])
                dq = np.sqrt((qx[r] - xc) ** 2 + (qy[r] - yc) ** 2)
                Ru = max(Ru, dq + cut * hmax * (1.0 + 1e-12))
            if not Ru > 0.0:                   # (NaN queries)
                for q in range(q0, q1):
                    for k in range(out.shape[0]):
                        for m in range(M):
                            out[k, order[q], m] = np.nan
                continue
            need = _disc_count(xc, yc, Ru * (1.0 + 1e-12), cell_start, x0, y0, cell, nx,
                               ny) + 1
            if need > cap:
                cap = max(need, 2 * cap)
                T = np.empty((4, cap))
                tb = np.empty(cap, np.int64)
                B = np.empty((4, cap))
                Q = np.empty((3, cap))
            nu = _gather_run(xc, yc, Ru, px, py, pz, pw, cell_start, x0, y0, cell, nx, ny,
                             T, tb, ends, B)
            to_bin = _RING_BINS / (Ru * Ru)
            for q in range(q0, q1):
                r = order[q]
                row = r if per_query else 0
                for m in range(M):             # the query's scales, increasing
                    h = scales[row, m]
                    qe[m] = np.nan
                    ql[m] = np.nan
                    i = m
                    while i > 0 and hs[i - 1] > h:
                        hs[i] = hs[i - 1]
                        om[i] = om[i - 1]
                        i -= 1
                    hs[i] = h
                    om[i] = m
                for k in range(out.shape[0]):
                    for m in range(M):
                        out[k, r, m] = np.nan
                ox = qx[r] - xc
                oy = qy[r] - yc
                dq = np.sqrt(ox * ox + oy * oy)
                for i in range(M - 1, -1, -1):  # the largest first: its prefix holds all
                    h = hs[i]
                    t = (cut * h * (1.0 + 1e-12) + dq) ** 2 * to_bin
                    n = nu if t >= _RING_BINS - 1 else ends[int(t) + 1]
                    if i == M - 1:             # the neighbours from the query
                        for j in range(n):
                            Q[0, j] = B[0, j] - ox
                            Q[1, j] = B[1, j] - oy
                    _kernel_moments(n, Q[0], Q[1], B[2], B[3], 1.0 / (h * h), cut2, ec, s,
                                    Q[2], S, Z)
                    if not _solve_scale(h, S, Z, cvec, gvec, rtol):
                        continue
                    m = om[i]
                    out[0, r, m] = cvec[0]
                    out[1, r, m] = cvec[1] / h
                    out[2, r, m] = cvec[2] / h
                    out[3, r, m] = gvec[0] * norm  # (the weights' factor, _kernel_moments)
                    qe[m] = cvec[0]
                    if variance:                # (the basis in dx, dy: divided by h^deg)
                        i1 = 1.0 / h
                        gsc[0] = gvec[0]
                        gsc[1] = gvec[1] * i1
                        gsc[2] = gvec[2] * i1
                        gsc[3] = gvec[3] * (i1 * i1)
                        gsc[4] = gvec[4] * (i1 * i1)
                        gsc[5] = gvec[5] * (i1 * i1)
                        l2 = _lnorm2(n, Q[2], Q[0], Q[1], gsc)
                        ql[m] = l2
                        if lnorm:
                            out[4, r, m] = l2
                if ici:
                    pick[r] = _ici_pick(qe, ql, noise[r if noise.size > 1 else 0], gamma, atol)


@dataclass(frozen=True)
class _Grid:
    """Points sorted into square cells for radius searches inside numba kernels."""

    x0: float
    y0: float
    cell: float
    nx: int
    ny: int
    order: np.ndarray       # (n,) int: sorted position -> original index
    cell_start: np.ndarray  # (nx * ny + 1,) int


def _build_grid(xy: np.ndarray, radius: float, subdiv: int = _GRID_SUBDIV) -> _Grid:
    """Bin ``xy`` (n, 2) into square cells of side ``radius / subdiv`` (enlarged if the grid
    would have more than ``4 n`` cells), for searches within ``radius`` or less."""
    lo = xy.min(axis=0)
    ext = np.ptp(xy, axis=0)
    cell = float(radius) / subdiv
    max_cells = max(4 * len(xy), 1024)
    while np.prod(np.floor(ext / cell) + 1) > max_cells:
        cell *= 2.0
    nx, ny = (np.floor(ext / cell) + 1).astype(np.int64)
    ij = np.floor((xy - lo) / cell).astype(np.int64)
    ij[:, 0] = np.minimum(ij[:, 0], nx - 1)
    ij[:, 1] = np.minimum(ij[:, 1], ny - 1)
    key = ij[:, 0] * ny + ij[:, 1]
    order = np.argsort(key, kind="stable")
    counts = np.bincount(key, minlength=nx * ny)
    cell_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return _Grid(float(lo[0]), float(lo[1]), cell, int(nx), int(ny), order, cell_start)


@numba.njit(cache=True, fastmath=_SUM_FLAGS)
def _weighted_sum(j0, j1, xq, yq, px, py, val, r2, ec):
    """Over points ``j0:j1`` within ``sqrt(r2)`` of ``(xq, yq)`` with a finite value, the sums
    of the truncated Gaussian weights (2 standard deviations at ``sqrt(r2)``,
    ``ec = exp(-2)`` as :func:`_exp_neg` computes it) and of the weights times the values."""
    a = -2.0 / r2 * 0.125                   # exp(-t^2 / 2) = exp(a d^2 / 8)^8, t = 2 d / r
    iden = 1.0 / (1.0 - ec)
    sw = 0.0
    sv = 0.0
    ax = px[j0:j1]                          # (slices: indices known >= 0, see _gather_run)
    ay = py[j0:j1]
    av = val[j0:j1]
    for t in range(j1 - j0):
        dx = ax[t] - xq
        dy = ay[t] - yq
        d2 = dx * dx + dy * dy
        v = av[t]
        e = _exp_quarter(d2 * a)
        e *= e
        e *= e
        e *= e
        ok = (d2 < r2) & np.isfinite(v)
        w = (e - ec) * iden if ok else 0.0
        sw += w
        sv += w * v if ok else 0.0
    return sw, sv


@numba.njit(cache=True)
def _range_min(j0, j1, xq, yq, px, py, val, r2):
    """The least finite ``val`` of points ``j0:j1`` within ``sqrt(r2)`` of ``(xq, yq)``
    (inf if none)."""
    lo = np.inf
    ax = px[j0:j1]
    ay = py[j0:j1]
    av = val[j0:j1]
    for t in range(j1 - j0):
        dx = ax[t] - xq
        dy = ay[t] - yq
        v = av[t]
        if dx * dx + dy * dy < r2 and v < lo and np.isfinite(v):
            lo = v
    return lo


@numba.njit(parallel=True, cache=True)
def _field_reduce(qx, qy, order, px, py, val, cell_start, x0, y0, cell, nx, ny, radius,
                  minimum):
    """Over the points within ``radius`` of each query, the minimum of ``val`` (finite
    entries; ``minimum=True``) or its kernel-weighted mean (truncated Gaussian, ``radius`` = 2
    standard deviations); NaN where there are none. (len(qx),) float.

    The queries ``(qx[r], qy[r])`` are visited for ``r`` in ``order`` (see
    :func:`_mls_multiscale`; the others stay NaN). Same grid as :func:`_mls_multiscale` (any
    cell size)."""
    nq = order.size
    out = np.full(qx.size, np.nan)
    r2 = radius * radius
    R = radius * (1.0 + 1e-12)
    ec = _exp_neg(-2.0, 3)
    nchunk = (nq + _QUERY_CHUNK - 1) // _QUERY_CHUNK
    for ch in numba.prange(nchunk):
        for q in range(ch * _QUERY_CHUNK, min(nq, (ch + 1) * _QUERY_CHUNK)):
            r = order[q]
            xq = qx[r]
            yq = qy[r]
            sw = 0.0
            sv = 0.0
            lo = np.inf
            ix0, ix1 = _disc_columns(xq, R, x0, cell, nx)
            for ix in range(ix0, ix1):
                r0, r1 = _column_rows(ix, xq, yq, R, x0, y0, cell, ny)
                if r1 <= r0:
                    continue
                j0 = cell_start[ix * ny + r0]
                j1 = cell_start[ix * ny + r1]
                if minimum:
                    lo = min(lo, _range_min(j0, j1, xq, yq, px, py, val, r2))
                else:
                    a, b = _weighted_sum(j0, j1, xq, yq, px, py, val, r2, ec)
                    sw += a
                    sv += b
            if minimum:
                if lo < np.inf:
                    out[r] = lo
            elif sw > 0.0:
                out[r] = sv / sw
    return out


@numba.njit(cache=True)
def _spread_min(px, py, val, sources, cell_start, x0, y0, cell, nx, ny, radius, out):
    """``out[q] = min(out[q], val[p])`` for every point ``q`` within ``radius`` of each source
    ``p`` (indices into the points sorted by grid cell, see :func:`_mls_multiscale`): the
    minimum field of :func:`_field_reduce` at the points themselves, spread from the few
    points whose values are below the others' instead of gathered at every point (the same
    distances, the same test). NaN entries of ``out`` stay NaN."""
    r2 = radius * radius
    R = radius * (1.0 + 1e-12)
    for p in sources:
        xp = px[p]
        yp = py[p]
        vp = val[p]
        ix0, ix1 = _disc_columns(xp, R, x0, cell, nx)
        for ix in range(ix0, ix1):
            lo, hi = _column_rows(ix, xp, yp, R, x0, y0, cell, ny)
            if hi <= lo:
                continue
            j0 = cell_start[ix * ny + lo]
            j1 = cell_start[ix * ny + hi]
            ax = px[j0:j1]                     # (slices: see _gather_run)
            ay = py[j0:j1]
            ao = out[j0:j1]
            for t in range(j1 - j0):
                dx = xp - ax[t]
                dy = yp - ay[t]
                if dx * dx + dy * dy < r2 and vp < ao[t]:
                    ao[t] = vp


@numba.njit(cache=True)
def _kth_smallest(a, n, k):
    """The ``k``-th smallest (0-based) of ``a[:n]``, rearranging ``a[:n]`` so that none before
    position ``k`` is larger and none after it smaller (Hoare's quickselect with
    median-of-three pivots; ``np.partition`` without its copy)."""
    lo = 0
    hi = n - 1
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < a[lo]:
            a[mid], a[lo] = a[lo], a[mid]
        if a[hi] < a[lo]:
            a[hi], a[lo] = a[lo], a[hi]
        if a[hi] < a[mid]:
            a[hi], a[mid] = a[mid], a[hi]
        pivot = a[mid]
        i = lo
        j = hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return a[k]


@numba.njit(cache=True)
def _kth_smallest_of(a, n, k, tmp):
    """:func:`_kth_smallest` of ``a[:n]``, leaving ``a`` as it is (``tmp``: room for ``n``).
    (The copy is made here, not in the caller's parallel loop: numba's parfor pass
    miscompiled a slice assignment there, ``tmp[:m] = d2[:m]``, into wrong results.)"""
    for j in range(n):
        tmp[j] = a[j]
    return _kth_smallest(tmp, n, k)


#: bins of the squared distance in :func:`_kth_within`
_KTH_BINS = 32


@numba.njit(cache=True)
def _kth_within(d2, m, k, r2, bins, hist, tmp):
    """The ``k``-th smallest (1-based) of ``d2[:m]``, of which at least ``k`` are below
    ``r2``: a histogram of ``[0, r2)`` in ``_KTH_BINS`` bins (the bin of a value never
    decreases with it, so the k-th is in the bin where the counts reach ``k``), then a
    selection among that bin's few values (:func:`_kth_smallest`) instead of among all."""
    to_bin = _KTH_BINS / r2
    for b in range(_KTH_BINS + 1):
        hist[b] = 0
    for j in range(m):
        v = d2[j]
        b = min(int(v * to_bin), _KTH_BINS) if v < r2 else _KTH_BINS
        bins[j] = b
        hist[b] += 1
    below = 0
    b = 0
    while below + hist[b] < k:
        below += hist[b]
        b += 1
    nb = 0
    for j in range(m):
        if bins[j] == b:
            tmp[nb] = d2[j]
            nb += 1
    return _kth_smallest(tmp, nb, k - below - 1)


@numba.njit(cache=True)
def _median_inplace(a, n):
    """``np.median(a[:n])`` of ``n >= 1`` values without NaN (the same value: the middle one,
    or the mean ``(a + b) / 2`` of the middle two), rearranging ``a[:n]``."""
    half = n >> 1
    if n & 1:
        return _kth_smallest(a, n, half)
    lo = _kth_smallest(a, n, half - 1)
    hi = a[half]
    for j in range(half + 1, n):
        hi = min(hi, a[j])
    return (lo + hi) / 2


@numba.njit(parallel=True, cache=True)
def _knn_median_kernel(px, py, val, cell_start, x0, y0, cell, nx, ny, k, rings):
    """:func:`_knn_median` over points sorted by grid cell (see :func:`_mls_multiscale`)."""
    n = px.size
    out = np.full(n, np.nan)
    nchunk = (n + _QUERY_CHUNK - 1) // _QUERY_CHUNK
    for ch in numba.prange(nchunk):
        cap = 4 * k
        d2 = np.empty(cap)
        vv = np.empty(cap)
        tmp = np.empty(cap)
        bins = np.empty(cap, np.int64)
        hist = np.empty(_KTH_BINS + 1, np.int64)
        fin = np.empty(k)
        for q in range(ch * _QUERY_CHUNK, min(n, (ch + 1) * _QUERY_CHUNK)):
            xq = px[q]
            yq = py[q]
            cx = min(max(int(np.floor((xq - x0) / cell)), 0), nx - 1)
            cy = min(max(int(np.floor((yq - y0) / cell)), 0), ny - 1)
            # the distance to the query's cell's nearest side: with t rings of cells around
            # it, every point within t * cell + edge lies in the block
            edge = max(min(xq - (x0 + cx * cell), x0 + (cx + 1) * cell - xq,
                           yq - (y0 + cy * cell), y0 + (cy + 1) * cell - yq), 0.0)
            t = rings
            while True:
                ix0, ix1 = max(cx - t, 0), min(cx + t + 1, nx)
                iy0, iy1 = max(cy - t, 0), min(cy + t + 1, ny)
                m = 0
                for ix in range(ix0, ix1):
                    m += cell_start[ix * ny + iy1] - cell_start[ix * ny + iy0]
                if m > cap:
                    cap = 2 * m
                    d2 = np.empty(cap)
                    vv = np.empty(cap)
                    tmp = np.empty(cap)
                    bins = np.empty(cap, np.int64)
                m = 0
                for ix in range(ix0, ix1):
                    j0 = cell_start[ix * ny + iy0]
                    j1 = cell_start[ix * ny + iy1]
                    ax = px[j0:j1]                 # (slices: see _gather_run)
                    ay = py[j0:j1]
                    av = val[j0:j1]
                    bd = d2[m:]
                    bv = vv[m:]
                    for j in range(j1 - j0):
                        dx = ax[j] - xq
                        dy = ay[j] - yq
                        bd[j] = dx * dx + dy * dy
                        bv[j] = av[j]
                    m += j1 - j0
                whole = ix0 == 0 and iy0 == 0 and ix1 == nx and iy1 == ny
                r = t * cell + edge
                inside = 0
                for j in range(m):
                    inside += d2[j] < r * r
                if inside >= k or whole:
                    break
                t += 1
            # the k-th smallest distance; the points closer, then as many at it as needed
            if inside >= k:
                dk = _kth_within(d2, m, k, r * r, bins, hist, tmp)
            else:                              # (all the points, fewer than k within r)
                dk = _kth_smallest_of(d2, m, k - 1, tmp)
            c = 0
            f = 0
            for j in range(m):
                if d2[j] < dk:
                    c += 1
                    if np.isfinite(vv[j]):
                        fin[f] = vv[j]
                        f += 1
            for j in range(m):
                if c >= k:
                    break
                if d2[j] == dk:
                    c += 1
                    if np.isfinite(vv[j]):
                        fin[f] = vv[j]
                        f += 1
            if f > 0:
                out[q] = _median_inplace(fin, f)
    return out


@numba.njit(parallel=True, cache=True)
def _neighbour_medians(val, idx):
    """``np.nanmedian(val[idx], axis=1)`` of ``val`` (n,) over the neighbourhoods ``idx``
    (m, k) int (the same values; NaN where none of a row's values is finite), without the
    (m, k) array of values or numpy's per-row partitions."""
    m, k = idx.shape
    out = np.full(m, np.nan)
    rows = 1024
    for ch in numba.prange((m + rows - 1) // rows):
        buf = np.empty(k)
        for i in range(ch * rows, min(m, (ch + 1) * rows)):
            f = 0
            for j in range(k):
                v = val[idx[i, j]]
                if np.isfinite(v):
                    buf[f] = v
                    f += 1
            if f > 0:
                out[i] = _median_inplace(buf, f)
    return out
