"""Height-field interpolants on an arbitrary triangulation of the leaf: LIN and CUB.

A leaf surface is a height field ``z = f(x, y)`` in the fitting frame, defined on a
triangulation of (part of) the data points inside the leaf outline (Loch, Belward & Hanan).
Unlike scipy's interpolators, which only accept a Qhull ``Delaunay`` of the convex hull,
these accept *any* triangulation, convex or not (a notched or lobed leaf): point location is
matplotlib's trapezoid map, so points in a sinus between lobes are outside (NaN).

* :class:`LinearInterpolant` -- piecewise linear (LIN), C0.
* :class:`CloughTocherInterpolant` -- Clough–Tocher macro-elements (CUB), C1; the
  per-triangle mathematics lives in :mod:`leafsurf.fitting._ct_kernels` (numba).
* :func:`local_quadratic_gradients`, :func:`triangulation_gradients` -- vertex gradients;
  :func:`local_quadratic_hessians` -- second derivatives (the LIN triangles' metric).

Examples
--------
>>> import numpy as np
>>> pts = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
>>> tris = np.array([[0, 1, 2], [1, 3, 2]])
>>> f = LinearInterpolant(pts, pts @ [2.0, -1.0] + 3.0, tris)
>>> float(f(0.25, 0.5)), f.gradient(0.25, 0.5).tolist()
(3.0, [2.0, -1.0])
>>> bool(np.isnan(f(2.0, 2.0)))
True
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from . import _ct_kernels as _k
from .._errors import FittingError, NumericalWarning
from .._tol import tol
from .._validate import check_array, check_choice
from ..scans._knn import query_workers

__all__ = [
    "LinearInterpolant",
    "CloughTocherInterpolant",
    "EDGE_RULES",
    "triangle_neighbors",
    "local_quadratic_gradients",
    "local_quadratic_hessians",
    "triangulation_gradients",
]

#: cross-boundary derivative rules of :class:`CloughTocherInterpolant`
EDGE_RULES = ("mean", "scipy")

# queries per chunk in local_quadratic_gradients (bounds the (chunk, k) neighbour array)
_CHUNK = 1 << 18


# --------------------------------------------------------------------------------------
# triangulation helpers
# --------------------------------------------------------------------------------------

def _check_triangles(triangles, n: int) -> np.ndarray:
    tri = np.asarray(triangles)
    if tri.ndim != 2 or tri.shape[1] != 3 or tri.shape[0] == 0:
        raise ValueError(f"triangles: expected shape (m, 3) with m >= 1, got {tuple(tri.shape)}")
    if tri.dtype.kind not in "iu":
        if tri.dtype.kind != "f" or not np.all(tri == np.round(tri)):
            raise ValueError(f"triangles: expected integer vertex indices, got dtype {tri.dtype}")
    tri = tri.astype(np.int64)
    if tri.min() < 0 or tri.max() >= n:
        raise ValueError(f"triangles: vertex indices must lie in [0, {n}), "
                         f"got [{tri.min()}, {tri.max()}]")
    return np.ascontiguousarray(tri)


def _signed_double_areas(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Twice the signed area of each triangle, (m,); positive = counter-clockwise."""
    p0, p1, p2 = (points[triangles[:, j]] for j in range(3))
    e1 = p1 - p0
    e2 = p2 - p0
    return e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]


def _check_nondegenerate(points: np.ndarray, triangles: np.ndarray) -> None:
    """Raise ValueError for triangles of (relatively) zero area."""
    area2 = np.abs(_signed_double_areas(points, triangles))
    p = points[triangles]
    longest2 = np.max(np.sum((p - np.roll(p, 1, axis=1)) ** 2, axis=2), axis=1)
    bad = ~(area2 > tol.degenerate * longest2)
    if np.any(bad):
        raise ValueError(f"triangles: {int(bad.sum())} degenerate (zero-area) triangle(s), "
                         f"first index {int(np.flatnonzero(bad)[0])}")


