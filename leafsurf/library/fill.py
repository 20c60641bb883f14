"""Gaps of the scan filled in a template: notches in the blade's margin and a ragged base.

A scan misses parts of a blade (occlusion, a photogrammetry hole reaching the margin, the
cut at the sheath): the fitted outline then has **notches** (concave bites of the margin) and
the placed leaf has holes there, although the leaf had none. A strap blade (a grass leaf:
:func:`is_strap`) has a margin that is locally convex at the scale of its width, and its base
(the ligule end) is as wide as the blade just above it. :func:`fill_gaps` restores both in
the template's (s, t) plane (units of the blade length):

* a notch is a stretch of the triangulation's boundary between two boundary vertices whose
  chord is at most ``mouth`` long and lies outside the blade; the largest such stretches
  (no two overlapping) are closed by their chords and triangulated from their own vertices,
  so the fill adds no vertex;
* a ragged or oblique base is squared: two corner vertices at the base station s0 (the
  lowest s of the blade) at the lateral extent of the blade over ``s0 .. s0 + base``, their
  heights and gradients from the nearest boundary vertex (h extended along its gradient,
  clamped to the heights of the ragged margin), the ragged margin's vertices projected
  along s onto the base line between a corner and the lowest vertex (heights kept: the
  squared base follows the blade's cross-section instead of bridging it), and the region
  between them and the blade triangulated.

The fill's triangles and vertices are appended (``report['first_triangle']``,
``report['first_vertex']``) and a template's relief is **linear** over those triangles, CUB
included (:attr:`leafsurf.library.template.LeafTemplate.surface`): the cubic with the data
vertices' gradients overshoots across a gap (the bundled maize leaf2's squared base rose
0.19 L over its midrib, between a base vertex whose fitted gradient is -15.6 along s and the
far margin), a linear triangle stays within its vertices' heights. Nothing else of the
relief changes: the fitted triangles are kept as they are.
"""

from __future__ import annotations

import numpy as np

from .._errors import LeafsurfError

__all__ = ["STRAP_BASE_WIDTH", "boundary_ring", "fill_gaps", "is_strap", "notches"]

#: a blade is a strap when its width at 5 % of its length is at least this fraction of its
#: largest width (the eight Ando dicot templates: at most 0.40; the maize blades: 0.71)
STRAP_BASE_WIDTH = 0.6
#: notch mouths up to this many blade widths are closed. The mouth runs between the relief's
#: boundary vertices, which lie up to a few point spacings beyond a bite's edges: the fewer
#: points a fit needs, the wider it is (a gapped strap fitted with its crease kept had a
#: bite of 0.8 widths at the scan with a mouth of 1.15 widths, left open at 1.0)
MOUTH_WIDTHS = 1.5
#: the base is squared to the blade's extent over this fraction of the blade length
BASE_REACH = 0.08


def is_strap(width_profile: np.ndarray, petiole_length: float = 0.0) -> bool:
    """True for a grass-like blade: no petiole and wide at the base.

    Parameters
    ----------
    width_profile : (j, 2) float
        Columns (s, width), units of the blade length (:attr:`LeafTemplate.width_profile`).
    petiole_length : float
        Units of the blade length.
    """
    wp = np.asarray(width_profile, float)
    wmax = float(wp[:, 1].max()) if len(wp) else 0.0
    if petiole_length > 0 or wmax <= 0:
        return False
    return float(np.interp(0.05, wp[:, 0], wp[:, 1])) >= STRAP_BASE_WIDTH * wmax


