"""Numba kernel of :mod:`leafsurf.canopy.light`'s z-buffer engine: first hits of parallel rays."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def first_hits(tu, tv, td, su, sv, u0, v0, hu, hv):  # pragma: no cover - compiled
    """Index of the nearest triangle containing each ray sample, or -1.

    Parameters
    ----------
    tu, tv : (m, 3) float
        Triangle corners projected on the grid plane's axes (absolute coordinates).
    td : (m, 3) float
        Corner depths along the ray direction (smaller = hit first).
    su, sv : (nu, nv) float
        Ray samples on the plane; sample (i, j) lies in cell (i, j) of the grid with origin
        (u0, v0) and cell size (hu, hv) (cell centres, or jittered within the cell).

    Returns
    -------
    (nu, nv) int64
    """
    nu, nv = su.shape
    hit = np.full((nu, nv), -1, dtype=np.int64)
    depth = np.full((nu, nv), np.inf)
    for t in range(tu.shape[0]):
        ax, ay, bx, by, cx, cy = tu[t, 0], tv[t, 0], tu[t, 1], tv[t, 1], tu[t, 2], tv[t, 2]
        det = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
        if det == 0.0:
            continue                                  # seen edge-on: intercepts nothing
        i0 = max(int(np.floor((min(ax, bx, cx) - u0) / hu)), 0)
        i1 = min(int(np.floor((max(ax, bx, cx) - u0) / hu)), nu - 1)
        j0 = max(int(np.floor((min(ay, by, cy) - v0) / hv)), 0)
        j1 = min(int(np.floor((max(ay, by, cy) - v0) / hv)), nv - 1)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                px, py = su[i, j], sv[i, j]
                w1 = ((px - ax) * (cy - ay) - (cx - ax) * (py - ay)) / det
                w2 = ((bx - ax) * (py - ay) - (px - ax) * (by - ay)) / det
                w0 = 1.0 - w1 - w2
                if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                    continue
                z = w0 * td[t, 0] + w1 * td[t, 1] + w2 * td[t, 2]
                if z < depth[i, j]:
                    depth[i, j] = z
                    hit[i, j] = t
    return hit
