"""Removing the vertices a LIN surface does not need: the decimation pass of the compact fit.

The greedy reduction (:mod:`leafsurf.fitting.reduce`) inserts points until the *interpolating*
surface is within the accuracy; the compact fit (:func:`leafsurf.fitting.fit.fit_leaf`) keeps the
shortest prefix of that order whose *approximating* surface (vertex values from a linear
program) is within it. Once the values may move inside the band, some vertices of the prefix
are no longer needed. :func:`decimate_lin` visits the removable vertices, least important
first (the reverse of the greedy's order), and removes each one whose removal keeps every
error within the threshold. Refinement followed by decimation is the hybrid that Garland &
Heckbert (1995, section 6) describe; here the decimation checks the band exactly.

One removal: the vertex's star (its triangles) is re-triangulated, the points of the star
are located in the new triangles, and the values of the star polygon's vertices and of their
neighbours are re-chosen by a small minimax linear program over the points whose value
depends on them, all other values fixed (a global program per trial would cost a scan-sized
solve each). The removal is kept if that minimax error is within the threshold: refused when
the exact solver's certified lower bound, over the star's points and the neighbours' that can
bind (:func:`leafsurf.fitting.approximate.binding_points`), exceeds it (by constraint
generation, :func:`leafsurf.fitting._chebyshev.chebyshev_rows`: a star of a 10^6-point scan
holds 10^4-10^5 points, of which a few dozen enter the solves), otherwise decided by HiGHS
over the points that can bind, whose values are kept. The re-triangulations tried,
until one is within it: Delaunay inside the star polygon (under the metric if one is given),
then the fans an edge collapse onto each of its vertices would leave, then other
triangulations of the polygon, up to :data:`STAR_TRIANGULATIONS` in all, the others only if
their smallest angle is at least :data:`ANGLE_GUARD` times the star's. Every kept step
leaves the whole surface within the threshold, so the result is; the outline's vertices are
never removed (the domain does not change).

Frames and units: the fitting frame (x, y) and the heights' units, as in
:mod:`leafsurf.fitting.approximate`.
"""

from __future__ import annotations

import itertools

import numpy as np

from .._validate import check_array
from .approximate import LP_MARGIN as _LP_MARGIN

__all__ = ["decimate_lin"]

#: triangulations of a star polygon tried per removal: Delaunay (under the metric) first,
#: then the edge-collapse fans, then others, up to this many
STAR_TRIANGULATIONS = 12
#: a triangulation other than Delaunay is tried only if its smallest angle is at least this
#: fraction of the smallest angle of the star it replaces, so that the mesh stays fit for
#: bending and rendering. Measured on the eight shared scans (LIN at 1 %, the fit's points
#: summed over them): Delaunay alone 1059, 12 tries with this guard at 0.5 964, at 0.75 991,
#: without it 947 (but then the 5 % soybean template's area changed by 0.68 % when bent
#: 180 degrees, against 0.13 % before); 20 or 30 tries add < 1 % (measured without the guard).
ANGLE_GUARD = 0.5