def boundary_ring(triangles: np.ndarray, st: np.ndarray) -> np.ndarray:
    """The outer boundary loop of a triangulation, counter-clockwise vertex indices.

    Parameters
    ----------
    triangles : (m, 3) int
        Counter-clockwise triangles.
    st : (v, 2) float
        Vertex coordinates.
    """
    tri = np.asarray(triangles, np.int64)
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    key = np.sort(e, axis=1)
    _, inv, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    bnd = e[count[inv.ravel()] == 1]                # directed, interior on the left
    nxt = {}
    for a, b in bnd.tolist():
        nxt.setdefault(a, []).append(b)
    loops, seen = [], set()
    for a0, b0 in bnd.tolist():
        if (a0, b0) in seen:
            continue
        loop, a, b = [a0], a0, b0
        while (a, b) not in seen:
            seen.add((a, b))
            loop.append(b)
            cand = [c for c in nxt.get(b, []) if (b, c) not in seen]
            if not cand:
                break
            a, b = b, cand[0]
        loops.append(np.asarray(loop[:-1] if loop[-1] == loop[0] else loop, np.int64))

    def area(lp):
        p = st[lp]
        return 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))

    return max(loops, key=area)


def notches(ring_xy: np.ndarray, mouth: float) -> list[tuple[int, int]]:
    """The notches of a counter-clockwise ring: pairs (i, j) of ring positions such that the
    chord from vertex i to vertex j is at most ``mouth`` long, lies outside the polygon, and
    the ring's path from i forward to j is longer than the chord; the largest (by the area
    the chord closes), no two overlapping.

    Parameters
    ----------
    ring_xy : (n, 2) float
        Counter-clockwise polygon vertices (not closed).
    mouth : float
        Longest chord closed, same units.

    Returns
    -------
    list of (int, int)
        (i, j) with the path i, i+1, ..., j (modulo n) the notch's margin.
    """
    import shapely

    p = np.asarray(ring_xy, float)
    n = len(p)
    if n < 4 or not mouth > 0:
        return []
    poly = shapely.Polygon(p)
    if not poly.is_valid:
        poly = shapely.make_valid(poly)
    seg = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    perim = cum[-1]
    ii, kk = np.meshgrid(np.arange(n), np.arange(2, n - 1), indexing="ij")
    jj = (ii + kk) % n
    chord = np.linalg.norm(p[jj] - p[ii], axis=2)
    path = np.where(jj > ii, cum[jj] - cum[ii], perim - cum[ii] + cum[jj])
    ok = (chord <= mouth) & (path > 1.05 * chord + 1e-12) & (path < 0.5 * perim)
    mid = 0.5 * (p[ii] + p[jj])
    ok &= ~shapely.contains_xy(poly, mid[..., 0], mid[..., 1])
    cand = np.argwhere(ok)
    if not len(cand):
        return []
    found = []
    lines = shapely.linestrings(np.stack([p[ii[ok]], p[jj[ok]]], axis=1))
    inside = shapely.length(shapely.intersection(lines, poly))
    clear = inside <= 1e-9 * np.maximum(chord[ok], 1e-300) + 1e-12
    for (a, b), good in zip(cand, clear):
        if not good:
            continue
        i, j = int(a), int(jj[a, b])
        idx = [(i + q) % n for q in range(int(kk[a, b]) + 1)]
        area = abs(float(shapely.Polygon(p[idx]).area)) if len(idx) >= 3 else 0.0
        found.append((area, i, int(kk[a, b]), j))
    found.sort(reverse=True)
    taken = np.zeros(n, bool)
    out = []
    for area, i, k, j in found:
        inner = [(i + q) % n for q in range(1, k)]
        # notches may share an end vertex, never an inner one (nor hold a taken end inside)
        if area <= 0 or taken[inner].any() or taken[i] or taken[j]:
            continue
        taken[inner] = True
        out.append((i, j))
    return out


def _triangulate_polygon(xy: np.ndarray) -> np.ndarray | None:
    """Triangles (k, 3) of positions into a simple polygon's vertices ``xy (m, 2)``
    (counter-clockwise), or None when it cannot be triangulated (degenerate)."""
    from ..fitting.triangulation import triangulate

    m = len(xy)
    if m < 3:
        return None
    if m == 3:
        return np.array([[0, 1, 2]])
    import shapely

    if not shapely.Polygon(xy).is_valid:            # the path touches itself: leave the gap
        return None
    try:
        return np.asarray(triangulate(xy, np.arange(m)).triangles, np.int64)
    except (LeafsurfError, ValueError):            # a sliver the exact predicates refuse
        return None


