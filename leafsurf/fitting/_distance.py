"""Exact point-to-mesh distances in 3D, by a uniform grid of triangles and a numba kernel.

:func:`mesh_distances` gives each query point's Euclidean distance to the nearest point of a
triangle mesh: the same quantity as trimesh's ``trimesh.proximity.closest_point`` (which
searches an r-tree of triangle boxes), measured to rounding on the shared scans and on
synthetic clouds (``tests/test_distance.py``), about 20x faster on a 100,000-point leaf.

The triangles are binned into a uniform 3D grid by their bounding boxes. A query visits the
grid cells in shells of growing Chebyshev radius around its own cell, tests every triangle
listed there exactly (Ericson's closest point on a triangle), skipping cells no nearer than
the best distance so far, and stops once that distance is no more than the distance to the
first shell not yet visited: every triangle outside the visited block lies beyond it, so the answer is exact whatever the mesh
(a height field, a midrib frame's curved sheet, a subdivided CUB surface).

Units and frame: whatever the inputs share (the fit's scan coordinates and units).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["mesh_distances"]

#: most grid cells the triangle grid may have (its cell-start array takes 8 bytes a cell)
_MAX_CELLS = 4_000_000


@numba.njit(cache=True, error_model="numpy")
def _point_triangle_d2(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Squared distance from point p to triangle abc (Ericson, Real-Time Collision Detection
    5.1.5: the Voronoi region of p among the vertices, edges and face); a triangle of zero
    area is the union of its edges."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    nx = aby * acz - abz * acy
    ny = abz * acx - abx * acz
    nz = abx * acy - aby * acx
    if nx * nx + ny * ny + nz * nz == 0.0:
        return min(_segment_d2(px, py, pz, ax, ay, az, bx, by, bz),
                   _segment_d2(px, py, pz, bx, by, bz, cx, cy, cz),
                   _segment_d2(px, py, pz, cx, cy, cz, ax, ay, az))
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = ax, ay, az
    else:
        bpx, bpy, bpz = px - bx, py - by, pz - bz
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = bx, by, bz
        else:
            vc = d1 * d4 - d3 * d2
            if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
                v = d1 / (d1 - d3)
                qx, qy, qz = ax + v * abx, ay + v * aby, az + v * abz
            else:
                cpx, cpy, cpz = px - cx, py - cy, pz - cz
                d5 = abx * cpx + aby * cpy + abz * cpz
                d6 = acx * cpx + acy * cpy + acz * cpz
                if d6 >= 0.0 and d5 <= d6:
                    qx, qy, qz = cx, cy, cz
                else:
                    vb = d5 * d2 - d1 * d6
                    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
                        w = d2 / (d2 - d6)
                        qx, qy, qz = ax + w * acx, ay + w * acy, az + w * acz
                    else:
                        va = d3 * d6 - d5 * d4
                        if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
                            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
                            qx = bx + w * (cx - bx)
                            qy = by + w * (cy - by)
                            qz = bz + w * (cz - bz)
                        else:
                            den = va + vb + vc
                            v = vb / den
                            w = vc / den
                            qx = ax + abx * v + acx * w
                            qy = ay + aby * v + acy * w
                            qz = az + abz * v + acz * w
    dx, dy, dz = px - qx, py - qy, pz - qz
    return dx * dx + dy * dy + dz * dz


@numba.njit(cache=True)
def _segment_d2(px, py, pz, ax, ay, az, bx, by, bz):
    """Squared distance from point p to segment ab."""
    ux, uy, uz = bx - ax, by - ay, bz - az
    den = ux * ux + uy * uy + uz * uz
    t = 0.0
    if den > 0.0:
        t = ((px - ax) * ux + (py - ay) * uy + (pz - az) * uz) / den
        t = min(max(t, 0.0), 1.0)
    dx, dy, dz = px - ax - t * ux, py - ay - t * uy, pz - az - t * uz
    return dx * dx + dy * dy + dz * dz


@numba.njit(cache=True)
def _bin_triangles(v, f, lo, h, nc):
    """CSR lists of the triangles whose bounding box meets each grid cell: (start, items)."""
    m = f.shape[0]
    ncell = nc[0] * nc[1] * nc[2]
    rng = np.empty((m, 6), np.int64)
    count = np.zeros(ncell + 1, np.int64)
    for t in range(m):
        for a in range(3):
            x0 = min(v[f[t, 0], a], v[f[t, 1], a], v[f[t, 2], a])
            x1 = max(v[f[t, 0], a], v[f[t, 1], a], v[f[t, 2], a])
            i0 = min(max(int(np.floor((x0 - lo[a]) / h)), 0), nc[a] - 1)
            i1 = min(max(int(np.floor((x1 - lo[a]) / h)), 0), nc[a] - 1)
            rng[t, 2 * a] = i0
            rng[t, 2 * a + 1] = i1
        for i in range(rng[t, 0], rng[t, 1] + 1):
            for j in range(rng[t, 2], rng[t, 3] + 1):
                for k in range(rng[t, 4], rng[t, 5] + 1):
                    count[(i * nc[1] + j) * nc[2] + k + 1] += 1
    for c in range(ncell):
        count[c + 1] += count[c]
    items = np.empty(count[ncell], np.int64)
    fill = count[:ncell].copy()
    for t in range(m):
        for i in range(rng[t, 0], rng[t, 1] + 1):
            for j in range(rng[t, 2], rng[t, 3] + 1):
                for k in range(rng[t, 4], rng[t, 5] + 1):
                    c = (i * nc[1] + j) * nc[2] + k
                    items[fill[c]] = t
                    fill[c] += 1
    return count, items


@numba.njit(cache=True)
def _shell_bound(p, c, r, lo, h, nc):
    """Least distance from point p (in, or clamped to, cell c) to any grid cell outside the
    block of Chebyshev radius r around c; inf when the block covers the whole grid."""
    best = np.inf
    for a in range(3):
        if c[a] - r > 0:
            best = min(best, p[a] - (lo[a] + (c[a] - r) * h))
        if c[a] + r < nc[a] - 1:
            best = min(best, (lo[a] + (c[a] + r + 1) * h) - p[a])
    return best


@numba.njit(cache=True)
def _cell_d2(p, i, j, k, lo, h):
    """Squared distance from point p to the box of grid cell (i, j, k). A triangle's point
    nearest to p lies in a cell the triangle is listed in, so a cell no nearer than the best
    distance found cannot hold a nearer triangle point."""
    d2 = 0.0
    idx = (i, j, k)
    for a in range(3):
        x0 = lo[a] + idx[a] * h
        if p[a] < x0:
            d2 += (x0 - p[a]) ** 2
        elif p[a] > x0 + h:
            d2 += (p[a] - x0 - h) ** 2
    return d2


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _distances(pts, v, f, lo, h, nc, start, items, order):
    """Distance of each ``pts[q]`` to the mesh, the points visited in ``order`` (neighbours
    one after another: the triangles they test stay in cache)."""
    n = pts.shape[0]
    out = np.empty(n)
    block = 1024
    for blk in numba.prange((n + block - 1) // block):
        c = np.empty(3, np.int64)
        for qi in range(blk * block, min(n, (blk + 1) * block)):
            q = order[qi]
            out[q] = _distance_one(pts[q], v, f, lo, h, nc, start, items, c)
    return out


@numba.njit(cache=True, error_model="numpy")
def _distance_one(p, v, f, lo, h, nc, start, items, c):
    """Distance of point ``p`` to the mesh (``c``: a work array of 3 ints)."""
    for a in range(3):
        c[a] = min(max(int(np.floor((p[a] - lo[a]) / h)), 0), nc[a] - 1)
    best = np.inf
    r = 0
    while True:
        for i in range(max(c[0] - r, 0), min(c[0] + r, nc[0] - 1) + 1):
            ei = abs(i - c[0]) == r
            for j in range(max(c[1] - r, 0), min(c[1] + r, nc[1] - 1) + 1):
                eij = ei or abs(j - c[1]) == r
                for k in range(max(c[2] - r, 0), min(c[2] + r, nc[2] - 1) + 1):
                    if not (eij or abs(k - c[2]) == r):
                        continue            # inside the shell: visited before
                    if _cell_d2(p, i, j, k, lo, h) >= best:
                        continue            # no triangle's nearest part lies in it
                    cell = (i * nc[1] + j) * nc[2] + k
                    for s in range(start[cell], start[cell + 1]):
                        t = items[s]
                        a, b, cc = f[t, 0], f[t, 1], f[t, 2]
                        d2 = _point_triangle_d2(p[0], p[1], p[2],
                                                v[a, 0], v[a, 1], v[a, 2],
                                                v[b, 0], v[b, 1], v[b, 2],
                                                v[cc, 0], v[cc, 1], v[cc, 2])
                        if d2 < best:
                            best = d2
        bound = _shell_bound(p, c, r, lo, h, nc)
        if bound == np.inf or (bound > 0.0 and best <= bound * bound):
            break
        r += 1
    return np.sqrt(best)


def _grid(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Origin, cell size and cell counts of the triangle grid: cells about the size of a
    triangle's bounding box, at most :data:`_MAX_CELLS` of them."""
    corners = v[f]                              # (m, 3, 3): only the vertices in use
    lo = corners.min(axis=(0, 1))
    ext = np.maximum(corners.max(axis=(0, 1)) - lo, 0.0)
    box = float(np.mean(corners.max(axis=1) - corners.min(axis=1), axis=0).max())
    span = float(ext.max())
    h = max(box, span * 1e-9, 1e-300)
    vol = float(np.prod(np.maximum(ext, h)))
    h = max(h, (vol / _MAX_CELLS) ** (1.0 / 3.0))
    nc = np.maximum(np.ceil(ext / h).astype(np.int64), 1)
    while int(np.prod(nc)) > _MAX_CELLS:        # (rounding up of each axis)
        h *= 1.1
        nc = np.maximum(np.ceil(ext / h).astype(np.int64), 1)
    return lo, h, nc