def triangle_neighbors(triangles: np.ndarray) -> np.ndarray:
    """Neighbour table of a triangulation.

    Parameters
    ----------
    triangles : (m, 3) int
        Vertex indices of each triangle.

    Returns
    -------
    (m, 3) int64
        ``neighbors[t, k]`` is the triangle sharing the edge opposite vertex ``k`` of
        triangle ``t`` (scipy's ``Delaunay.neighbors`` convention), -1 on the boundary.

    Raises
    ------
    ValueError
        If an edge is shared by more than two triangles (not a manifold triangulation).

    Examples
    --------
    >>> triangle_neighbors(np.array([[0, 1, 2], [1, 3, 2]])).tolist()
    [[1, -1, -1], [-1, 0, -1]]
    """
    tri = np.asarray(triangles, dtype=np.int64)
    m = tri.shape[0]
    a = np.concatenate([tri[:, 1], tri[:, 2], tri[:, 0]])      # half-edge k*m + t
    b = np.concatenate([tri[:, 2], tri[:, 0], tri[:, 1]])
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    key = lo * (int(tri.max()) + 1) + hi
    order = np.argsort(key, kind="stable")
    sk = key[order]
    same = sk[1:] == sk[:-1]
    if np.any(same[1:] & same[:-1]):
        raise ValueError("triangles: an edge is shared by more than two triangles")
    i = np.flatnonzero(same)
    h1, h2 = order[i], order[i + 1]
    nb = np.full(3 * m, -1, dtype=np.int64)
    nb[h1] = h2 % m
    nb[h2] = h1 % m
    return np.ascontiguousarray(nb.reshape(3, m).T)


def _query_arrays(x, y) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """Flatten the query ``f(x, y)`` (broadcast), ``f((x, y))`` (a tuple of coordinate
    arrays, as scipy's interpolators take it) or ``f(xy)`` (an array ``(..., 2)``)."""
    if y is None and isinstance(x, tuple):
        if len(x) != 2:
            raise ValueError(f"xy: a tuple of query coordinates must be (x, y), got {len(x)} "
                             "of them")
        x, y = x
    if y is None:
        xy = np.asarray(x, dtype=np.float64)
        if xy.ndim == 0 or xy.shape[-1] != 2:
            raise ValueError(f"xy: expected shape (..., 2), got {tuple(xy.shape)}")
        shape = xy.shape[:-1]
        xs, ys = xy[..., 0], xy[..., 1]
    else:
        xs, ys = np.broadcast_arrays(np.asarray(x, dtype=np.float64),
                                     np.asarray(y, dtype=np.float64))
        shape = xs.shape
    return (np.ascontiguousarray(xs.ravel()), np.ascontiguousarray(ys.ravel()), shape)


# --------------------------------------------------------------------------------------
# interpolants
# --------------------------------------------------------------------------------------

def _own(arr: np.ndarray) -> np.ndarray:
    """A read-only C-contiguous copy of ``arr`` (the interpolant's own: the caller's array
    can change without changing the surface, as scipy's interpolators copy too)."""
    out = np.array(arr, order="C", copy=True)
    out.flags.writeable = False
    return out