def _ccw(xy: np.ndarray) -> bool:
    return float(np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])) > 0


def fill_gaps(vertices: np.ndarray, triangles: np.ndarray, gradients: np.ndarray | None,
              *, width: float, square_base: bool = True,
              mouth: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None,
                                                   list[np.ndarray], dict]:
    """Close the notches of a relief's boundary and square its base (module docstring).

    Parameters
    ----------
    vertices : (v, 3) float
        Relief (s, t, h), units of the blade length, the base at s = 0 and the tip toward +s.
    triangles : (m, 3) int
        Counter-clockwise in (s, t).
    gradients : (v, 2) float or None
        CUB vertex gradients (dh/ds, dh/dt).
    width : float
        The blade's largest width, units of the blade length.
    square_base : bool
        Also square a ragged or oblique base.
    mouth : float, optional
        Longest notch mouth closed; default ``MOUTH_WIDTHS * width``.

    Returns
    -------
    vertices, triangles, gradients
        With the fill (new vertices appended, new triangles appended).
    polygons : list of (k, 2) float
        The filled regions in (s, t), for the outline.
    report : dict
        ``notches`` (count), ``filled_area`` (units of the blade length squared),
        ``base_squared`` (bool), ``first_triangle`` and ``first_vertex`` (the fill's
        triangles and vertices are those from these indices on; a template's relief is
        linear over them).
    """
    v = np.asarray(vertices, float).copy()
    tri = np.asarray(triangles, np.int64).copy()
    g = None if gradients is None else np.asarray(gradients, float).copy()
    mouth = MOUTH_WIDTHS * width if mouth is None else float(mouth)
    first, first_vertex = len(tri), len(v)
    polys: list[np.ndarray] = []
    new_tris = []
    area = 0.0
    squared = False
    if square_base:
        v, tri, g, base_poly = _square_base(v, tri, g, width)
        if base_poly is not None:
            polys.append(base_poly)
            squared = True
            area += abs(_area(base_poly))
    ring = boundary_ring(tri, v[:, :2])
    count = 0
    for i, j in notches(v[ring, :2], mouth):
        n = len(ring)
        k = (j - i) % n
        idx = ring[[(i + q) % n for q in range(k + 1)]]
        # the notch polygon: the margin from i to j (clockwise around the gap) closed by the
        # chord; reversed to be counter-clockwise
        pxy = v[idx, :2]
        if not _ccw(pxy):
            idx, pxy = idx[::-1], pxy[::-1]
        t = _triangulate_polygon(pxy)
        if t is None:
            continue
        new_tris.append(idx[t])
        polys.append(pxy)
        area += abs(_area(pxy))
        count += 1
    if new_tris:
        tri = np.vstack([tri] + new_tris)
    return v, tri, g, polys, {"notches": count, "filled_area": float(area),
                              "base_squared": squared, "first_triangle": first,
                              "first_vertex": first_vertex}


def _area(xy: np.ndarray) -> float:
    return 0.5 * float(np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1]))


def _base_projections(pts: np.ndarray, corner: np.ndarray) -> np.ndarray:
    """Positions into ``pts`` (a ragged base's margin, from its far end to the lowest
    vertex ``pts[-1]``, (n, 2) in (s, t)) whose projections along s onto the base line
    between the lowest vertex and ``corner`` (at the lowest vertex's s) make a monotone run
    from the lowest vertex toward the corner: each strictly farther from the lowest vertex's
    t than the last, none reaching the corner's t, and none already on the base line."""
    s0, t0, tc = float(pts[-1, 0]), float(pts[-1, 1]), float(corner[1])
    span = tc - t0
    out, last = [], 0.0
    for i in range(len(pts) - 2, 0, -1):            # from the lowest vertex outward
        f = (float(pts[i, 1]) - t0) / span if span else 0.0
        if last + 1e-3 < f < 1.0 - 1e-3 and pts[i, 0] > s0 + 1e-9:
            out.append(i)
            last = f
    return np.asarray(out[::-1], np.int64)          # nearest the corner first


