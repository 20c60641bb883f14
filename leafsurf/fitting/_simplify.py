"""Numba kernel of :func:`leafsurf.fitting.outline.simplify_outline`: the fewest-vertex simplification
of a closed polygon within a tolerance (Imai & Iri 1988, "Polygonal approximations of a curve").

A *shortcut* ``i -> i + d`` (positions along the closed polygon, modulo its length) is valid
when every vertex strictly between lies within ``tol`` of the segment from vertex ``i`` to
vertex ``i + d``; the simplification is a shortest cycle of valid shortcuts, which is
Douglas-Peucker's guarantee (every dropped vertex within ``tol`` of its chord, so the
Hausdorff distance is at most ``tol``) with as few vertices as that guarantee allows: on the
eight shared scans' outlines at one point spacing, 4-42 % fewer than Douglas-Peucker
(21-27 % on five of them).

Which shortcuts are valid, from each ``i``: a ray from ``i`` passes within ``tol`` of a vertex
``k`` at distance ``r > tol`` exactly when its direction is within ``asin(tol / r)`` of
``k``'s; the intersection of those arcs over the vertices passed (the *wedge*) only shrinks,
and once it is empty no longer shortcut can be valid (the distance to a ray is at most the
distance to a segment on it), so the scan from ``i`` stops there. A shortcut whose direction
is inside the wedge is then checked exactly against the segment.

Among the cycles with the fewest vertices the kernel takes the one whose chords cut off the
least area (the sum over chords of the absolute area between the chord and the outline it
replaces). The cycle is searched through a given start vertex; the caller tries a few.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _segment_distance(px, py, ax, ay, bx, by):
    dx, dy = bx - ax, by - ay
    ll = dx * dx + dy * dy
    t = 0.0
    if ll > 0.0:
        t = ((px - ax) * dx + (py - ay) * dy) / ll
        t = min(1.0, max(0.0, t))
    ex, ey = ax + t * dx - px, ay + t * dy - py
    return np.sqrt(ex * ex + ey * ey)


@njit(cache=True)
def _valid_spans(xy, tol):
    """Valid shortcuts ``d >= 2`` from every vertex, CSR: ``spans[start[i]:start[i + 1]]``."""
    n = len(xy)
    start = np.zeros(n + 1, np.int64)
    spans = np.empty(4 * n, np.int64)
    total = 0
    for i in range(n):
        start[i] = total
        xi, yi = xy[i, 0], xy[i, 1]
        lo, hi = -np.inf, np.inf
        ref = np.nan                     # reference angle: the first vertex farther than tol
        for d in range(1, n - 1):
            j = (i + d) % n
            dx, dy = xy[j, 0] - xi, xy[j, 1] - yi
            r = np.sqrt(dx * dx + dy * dy)
            phi = 0.0
            if r > tol:
                if np.isnan(ref):
                    ref = np.arctan2(dy, dx)
                phi = (np.arctan2(dy, dx) - ref + np.pi) % (2.0 * np.pi) - np.pi
            if d >= 2 and (r <= tol or lo <= phi <= hi):
                ok = True
                for m in range(1, d):
                    k = (i + m) % n
                    if _segment_distance(xy[k, 0], xy[k, 1], xi, yi, xy[j, 0], xy[j, 1]) > tol:
                        ok = False
                        break
                if ok:
                    if total == len(spans):
                        grown = np.empty(2 * len(spans), np.int64)
                        grown[:total] = spans
                        spans = grown
                    spans[total] = d
                    total += 1
            if r > tol:                  # j's own constraint on the longer shortcuts
                half = np.arcsin(tol / r)
                lo = max(lo, phi - half)
                hi = min(hi, phi + half)
                if lo > hi:
                    break
    start[n] = total
    return start, spans[:total]


@njit(cache=True)
def _chord_areas(xy, i, spans_i):
    """Absolute area between each chord ``i -> i + d`` and the outline it replaces."""
    n = len(xy)
    out = np.empty(len(spans_i))
    for q in range(len(spans_i)):
        d = spans_i[q]
        a = 0.0
        for m in range(d):
            k, k1 = (i + m) % n, (i + m + 1) % n
            a += xy[k, 0] * xy[k1, 1] - xy[k1, 0] * xy[k, 1]
        j = (i + d) % n
        a += xy[j, 0] * xy[i, 1] - xy[i, 0] * xy[j, 1]
        out[q] = 0.5 * abs(a)
    return out


@njit(cache=True)
def shortcuts(xy, tol):
    """The valid shortcuts (CSR ``start``, ``spans``) and the area each cuts off."""
    start, spans = _valid_spans(xy, tol)
    area = np.empty(len(spans))
    for i in range(len(xy)):
        area[start[i]:start[i + 1]] = _chord_areas(xy, i, spans[start[i]:start[i + 1]])
    return start, spans, area


@njit(cache=True)
def shortest_cycle(n, start, spans, area, allowed, s):
    """The cycle through position ``s`` with the fewest shortcuts (those ``allowed``), least
    total area among those: (sorted positions, total area)."""
    count = np.full(n + 1, n + 1, np.int64)
    cost = np.full(n + 1, np.inf)
    prev = np.full(n + 1, -1, np.int64)
    count[0], cost[0] = 0, 0.0
    for a in range(n):
        i = (s + a) % n
        # the neighbour edge (d = 1) is always valid and cuts off nothing
        if count[a] + 1 < count[a + 1] or (count[a] + 1 == count[a + 1]
                                           and cost[a] < cost[a + 1]):
            count[a + 1], cost[a + 1], prev[a + 1] = count[a] + 1, cost[a], a
        for q in range(start[i], start[i + 1]):
            b = a + spans[q]
            if b > n or not allowed[q]:
                continue
            c, w = count[a] + 1, cost[a] + area[q]
            if c < count[b] or (c == count[b] and w < cost[b]):
                count[b], cost[b], prev[b] = c, w, a
    path = np.empty(count[n], np.int64)
    b, m = n, 0
    while b > 0:
        b = prev[b]
        path[m] = (s + b) % n
        m += 1
    return np.sort(path), cost[n]
