"""Point location in a 2D triangulation by a uniform grid of triangles (numba).

:func:`find_triangles` gives the triangle containing each query point, -1 outside: what
matplotlib's ``TrapezoidMapTriFinder`` gives (which :mod:`leafsurf.fitting.interpolate` uses),
but built and queried in one pass over a grid: 0.3 s instead of 22 s for a million points in
a 74,000-triangle fit (measured). A point on an edge two triangles share may be given either
of them (the trapezoid map also picks one); both give it the same height on a continuous
surface.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["find_triangles"]


@numba.njit(cache=True)
def _bin(vxy, tri, lo, h, nx, ny):
    m = tri.shape[0]
    rng = np.empty((m, 4), np.int64)
    count = np.zeros(nx * ny + 1, np.int64)
    for t in range(m):
        for a in range(2):
            x0 = min(vxy[tri[t, 0], a], vxy[tri[t, 1], a], vxy[tri[t, 2], a])
            x1 = max(vxy[tri[t, 0], a], vxy[tri[t, 1], a], vxy[tri[t, 2], a])
            n = nx if a == 0 else ny
            rng[t, 2 * a] = min(max(int(np.floor((x0 - lo[a]) / h)), 0), n - 1)
            rng[t, 2 * a + 1] = min(max(int(np.floor((x1 - lo[a]) / h)), 0), n - 1)
        for i in range(rng[t, 0], rng[t, 1] + 1):
            for j in range(rng[t, 2], rng[t, 3] + 1):
                count[i * ny + j + 1] += 1
    for c in range(nx * ny):
        count[c + 1] += count[c]
    items = np.empty(count[nx * ny], np.int64)
    fill = count[:nx * ny].copy()
    for t in range(m):
        for i in range(rng[t, 0], rng[t, 1] + 1):
            for j in range(rng[t, 2], rng[t, 3] + 1):
                c = i * ny + j
                items[fill[c]] = t
                fill[c] += 1
    return count, items


@numba.njit(parallel=True, cache=True)
def _find(px, py, vxy, tri, lo, h, nx, ny, start, items):
    n = px.shape[0]
    out = np.full(n, -1, np.int64)
    for q in numba.prange(n):
        x = px[q]
        y = py[q]
        i = int(np.floor((x - lo[0]) / h))
        j = int(np.floor((y - lo[1]) / h))
        if i < 0 or j < 0 or i >= nx or j >= ny:
            # (beyond the grid only on its closing edge, by rounding: clamp)
            if i == nx:
                i = nx - 1
            if j == ny:
                j = ny - 1
            if i < 0 or j < 0 or i >= nx or j >= ny:
                continue
        c = i * ny + j
        for s in range(start[c], start[c + 1]):
            t = items[s]
            ax, ay = vxy[tri[t, 0], 0], vxy[tri[t, 0], 1]
            bx, by = vxy[tri[t, 1], 0], vxy[tri[t, 1], 1]
            cx, cy = vxy[tri[t, 2], 0], vxy[tri[t, 2], 1]
            if ((bx - ax) * (y - ay) - (by - ay) * (x - ax) >= 0.0
                    and (cx - bx) * (y - by) - (cy - by) * (x - bx) >= 0.0
                    and (ax - cx) * (y - cy) - (ay - cy) * (x - cx) >= 0.0):
                out[q] = t
                break
    return out


def find_triangles(vertices_xy: np.ndarray, triangles: np.ndarray, x: np.ndarray,
                   y: np.ndarray) -> np.ndarray:
    """Index of the triangle containing each point (x, y), -1 outside.

    Parameters
    ----------
    vertices_xy : (v, 2) float
        Triangulation vertices, fitting frame.
    triangles : (m, 3) int
        Triangles of non-zero area that do not overlap, indices into ``vertices_xy``; m >= 1.
    x, y : (n,) float
        Query points, same frame (NaN gives -1).

    Returns
    -------
    (n,) int64
    """
    vxy = np.ascontiguousarray(vertices_xy, dtype=np.float64)
    tri = np.ascontiguousarray(triangles, dtype=np.int64)
    px = np.ascontiguousarray(x, dtype=np.float64).ravel()
    py = np.ascontiguousarray(y, dtype=np.float64).ravel()
    corners = vxy[tri]
    cross = ((corners[:, 1, 0] - corners[:, 0, 0]) * (corners[:, 2, 1] - corners[:, 0, 1])
             - (corners[:, 1, 1] - corners[:, 0, 1]) * (corners[:, 2, 0] - corners[:, 0, 0]))
    if np.any(cross < 0):                       # (clockwise ones turned, same index)
        tri = np.where((cross < 0)[:, None], tri[:, [0, 2, 1]], tri)
    lo = corners.min(axis=(0, 1))
    ext = corners.max(axis=(0, 1)) - lo
    # about one triangle's box a cell, at most 4 cells per triangle in all
    area = max(float(ext[0] * ext[1]), 1e-300)
    h = max(np.sqrt(area / len(tri)), float(ext.max()) / 4096.0, 1e-300)
    nx = max(int(np.ceil(ext[0] / h)), 1)
    ny = max(int(np.ceil(ext[1] / h)), 1)
    start, items = _bin(vxy, tri, lo, h, nx, ny)
    ok = np.isfinite(px) & np.isfinite(py)
    out = np.full(len(px), -1, np.int64)
    if ok.all():
        return _find(px, py, vxy, tri, lo, h, nx, ny, start, items)
    out[ok] = _find(px[ok], py[ok], vxy, tri, lo, h, nx, ny, start, items)
    return out
