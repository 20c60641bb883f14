"""Triangulations inside the leaf outline: the :class:`Triangulation` data type and
:func:`triangulate`, a constrained Delaunay triangulation of given points whose constrained
edges are the outline (so no triangle ever bridges two lobes).

The construction is the incremental one of :mod:`leafsurf._tin` (exact predicates on a snapped
grid): ear clipping of the outline, Lawson flips to the constrained Delaunay triangulation, then
insertion of the interior points with flips that never cross the outline.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ._validate import check_array

__all__ = ["Triangulation", "triangulate", "is_constrained_delaunay"]


@dataclass(frozen=True)
class Triangulation:
    """Triangles over points in the plane.

    Attributes
    ----------
    points : (n, 2) float
        Vertex coordinates (fitting frame). May include points no triangle uses.
    triangles : (m, 3) int
        Counter-clockwise vertex indices into ``points``.
    neighbors : (m, 3) int
        ``neighbors[t, k]`` is the triangle across the edge opposite ``triangles[t, k]``,
        -1 on the outline.
    """

    points: np.ndarray
    triangles: np.ndarray
    neighbors: np.ndarray

    @cached_property
    def areas(self) -> np.ndarray:
        """(m,) float: triangle areas (positive: counter-clockwise)."""
        p = self.points[self.triangles]
        d1 = p[:, 1] - p[:, 0]
        d2 = p[:, 2] - p[:, 0]
        return 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])

    @property
    def area(self) -> float:
        return float(self.areas.sum())

    @cached_property
    def vertices(self) -> np.ndarray:
        """(v,) int: the point ids used by some triangle, sorted."""
        return np.unique(self.triangles)

    @cached_property
    def boundary_edges(self) -> np.ndarray:
        """(b, 2) int: outline edges, directed counter-clockwise (interior on the left)."""
        t, k = np.nonzero(self.neighbors < 0)
        tri = self.triangles
        return np.column_stack([tri[t, (k + 1) % 3], tri[t, (k + 2) % 3]])


def triangulate(xy, ring, *, interior=None) -> Triangulation:
    """Constrained Delaunay triangulation of a simple polygon and interior points.

    Parameters
    ----------
    xy : (n, 2) float
        All points (fitting frame); ``ring`` and ``interior`` index into it. The points are
        snapped as in :func:`leafsurf.reduce.snap_xy`, and the result holds the snapped ones.
    ring : (m,) int
        Counter-clockwise simple polygon: its edges are the constraints.
    interior : (k,) int, optional
        Points inside the polygon to add as vertices.
    """
    from .reduce import Reducer

    xy = check_array(xy, "xy", (None, 2))
    r = Reducer(xy, np.zeros(len(xy)), ring, threshold=-1.0)
    for p in (() if interior is None else interior):
        r.insert(int(p))
    return Triangulation(r.xy, r.triangles, r.neighbors)


def is_constrained_delaunay(tri: Triangulation) -> bool:
    """True if every edge shared by two triangles passes the empty-circle test (the
    opposite vertex of the neighbour is not strictly inside the circumcircle). Exact in
    rational arithmetic; O(m), for tests."""
    from fractions import Fraction

    P = [(Fraction(x), Fraction(y)) for x, y in tri.points.tolist()]
    T = tri.triangles.tolist()
    N = tri.neighbors.tolist()
    for t, (tv, tn) in enumerate(zip(T, N)):
        for k in range(3):
            u = tn[k]
            if u < 0:
                continue
            d = [v for v in T[u] if v not in tv][0]
            a, b, c = (P[v] for v in tv)
            dx, dy = P[d]
            rows = [(px - dx, py - dy) for px, py in (a, b, c)]
            m = [(x, y, x * x + y * y) for x, y in rows]
            det = (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                   - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                   + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))
            if det > 0:
                return False
    return True
