"""numba kernels of :func:`leafsurf.fitting.decimate.decimate_lin` (imported on use): the
points of a vertex's star located in a re-triangulation of it, and their rows in the local
program, in one pass over the points instead of arrays of (points x triangles x 3)."""

from __future__ import annotations

import numba
import numpy as np

#: a point whose smallest barycentric coordinate in a triangle exceeds this is inside it by
#: more than rounding (coordinates of points in or near a star are O(1), their rounding
#: errors O(1e-15)): no other triangle of the star can hold it as well
INSIDE = 1e-9


@numba.njit(cache=True)
def star_locate(at, vxy, new, col, values, target, best, pv, pw, cols, rhs):
    """Locate the points ``at`` (p, 2) in the triangles ``new`` (m, 3) (vertex ids into
    ``vxy``) and write their rows of the local program.

    For each point: the triangle it is most inside (largest smallest barycentric coordinate,
    the first on ties) into ``best``, its vertices and barycentric coordinates there into
    ``pv``, ``pw`` (p, 3), and its row (:func:`local_rows`) into ``cols``, ``rhs``. The
    same arithmetic, operation by operation, as :func:`leafsurf.fitting.decimate._barycentric`
    followed by ``argmax(min(axis=2))``, so the same numbers; a point inside a triangle by
    more than rounding (smallest coordinate above :data:`INSIDE`) is inside no other, where
    its smallest coordinate is at most 0 up to rounding, so the search stops there."""
    m = new.shape[0]
    # per triangle: its first corner and the differences the coordinates are made of
    ax = np.empty(m)
    ay = np.empty(m)
    bxa = np.empty(m)
    bya = np.empty(m)
    cxa = np.empty(m)
    cya = np.empty(m)
    det = np.empty(m)
    for t in range(m):
        a, b, c = new[t, 0], new[t, 1], new[t, 2]
        ax[t], ay[t] = vxy[a, 0], vxy[a, 1]
        bxa[t], bya[t] = vxy[b, 0] - ax[t], vxy[b, 1] - ay[t]
        cxa[t], cya[t] = vxy[c, 0] - ax[t], vxy[c, 1] - ay[t]
        det[t] = bxa[t] * cya[t] - cxa[t] * bya[t]
    for i in range(at.shape[0]):
        px, py = at[i, 0], at[i, 1]
        top = -np.inf
        arg = 0
        w0 = w1 = w2 = 0.0
        for t in range(m):
            dx = px - ax[t]
            dy = py - ay[t]
            b1 = (dx * cya[t] - cxa[t] * dy) / det[t]
            b2 = (bxa[t] * dy - dx * bya[t]) / det[t]
            b0 = 1.0 - b1 - b2
            low = min(b0, min(b1, b2))
            if low > top or t == 0:
                top = low
                arg = t
                w0, w1, w2 = b0, b1, b2
                if low > INSIDE:
                    break
        best[i] = arg
        pw[i, 0] = w0
        pw[i, 1] = w1
        pw[i, 2] = w2
        c = 0.0
        for j in range(3):
            u = new[arg, j]
            pv[i, j] = u
            cols[i, j] = col[u]
            if col[u] < 0:
                c += pw[i, j] * values[u]
        rhs[i] = target[i] - c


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
