"""Triangulations inside the leaf outline: the :class:`Triangulation` data type and
:func:`triangulate`, a constrained Delaunay triangulation of given points whose constrained
edges are the outline (so no triangle ever bridges two lobes).

The construction is the incremental one of :mod:`leafsurf.fitting._tin` (exact predicates on a snapped
grid): ear clipping of the outline, Lawson flips to the constrained Delaunay triangulation, then
insertion of the interior points with flips that never cross the outline.

:func:`lin_metric` gives the *anisotropic* alternative for piecewise linear fits: a metric tensor
per point from the surface's Hessian, under which the flips make triangles long where the leaf
is straight and short across its bends (see :class:`leafsurf.fitting.reduce.Reducer`, ``metric``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .._tol import tol
from .._validate import check_array

__all__ = ["Triangulation", "triangulate", "is_constrained_delaunay", "lin_metric", "LinMetric",
           "subdivide"]

#: neighbours of the local quadratic fit that estimates the Hessian in :func:`lin_metric`
METRIC_NEIGHBORS = 30
#: largest ratio of a :func:`lin_metric` tensor's eigenvalues (the triangles' aspect ratio
#: is at most its square root)
MAX_ANISOTROPY = 20.0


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


def lin_metric(xy, z, *, k: int = METRIC_NEIGHBORS,
               max_anisotropy: float = MAX_ANISOTROPY) -> np.ndarray:
    """Metric tensors that shape triangles for a piecewise linear (LIN) surface.

    The error of linear interpolation over a small triangle is set by the surface's Hessian
    H: for a quadratic it is largest along the directions of large curvature, and the
    triangles with the least maximum error for their area are equilateral under the metric
    ``|H|`` (H's eigenvectors, absolute eigenvalues; D'Azevedo & Simpson 1989, Nadler 1986):
    long where the leaf is straight (along an arched midrib, a fold, a cylindrical roll),
    short across the bend. On the eight shared scans a Delaunay triangulation under this
    metric lets the compact LIN fit at 1 % use up to 6 % fewer points than under the
    Euclidean one (-1 to 6 %, 2 % on the median scan; ``python benchmarks/bench_noisy.py``).

    H comes from a least-squares quadratic on each point's ``k`` nearest neighbours
    (:func:`leafsurf.fitting.interpolate.local_quadratic_hessians`); give ``z`` smooth (a
    denoised surface): the Hessian of raw noise is noise. Each tensor is scaled to
    determinant 1 (only its shape matters to the Delaunay criterion) and its smaller
    eigenvalue raised to at least ``1 / max_anisotropy`` of the larger, so flat or
    umbilic spots (and saddles with equal curvatures) get round triangles, and no
    triangle gets slivered by a noisy estimate.

    Parameters
    ----------
    xy : (n, 2) float
        Point locations (fitting frame).
    z : (n,) float
        Heights there (smooth).
    k : int
        Neighbours per quadratic fit (>= 6).
    max_anisotropy : float
        Largest eigenvalue ratio (>= 1; 1 gives the identity: plain Delaunay).

    Returns
    -------
    (n, 3) float
        ``(m11, m12, m22)`` of the symmetric positive definite tensor at each point.
    """
    metric = LinMetric(xy, z, k=k, max_anisotropy=max_anisotropy)
    return metric[np.arange(len(metric))]


class LinMetric:
    """:func:`lin_metric`'s tensors, each computed when first asked for.

    A greedy reduction needs the metric at its vertices only (tens to hundreds of a scan's
    points; :class:`leafsurf.fitting.reduce.Reducer` asks for each before inserting it, with
    the candidates its heap holds, in batches): a 10^6-point leaf's metric over all points
    took 11 s of CPU (load 5), for the 90 points its greedy inserted; asked this way, 349 rows
    were computed (the synthetic leaf of ``benchmarks/bench_fit_scale.py``). The tensors
    are those :func:`lin_metric` gives at the same rows, bit for bit (the same neighbours of
    one k-d tree, the same fits and arithmetic row by row).

    Parameters
    ----------
    xy, z, k, max_anisotropy
        As :func:`lin_metric`.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> xy = rng.random((500, 2))
    >>> z = xy[:, 0] ** 2 + 0.1 * xy[:, 1] ** 2
    >>> m = LinMetric(xy, z)
    >>> bool(np.array_equal(m[[3, 7]], lin_metric(xy, z)[[3, 7]])), m.n_computed
    (True, 2)
    """

    #: read by :class:`leafsurf.fitting.reduce.Reducer`: rows are computed on request
    lazy = True

    def __init__(self, xy, z, *, k: int = METRIC_NEIGHBORS,
                 max_anisotropy: float = MAX_ANISOTROPY):
        self.xy = np.ascontiguousarray(check_array(xy, "xy", (None, 2)))
        self.z = np.ascontiguousarray(check_array(z, "z", (len(self.xy),)))
        try:
            ratio = float(max_anisotropy)
        except (TypeError, ValueError):
            ratio = float("nan")
        if not np.isfinite(ratio) or ratio < 1:
            raise ValueError(f"max_anisotropy: expected a number >= 1, got {max_anisotropy!r}")
        self.k, self.ratio = k, ratio
        n = len(self.xy)
        # a curvature that moves z by a rounding error over the whole leaf is no curvature
        self._extent = max(float(np.ptp(self.xy, axis=0).max()), 1e-300) if n else 1.0
        self._flat = tol.degenerate * max(float(np.ptp(self.z)) if n else 0.0,
                                          self._extent) / self._extent ** 2
        self._rows = np.zeros((n, 3))
        self._known = np.zeros(n, bool)
        self._tree = None

    def __len__(self) -> int:
        return len(self.xy)

    @property
    def shape(self) -> tuple[int, int]:
        return (len(self.xy), 3)

    @property
    def n_computed(self) -> int:
        """How many rows have been computed so far."""
        return int(self._known.sum())

    def __getitem__(self, ids) -> np.ndarray:
        """The tensors ``(m11, m12, m22)`` of the rows ``ids`` (an index array, a list or an
        int), computing the missing ones."""
        ids = np.asarray(ids, dtype=np.int64)
        want = np.unique(ids[~self._known[ids]])
        if len(want):
            self._rows[want] = self._compute(want)
            self._known[want] = True
        return self._rows[ids]

    def row(self, p: int, prefetch=()) -> np.ndarray:
        """The tensor of row ``p`` (3,); if it is not known yet, computed together with
        those of the rows ``prefetch`` (likely to be asked for next: one batch is much
        cheaper than many single rows)."""
        if not self._known[p]:
            self[np.append(np.asarray(prefetch, dtype=np.int64), p)]
        return self._rows[p].copy()

    def _compute(self, ids: np.ndarray) -> np.ndarray:
        from scipy.spatial import cKDTree

        from .interpolate import local_quadratic_hessians

        if self._tree is None:
            self._tree = cKDTree(self.xy)
        h = local_quadratic_hessians(self.xy, self.z, self.xy[ids], k=self.k, tree=self._tree)
        H = np.stack([h[:, [0, 1]], h[:, [1, 2]]], axis=1)          # (n, 2, 2)
        lam, vec = np.linalg.eigh(H)
        lam = np.abs(lam)
        top = lam.max(axis=1, keepdims=True)
        flat = top <= self._flat
        lam = np.where(flat, 1.0, np.maximum(lam, top / self.ratio))
        lam = lam / np.sqrt(lam.prod(axis=1, keepdims=True))
        M = np.einsum("nij,nj,nkj->nik", vec, lam, vec)
        return np.column_stack([M[:, 0, 0], M[:, 0, 1], M[:, 1, 1]])


def triangulate(xy, ring, *, interior=None, metric=None, grid=None) -> Triangulation:
    """Constrained Delaunay triangulation of a simple polygon and interior points.

    Parameters
    ----------
    xy : (n, 2) float
        All points (fitting frame); ``ring`` and ``interior`` index into it. The points are
        snapped as in :func:`leafsurf.fitting.reduce.snap_xy`, and the result holds the snapped ones.
    ring : (m,) int
        Counter-clockwise simple polygon: its edges are the constraints.
    interior : (k,) int, optional
        Points inside the polygon to add as vertices.
    metric : (n, 3) float, optional
        Delaunay under these local metrics (:func:`lin_metric`) instead of the Euclidean
        one; the result then depends on the order of ``interior`` (as in the greedy
        reduction that chose them).
    grid : (n, 2) int, optional
        The points' coordinates on the grid of a larger set they were snapped with
        (:class:`leafsurf.fitting.reduce.Reducer`'s ``grid``; ``xy`` then the snapped
        coordinates): the triangulation of a few of a Reducer's points, ``xy = red.xy[ids]``,
        ``grid = red.ixy[ids]``, is the one :func:`triangulate` gives on all of them, at a cost
        that does not grow with the points left out.
    """
    from .reduce import Reducer

    xy = check_array(xy, "xy", (None, 2))
    if interior is None or len(interior) == 0:
        return _polygon(xy, ring, metric, grid)
    r = Reducer(xy, np.zeros(len(xy)), ring, threshold=-1.0, metric=metric, grid=grid)
    for p in (() if interior is None else interior):
        r.insert(int(p))
    return Triangulation(r.xy, r.triangles, r.neighbors)


def _polygon(xy: np.ndarray, ring, metric, grid) -> Triangulation:
    """:func:`triangulate` without interior points: the ear clipping and Lawson flips of the
    :class:`leafsurf.fitting.reduce.Reducer`'s set-up (which do not use the metric), on
    the same grid, with the same checks and errors, without the Reducer's per-point state
    (the decimation triangulates thousands of small star polygons)."""
    from . import _tin
    from .._errors import FittingError
    from .reduce import _check_metric, _morton, snap_xy

    n = len(xy)
    ring = np.asarray(ring, dtype=np.int64)
    if ring.ndim != 1 or len(ring) < 3:
        raise FittingError(f"the initial outline needs at least 3 points, got {len(ring)}")
    if len(np.unique(ring)) != len(ring) or ring.min() < 0 or ring.max() >= n:
        raise FittingError("initial outline indices must be distinct point indices")
    if metric is not None:
        _check_metric(metric, n)
    if grid is None:
        ixy, fxy = snap_xy(xy)
    else:
        ixy, fxy = np.ascontiguousarray(check_array(grid, "grid", (n, 2), dtype=np.int64)), xy
    key = np.sort(_morton(ixy))
    if np.any(key[1:] == key[:-1]):
        raise FittingError("two or more points share the same (x, y) after snapping: "
                           "merge duplicates first")
    m = len(ring)
    tv = np.full((m, 3), -1, np.int64)
    tn = np.full((m, 3), -1, np.int64)
    tc = np.zeros((m, 3), np.bool_)
    nt = _tin.ear_clip(ring, np.ascontiguousarray(ixy[:, 0]), np.ascontiguousarray(ixy[:, 1]),
                       tv, tn, tc)
    if nt < 0:
        raise FittingError("the initial outline is not a simple counter-clockwise polygon")
    return Triangulation(fxy, tv[:nt].copy(), tn[:nt].copy())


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


def subdivide(xy: np.ndarray, tris: np.ndarray, r: int
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split every triangle of ``tris`` (m, 3) over the points ``xy`` (n, 2) into ``r*r``
    similar ones. Returns the points ((m * (r+1)(r+2)/2, 2), not shared between triangles),
    the faces, and the triangle each point was made in (int64).

    (Here rather than in :mod:`leafsurf.fitting.fit`, so that meshing a template does not
    import the whole fit.)"""
    ij = [(i, j) for i in range(r + 1) for j in range(r + 1 - i)]
    idx = {v: k for k, v in enumerate(ij)}
    bary = np.array([[1 - (i + j) / r, i / r, j / r] for i, j in ij])
    local = []
    for i in range(r):
        for j in range(r - i):
            local.append((idx[(i, j)], idx[(i + 1, j)], idx[(i, j + 1)]))
            if i + j < r - 1:
                local.append((idx[(i + 1, j)], idx[(i + 1, j + 1)], idx[(i, j + 1)]))
    local = np.asarray(local)
    corners = xy[tris]                                   # (m, 3, 2)
    pts = np.einsum("kc,mcd->mkd", bary, corners).reshape(-1, 2)
    off = (np.arange(len(tris)) * len(ij))[:, None, None]
    faces = (local[None] + off).reshape(-1, 3)
    return pts, faces, np.repeat(np.arange(len(tris), dtype=np.int64), len(ij))