def _cross(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Twice the signed area of triangles (a, b, c) (..., 2 each, broadcast), > 0
    counter-clockwise."""
    return ((b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1])
            - (c[..., 0] - a[..., 0]) * (b[..., 1] - a[..., 1]))


def _twice_areas(p: np.ndarray) -> np.ndarray:
    """Twice the signed areas of triangles p (..., 3, 2), > 0 counter-clockwise."""
    return _cross(p[..., 0, :], p[..., 1, :], p[..., 2, :])


def _barycentric(p: np.ndarray, tri_xy: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (..., 3) of points p (..., 2) in triangles tri_xy (..., 3, 2)
    (broadcast against each other)."""
    a, b, c = tri_xy[..., 0, :], tri_xy[..., 1, :], tri_xy[..., 2, :]
    det = _twice_areas(tri_xy)
    b1 = _cross(a, p, c) / det
    b2 = _cross(a, b, p) / det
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
    return new if np.all(_twice_areas(vxy[new]) > 0) else None


def _exact_refuses(cols: np.ndarray, weights: np.ndarray, rhs: np.ndarray, k: int,
                   group: np.ndarray, x0: np.ndarray, threshold: float) -> bool:
    """The exact solver's answer to "does ``min_x max |rhs - W x|`` exceed the threshold?"
    (``W``: ``weights`` at the columns ``cols``, see
    :func:`leafsurf.fitting._chebyshev.chebyshev_rows`): True only when its certified lower
    bound does. HiGHS, whose answer is feasible, hence no better than the optimum, would
    refuse every removal refused here: the same decision, in a millisecond or less instead of
    HiGHS's set-up and solve. False (ask HiGHS) otherwise, and when the solver does not finish.

    The rows are the star's points (all of them) and the neighbours' binding ones; the
    solver works on those that bind, by constraint generation from each triangle's (``group``)
    extreme rows at the current values ``x0``: at 10^6 points a star holds 10^4-10^5 points,
    of which a few dozen enter."""
    from ._chebyshev import chebyshev_rows

    if not k:
        return False
    limit = threshold * (1 - _LP_MARGIN)
    got = chebyshev_rows(cols, weights, rhs, k, group=group, x0=x0, refuse_above=limit,
                         accept_below=limit)
    return got is not None and got[2] > limit


def _minimax(target: np.ndarray, A: np.ndarray, c: np.ndarray, threshold: float):
    """Values x minimising max |target - (A x + c)| (HiGHS,
    :func:`leafsurf.fitting.approximate.minimax_values`), if that is within the threshold."""
    from .approximate import minimax_values

    limit = threshold * (1 - _LP_MARGIN)
    mm = minimax_values(A, target - c)
    if mm is None or mm[1] > limit:
        return None
    return mm[0]


def _rows(rows_v: np.ndarray, rows_w: np.ndarray, col: np.ndarray,
          values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The local program's rows: each point's value ``A x + c`` in the free values ``x``
    (vertex ``u`` free in column ``col[u] >= 0``; ``col`` -1 for the other vertices, whose
    values are fixed)."""
    A = np.zeros((len(rows_v), int(col.max(initial=-1)) + 1))
    c = np.zeros(len(rows_v))
    for j in range(3):
        cj = col[rows_v[:, j]]
        is_free = cj >= 0
        idx = np.flatnonzero(is_free)
        np.add.at(A, (idx, cj[idx]), rows_w[idx, j])
        c[~is_free] += rows_w[~is_free, j] * values[rows_v[~is_free, j]]
    return A, c


def _polygon_triangulations(p: np.ndarray, limit: int):
    """Up to ``limit`` triangulations of the counter-clockwise simple polygon ``p`` (k, 2),
    each a (k - 2, 3) array of positions into ``p``, by the recursion on the triangle over
    the edge (0, k - 1); a triangle must be counter-clockwise and hold no other vertex."""
    k = len(p)
    # every triangle (i, m, j), i < m < j, at once: counter-clockwise, no other vertex in it
    # or on its edges
    tri = np.array([(i, m, j) for i in range(k) for m in range(i + 1, k)
                    for j in range(m + 1, k)], np.int64).reshape(-1, 3)
    a, b, c = (p[tri[:, n]][:, None, :] for n in range(3))
    o = p[None, :, :]
    inside = (_cross(a, b, o) >= 0) & (_cross(b, c, o) >= 0) & (_cross(c, a, o) >= 0)
    inside[np.arange(len(tri))[:, None], tri] = False        # (its own vertices)
    good = (_cross(a[:, 0], b[:, 0], c[:, 0]) > 0) & ~inside.any(axis=1)
    table = dict(zip(map(tuple, tri.tolist()), good.tolist()))

    def ok(i, m, j):
        return table[(i, m, j)]

    memo: dict[tuple[int, int], list] = {}

    def sub(i, j):                        # triangulations of the chain i..j closed by (j, i)
        if j - i < 2:
            return [[]]
        if (i, j) not in memo:
            out = []
            for m in range(i + 1, j):
                if not ok(i, m, j):
                    continue
                for left in sub(i, m):
                    for right in sub(m, j):
                        out.append(left + right + [(i, m, j)])
                        if len(out) >= limit:
                            break
                    if len(out) >= limit:
                        break
                if len(out) >= limit:
                    break
            memo[(i, j)] = out
        return memo[(i, j)]

    area = float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - p[:, 1] * np.roll(p[:, 0], -1)))
    for tris in sub(0, k - 1):          # (the areas adding up rules out overlaps)
        t = np.asarray(tris)
        if abs(_twice_areas(p[t]).sum() - area) <= 1e-9 * max(abs(area), 1e-300):
            yield t


def _fan(link: list[int], vxy: np.ndarray, u: int) -> np.ndarray | None:
    """The fan of the star polygon ``link`` from its ``u``-th vertex (the triangulation an
    edge collapse onto that vertex leaves), or None if it is not counter-clockwise.

    (In Python floats: a star has a handful of corners, and numpy's per-call cost was most
    of the time; the same operations as :func:`_twice_areas`, so the same signs.)"""
    ids = [int(i) for i in link[u:]] + [int(i) for i in link[:u]]
    p = vxy[ids].tolist()
    ax, ay = p[0]
    for (bx, by), (cx, cy) in zip(p[1:-1], p[2:]):
        if not (bx - ax) * (cy - ay) - (cx - ax) * (by - ay) > 0:
            return None
    return np.array([(ids[0], b, c) for b, c in zip(ids[1:-1], ids[2:])], np.int64)


def _star_triangulations(link: list[int], vxy: np.ndarray, metric, tries: int,
                         min_angle: float = 0.0):
    """Up to ``tries`` triangulations (m, 3) of the star polygon ``link`` to try: Delaunay
    (under the metric) first, then the fans of the edge collapses onto each link vertex,
    then others, these only if their smallest angle is at least ``min_angle`` (radians)."""
    ids = np.asarray(link, np.int64)
    delaunay = _retriangulate(link, vxy, metric)
    seen = set()
    if delaunay is not None:
        seen.add(frozenset(map(frozenset, delaunay.tolist())))
        yield delaunay
    if len(link) == 3:
        return
    others = itertools.chain((_fan(link, vxy, u) for u in range(len(link))),
                             (ids[t] for t in _polygon_triangulations(vxy[ids], 4 * tries)))
    for cand in others:
        if len(seen) >= tries:
            return
        if cand is None:
            continue
        key = frozenset(map(frozenset, cand.tolist()))
        if key in seen:
            continue
        seen.add(key)
        if _min_angle(vxy, cand) >= min_angle:
            yield cand


def _min_angle(vxy: np.ndarray, tris) -> float:
    """The smallest angle (radians) of the triangles ``tris`` (m, 3) of vertices ``vxy``."""
    p = vxy[np.asarray(tris, np.int64)]
    a = p[:, [1, 2, 0]] - p                        # at each corner, its two edges
    b = p[:, [2, 0, 1]] - p
    cos = np.sum(a * b, axis=2) / (np.hypot(a[..., 0], a[..., 1])
                                   * np.hypot(b[..., 0], b[..., 1]))
    return float(np.arccos(np.clip(cos, -1.0, 1.0)).min()) if len(p) else np.inf


def _hull_points(p: np.ndarray, at: np.ndarray, target: np.ndarray,
                 cache: dict[bytes, np.ndarray]) -> np.ndarray:
    """The points among ``p`` (sorted point ids, one triangle's) that can bind a plane's
    maximum error over them (:func:`leafsurf.fitting.approximate.binding_points` of that one
    triangle), looked up in ``cache`` by the point set first: the re-triangulations of a star
    tried one after the other share most of their triangles, and so their point sets."""
    from .approximate import binding_points

    key = p.tobytes()
    hit = cache.get(key)
    if hit is None:
        hit = p[binding_points(np.zeros(len(p), np.int64), at[p], target[p])]
        cache[key] = hit
    return hit


def _star_binding(best: np.ndarray, cav: np.ndarray, at: np.ndarray, target: np.ndarray,
                  cache: dict[bytes, np.ndarray]) -> np.ndarray:
    """``binding_points(best, at[cav], target[cav])``: positions into ``cav`` (sorted point ids)
    of the points that can bind the error of the new triangles (``best``: each point's), one
    triangle at a time through :func:`_hull_points` (the same points: per triangle the same
    rows in the same order, and the union sorted)."""
    order = np.argsort(best, kind="stable")
    starts = np.flatnonzero(np.r_[True, best[order][1:] != best[order][:-1]])
    out = [_hull_points(cav[order[a:b]], at, target, cache)
           for a, b in zip(starts, np.r_[starts[1:], len(order)])]
    return np.searchsorted(cav, np.unique(np.concatenate(out)))


def decimate_lin(xy, target, vertices_xy, values, triangles, *, threshold: float,
                 order=None, metric=None, tries: int | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
        (:func:`leafsurf.fitting.triangulation.lin_metric`).
    tries : int, optional
        Re-triangulations of a star tried per vertex (default :data:`STAR_TRIANGULATIONS`;
        1: Delaunay only).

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
    from .approximate import locate_points

    xy = check_array(xy, "xy", (None, 2))
    target = check_array(target, "target", (len(xy),))
    vxy = check_array(vertices_xy, "vertices_xy", (None, 2))
    values = check_array(values, "values", (len(vxy),)).copy()
    tris = np.array(triangles, dtype=np.int64).reshape(-1, 3)
    if metric is not None:
        metric = check_array(metric, "metric", (len(vxy), 3))
    from ._decimate_kernels import local_rows, star_locate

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
    # each triangle's points, sorted ids (arrays: a scan of 10^6 points has 10^4 a triangle)
    by_tri = np.argsort(ti, kind="stable")
    cuts = np.searchsorted(ti[by_tri], np.arange(len(tris) + 1))
    pts_of_tri: list[np.ndarray] = [by_tri[cuts[t]:cuts[t + 1]] for t in range(len(tris))]
    bind: dict[int, np.ndarray] = {}          # triangle -> its points that can bind
    hulls: dict[bytes, np.ndarray] = {}       # point set -> its points that can bind (per vertex)

    def binding_of(t: int) -> np.ndarray:
        if t not in bind:
            bind[t] = _hull_points(pts_of_tri[t], at, target, hulls)
        return bind[t]

    tries = STAR_TRIANGULATIONS if tries is None else int(tries)
    keep = np.ones(len(vxy), bool)
    order = np.arange(len(vxy))[::-1] if order is None else np.asarray(order, np.int64)
    for v in order:
        v = int(v)
        hulls.clear()                         # (the point sets of this vertex's stars only)
        star = sorted(vt[v])
        if not star:
            continue
        link = _link(v, star, tri_list)
        if link is None:
            continue
        cav = np.sort(np.concatenate([pts_of_tri[t] for t in star]))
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
        region = sorted(region)
        dep = [binding_of(t) for t in region]
        dep_group = np.repeat(np.arange(len(region)), [len(d) for d in dep])
        dep = np.concatenate(dep) if dep else np.zeros(0, np.int64)
        col = np.full(len(vxy), -1, np.int64)
        col[lk] = np.arange(len(lk))
        # the rows of the exact decision, (column, weight) x 3 a row and the fixed part moved
        # to the right-hand side, the neighbours' first, then the star's (rewritten for each
        # re-triangulation tried); the dense ones of HiGHS's program only when it is asked
        n_dep, n_cav = len(dep), len(cav)
        cols = np.empty((n_dep + n_cav, 3), np.int64)
        rhs = np.empty(n_dep + n_cav)
        weights = np.empty((n_dep + n_cav, 3))
        group = np.empty(n_dep + n_cav, np.int64)
        weights[:n_dep] = pw[dep]
        group[:n_dep] = dep_group
        local_rows(pv[dep], weights[:n_dep], col, values, target[dep], cols[:n_dep],
                   rhs[:n_dep])
        at_cav, target_cav = at[cav], target[cav]
        best = group[n_dep:]                       # (a view: the new triangle of each point)
        cav_w = weights[n_dep:]
        dense_dep = None
        x = None
        floor = _min_angle(vxy, [tri_list[t] for t in star]) * ANGLE_GUARD
        for new in _star_triangulations(link, vxy, metric, tries, floor):
            if n_dep + n_cav == 0:
                break
            # the star's points, located in the new triangles, and their rows
            cav_v = np.empty((n_cav, 3), np.int64)
            star_locate(at_cav, vxy, new, col, values, target_cav, best, cav_v, cav_w,
                        cols[n_dep:], rhs[n_dep:])
            # decided on all the star's points and the neighbours' binding ones, by the exact
            # solver on the rows that bind (constraint generation: the same decision), the
            # star's rows grouped by their new triangle
            group[n_dep:] += len(region)
            refused = _exact_refuses(cols, weights, rhs, len(lk), group, values[lk],
                                     threshold)
            group[n_dep:] -= len(region)
            if refused:
                continue
            if dense_dep is None:
                dense_dep = _rows(pv[dep], pw[dep], col, values)
            A_dep, c_dep = dense_dep
            if len(cav):
                # HiGHS's program, as before: only the points that can bind the new
                # triangles' maximum error enter (the same rows, the same values)
                cav_bind = _star_binding(best, cav, at, target, hulls)
                A_cav, c_cav = _rows(cav_v[cav_bind], cav_w[cav_bind], col, values)
                A = np.vstack([A_dep, A_cav])
                c = np.concatenate([c_dep, c_cav])
                rows_p = np.concatenate([dep, cav[cav_bind]])
            else:
                A, c, rows_p = A_dep, c_dep, dep
            x = _minimax(target[rows_p], A, c, threshold)
            if x is not None:
                break
        if x is None:
            continue
        # accept: v goes, its star is replaced by ``new`` (the loop's last: the one that
        # kept the band, with its points' cav_v, cav_w, best)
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
            pts_of_tri.append(cav[best == k] if len(cav) else np.zeros(0, np.int64))
            for u in (a, b, cc):
                vt[u].add(first + k)
        if len(cav):
            pv[cav] = cav_v
            pw[cav] = cav_w
            for k in range(len(new)):             # the new triangles' hulls, known already
                hit = hulls.get(pts_of_tri[first + k].tobytes())
                if hit is not None:
                    bind[first + k] = hit
        for t in star:
            pts_of_tri[t] = np.zeros(0, np.int64)
            bind.pop(t, None)
    out = np.asarray([t for t, ok in zip(tri_list, alive_t) if ok], np.int64).reshape(-1, 3)
    return keep, out, values

