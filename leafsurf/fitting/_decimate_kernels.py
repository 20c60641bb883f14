"""numba kernels of :func:`leafsurf.fitting.decimate.decimate_lin` (imported on use): the
points of a vertex's star located in a re-triangulation of it, and their rows in the local
program, in one pass over the points instead of arrays of (points x triangles x 3)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def star_locate(at, tri_xy):
    """For each point ``at`` (p, 2), the triangle of ``tri_xy`` (m, 3, 2) it is most inside
    (largest smallest barycentric coordinate, the first on ties) and its barycentric
    coordinates there: (best (p,) int, weights (p, 3)).

    The same arithmetic, operation by operation, as :func:`leafsurf.fitting.decimate._barycentric`
    followed by ``argmax(min(axis=2))``, so the same numbers."""
    m = tri_xy.shape[0]
    best = np.empty(at.shape[0], np.int64)
    out = np.empty((at.shape[0], 3))
    for i in range(at.shape[0]):
        px, py = at[i, 0], at[i, 1]
        top = -np.inf
        arg = 0
        w0 = w1 = w2 = 0.0
        for t in range(m):
            ax, ay = tri_xy[t, 0, 0], tri_xy[t, 0, 1]
            bx, by = tri_xy[t, 1, 0], tri_xy[t, 1, 1]
            cx, cy = tri_xy[t, 2, 0], tri_xy[t, 2, 1]
            det = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
            b1 = ((px - ax) * (cy - ay) - (cx - ax) * (py - ay)) / det
            b2 = ((bx - ax) * (py - ay) - (px - ax) * (by - ay)) / det
            b0 = 1.0 - b1 - b2
            low = min(b0, min(b1, b2))
            if low > top or t == 0:
                top = low
                arg = t
                w0, w1, w2 = b0, b1, b2
        best[i] = arg
        out[i, 0] = w0
        out[i, 1] = w1
        out[i, 2] = w2
    return best, out


@numba.njit(cache=True)
def local_rows(pv, pw, col, values, target, cols, rhs):
    """The local program's rows for points whose value is ``sum_j pw[i, j] *
    values[pv[i, j]]``: ``cols[i, j] = col[pv[i, j]]`` (-1 where the vertex is fixed) and
    ``rhs[i] = target[i] - (the fixed vertices' part)``."""
    for i in range(pv.shape[0]):
        c = 0.0
        for j in range(3):
            u = pv[i, j]
            cols[i, j] = col[u]
            if col[u] < 0:
                c += pw[i, j] * values[u]
        rhs[i] = target[i] - c