def _square_base(v, tri, g, width):
    """Square the base (module docstring): returns the new arrays and the added region's
    polygon (None where the base is already square or cannot be squared)."""
    import shapely

    ring = boundary_ring(tri, v[:, :2])
    st = v[ring, :2]
    n = len(ring)
    s0 = float(st[:, 0].min())
    low = st[:, 0] <= s0 + BASE_REACH
    if low.all():
        return v, tri, g, None
    # the run of ring positions a .. b (forward) with s <= s0 + reach through the lowest
    # vertex: counter-clockwise it runs from the left margin (t > 0) through the base to
    # the right margin (t < 0); the gap lies on its right (outside the blade)
    start = int(np.argmin(st[:, 0]))
    a = start
    while low[(a - 1) % n]:
        a = (a - 1) % n
    b = start
    while low[(b + 1) % n]:
        b = (b + 1) % n
    path = np.array([(a + q) % n for q in range((b - a) % n + 1)])
    ps = st[path]
    t_hi, t_lo = float(ps[:, 1].max()), float(ps[:, 1].min())
    if len(path) < 2 or t_hi - t_lo < 0.2 * width:
        return v, tri, g, None
    # two gaps, split at the lowest vertex: above it up to the left corner (s0, t_hi), below
    # it down to the right corner (s0, t_lo)
    k0 = int(np.flatnonzero(path == start)[0])
    blade = shapely.Polygon(st)
    polys = []
    allv, allg, tris = v, g, [tri]
    for corner, part in (((s0, t_hi), path[:k0 + 1]), ((s0, t_lo), path[k0:][::-1])):
        c = np.asarray(corner, float)
        pts = st[part]
        if np.min(np.linalg.norm(pts - c, axis=1)) <= 1e-9 or len(part) < 2:
            continue                                    # the corner is there already
        gap = np.vstack([c, pts[::-1]])
        gpoly = shapely.Polygon(gap)
        if (not gpoly.is_valid or gpoly.area < 1e-3 * BASE_REACH * (t_hi - t_lo)
                or gpoly.intersection(blade).area > 1e-6 * blade.area):
            continue
        # the corner vertex: h extended from the nearest boundary vertex along its gradient,
        # clamped to the heights of the gap's margin (an extrapolated gradient overshoots)
        hp = allv[ring[part], 2]
        k = int(ring[part][int(np.argmin(np.linalg.norm(pts - c, axis=1)))])
        h = allv[k, 2] + (float(allg[k] @ (c - allv[k, :2])) if allg is not None else 0.0)
        h = float(np.clip(h, hp.min(), hp.max()))
        # the base line from the corner to the lowest vertex carries the ragged margin's
        # vertices projected onto it along s (their heights kept), so the squared base
        # follows the blade's cross-section just above it instead of bridging it
        proj = _base_projections(pts, c)
        new_v = np.vstack([[c[0], c[1], h],
                           np.column_stack([np.full(len(proj), s0), pts[proj, 1],
                                            allv[ring[part][proj], 2]])])
        n0 = len(allv)
        idx = np.concatenate([[n0], n0 + 1 + np.arange(len(proj)), ring[part][::-1]])
        cand_v = np.vstack([allv, new_v])
        pxy = cand_v[idx, :2]
        if not _ccw(pxy):
            idx, pxy = idx[::-1], pxy[::-1]
        t = _triangulate_polygon(pxy)
        if t is None:
            continue
        allv = cand_v
        if allg is not None:
            allg = np.vstack([allg, allg[k], allg[ring[part][proj]]])
        tris.append(idx[t])
        polys.append(pxy)
    if not polys:
        return v, tri, g, None
    region = shapely.union_all([shapely.Polygon(q) for q in polys])
    region = region if region.geom_type == "Polygon" else max(region.geoms, key=lambda q: q.area)
    return allv, np.vstack(tris), allg, np.asarray(region.exterior.coords)[:-1]