class _TriangulatedSurface:
    """Common part of the interpolants: checked arrays and point location.

    The arrays ``points``, ``values``, ``triangles``, ``neighbors`` (and ``gradients``) are
    read-only copies of those given: editing the caller's arrays afterwards leaves the
    interpolant as it was.
    """

    #: the read-only array attributes (:meth:`__setstate__`)
    _ARRAYS = ("points", "values", "triangles", "neighbors")

    def __init__(self, points, values, triangles, neighbors=None):
        self.points = _own(check_array(points, "points", (None, 2)))
        n = self.points.shape[0]
        self.values = _own(check_array(values, "values", (n,)))
        self.triangles = _check_triangles(triangles, n)         # (a new array)
        self.triangles.flags.writeable = False
        _check_nondegenerate(self.points, self.triangles)
        m = self.triangles.shape[0]
        if neighbors is None:
            self.neighbors = triangle_neighbors(self.triangles)     # (a new array)
            self.neighbors.flags.writeable = False
        else:
            nb = check_array(neighbors, "neighbors", (m, 3), dtype=np.int64)
            if nb.min() < -1 or nb.max() >= m:
                raise ValueError(f"neighbors: entries must lie in [-1, {m})")
            self.neighbors = _own(nb)

    def __getstate__(self) -> dict:
        """Pickled without the point-location structure (matplotlib's trapezoid map, not
        picklable): it is built again at the first query."""
        state = self.__dict__.copy()
        state.pop("_trifinder", None)
        return state

    def __setstate__(self, state: dict) -> None:
        """Unpickling: the arrays come back writeable; made read-only again."""
        self.__dict__.update(state)
        for name in self._ARRAYS:
            if name in self.__dict__ and self.__dict__[name].flags.writeable:
                self.__dict__[name] = _own(self.__dict__[name])

    @cached_property
    def _trifinder(self):
        try:
            return _trapezoid_map(self.points, self.triangles)
        except RuntimeError as exc:      # overlapping triangles, duplicate points, ...
            raise FittingError(f"triangulation cannot be searched: {exc}") from exc

    def find_triangle(self, x, y=None) -> np.ndarray:
        """Index of the triangle containing each point, -1 outside the triangulated domain.

        Parameters
        ----------
        x, y : array_like
            Query coordinates, broadcast together; or ``x`` of shape ``(..., 2)`` and no y.

        Returns
        -------
        (...) int64
        """
        xs, ys, shape = _query_arrays(x, y)
        return self._locate(xs, ys).reshape(shape)

    def _locate(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        out = np.full(xs.shape, -1, dtype=np.int64)
        ok = np.isfinite(xs) & np.isfinite(ys)
        if np.any(ok):
            out[ok] = self._trifinder(xs[ok], ys[ok])
        return out

    def __call__(self, x, y=None) -> np.ndarray:
        """Height at the query points, NaN outside the triangulated domain.

        Parameters
        ----------
        x, y : array_like
            Query coordinates in the fitting frame, broadcast together; or ``x`` of shape
            ``(..., 2)`` and no y.

        Returns
        -------
        (...) float64
        """
        xs, ys, shape = _query_arrays(x, y)
        return self._eval(self._locate(xs, ys), xs, ys).reshape(shape)

    def gradient(self, x, y=None) -> np.ndarray:
        """Gradient ``(dz/dx, dz/dy)`` at the query points, NaN outside the domain.

        Parameters
        ----------
        x, y : array_like
            As for :meth:`__call__`.

        Returns
        -------
        (..., 2) float64
        """
        xs, ys, shape = _query_arrays(x, y)
        return self._grad(self._locate(xs, ys), xs, ys).reshape(shape + (2,))


def _trapezoid_map(points: np.ndarray, triangles: np.ndarray):
    """matplotlib's trapezoid-map point locator of a triangulation, as a callable
    ``(x, y) -> triangle index or -1``.

    Built from matplotlib's C++ extension (``matplotlib._tri``) the way
    ``matplotlib.tri.TrapezoidMapTriFinder`` builds it (the same objects and answers):
    importing ``matplotlib.tri`` would load matplotlib's contouring and plotting modules too,
    0.4 s of CPU at start-up that a fit does not need (measured, ``python -c 'import
    matplotlib.tri'`` against ``'from matplotlib import _tri'``, 0.97 s and 0.57 s user at
    load 6.8). Falls back to the public classes if the extension is not there.
    """
    x = np.asarray(points[:, 0], dtype=np.float64)
    y = np.asarray(points[:, 1], dtype=np.float64)
    try:
        from matplotlib import _tri

        cpp = _tri.Triangulation(x, y, np.array(triangles, dtype=np.int32, order="C"),
                                 (), (), (), True)
        finder = _tri.TrapezoidMapTriFinder(cpp)
        finder.initialize()
    except (ImportError, AttributeError, TypeError):
        from matplotlib.tri import Triangulation, TrapezoidMapTriFinder

        return TrapezoidMapTriFinder(Triangulation(x, y, triangles))

    def find(xs, ys):
        xs = np.asarray(xs, dtype=np.float64)
        ys = np.asarray(ys, dtype=np.float64)
        return finder.find_many(xs.ravel(), ys.ravel()).reshape(xs.shape)

    return find


class LinearInterpolant(_TriangulatedSurface):
    """Piecewise linear surface (LIN) on a given triangulation.

    Parameters
    ----------
    points : (n, 2) float
        Vertex positions (x, y) in the fitting frame. Points used by no triangle are allowed.
    values : (n,) float
        Heights z at the vertices.
    triangles : (m, 3) int
        Vertex indices, counter-clockwise by convention (either orientation is accepted);
        the triangles must not overlap. The domain may be non-convex or have holes.
    neighbors : (m, 3) int, optional
        ``neighbors[t, k]`` = triangle opposite vertex ``k``, -1 on the boundary; computed
        by :func:`triangle_neighbors` if not given.

    Attributes
    ----------
    points, values, triangles, neighbors : ndarray
        Read-only copies of the arrays given (``neighbors`` computed if not given): editing
        the caller's arrays afterwards does not change the surface.

    Notes
    -----
    Callable as ``f(x, y)`` (arrays broadcast) or ``f(xy)`` with ``xy`` of shape
    ``(..., 2)``; NaN outside the triangulated domain. Values on an edge or vertex are
    those of whichever incident triangle the locator returns (they agree: C0).
    """

    def _eval(self, tri_index, xs, ys):
        return _k.lin_eval_many(self.points, self.triangles, self.values, tri_index, xs, ys)

    def _grad(self, tri_index, xs, ys):
        return _k.lin_grad_many(self.points, self.triangles, self.values, tri_index)


class CloughTocherInterpolant(_TriangulatedSurface):
    """Clough–Tocher C1 piecewise cubic surface (CUB) on a given triangulation.

    Each triangle is split at its centroid into three cubic Bézier micro-triangles,
    interpolating the vertex values and gradients, C1 across every inner and outer edge.

    Parameters
    ----------
    points : (n, 2) float
        Vertex positions (x, y) in the fitting frame.
    values : (n,) float
        Heights z at the vertices.
    triangles : (m, 3) int
        Vertex indices, counter-clockwise by convention (either orientation is accepted),
        non-overlapping; the domain may be non-convex.
    gradients : (n, 2) float
        ``(dz/dx, dz/dy)`` at the vertices (e.g. :func:`local_quadratic_gradients`);
        must be finite at every vertex used by a triangle.
    neighbors : (m, 3) int, optional
        As for :class:`LinearInterpolant`; computed if not given.
    edge_rule : {'mean', 'scipy'}
        Cross-boundary derivative at each edge midpoint.
        ``'mean'``: the normal derivative at the midpoint is the mean of the normal
        derivatives at the edge's ends (it is linear along the edge); each macro-triangle
        then depends only on its own vertices, so a local change (greedy vertex insertion)
        only changes the triangles it touches. Invariant under rigid motions and uniform
        scaling of the plane.
        ``'scipy'``: scipy's affine-invariant rule, the derivative toward the neighbouring
        triangle's centroid (on the boundary toward the triangle's own centroid); equal to
        ``scipy.interpolate.CloughTocher2DInterpolator`` on the same triangulation and
        gradients. Both rules reproduce quadratics exactly given exact gradients.

    Attributes
    ----------
    points, values, triangles, neighbors, gradients : ndarray
        Read-only copies of the arrays given (or computed, ``neighbors``).
    control : (m, 19) float64
        Bézier ordinates of each macro-element (layout in :mod:`leafsurf.fitting._ct_kernels`),
        computed here and the interpolant's own (writeable).
    """

    _ARRAYS = _TriangulatedSurface._ARRAYS + ("gradients",)

    def __init__(self, points, values, triangles, gradients, *, neighbors=None,
                 edge_rule: str = "mean"):
        super().__init__(points, values, triangles, neighbors)
        self.edge_rule = check_choice(edge_rule, "edge_rule", EDGE_RULES)
        g = check_array(gradients, "gradients", (self.points.shape[0], 2), finite=False)
        used = np.unique(self.triangles)
        if not np.all(np.isfinite(g[used])):
            bad = int(np.count_nonzero(~np.isfinite(g[used]).all(axis=1)))
            raise ValueError(f"gradients: {bad} vertex(es) of the triangulation have "
                             "non-finite gradients")
        self.gradients = _own(g)
        rule = _k.CT_RULE_MEAN if self.edge_rule == "mean" else _k.CT_RULE_SCIPY
        self.control = _k.ct_control_points_all(self.points, self.triangles, self.values,
                                                self.gradients, self.neighbors, rule)

    def _eval(self, tri_index, xs, ys):
        return _k.ct_eval_control_many(self.points, self.triangles, self.control,
                                       tri_index, xs, ys)

    def _grad(self, tri_index, xs, ys):
        return _k.ct_grad_control_many(self.points, self.triangles, self.control,
                                       tri_index, xs, ys)


# --------------------------------------------------------------------------------------
# vertex gradients
# --------------------------------------------------------------------------------------

def _morton_order(xy: np.ndarray) -> np.ndarray:
    """Permutation sorting (m, 2) points along a Z-order (Morton) curve, 16 bits per axis."""
    if xy.shape[0] < 2:
        return np.arange(xy.shape[0])
    lo = xy.min(axis=0)
    span = float(np.ptp(xy, axis=0).max()) or 1.0
    q = ((xy - lo) / span * 65535.0).astype(np.uint64)

    def spread(v):
        v = (v | (v << np.uint64(8))) & np.uint64(0x00FF00FF)
        v = (v | (v << np.uint64(4))) & np.uint64(0x0F0F0F0F)
        v = (v | (v << np.uint64(2))) & np.uint64(0x33333333)
        return (v | (v << np.uint64(1))) & np.uint64(0x55555555)

    return np.argsort(spread(q[:, 0]) | (spread(q[:, 1]) << np.uint64(1)), kind="stable")


def local_quadratic_gradients(xy, z, at, *, k: int = 20, weights=None,
                              tree: cKDTree | None = None) -> np.ndarray:
    """Gradient at query points from a least-squares quadratic fit to the nearest data.

    For each query point the ``k`` nearest data points (by :class:`scipy.spatial.cKDTree`)
    are fitted by a full quadratic ``z ~ a + b dx + c dy + d dx^2 + e dx dy + f dy^2``
    centred on the query point, and ``(b, c)`` is returned.

    Why this estimator for leafsurf: it is *local* -- a vertex's gradient depends only on
    the raw scan near it, not on the triangulation -- so inserting a vertex during greedy
    reduction never changes the other vertices' gradients (with the ``'mean'`` CT rule only
    the triangles around the new vertex change). It is *exact* for quadratic data (so CUB
    then reproduces the quadratic), and with noisy scans the over-determined fit
    (k = 20 points, 6 unknowns) smooths the noise instead of differentiating it.

    Parameters
    ----------
    xy : (n, 2) float
        Data points (x, y) in the fitting frame, n >= 6.
    z : (n,) float
        Data heights.
    at : (m, 2) float
        Where to estimate the gradient (typically the triangulation's vertices).
    k : int
        Number of nearest data points per fit, >= 6 (capped at n).
    weights : (n,) float, optional
        Non-negative weight of each data point (e.g. inverse noise variance).
    tree : cKDTree, optional
        A tree already built on ``xy``, to reuse between calls.

    Returns
    -------
    (m, 2) float64
        ``(dz/dx, dz/dy)`` at each query point.

    Warns
    -----
    NumericalWarning
        If some neighbourhoods are degenerate (collinear or coincident points): the fit
        there drops the dependent terms (e.g. a line fit along a row of points).

    Notes
    -----
    The fits are solved in one compiled loop (numba, :func:`_ct_kernels.lsq_quadratic_fits`)
    by QR of the scaled design matrix; queries are processed in chunks to bound memory.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> xy = rng.random((200, 2))
    >>> z = 1 + 2 * xy[:, 0] - xy[:, 1] + xy[:, 0] * xy[:, 1]
    >>> np.round(local_quadratic_gradients(xy, z, [[0.5, 0.5]]), 12).tolist()
    [[2.5, -0.5]]
    """
    return _local_quadratics(xy, z, at, k=k, weights=weights, tree=tree,
                             name="local_quadratic_gradients")[0]


def local_quadratic_hessians(xy, z, at, *, k: int = 20, weights=None,
                             tree: cKDTree | None = None) -> np.ndarray:
    """Second derivatives at query points, from the same least-squares quadratic fits as
    :func:`local_quadratic_gradients` (same parameters).

    Returns
    -------
    (m, 3) float64
        ``(d2z/dx2, d2z/dxdy, d2z/dy2)`` at each query point (z units per squared xy unit).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> xy = rng.random((200, 2))
    >>> z = xy[:, 0] ** 2 + 3 * xy[:, 0] * xy[:, 1]
    >>> (np.round(local_quadratic_hessians(xy, z, [[0.5, 0.5]]), 9) + 0.0).tolist()
    [[2.0, 3.0, 0.0]]
    """
    return _local_quadratics(xy, z, at, k=k, weights=weights, tree=tree,
                             name="local_quadratic_hessians")[1]


def _local_quadratics(xy, z, at, *, k, weights, tree, name):
    """(gradients (m, 2), Hessians (m, 3)) of the local quadratic fits (see
    :func:`local_quadratic_gradients`)."""
    xy = np.ascontiguousarray(check_array(xy, "xy", (None, 2)))
    n = xy.shape[0]
    z = np.ascontiguousarray(check_array(z, "z", (n,)))
    at = np.ascontiguousarray(check_array(at, "at", (None, 2)))
    if int(k) != k or k < 6:
        raise ValueError(f"k: expected an integer >= 6 (a quadratic has 6 terms), got {k!r}")
    if n < 6:
        raise FittingError(f"{name} needs at least 6 data points, got {n}")
    k = min(int(k), n)
    if weights is None:
        w = np.ones(n)
    else:
        w = np.ascontiguousarray(check_array(weights, "weights", (n,)))
        if np.any(w < 0):
            raise ValueError("weights: expected non-negative values")
    if tree is None:
        tree = cKDTree(xy)
    elif tree.n != n:
        raise ValueError(f"tree: built on {tree.n} points, but xy has {n}")
    out = np.empty((at.shape[0], 2))
    hess = np.empty((at.shape[0], 3))
    order = _morton_order(at)              # nearby queries together: 3-4x fewer cache misses
    low = 0
    for s in range(0, at.shape[0], _CHUNK):
        sel = order[s:s + _CHUNK]
        chunk = np.ascontiguousarray(at[sel])
        _, idx = tree.query(chunk, k=k, workers=query_workers(len(chunk)))
        idx = np.ascontiguousarray(idx.reshape(len(chunk), k), dtype=np.int64)
        g, hh, rank = _k.lsq_quadratic_fits(xy, z, w, idx, chunk, tol.degenerate)
        out[sel] = g
        hess[sel] = hh
        low += int(np.count_nonzero(rank < 6))
    if low:
        import warnings

        warnings.warn(f"{name}: {low} of {at.shape[0]} neighbourhoods "
                      "are degenerate (collinear or coincident); lower-order fits used",
                      NumericalWarning, stacklevel=3)
    return out, hess


def triangulation_gradients(points, values, triangles) -> np.ndarray:
    """Vertex gradients from the triangulation itself: area-weighted mean of the LIN facets.

    The classic estimate (for comparisons): the gradient at a vertex is the mean of the
    gradients of the planes of its incident triangles, weighted by their areas. It depends
    on the triangulation (inserting a vertex changes its neighbours' gradients) and is
    exact only for planes.

    Parameters
    ----------
    points : (n, 2) float
        Vertex positions.
    values : (n,) float
        Heights at the vertices.
    triangles : (m, 3) int
        Vertex indices.

    Returns
    -------
    (n, 2) float64
        NaN for points used by no triangle.
    """
    pts = check_array(points, "points", (None, 2))
    n = pts.shape[0]
    z = check_array(values, "values", (n,))
    tri = _check_triangles(triangles, n)
    p0, p1, p2 = (pts[tri[:, j]] for j in range(3))
    z0, z1, z2 = (z[tri[:, j]] for j in range(3))
    e1 = p1 - p0
    e2 = p2 - p0
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    dz1 = z1 - z0
    dz2 = z2 - z0
    # solve [e1; e2] g = [dz1, dz2] per triangle (Cramer)
    with np.errstate(divide="ignore", invalid="ignore"):
        gx = (dz1 * e2[:, 1] - dz2 * e1[:, 1]) / det
        gy = (e1[:, 0] * dz2 - e2[:, 0] * dz1) / det
    area = 0.5 * np.abs(det)
    good = area > 0
    acc = np.zeros((n, 2))
    wsum = np.zeros(n)
    for j in range(3):
        v = tri[good, j]
        np.add.at(wsum, v, area[good])
        np.add.at(acc[:, 0], v, area[good] * gx[good])
        np.add.at(acc[:, 1], v, area[good] * gy[good])
    with np.errstate(invalid="ignore", divide="ignore"):
        return acc / wsum[:, None]
