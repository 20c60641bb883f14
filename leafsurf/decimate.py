"""Removing the vertices a LIN surface does not need: the decimation pass of the compact fit.

The greedy reduction (:mod:`leafsurf.reduce`) inserts points until the *interpolating*
surface is within the accuracy; the compact fit (:func:`leafsurf.fit.fit_leaf`) keeps the
shortest prefix of that order whose *approximating* surface (vertex values from a linear
program) is within it. Once the values may move inside the band, some vertices of the prefix
are no longer needed. :func:`decimate_lin` visits the removable vertices, least important
first (the reverse of the greedy's order), and removes each one whose removal keeps every
error within the threshold. Refinement followed by decimation is the hybrid that Garland &
Heckbert (1995, section 6) describe; here the decimation checks the band exactly.

One removal: the vertex's star (its triangles) is re-triangulated (Delaunay inside the star
polygon, under the metric if one is given), the points of the star are located in the new
triangles, and the values of the star polygon's vertices and of their neighbours are
re-chosen by a small minimax linear program over the points whose value depends on them
(only those that can bind: :func:`leafsurf.approximate.binding_points`), all other values
fixed (a global program per trial would cost a scan-sized solve each). The
removal is kept if that minimax error is within the threshold. Every kept step leaves the
whole surface within the threshold, so the result is; the outline's vertices are never
removed (the domain does not change).

Frames and units: the fitting frame (x, y) and the heights' units, as in
:mod:`leafsurf.approximate`.
"""

from __future__ import annotations

import numpy as np

from ._validate import check_array

__all__ = ["decimate_lin"]

#: the local linear programs ask for errors within (1 - this) x the threshold (the solver's
#: feasibility tolerance; as in the band fit)
_LP_MARGIN = 1e-4