def mesh_distances(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, *,
                   order: np.ndarray | None = None) -> np.ndarray:
    """Distance from each point to the nearest point of a triangle mesh.

    Parameters
    ----------
    vertices : (v, 3) float
        Mesh vertices (any frame and units, the points' own).
    faces : (m, 3) int
        Triangles, indices into ``vertices`` (orientation does not matter); m >= 1.
    points : (n, 3) float
        Query points.
    order : (n,) int, optional
        A permutation of the points to visit them in, neighbours one after another (only
        the speed depends on it); default :func:`leafsurf.scans._knn.coherent_order`.

    Returns
    -------
    (n,) float
        Euclidean distances, same units; exact up to rounding (the grid only decides which
        triangles are tested).
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    p = np.ascontiguousarray(points, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ValueError(f"mesh: vertices must be (v, 3) and faces (m >= 1, 3), got "
                         f"{v.shape} and {f.shape}")
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points: must be (n, 3), got {p.shape}")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError(f"faces: indices must be in [0, {len(v)}), got {f.min()}..{f.max()}")
    if not (np.isfinite(v).all() and np.isfinite(p).all()):
        raise ValueError("mesh_distances: vertices and points must be finite")
    if len(p) == 0:
        return np.empty(0)
    lo, h, nc = _grid(v, f)
    start, items = _bin_triangles(v, f, lo, h, nc)
    from ..scans._knn import coherent_order

    if order is None:
        order = coherent_order(p) if len(p) > 1 else np.arange(len(p))
    order = np.asarray(order, dtype=np.int64)
    if order.shape != (len(p),) or (len(p) and (
            order.min() < 0 or order.max() >= len(p)
            or not np.all(np.bincount(order, minlength=len(p)) == 1))):
        raise ValueError(f"order: must be a permutation of the {len(p)} points, got shape "
                         f"{order.shape}")
    return _distances(p, v, f, lo, h, nc, start, items, order)
