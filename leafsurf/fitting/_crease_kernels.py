"""numba kernel of the crease detection's strip means (:func:`leafsurf.fitting._creases.
_strip_scores`): the residuals averaged along strips through a point, in several directions,
gathered from a grid of cells (:func:`leafsurf.fitting._mls_kernels._build_grid`) instead
of a k-d tree's ``k`` nearest, and summed direction by direction without the (points x
neighbours x directions) arrays of the numpy form.

Frame and units: the height-field frame's (x, y), scan units; the residuals already scaled
by the noise (dimensionless).
"""

from __future__ import annotations

import numba
import numpy as np

from ._mls_kernels import (
    _QUERY_CHUNK,
    _SUM_FLAGS,
    _column_rows,
    _disc_columns,
    _disc_count,
    _kth_smallest_of,
)


@numba.njit(cache=True, fastmath=_SUM_FLAGS)
def _strip_sum(c, dxs, dys, val, nx_, ny_, w, off):
    """Over the first ``c`` offsets ``(dxs, dys)`` with values ``val``, the sum and the count
    of those whose distance along the normal ``(nx_, ny_)`` from ``off`` is at most ``w``
    (a strip ``2 w`` wide, ``off`` beside the line through the origin)."""
    sv = 0.0
    sn = 0.0
    for j in range(c):
        inside = abs(dxs[j] * nx_ + dys[j] * ny_ - off) <= w
        sv += val[j] if inside else 0.0
        sn += 1.0 if inside else 0.0
    return sv, sn


@numba.njit(parallel=True, cache=True)
def strip_scores(qx, qy, qs, px, py, ps, cell_start, x0, y0, cell, nx, ny, half, k,
                 vx, vy, w, off):
    """For each query ``(qx, qy)`` with residual sign ``qs`` (m,), over its ``k`` nearest
    points within ``half`` (``px, py, ps``: sorted by grid cell, see
    :mod:`leafsurf.fitting._mls_kernels`), in each direction ``d`` (the strip's normal
    ``(vx[d], vy[d])``): the points within ``w`` of the line through the query (the centre
    strip). Picks the direction whose strip mean ``z = mean x sqrt(count)`` has the query's
    sign and the largest ``|z|`` (the first of equals; the first direction if none has its
    sign), and returns (m, 7): ``z``; the mean of the perpendicular direction's strip (the
    direction ``D / 2`` on); the centre strip's mean; the means of the strips ``-off`` and
    ``+off`` beside it; the centre strip's count and the emptier flank's count. Strips with
    no point have mean 0."""
    m = qx.size
    D = vx.size
    out = np.zeros((m, 7))
    r2 = half * half
    R = half * (1.0 + 1e-12)                   # (a cell at the disc's rim is not missed)
    nchunk = (m + _QUERY_CHUNK - 1) // _QUERY_CHUNK
    for ch in numba.prange(nchunk):
        q0 = ch * _QUERY_CHUNK
        q1 = min(m, q0 + _QUERY_CHUNK)
        cap = 1
        for q in range(q0, q1):
            cap = max(cap, _disc_count(qx[q], qy[q], R, cell_start, x0, y0, cell, nx, ny))
        d2 = np.empty(cap)
        tmp = np.empty(cap)
        dxs = np.empty(cap)
        dys = np.empty(cap)
        val = np.empty(cap)
        s = np.empty(D)
        n = np.empty(D)
        for q in range(q0, q1):
            xq = qx[q]
            yq = qy[q]
            c = 0
            ix0, ix1 = _disc_columns(xq, R, x0, cell, nx)
            for ix in range(ix0, ix1):
                lo, hi = _column_rows(ix, xq, yq, R, x0, y0, cell, ny)
                if hi <= lo:
                    continue
                for j in range(cell_start[ix * ny + lo], cell_start[ix * ny + hi]):
                    dx = px[j] - xq
                    dy = py[j] - yq
                    e = dx * dx + dy * dy
                    if e < r2:
                        d2[c] = e
                        dxs[c] = dx
                        dys[c] = dy
                        val[c] = ps[j]
                        c += 1
            # the k nearest: those at most as far as the k-th (ties are measure zero)
            if c > k:
                lim = _kth_smallest_of(d2, c, k - 1, tmp)
                kept = 0
                for j in range(c):
                    if d2[j] <= lim:
                        dxs[kept] = dxs[j]
                        dys[kept] = dys[j]
                        val[kept] = val[j]
                        kept += 1
                c = kept
            best = 0
            top = -2.0
            own = qs[q]
            for d in range(D):
                s[d], n[d] = _strip_sum(c, dxs, dys, val, vx[d], vy[d], w, 0.0)
                mean = s[d] / max(n[d], 1.0)
                z = mean * np.sqrt(n[d])
                a = abs(z) if np.sign(z) == own else -1.0
                if a > top:
                    top = a
                    best = d
            centre = s[best] / max(n[best], 1.0)
            ortho = (best + D // 2) % D
            sa, na = _strip_sum(c, dxs, dys, val, vx[best], vy[best], w, -off)
            sb, nb = _strip_sum(c, dxs, dys, val, vx[best], vy[best], w, off)
            out[q, 0] = centre * np.sqrt(n[best])
            out[q, 1] = s[ortho] / max(n[ortho], 1.0)
            out[q, 2] = centre
            out[q, 3] = sa / max(na, 1.0)
            out[q, 4] = sb / max(nb, 1.0)
            out[q, 5] = n[best]
            out[q, 6] = min(na, nb)
    return out