def _barycentric(p: np.ndarray, tri_xy: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (..., 3) of points p (..., 2) in triangles tri_xy (..., 3, 2)
    (broadcast against each other)."""
    a, b, c = tri_xy[..., 0, :], tri_xy[..., 1, :], tri_xy[..., 2, :]
    det = (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) \
        - (c[..., 0] - a[..., 0]) * (b[..., 1] - a[..., 1])
    x = p[..., 0] - a[..., 0]
    y = p[..., 1] - a[..., 1]
    b1 = (x * (c[..., 1] - a[..., 1]) - (c[..., 0] - a[..., 0]) * y) / det
    b2 = ((b[..., 0] - a[..., 0]) * y - x * (b[..., 1] - a[..., 1])) / det
    return np.stack([1.0 - b1 - b2, b1, b2], axis=-1)


def _link(v: int, star: list[int], tris) -> list[int] | None:
    """The star polygon of vertex v (counter-clockwise), or None if v is on the outline."""
    nxt = {}
    for t in star:
        a, b, c = (int(i) for i in tris[t])
        if v == a:
            nxt[b] = c
        elif v == b:
            nxt[c] = a
        else:
            nxt[a] = b
    start = next(iter(nxt))
    ring = [start]
    while True:
        w = nxt.get(ring[-1])
        if w is None:
            return None                                  # open: v is on the outline
        if w == start:
            break
        ring.append(w)
        if len(ring) > len(nxt):
            return None
    return ring if len(ring) == len(star) else None


def _retriangulate(link: list[int], vxy: np.ndarray, metric) -> np.ndarray | None:
    """Triangles (into vertex ids) of the star polygon ``link``, or None if they are not all
    positively oriented in the global coordinates."""
    from .triangulation import triangulate

    ids = np.asarray(link, np.int64)
    if len(ids) == 3:
        new = ids[None, :]
    else:
        tri = triangulate(vxy[ids], np.arange(len(ids)),
                          metric=None if metric is None else metric[ids])
        new = ids[tri.triangles]
    p = vxy[new]
    area = ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
            - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))
    return new if np.all(area > 0) else None


def _minimax(target: np.ndarray, A: np.ndarray, c: np.ndarray, threshold: float):
    """Values x minimising max |target - (A x + c)|, if that is within the threshold."""
    from .approximate import minimax_values

    mm = minimax_values(A, target - c)
    if mm is None or mm[1] > threshold * (1 - _LP_MARGIN):
        return None
    return mm[0]


def decimate_lin(xy, target, vertices_xy, values, triangles, *, threshold: float,
                 order=None, metric=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Remove the vertices a LIN surface within ``threshold`` of ``target`` does not need.

    Parameters
    ----------
    xy : (n, 2) float
        Data points, fitting frame.
    target : (n,) float
        Heights the surface must stay within ``threshold`` of (the denoised surface).
    vertices_xy : (v, 2) float
        Vertex positions.
    values : (v,) float
        Vertex values with every error within ``threshold`` (for example the band fit's).
    triangles : (m, 3) int
        Counter-clockwise triangles into the vertices. Points outside their domain are
        measured at their projection onto its outline (as everywhere in leafsurf).
    threshold : float
        The accuracy, z units.
    order : (v,) int, optional
        Vertices in the order to try them (default: last to first). Vertices on the outline
        are never removed.
    metric : (v, 3) float, optional
        Per-vertex metric tensors for the re-triangulation
        (:func:`leafsurf.triangulation.lin_metric`).

    Returns
    -------
    keep : (v,) bool
        The vertices kept.
    triangles : (m', 3) int
        The new triangles, into the original vertex ids.
    values : (v,) float
        Vertex values (within ``threshold`` everywhere; those of removed vertices unused).

    Raises
    ------
    ValueError
        The given values are not within ``threshold`` (the pass keeps that property, it
        cannot create it).
    """
    from .approximate import binding_points, locate_points

    xy = check_array(xy, "xy", (None, 2))
    target = check_array(target, "target", (len(xy),))
    vxy = check_array(vertices_xy, "vertices_xy", (None, 2))
    values = check_array(values, "values", (len(vxy),)).copy()
    tris = np.array(triangles, dtype=np.int64).reshape(-1, 3)
    if metric is not None:
        metric = check_array(metric, "metric", (len(vxy), 3))
    ti, at, _ = locate_points(xy, vxy, tris, outside="project")
    bary = _barycentric(at, vxy[tris[ti]])
    # per point: its triangle and the three (vertex, weight) of its value
    pv = tris[ti].copy()
    pw = bary
    err = np.abs(target - np.sum(pw * values[pv], axis=1))
    if err.max(initial=0.0) > threshold * (1 + 1e-9):
        raise ValueError(f"values: errors up to {err.max():.6g} exceed the threshold "
                         f"{threshold:.6g}")
    alive_t = [True] * len(tris)
    tri_list = [tuple(int(i) for i in t) for t in tris]
    vt: list[set[int]] = [set() for _ in range(len(vxy))]
    for t, (a, b, c) in enumerate(tri_list):
        vt[a].add(t), vt[b].add(t), vt[c].add(t)
    pts_of_tri: list[set[int]] = [set() for _ in range(len(tris))]
    for p, t in enumerate(ti.tolist()):
        pts_of_tri[t].add(p)
    bind: dict[int, np.ndarray] = {}          # triangle -> its points that can bind

    def binding_of(t: int) -> np.ndarray:
        if t not in bind:
            p = np.fromiter(sorted(pts_of_tri[t]), np.int64)
            bind[t] = p[binding_points(np.zeros(len(p), np.int64), at[p], target[p])]
        return bind[t]

    keep = np.ones(len(vxy), bool)
    order = np.arange(len(vxy))[::-1] if order is None else np.asarray(order, np.int64)
    for v in order:
        v = int(v)
        star = sorted(vt[v])
        if not star:
            continue
        link = _link(v, star, tri_list)
        if link is None:
            continue
        new = _retriangulate(link, vxy, metric)
        if new is None:
            continue
        # the star's points, located in the new triangles
        cav = np.fromiter(sorted(set().union(*(pts_of_tri[t] for t in star))), np.int64)
        if len(cav):
            b = _barycentric(at[cav][:, None, :], vxy[new][None])
            best = np.argmax(b.min(axis=2), axis=1)
            cav_w = b[np.arange(len(cav)), best]
            cav_v = new[best]
            # only the points that can bind the new triangles' maximum error enter the program
            cav_bind = binding_points(best, at[cav], target[cav])
        else:
            cav_bind = np.zeros(0, np.int64)
        # the free values: the link's vertices and their neighbours (measured: 2-5 % fewer
        # vertices than freeing the link's alone), and the points whose value depends on them
        free = set(link)
        for u in link:
            for t in vt[u]:
                free.update(tri_list[t])
        free.discard(v)
        lk = np.asarray(sorted(free), np.int64)
        region = set()
        for u in lk.tolist():
            region |= vt[u]
        region -= set(star)
        dep = [binding_of(t) for t in sorted(region)]
        dep = np.concatenate(dep) if dep else np.zeros(0, np.int64)
        rows_v = np.vstack([pv[dep], cav_v[cav_bind]]) if len(cav) else pv[dep]
        rows_w = np.vstack([pw[dep], cav_w[cav_bind]]) if len(cav) else pw[dep]
        rows_p = np.concatenate([dep, cav[cav_bind]])
        if len(rows_p) == 0:
            continue
        col = {int(u): j for j, u in enumerate(lk)}
        A = np.zeros((len(rows_p), len(lk)))
        c = np.zeros(len(rows_p))
        for j in range(3):
            vj = rows_v[:, j]
            is_link = np.isin(vj, lk)
            idx = np.flatnonzero(is_link)
            np.add.at(A, (idx, [col[int(u)] for u in vj[idx]]), rows_w[idx, j])
            c[~is_link] += rows_w[~is_link, j] * values[vj[~is_link]]
        x = _minimax(target[rows_p], A, c, threshold)
        if x is None:
            continue
        # accept: v goes, its star is replaced by the new triangles
        keep[v] = False
        values[lk] = x
        for t in star:
            alive_t[t] = False
            for u in tri_list[t]:
                vt[u].discard(t)
        first = len(tri_list)
        for k, (a, b, cc) in enumerate(new.tolist()):
            tri_list.append((a, b, cc))
            alive_t.append(True)
            pts_of_tri.append(set())
            for u in (a, b, cc):
                vt[u].add(first + k)
        if len(cav):
            pv[cav] = cav_v
            pw[cav] = cav_w
            for p, t in zip(cav.tolist(), (first + best).tolist()):
                pts_of_tri[t].add(p)
        for t in star:
            pts_of_tri[t] = set()
            bind.pop(t, None)
    out = np.asarray([t for t, ok in zip(tri_list, alive_t) if ok], np.int64).reshape(-1, 3)
    return keep, out, values

