"""Approximating leaf surfaces for noisy scans: least-squares vertex values and
data-dependent triangulations.

The greedy reduction (:mod:`leafsurf.fitting.reduce`) builds an *interpolating* surface: it passes
through the heights of the selected points. On a noisy scan those heights carry the noise (and
the greedy rule even prefers the points of largest error, i.e. the noisiest ones). Keeping the
triangulation but choosing the vertex unknowns by least squares over *all* data points gives
an approximating surface that averages the noise out:

* :func:`fit_vertex_values` -- LIN heights, or CUB heights and gradients, by sparse weighted
  least squares on a fixed triangulation (:func:`design_matrix` holds the basis);
  :func:`minimax_values` -- the values of least maximum error, by linear programming, and
  :func:`binding_points`, the only points that can set that maximum.
* :func:`data_dependent_flips` -- Garland & Heckbert's data-dependent triangulation for LIN:
  flip interior edges of convex quadrilaterals while that lowers the error over the data.
* :func:`refine_lin` -- both, alternated; :func:`surface_residuals`,
  :func:`error_summary` and :func:`compare_triangulations` -- the numbers for a benchmark.

Frames and units: everything is in the fitting frame (x, y) of the height field
``z = f(x, y)``, in scan units. A triangulation is given *compactly*: ``vertices_xy (v, 2)``
and ``triangles (m, 3)`` indexing into it, counter-clockwise, non-overlapping (any domain:
non-convex, lobed). :func:`compact_triangulation` turns the point-id triangles of
:class:`leafsurf.fitting.reduce.Reducer` or :func:`leafsurf.fitting.triangulation.triangulate` into that form.

Data points outside the triangulated domain (the outline is simplified, so a few margin points
lie outside it) are given to the triangle of the nearest boundary edge and measured there:
at their projection onto that edge (``outside='project'``, as
:attr:`leafsurf.fitting.reduce.Reducer.errors` measures them; the default for reporting errors), or
by the triangle's patch continued to the point itself (``'extrapolate'``, the default for
fitting, where projecting would bias the boundary heights); ``'drop'`` ignores them.

References: M. Garland, P. S. Heckbert, *Fast polygonal approximation of terrains and height
fields*, CMU-CS-95-181 (1995), section on data-dependent triangulation; N. Dyn, D. Levin,
S. Rippa, *Data dependent triangulations for piecewise linear interpolation*, IMA J. Numer.
Anal. 10 (1990) 137.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> verts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
>>> xy = np.vstack([verts, rng.random((400, 2))])
>>> z = 1.0 + 2.0 * xy[:, 0] - xy[:, 1]
>>> tris = np.array([[0, 1, 2], [0, 2, 3]])
>>> values, _ = fit_vertex_values(xy, z, verts, tris)
>>> np.round(values, 9).tolist()
[1.0, 3.0, 2.0, 0.0]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from ._ct_kernels import ct_control_points_mean, ct_eval
from .._errors import FittingError
from .._tol import tol
from .._validate import check_array, check_choice
from .interpolate import (LinearInterpolant, _check_nondegenerate, _check_triangles,
                          _signed_double_areas, local_quadratic_gradients,
                          triangle_neighbors)

__all__ = [
    "METHODS",
    "OUTSIDE",
    "CRITERIA",
    "compact_triangulation",
    "locate_points",
    "design_matrix",
    "fit_vertex_values",
    "minimax_values",
    "lp_scale",
    "binding_points",
    "surface_residuals",
    "error_summary",
    "data_dependent_flips",
    "refine_lin",
    "compare_triangulations",
]

#: surface types: piecewise linear, Clough–Tocher ('mean' cross-boundary rule)
METHODS = ("lin", "cub")
#: what to do with data points outside the triangulated domain
OUTSIDE = ("project", "extrapolate", "drop")
#: error measures of :func:`data_dependent_flips`
CRITERIA = ("sse", "max")

_CRIT_SSE = 0
_CRIT_MAX = 1
# a flip must lower the quadrilateral's error by more than _FLIP_RTOL of it plus a floor of
# _FLIP_FLOOR * ptp(z) (criterion 'max') or (_FLIP_FLOOR * ptp(z))**2 ('sse'): round-off
# cannot flip back and forth, and gains too small to matter (where the data is flat, or fitted
# exactly) do not cost passes
_FLIP_RTOL = 1e-12
_FLIP_FLOOR = 1e-6


# --------------------------------------------------------------------------------------
# input checks and small helpers
# --------------------------------------------------------------------------------------

def _check_mesh(vertices_xy, triangles) -> tuple[np.ndarray, np.ndarray]:
    """Checked (v, 2) float vertices and (m, 3) int64 CCW, non-degenerate triangles."""
    vxy = np.ascontiguousarray(check_array(vertices_xy, "vertices_xy", (None, 2)))
    tri = _check_triangles(triangles, vxy.shape[0])
    _check_nondegenerate(vxy, tri)
    if np.any(_signed_double_areas(vxy, tri) <= 0):
        bad = int(np.count_nonzero(_signed_double_areas(vxy, tri) <= 0))
        raise ValueError(f"triangles: {bad} triangle(s) are clockwise; expected "
                         "counter-clockwise vertex order")
    return vxy, tri


def _check_neighbors(neighbors, triangles: np.ndarray) -> np.ndarray:
    if neighbors is None:
        return triangle_neighbors(triangles)
    m = triangles.shape[0]
    nb = check_array(neighbors, "neighbors", (m, 3), dtype=np.int64)
    if nb.min() < -1 or nb.max() >= m:
        raise ValueError(f"neighbors: entries must lie in [-1, {m})")
    return np.ascontiguousarray(nb)


def _check_data(xy, z) -> tuple[np.ndarray, np.ndarray]:
    xy = np.ascontiguousarray(check_array(xy, "xy", (None, 2)))
    z = np.ascontiguousarray(check_array(z, "z", (xy.shape[0],)))
    return xy, z


def compact_triangulation(triangles) -> tuple[np.ndarray, np.ndarray]:
    """Renumber triangles given by data point ids into a compact vertex list.

    Parameters
    ----------
    triangles : (m, 3) int
        Triangles as point ids (e.g. :attr:`leafsurf.fitting.reduce.Reducer.triangles`).

    Returns
    -------
    vertex_ids : (v,) int64
        The point ids used, sorted: ``vertices_xy = xy[vertex_ids]``.
    triangles : (m, 3) int64
        The same triangles (same order and orientation) as indices into ``vertex_ids``.

    Examples
    --------
    >>> ids, tris = compact_triangulation([[7, 3, 9], [3, 4, 9]])
    >>> ids.tolist(), tris.tolist()
    ([3, 4, 7, 9], [[2, 0, 3], [0, 1, 3]])
    """
    tri = np.asarray(triangles, dtype=np.int64)
    if tri.ndim != 2 or tri.shape[1] != 3:
        raise ValueError(f"triangles: expected shape (m, 3), got {tuple(tri.shape)}")
    ids, inv = np.unique(tri, return_inverse=True)
    return ids, np.ascontiguousarray(inv.reshape(tri.shape).astype(np.int64))


def _boundary_edges(triangles: np.ndarray, neighbors: np.ndarray) -> np.ndarray:
    """(b, 3) int64 rows (triangle, vertex a, vertex b) of the edges with no neighbour."""
    t, k = np.nonzero(neighbors < 0)
    return np.ascontiguousarray(np.column_stack(
        [t, triangles[t, (k + 1) % 3], triangles[t, (k + 2) % 3]]).astype(np.int64))


@njit(cache=True)
def _nearest_boundary(qx, qy, vxy, bedges, out_t, out_x, out_y):
    """For each query, the nearest boundary edge (brute force) and the projection onto it."""
    for i in range(qx.shape[0]):
        best = np.inf
        for e in range(bedges.shape[0]):
            a = bedges[e, 1]
            b = bedges[e, 2]
            ax, ay = vxy[a, 0], vxy[a, 1]
            ex, ey = vxy[b, 0] - ax, vxy[b, 1] - ay
            s = ((qx[i] - ax) * ex + (qy[i] - ay) * ey) / (ex * ex + ey * ey)
            s = min(1.0, max(0.0, s))
            px = ax + s * ex
            py = ay + s * ey
            d = (qx[i] - px) ** 2 + (qy[i] - py) ** 2
            if d < best:
                best = d
                out_t[i] = bedges[e, 0]
                out_x[i] = px
                out_y[i] = py


def locate_points(xy, vertices_xy, triangles, neighbors=None, *,
                  outside: str = "project") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The triangle of each data point and where the surface is measured for it.

    Parameters
    ----------
    xy : (n, 2) float
        Data points, fitting frame.
    vertices_xy : (v, 2) float
        Triangulation vertices.
    triangles : (m, 3) int
        Counter-clockwise triangles, indices into ``vertices_xy``.
    neighbors : (m, 3) int, optional
        Neighbour table (:func:`leafsurf.fitting.interpolate.triangle_neighbors` if not given).
    outside : {'project', 'extrapolate', 'drop'}
        Points outside the domain: measured at their projection onto the nearest boundary
        edge (in that edge's triangle; as :attr:`leafsurf.fitting.reduce.Reducer.errors`), measured
        at the point itself by that triangle's patch continued beyond the edge
        ('extrapolate'), or dropped (triangle -1).

    Returns
    -------
    tri_index : (n,) int64
        Triangle of each point, -1 for dropped points.
    at : (n, 2) float64
        Where the surface is evaluated for each point: the point itself, except outside
        with 'project': its projection onto the boundary.
    is_outside : (n,) bool
        Points outside the triangulated domain (whatever ``outside`` did with them).
    """
    xy = np.ascontiguousarray(check_array(xy, "xy", (None, 2)))
    vxy, tri = _check_mesh(vertices_xy, triangles)
    nb = _check_neighbors(neighbors, tri)
    check_choice(outside, "outside", OUTSIDE)
    from ._locate import find_triangles

    LinearInterpolant(vxy, np.zeros(len(vxy)), tri, neighbors=nb)    # (its checks)
    # a grid of triangles, not matplotlib's trapezoid map: 0.07 s instead of 2.3 s for
    # 100,000 points, the same triangles (leafsurf.fitting._locate)
    t = find_triangles(vxy, tri, xy[:, 0], xy[:, 1])
    at = xy.copy()
    out = t < 0
    if outside != "drop" and np.any(out):
        sel = np.flatnonzero(out)
        qt = np.empty(len(sel), np.int64)
        qx = np.empty(len(sel))
        qy = np.empty(len(sel))
        _nearest_boundary(np.ascontiguousarray(xy[sel, 0]), np.ascontiguousarray(xy[sel, 1]),
                          vxy, _boundary_edges(tri, nb), qt, qx, qy)
        t[sel] = qt
        if outside == "project":
            at[sel, 0] = qx
            at[sel, 1] = qy
    return t, at, out


# --------------------------------------------------------------------------------------
# the basis: design matrices
# --------------------------------------------------------------------------------------

@njit(cache=True)
def _lin_rows(vxy, tri, tri_index, at, data, cols):
    """Barycentric coordinates (3 per row) of each point in its triangle; zeros if -1."""
    for i in range(tri_index.shape[0]):
        t = tri_index[i]
        if t < 0:
            for j in range(3):
                data[3 * i + j] = 0.0
                cols[3 * i + j] = 0
            continue
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        x0, y0 = vxy[a, 0], vxy[a, 1]
        det = (vxy[b, 0] - x0) * (vxy[c, 1] - y0) - (vxy[c, 0] - x0) * (vxy[b, 1] - y0)
        x = at[i, 0] - x0
        y = at[i, 1] - y0
        b1 = (x * (vxy[c, 1] - y0) - (vxy[c, 0] - x0) * y) / det
        b2 = ((vxy[b, 0] - x0) * y - x * (vxy[b, 1] - y0)) / det
        data[3 * i] = 1.0 - b1 - b2
        data[3 * i + 1] = b1
        data[3 * i + 2] = b2
        cols[3 * i] = a
        cols[3 * i + 1] = b
        cols[3 * i + 2] = c


@njit(cache=True)
def _ct_unit_controls(vxy, tri):
    """(m, 9, 19) Bézier ordinates of each macro-element for the 9 unit vertex vectors.

    Unit ``j`` is vertex ``j // 3`` of the triangle, unknown ``j % 3`` (0: height,
    1: dz/dx, 2: dz/dy). The 'mean' rule makes the element linear in these 9 unknowns.
    """
    m = tri.shape[0]
    out = np.empty((m, 9, 19))
    p = np.empty((3, 2))
    z = np.zeros(3)
    g = np.zeros((3, 2))
    for t in range(m):
        for j in range(3):
            p[j, 0] = vxy[tri[t, j], 0]
            p[j, 1] = vxy[tri[t, j], 1]
        for u in range(9):
            i = u // 3
            kind = u % 3
            z[:] = 0.0
            g[:, :] = 0.0
            if kind == 0:
                z[i] = 1.0
            else:
                g[i, kind - 1] = 1.0
            out[t, u, :] = ct_control_points_mean(p, z, g)
    return out


@njit(cache=True)
def _cub_rows(vxy, tri, tri_index, at, nv, data, cols):
    """CUB basis values (9 per row), columns in block layout [heights | dz/dx | dz/dy]."""
    units = _ct_unit_controls(vxy, tri)
    p = np.empty((3, 2))
    for i in range(tri_index.shape[0]):
        t = tri_index[i]
        if t < 0:
            for u in range(9):
                data[9 * i + u] = 0.0
                cols[9 * i + u] = 0
            continue
        for j in range(3):
            p[j, 0] = vxy[tri[t, j], 0]
            p[j, 1] = vxy[tri[t, j], 1]
        for u in range(9):
            data[9 * i + u] = ct_eval(p, units[t, u], at[i, 0], at[i, 1])
            cols[9 * i + u] = (u % 3) * nv + tri[t, u // 3]


def design_matrix(vertices_xy, triangles, tri_index, at, *, method: str = "lin") -> sp.csr_matrix:
    """The sparse basis matrix of the LIN or CUB surface at given points.

    ``f(at) = A @ u``, with ``u`` the vertex unknowns.

    Parameters
    ----------
    vertices_xy : (v, 2) float
        Triangulation vertices, fitting frame.
    triangles : (m, 3) int
        Counter-clockwise triangles, indices into ``vertices_xy``.
    tri_index : (n,) int
        Triangle of each point, -1 for none (a zero row); see :func:`locate_points`.
    at : (n, 2) float
        Where to evaluate (the point, or its projection onto the boundary).
    method : {'lin', 'cub'}
        ``'lin'``: ``u`` = heights (v,). ``'cub'``: Clough–Tocher with the 'mean' rule,
        ``u = [heights (v,), dz/dx (v,), dz/dy (v,)]`` (block layout, 3v unknowns).

    Returns
    -------
    (n, v) or (n, 3v) scipy.sparse.csr_matrix
        3 (LIN) or 9 (CUB) stored entries per row.
    """
    vxy, tri = _check_mesh(vertices_xy, triangles)
    check_choice(method, "method", METHODS)
    at = np.ascontiguousarray(check_array(at, "at", (None, 2)))
    n = at.shape[0]
    ti = np.ascontiguousarray(check_array(tri_index, "tri_index", (n,), dtype=np.int64))
    if n and (ti.min() < -1 or ti.max() >= tri.shape[0]):
        raise ValueError(f"tri_index: entries must lie in [-1, {tri.shape[0]})")
    nv = vxy.shape[0]
    per = 3 if method == "lin" else 9
    data = np.empty(per * n)
    cols = np.empty(per * n, np.int64)
    if method == "lin":
        _lin_rows(vxy, tri, ti, at, data, cols)
    else:
        _cub_rows(vxy, tri, ti, at, nv, data, cols)
    indptr = np.arange(0, per * n + 1, per, dtype=np.int64)
    ncols = nv if method == "lin" else 3 * nv
    return sp.csr_matrix((data, cols, indptr), shape=(n, ncols))


# --------------------------------------------------------------------------------------
# least-squares vertex values
# --------------------------------------------------------------------------------------

def _edge_length_scale(vxy: np.ndarray, tri: np.ndarray) -> float:
    """RMS edge length: the length that makes gradient unknowns commensurate with heights."""
    e = vxy[np.roll(tri, -1, axis=1)] - vxy[tri]
    return float(np.sqrt(np.mean(np.sum(e ** 2, axis=2))))


def fit_vertex_values(xy, z, vertices_xy, triangles, *, method: str = "lin", gradients=None,
                      weights=None, regularization: float = 1e-6, fit_gradients: bool = True,
                      initial_values=None, neighbors=None, outside: str = "extrapolate",
                      ) -> tuple[np.ndarray, np.ndarray | None]:
    """Vertex heights (LIN), or heights and gradients (CUB), by least squares over the data.

    Minimises, over the vertex unknowns ``u`` (LIN: heights; CUB: heights and gradients),

    ``sum_i w_i (z_i - f_u(x_i, y_i))^2 + lam * |S (u - u0)|^2``

    where ``f_u`` is the surface on the fixed triangulation, the sum runs over all data
    points (see ``outside``), ``u0`` are the initial (interpolating) unknowns and ``S``
    scales the gradient unknowns by the RMS edge length ``h`` (so that ``h * dz/dx`` is a
    height). The Tikhonov term keeps vertices that no data point constrains (a vertex whose
    triangles hold no data, or a CUB gradient with too few points around it) at their
    initial values; it moves a well-determined fit toward ``u0`` by about
    ``regularization * |u - u0|`` (a few 1e-7 of the noise with the default).
    ``lam = regularization * mean(diag(A^T W A))``: relative to the data's weight per unknown.

    Why damping toward the initial fit and not a Laplacian: it is zero for *any* surface the
    data and the initial values agree on, so exact data on a plane (LIN) or a quadratic (CUB,
    exact gradients) is reproduced exactly whatever ``regularization``; a discrete Laplacian
    would bias CUB's quadratics, and on a graph (umbrella) Laplacian even LIN's planes.

    Parameters
    ----------
    xy : (n, 2) float
        Data points, fitting frame (scan units).
    z : (n,) float
        Data heights (scan units).
    vertices_xy : (v, 2) float
        Vertices of the triangulation (e.g. ``Reducer.xy[vertex_ids]``).
    triangles : (m, 3) int
        Counter-clockwise triangles, indices into ``vertices_xy`` (see
        :func:`compact_triangulation`).
    method : {'lin', 'cub'}
        Piecewise linear, or Clough–Tocher with the 'mean' cross-boundary rule (each
        macro-triangle depends only on its own vertices' heights and gradients).
    gradients : (v, 2) float, optional
        CUB only: initial vertex gradients ``(dz/dx, dz/dy)`` (kept as they are with
        ``fit_gradients=False``). Default: :func:`leafsurf.fitting.interpolate.local_quadratic_gradients`
        of the data at the vertices.
    weights : (n,) float, optional
        Non-negative weight of each data point (e.g. inverse noise variance); 0 drops it.
    regularization : float
        Relative Tikhonov weight ``>= 0`` (see above). 0 needs every unknown determined by
        the data.
    fit_gradients : bool
        CUB only: fit the gradients too (3 unknowns per vertex), or keep ``gradients`` and
        fit the heights only.
    initial_values : (v,) float, optional
        The heights the Tikhonov term pulls toward. Default: the height of the nearest data
        point to each vertex -- for vertices that are data points (a greedy selection), the
        interpolating fit.
    neighbors : (m, 3) int, optional
        Neighbour table of ``triangles`` (computed if not given).
    outside : {'extrapolate', 'project', 'drop'}
        Data points outside the triangulated domain (see :func:`locate_points`). The
        default, 'extrapolate', compares them with the nearest boundary triangle's patch
        continued to the point: unbiased, so exact data stays exactly reproduced. 'project'
        compares them with the surface at their projection onto the outline (the
        :class:`~leafsurf.fitting.reduce.Reducer`'s error measure: it biases the boundary heights
        by slope x distance); 'drop' ignores them.

    Returns
    -------
    values : (v,) float64
        Fitted vertex heights.
    gradients : (v, 2) float64 or None
        CUB: the fitted (or, with ``fit_gradients=False``, the given) gradients; LIN: None.

    Raises
    ------
    FittingError
        If the least-squares system is singular (``regularization=0`` with undetermined
        vertices).

    Notes
    -----
    The design matrix (:func:`design_matrix`, 3 or 9 entries per row) is assembled by numba
    kernels; the normal equations ``(A^T W A + lam S^2) du = A^T W (z - A u0)`` are solved
    for the correction ``du`` by a sparse direct factorisation (SuperLU in symmetric mode:
    minimum-degree ordering on ``N + N^T``, diagonal pivots, i.e. a Cholesky-like LU; no
    cholmod needed), followed by one step of iterative refinement on the normal-equation
    residual. About 0.05 s for 10,000 points and 1,000 vertices (CUB: 3,000 unknowns).
    """
    prep = _ls_setup(xy, z, vertices_xy, triangles, method=method, gradients=gradients,
                     initial_values=initial_values, neighbors=neighbors, outside=outside)
    return _ls_solve(prep, weights=weights, regularization=regularization,
                     fit_gradients=fit_gradients)


@dataclass(frozen=True)
class _LeastSquares:
    """What :func:`fit_vertex_values` solves, before the weights: the data, the initial
    unknowns and the design matrix (the triangles located once for repeated solves with
    other weights, as the compact fit's Lawson rounds do)."""

    z: np.ndarray
    vxy: np.ndarray
    tri: np.ndarray
    method: str
    u0: np.ndarray
    g0: np.ndarray | None
    A: sp.csr_matrix                    # (n, v) LIN, (n, 3v) CUB: the full basis
    #: what does not depend on the weights, by ``fit_gradients``: (scaled design matrix, its
    #: transpose, the initial residual, initial unknowns, scales), made by the first solve
    _fixed: dict = field(default_factory=dict, compare=False, repr=False)

    def residuals(self, values: np.ndarray, gradients: np.ndarray | None = None) -> np.ndarray:
        """``z - f(at)`` of the surface with these unknowns (the points as located, so the
        same as :func:`surface_residuals` with the same ``outside``; NaN for dropped ones)."""
        u = values if self.method == "lin" else np.concatenate(
            [values, gradients[:, 0], gradients[:, 1]])
        return self.z - self.A @ u


def _ls_setup(xy, z, vertices_xy, triangles, *, method: str = "lin", gradients=None,
              initial_values=None, neighbors=None, outside: str = "extrapolate"
              ) -> _LeastSquares:
    """The checked inputs and the design matrix of :func:`fit_vertex_values`."""
    xy, z = _check_data(xy, z)
    vxy, tri = _check_mesh(vertices_xy, triangles)
    check_choice(method, "method", METHODS)
    check_choice(outside, "outside", OUTSIDE)
    nv = vxy.shape[0]
    if initial_values is None:
        _, nearest = cKDTree(xy).query(vxy)
        u0 = z[nearest].astype(np.float64)
    else:
        u0 = np.array(check_array(initial_values, "initial_values", (nv,)), dtype=np.float64)
    g0 = None
    if method == "cub":
        if gradients is None:
            g0 = local_quadratic_gradients(xy, z, vxy)
        else:
            g0 = np.array(check_array(gradients, "gradients", (nv, 2)), dtype=np.float64)
    ti, at, _ = locate_points(xy, vxy, tri, neighbors, outside=outside)
    A = design_matrix(vxy, tri, ti, at, method=method)
    return _LeastSquares(z=z, vxy=vxy, tri=tri, method=method, u0=u0, g0=g0, A=A)


def _ls_solve(prep: _LeastSquares, *, weights=None, regularization: float = 1e-6,
              fit_gradients: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`fit_vertex_values` on a prepared problem (:func:`_ls_setup`)."""
    if not (np.isfinite(regularization) and regularization >= 0):
        raise ValueError(f"regularization: expected a finite number >= 0, got {regularization!r}")
    n, nv = len(prep.z), prep.vxy.shape[0]
    w = np.ones(n) if weights is None else check_array(weights, "weights", (n,))
    if np.any(w < 0):
        raise ValueError("weights: expected non-negative values")
    fixed = prep._fixed.get(fit_gradients)
    if fixed is None:
        fixed = prep._fixed[fit_gradients] = _ls_fixed(prep, fit_gradients)
    As, AsT, b, x0, scale = fixed
    N = (AsT @ sp.diags(w) @ As).tocsc()
    diag = N.diagonal()
    lam = regularization * (float(diag.mean()) if diag.size and diag.mean() > 0 else 1.0)
    N = (N + lam * sp.identity(N.shape[0], format="csc")).tocsc()
    rhs = AsT @ (w * b)
    lu = _spd_factor(N)
    dx = _spd_solve(lu, rhs)
    dx = dx + _spd_solve(lu, rhs - N @ dx)        # one step of iterative refinement
    x = x0 + scale * dx
    if prep.method == "lin":
        return x, None
    if not fit_gradients:
        return x, prep.g0
    return x[:nv].copy(), np.column_stack([x[nv:2 * nv], x[2 * nv:]])


def _ls_fixed(prep: _LeastSquares, fit_gradients: bool):
    """The parts of :func:`_ls_solve`'s system that the weights do not change: the design
    matrix in scaled unknowns ``x' = x / scale`` and its transpose, the residual ``b`` of the
    initial unknowns ``x0``, and ``scale`` (made once per problem: the Lawson rounds of the
    compact fit solve the same one with new weights)."""
    z, vxy, tri, method, u0, g0, A = (prep.z, prep.vxy, prep.tri, prep.method, prep.u0,
                                      prep.g0, prep.A)
    nv = vxy.shape[0]
    if method == "lin":
        x0, scale = u0, np.ones(nv)
        b = z - A @ x0
    else:
        b = z - A @ np.concatenate([u0, g0[:, 0], g0[:, 1]])
        if fit_gradients:
            h = _edge_length_scale(vxy, tri)
            x0 = np.concatenate([u0, g0[:, 0], g0[:, 1]])
            scale = np.concatenate([np.ones(nv), np.full(2 * nv, 1.0 / h)])
        else:
            # the gradients are data, not unknowns: their part is already in b
            A = A[:, :nv]
            x0, scale = u0, np.ones(nv)
    # b is the residual of the initial fit: solve for the correction dx = x - x0
    As = A @ sp.diags(scale)                      # unknowns x' = x / scale
    return As, As.T, b, x0, scale


def _spd_factor(N: sp.csc_matrix):
    """Sparse LU of a symmetric positive (semi)definite matrix, as a Cholesky would pivot:
    symmetric minimum-degree ordering, diagonal pivots (SuperLU's symmetric mode)."""
    try:
        lu = splu(N, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                  options={"SymmetricMode": True})
    except RuntimeError as exc:                   # "Factor is exactly singular"
        raise FittingError(_SINGULAR) from exc
    return lu


def _spd_solve(lu, rhs: np.ndarray) -> np.ndarray:
    x = np.asarray(lu.solve(rhs), dtype=np.float64)
    if not np.all(np.isfinite(x)):
        raise FittingError(_SINGULAR)
    return x


_SINGULAR = ("fit_vertex_values: singular least-squares system (some vertices are not "
             "determined by the data; use regularization > 0)")


#: linear programs that must keep errors within a threshold ask HiGHS for (1 - this) x the
#: threshold: room for the solver's feasibility tolerance (relative to unit-size heights, see
#: :func:`lp_scale`)
LP_MARGIN = 1e-4


def lp_scale(b) -> float:
    """The factor that brings a linear program's heights ``b`` near unit size for HiGHS.

    HiGHS's feasibility and optimality tolerances are absolute (1e-7): heights of a scan in
    metres (a leaf's ~0.01) or smaller would sit at that level. Returns a power of two
    ``2**k`` (exact in floating point) with ``max |b| / 2**k`` near 1, or 1.0 when
    ``max |b|`` is already within ``[2**-4, 2**13]`` (scans in mm or um: their programs are
    solved as given)."""
    m = float(np.max(np.abs(b), initial=0.0))
    if not (m > 0 and np.isfinite(m)) or 2.0 ** -4 <= m <= 2.0 ** 13:
        return 1.0
    return float(2.0 ** np.round(np.log2(m)))


def _minimax_rows(A: sp.csr_matrix) -> sp.csc_matrix:
    """The inequality rows ``[[A, -1], [-A, -1]]`` (2n, k + 1) of the minimax program, in
    CSC: column by column, the stored entries of ``A``'s column (explicit zeros included),
    then their negatives ``n`` rows down, and the error's column of -1. The arrays
    ``sp.vstack([sp.hstack([A, -col]), sp.hstack([-A, -col])]).tocsc()`` gives, built
    directly (its sparse stacking cost more than HiGHS's solve on the decimation's small
    programs)."""
    n, k = A.shape
    ac = A.tocsc()
    ac.sort_indices()
    counts = np.diff(ac.indptr)
    indptr = np.zeros(k + 2, np.int64)
    indptr[1:k + 1] = np.cumsum(2 * counts)
    indptr[k + 1] = indptr[k] + 2 * n
    starts = np.repeat(indptr[:k], counts) if k else np.zeros(0, np.int64)
    pos = np.arange(ac.nnz) - np.repeat(ac.indptr[:k], counts) + starts
    width = np.repeat(counts, counts)
    indices = np.empty(indptr[-1], np.int64)
    data = np.empty(indptr[-1])
    indices[pos], data[pos] = ac.indices, ac.data
    indices[pos + width], data[pos + width] = ac.indices + n, -ac.data
    indices[indptr[k]:] = np.arange(2 * n)
    data[indptr[k]:] = -1.0
    return sp.csc_matrix((data, indices, indptr), shape=(2 * n, k + 1))


def minimax_values(A, b, *, max_iterations: int | None = None):
    """Unknowns ``x`` minimising ``max |b - A x|``: the minimax (Chebyshev) fit, by linear
    programming (HiGHS, :func:`leafsurf.fitting._highs.linprog`; unknowns ``x`` and the
    error ``e``, ``-e <= b - A x <= e``).

    (Solving on a growing subset of the rows, adding the violated ones, was tried here on a
    300,000-point leaf: the near-active rows are many and spread over every triangle, and
    without warm starts the rounds cost as much as one program over all rows. The exact
    solver's :func:`leafsurf.fitting._chebyshev.chebyshev_rows` does it with warm starts;
    the compact fit asks HiGHS only for the values it keeps.)

    Parameters
    ----------
    A : (n, k) sparse or dense
        The linear map (e.g. :func:`design_matrix`).
    b : (n,) float
        Targets.
    max_iterations : int, optional
        Simplex iterations the solver may take (a count, so the answer does not depend on the
        machine's load); default: no limit.

    Returns
    -------
    (x, e) or None
        The values and their maximum error, or None if the solver did not finish.
    """
    from ._highs import free_then_box, linprog

    A = sp.csr_matrix(A)
    b = np.asarray(b, float)
    n, k = A.shape
    a_ub = _minimax_rows(A)
    scale = lp_scale(b)                       # the solution scales with b: x(b / s) = x(b) / s
    res = linprog(np.r_[np.zeros(k), 1.0], A_ub=a_ub, b_ub=np.r_[b, -b] / scale,
                  bounds=free_then_box(k, 1, np.inf), max_iterations=max_iterations)
    if res.status != 0:
        return None
    x = res.x[:k] * scale
    return x, float(np.abs(b - A @ x).max(initial=0.0))


def binding_points(tri_index, at, z, *, keep=None,
                   cache: dict[bytes, np.ndarray] | None = None) -> np.ndarray:
    """The points that can bind a LIN surface's maximum error: per triangle, the vertices
    of the convex hull of its points lifted to (x, y, z).

    Over one triangle a LIN surface is a plane, and the largest ``z - plane`` (and
    ``plane - z``) over a set of points is attained at a vertex of their upper (lower)
    convex hull, whatever the plane: the other points can never set the maximum error, so
    a minimax program needs only these rows (exact; 10-20x fewer on a smooth dense scan).

    Parameters
    ----------
    tri_index : (n,) int
        Triangle of each point (:func:`locate_points`).
    at : (n, 2) float
        Where each point is measured.
    z : (n,) float
        Its target height.
    keep : (n,) bool, optional
        Points to keep in any case (e.g. those measured on the outline, whose hull in a
        triangle is degenerate).
    cache : dict, optional
        Hulls already computed, by the bytes of a triangle's lifted points (in the order
        given): a triangle whose points, positions and heights are the same as in an earlier
        call (the nested triangulations of a bisection share most of theirs) is looked up,
        not recomputed; the answer is the same.

    Returns
    -------
    (m,) int
        Sorted point indices.
    """
    from scipy.spatial import ConvexHull, QhullError

    ti = np.asarray(tri_index, np.int64)
    pts = np.column_stack([np.asarray(at, float), np.asarray(z, float)])
    out = [np.flatnonzero(keep)] if keep is not None else []
    order = np.argsort(ti, kind="stable")
    starts = np.flatnonzero(np.r_[True, ti[order][1:] != ti[order][:-1]])
    for a, b in zip(starts, np.r_[starts[1:], len(order)]):
        rows = order[a:b]
        if len(rows) <= 8:
            out.append(rows)
            continue
        key = None
        if cache is not None:
            key = pts[rows].tobytes()
            hit = cache.get(key)
            if hit is not None:
                out.append(rows[hit])
                continue
        try:
            where = ConvexHull(pts[rows]).vertices
        except (QhullError, ValueError):                    # flat or degenerate: keep all
            where = np.arange(len(rows))
        if key is not None:
            cache[key] = where
        out.append(rows[where])
    return np.unique(np.concatenate(out)) if out else np.zeros(0, np.int64)


def surface_residuals(xy, z, vertices_xy, values, triangles, *, method: str = "lin",
                      gradients=None, neighbors=None, outside: str = "project") -> np.ndarray:
    """Vertical residuals ``z - f(x, y)`` of the data against a LIN or CUB surface.

    Parameters
    ----------
    xy : (n, 2) float
        Data points, fitting frame.
    z : (n,) float
        Data heights.
    vertices_xy : (v, 2) float
        Triangulation vertices.
    values : (v,) float
        Vertex heights.
    triangles : (m, 3) int
        Counter-clockwise triangles, indices into ``vertices_xy``.
    method : {'lin', 'cub'}
        Surface type (CUB: Clough–Tocher, 'mean' rule).
    gradients : (v, 2) float
        Vertex gradients, required for CUB.
    neighbors : (m, 3) int, optional
        Neighbour table (computed if not given).
    outside : {'project', 'extrapolate', 'drop'}
        See :func:`locate_points`; dropped points get NaN.

    Returns
    -------
    (n,) float64
        Signed residuals (scan units), NaN for dropped points.
    """
    xy, z = _check_data(xy, z)
    vxy, tri = _check_mesh(vertices_xy, triangles)
    check_choice(method, "method", METHODS)
    nv = vxy.shape[0]
    u = check_array(values, "values", (nv,))
    if method == "cub":
        if gradients is None:
            raise ValueError("gradients: required for method='cub'")
        g = check_array(gradients, "gradients", (nv, 2))
        u = np.concatenate([u, g[:, 0], g[:, 1]])
    ti, at, _ = locate_points(xy, vxy, tri, neighbors, outside=outside)
    r = z - design_matrix(vxy, tri, ti, at, method=method) @ u
    r[ti < 0] = np.nan
    return r


def error_summary(residuals) -> dict[str, float]:
    """Max, RMS and sum of squares of residuals (NaN entries ignored).

    Parameters
    ----------
    residuals : (n,) float
        Vertical residuals, scan units.

    Returns
    -------
    dict
        ``{'max': max |r|, 'rms': sqrt(mean r^2), 'sse': sum r^2, 'n': count}``.

    Examples
    --------
    >>> error_summary([3.0, -4.0, np.nan])
    {'max': 4.0, 'rms': 3.5355339059327378, 'sse': 25.0, 'n': 2}
    """
    r = np.asarray(residuals, dtype=np.float64)
    r = r[np.isfinite(r)]
    if r.size == 0:
        return {"max": float("nan"), "rms": float("nan"), "sse": 0.0, "n": 0}
    return {"max": float(np.abs(r).max()), "rms": float(np.sqrt(np.mean(r * r))),
            "sse": float(np.sum(r * r)), "n": int(r.size)}


# --------------------------------------------------------------------------------------
# data-dependent triangulation (LIN edge flips)
# --------------------------------------------------------------------------------------

@njit(cache=True, inline="always")
def _area2(vxy, a, b, c):
    return ((vxy[b, 0] - vxy[a, 0]) * (vxy[c, 1] - vxy[a, 1])
            - (vxy[c, 0] - vxy[a, 0]) * (vxy[b, 1] - vxy[a, 1]))


@njit(cache=True, inline="always")
def _proper(vxy, a, b, c, rtol):
    """Counter-clockwise with area above the degeneracy tolerance (as interpolate checks)."""
    d2 = 0.0
    for (p, q) in ((a, b), (b, c), (c, a)):
        d2 = max(d2, (vxy[p, 0] - vxy[q, 0]) ** 2 + (vxy[p, 1] - vxy[q, 1]) ** 2)
    return _area2(vxy, a, b, c) > rtol * d2


@njit(cache=True, inline="always")
def _plane_err(vxy, vz, a, b, c, x, y, zp):
    """|zp - plane(a, b, c)(x, y)|."""
    x0, y0 = vxy[a, 0], vxy[a, 1]
    det = (vxy[b, 0] - x0) * (vxy[c, 1] - y0) - (vxy[c, 0] - x0) * (vxy[b, 1] - y0)
    dx = x - x0
    dy = y - y0
    b1 = (dx * (vxy[c, 1] - y0) - (vxy[c, 0] - x0) * dy) / det
    b2 = ((vxy[b, 0] - x0) * dy - dx * (vxy[b, 1] - y0)) / det
    return abs(zp - ((1.0 - b1 - b2) * vz[a] + b1 * vz[b] + b2 * vz[c]))


@njit(cache=True, inline="always")
def _min_angle(vxy, a, b, c):
    """The smallest interior angle of triangle (a, b, c), radians."""
    best = np.pi
    for (p, q, r) in ((a, b, c), (b, c, a), (c, a, b)):
        ux, uy = vxy[q, 0] - vxy[p, 0], vxy[q, 1] - vxy[p, 1]
        wx, wy = vxy[r, 0] - vxy[p, 0], vxy[r, 1] - vxy[p, 1]
        best = min(best, np.arctan2(abs(ux * wy - uy * wx), ux * wx + uy * wy))
    return best


@njit(cache=True)
def _tri_error(t, tv, vxy, vz, head, nxt, px, py, pz):
    """(sse, max) of the points of triangle t."""
    sse = 0.0
    mx = 0.0
    p = head[t]
    a, b, c = tv[t, 0], tv[t, 1], tv[t, 2]
    while p >= 0:
        e = _plane_err(vxy, vz, a, b, c, px[p], py[p], pz[p])
        sse += e * e
        mx = max(mx, e)
        p = nxt[p]
    return sse, mx


@njit(cache=True)
def _link_points(tri_index, head, nxt):
    for p in range(tri_index.shape[0] - 1, -1, -1):
        t = tri_index[p]
        if t >= 0:
            nxt[p] = head[t]
            head[t] = p


@njit(cache=True)
def _index_in(tv, t, v):
    for j in range(3):
        if tv[t, j] == v:
            return j
    return -1


@njit(cache=True, inline="always")
def _side_of(vxy, a, d, x, y):
    """True if (x, y) is strictly left of the directed line a -> d."""
    return ((vxy[d, 0] - vxy[a, 0]) * (y - vxy[a, 1])
            - (vxy[d, 1] - vxy[a, 1]) * (x - vxy[a, 0])) > 0.0


@njit(cache=True)
def _try_flip(t, k, vxy, vz, tv, tn, tc, px, py, pz, head, nxt, tsse, tmax, criterion,
              rtol_area, rtol_gain, floor, band, min_angle):
    """Flip edge k of triangle t if that lowers the error, keeps every point's error
    within ``band`` (or, where one was already past it, not above the quadrilateral's old
    maximum) and makes no angle under ``min_angle`` (radians) sharper than the old pair's
    sharpest; return the neighbour's slot or -1.

    Triangle t = (a, b, c) with edge k = (b, c) opposite a, neighbour u = (d, c, b) across
    it. The flip replaces them by t' = (a, b, d) and u' = (a, d, c), in the same slots.
    """
    u = tn[t, k]
    if u < 0 or tc[t, k]:
        return -1
    a = tv[t, k]
    b = tv[t, (k + 1) % 3]
    c = tv[t, (k + 2) % 3]
    j = _index_in(tn, u, t)                       # position of t among u's neighbours
    if j < 0:
        return -1
    d = tv[u, j]
    if not (_proper(vxy, a, b, d, rtol_area) and _proper(vxy, a, d, c, rtol_area)):
        return -1                                 # not strictly convex: the flip would fold
    # errors after the flip, from both triangles' points
    s1 = 0.0
    m1 = 0.0
    s2 = 0.0
    m2 = 0.0
    for src in (t, u):
        p = head[src]
        while p >= 0:
            if _side_of(vxy, a, d, px[p], py[p]):
                e = _plane_err(vxy, vz, a, d, c, px[p], py[p], pz[p])
                s2 += e * e
                m2 = max(m2, e)
            else:
                e = _plane_err(vxy, vz, a, b, d, px[p], py[p], pz[p])
                s1 += e * e
                m1 = max(m1, e)
            p = nxt[p]
    if criterion == _CRIT_SSE:
        old = tsse[t] + tsse[u]
        new = s1 + s2
    else:
        old = max(tmax[t], tmax[u])
        new = max(m1, m2)
    if not (new < old - rtol_gain * old - floor):
        return -1
    if max(m1, m2) > max(band, tmax[t], tmax[u]):
        return -1
    if min_angle > 0.0:                           # no new sliver (below min_angle, and
        new_angle = min(_min_angle(vxy, a, b, d), _min_angle(vxy, a, d, c))
        if new_angle < min(min_angle, _min_angle(vxy, a, b, c), _min_angle(vxy, d, c, b)):
            return -1                             # sharper than the old pair's sharpest)
    # neighbours and constraint flags of the four outer edges
    jc = (j + 1) % 3                              # u = (d, c, b), rotated
    if tv[u, jc] != c:
        jc = (j + 2) % 3
    jb = 3 - j - jc
    n_tb = tn[t, (k + 1) % 3]                     # across (c, a), opposite b in t
    n_tc = tn[t, (k + 2) % 3]                     # across (a, b), opposite c in t
    n_uc = tn[u, jc]                              # across (b, d), opposite c in u
    n_ub = tn[u, jb]                              # across (d, c), opposite b in u
    c_tb = tc[t, (k + 1) % 3]
    c_tc = tc[t, (k + 2) % 3]
    c_uc = tc[u, jc]
    c_ub = tc[u, jb]
    tv[t, 0], tv[t, 1], tv[t, 2] = a, b, d
    tn[t, 0], tn[t, 1], tn[t, 2] = n_uc, u, n_tc
    tc[t, 0], tc[t, 1], tc[t, 2] = c_uc, False, c_tc
    tv[u, 0], tv[u, 1], tv[u, 2] = a, d, c
    tn[u, 0], tn[u, 1], tn[u, 2] = n_ub, n_tb, t
    tc[u, 0], tc[u, 1], tc[u, 2] = c_ub, c_tb, False
    if n_uc >= 0:
        tn[n_uc, _index_in(tn, n_uc, u)] = t
    if n_tb >= 0:
        tn[n_tb, _index_in(tn, n_tb, t)] = u
    # redistribute the points
    pt = head[t]
    pu = head[u]
    head[t] = -1
    head[u] = -1
    for start in (pt, pu):
        p = start
        while p >= 0:
            q = nxt[p]
            dst = u if _side_of(vxy, a, d, px[p], py[p]) else t
            nxt[p] = head[dst]
            head[dst] = p
            p = q
    tsse[t] = s1
    tmax[t] = m1
    tsse[u] = s2
    tmax[u] = m2
    return u


@njit(cache=True)
def _flip_passes(vxy, vz, tv, tn, tc, px, py, pz, head, nxt, tsse, tmax, criterion,
                 max_passes, rtol_area, rtol_gain, floor, band, min_angle):
    """Garland–Heckbert edge flips. Returns (flips, passes, converged).

    A pass sweeps every interior edge once; after each flip the four outer edges of the
    quadrilateral are re-tried at once (depth-first, from a bounded stack), so improvements
    propagate within the pass. Converged = a whole pass flipped nothing.
    """
    m = tv.shape[0]
    for t in range(m):
        tsse[t], tmax[t] = _tri_error(t, tv, vxy, vz, head, nxt, px, py, pz)
    cap = 8 * m + 8
    st = np.empty(cap, np.int64)
    sk = np.empty(cap, np.int64)
    flips = 0
    passes = 0
    converged = False
    while passes < max_passes:
        passes += 1
        nflip = 0
        for t0 in range(m):
            for k0 in range(3):
                u0 = tn[t0, k0]
                if u0 < t0:                       # boundary, or seen from the other side
                    continue
                ns = 1
                st[0] = t0
                sk[0] = k0
                while ns > 0:
                    ns -= 1
                    t = st[ns]
                    k = sk[ns]
                    u = _try_flip(t, k, vxy, vz, tv, tn, tc, px, py, pz, head, nxt, tsse,
                                  tmax, criterion, rtol_area, rtol_gain, floor, band,
                                  min_angle)
                    if u < 0:
                        continue
                    nflip += 1
                    if ns + 4 <= cap:             # outer edges: t' (b,d), (a,b); u' (d,c), (c,a)
                        st[ns], sk[ns] = t, 0
                        st[ns + 1], sk[ns + 1] = t, 2
                        st[ns + 2], sk[ns + 2] = u, 0
                        st[ns + 3], sk[ns + 3] = u, 1
                        ns += 4
        flips += nflip
        if nflip == 0:
            converged = True
            break
    return flips, passes, converged


def _constraint_mask(triangles: np.ndarray, constrained) -> np.ndarray:
    """(m, 3) bool: edge k of triangle t (opposite vertex k) is in ``constrained``."""
    m = triangles.shape[0]
    mask = np.zeros((m, 3), dtype=np.bool_)
    if constrained is None:
        return mask
    c = np.asarray(constrained, dtype=np.int64)
    if c.size == 0:
        return mask
    if c.ndim != 2 or c.shape[1] != 2:
        raise ValueError(f"constrained: expected shape (c, 2) vertex pairs, got {tuple(c.shape)}")
    big = int(max(triangles.max(), c.max())) + 1
    keys = np.sort(c, axis=1) @ np.array([big, 1], dtype=np.int64)
    for k in range(3):
        a = triangles[:, (k + 1) % 3]
        b = triangles[:, (k + 2) % 3]
        mask[:, k] = np.isin(np.minimum(a, b) * big + np.maximum(a, b), keys)
    return mask


def data_dependent_flips(xy, z, vertices_xy, values, triangles, neighbors=None, *,
                         constrained=None, max_passes: int = 10, criterion: str = "sse",
                         band: float = np.inf, min_angle: float = 0.0,
                         ) -> tuple[np.ndarray, np.ndarray, dict]:
    """Data-dependent triangulation of a LIN surface by edge flips (Garland & Heckbert).

    For each interior, non-constrained edge whose two triangles form a strictly convex
    quadrilateral, the diagonal is flipped when the two new triangles fit the data points
    inside the quadrilateral better: smaller sum of squared vertical errors (``'sse'``) or
    smaller maximum vertical error (``'max'``), by more than a relative ``1e-12``. Passes
    over all edges (each flip re-trying the four outer edges of its quadrilateral at once)
    repeat until one flips nothing (or ``max_passes``). Every flip lowers the
    total SSE (or, for ``'max'``, the sorted list of per-triangle maxima), so it terminates;
    the result is a fixed point: calling again flips nothing.

    Parameters
    ----------
    xy : (n, 2) float
        Data points, fitting frame (scan units).
    z : (n,) float
        Data heights.
    vertices_xy : (v, 2) float
        Triangulation vertices.
    values : (v,) float
        Vertex heights of the LIN surface (interpolated or fitted, :func:`fit_vertex_values`).
    triangles : (m, 3) int
        Counter-clockwise triangles, indices into ``vertices_xy``.
    neighbors : (m, 3) int, optional
        ``neighbors[t, k]`` = triangle across the edge opposite vertex k, -1 on the outline.
    constrained : (c, 2) int, optional
        Further edges (vertex pairs, either order) never to flip, e.g. a midrib. Boundary
        (outline) edges are never flipped anyway.
    max_passes : int
        Upper bound on the passes over all edges.
    criterion : {'sse', 'max'}
        The error a flip must lower.
    band : float
        No flip takes a point's vertical error above this (scan units; a quadrilateral
        already past it may flip if its maximum does not rise): flips for a smaller RMS that
        keep a fit within its accuracy. Default: no limit.
    min_angle : float
        Degrees: no flip makes a triangle with an angle under this that is sharper than
        the sharpest angle of the two it replaces (no new slivers, which fold when the
        leaf is bent). Default 0: any shape.

    Returns
    -------
    triangles : (m, 3) int64
        The new triangles, counter-clockwise (same count, same vertices, same outline).
    neighbors : (m, 3) int64
        Their neighbour table.
    info : dict
        ``n_flips``, ``n_passes``, ``converged`` (a pass without flips was reached), and
        ``before`` / ``after``: :func:`error_summary` dicts of the data points inside the
        domain. Points outside it are left out: measured at their projection on the
        (unchanged) outline, their LIN errors do not depend on the flips.

    Examples
    --------
    >>> verts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    >>> tris = np.array([[0, 1, 2], [0, 2, 3]])          # diagonal 0-2
    >>> xy = np.array([[0.6, 0.4], [0.4, 0.6], [0.5, 0.5]])
    >>> values = np.array([0.0, 1.0, 0.0, 1.0])         # a ridge along 1-3
    >>> new, _, info = data_dependent_flips(xy, np.ones(3), verts, values, tris)
    >>> new.tolist(), info["n_flips"]
    ([[1, 2, 3], [1, 3, 0]], 1)
    """
    xy, z = _check_data(xy, z)
    vxy, tri = _check_mesh(vertices_xy, triangles)
    nv = vxy.shape[0]
    vz = np.ascontiguousarray(check_array(values, "values", (nv,)))
    nb = _check_neighbors(neighbors, tri)
    crit = check_choice(criterion, "criterion", CRITERIA)
    if int(max_passes) != max_passes or max_passes < 0:
        raise ValueError(f"max_passes: expected an integer >= 0, got {max_passes!r}")
    if not float(band) >= 0:
        raise ValueError(f"band: expected a length >= 0, got {band!r}")
    if not 0 <= float(min_angle) < 60:
        raise ValueError(f"min_angle: expected degrees in [0, 60), got {min_angle!r}")
    ti, _, _ = locate_points(xy, vxy, tri, nb, outside="drop")
    inside = ti >= 0
    before = error_summary(np.where(inside, surface_residuals(
        xy, z, vxy, vz, tri, neighbors=nb, outside="drop"), np.nan))
    m = tri.shape[0]
    tv = tri.copy()
    tn = nb.copy()
    tc = _constraint_mask(tri, constrained)
    head = np.full(m, -1, np.int64)
    nxt = np.full(len(z), -1, np.int64)
    _link_points(ti, head, nxt)
    floor = _FLIP_FLOOR * float(np.ptp(z)) if len(z) else 0.0
    flips, passes, converged = _flip_passes(
        vxy, vz, tv, tn, tc, np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1]),
        z, head, nxt, np.zeros(m), np.zeros(m), _CRIT_SSE if crit == "sse" else _CRIT_MAX,
        int(max_passes), tol.degenerate, _FLIP_RTOL, floor * floor if crit == "sse" else floor,
        float(band), np.radians(float(min_angle)))
    r = np.full(len(z), np.nan)
    if np.any(inside):
        r[inside] = surface_residuals(xy[inside], z[inside], vxy, vz, tv, neighbors=tn,
                                      outside="project")
    info = {"n_flips": int(flips), "n_passes": int(passes), "converged": bool(converged),
            "before": before, "after": error_summary(r)}
    return tv, tn, info


# --------------------------------------------------------------------------------------
# combinations and comparisons
# --------------------------------------------------------------------------------------

def refine_lin(xy, z, vertices_xy, triangles, *, iterations: int = 3, weights=None,
               regularization: float = 1e-6, initial_values=None, neighbors=None,
               constrained=None, criterion: str = "sse", outside: str = "extrapolate",
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Approximating LIN fit: alternate least-squares heights and data-dependent flips.

    Each iteration fits the heights on the current triangulation
    (:func:`fit_vertex_values`), then flips edges for those heights
    (:func:`data_dependent_flips`); it stops early when no edge flips. The last step is a
    height fit, so the heights are optimal for the returned triangulation.

    Parameters
    ----------
    xy, z, vertices_xy, triangles, weights, regularization, initial_values, neighbors, outside
        As for :func:`fit_vertex_values`.
    iterations : int
        Maximum number of (fit, flip) rounds.
    constrained, criterion
        As for :func:`data_dependent_flips`.

    Returns
    -------
    values : (v,) float64
        Fitted heights.
    triangles : (m, 3) int64
        The data-dependent triangulation.
    neighbors : (m, 3) int64
        Its neighbour table.
    info : dict
        ``n_flips`` (per round, list) and ``residuals``: :func:`error_summary` of the final
        surface's residuals, outside points measured at their projection (``'project'``,
        as :class:`~leafsurf.fitting.reduce.Reducer` does) whatever ``outside`` the fit used.
    """
    vxy, tri = _check_mesh(vertices_xy, triangles)
    nb = _check_neighbors(neighbors, tri)
    flips = []
    values = initial_values
    for _ in range(int(iterations)):
        values, _ = fit_vertex_values(xy, z, vxy, tri, weights=weights,
                                      regularization=regularization, initial_values=values,
                                      neighbors=nb, outside=outside)
        tri, nb, fi = data_dependent_flips(xy, z, vxy, values, tri, nb,
                                           constrained=constrained, criterion=criterion)
        flips.append(fi["n_flips"])
        if fi["n_flips"] == 0:
            break
    if not flips or flips[-1]:
        values, _ = fit_vertex_values(xy, z, vxy, tri, weights=weights,
                                      regularization=regularization, initial_values=values,
                                      neighbors=nb, outside=outside)
    res = surface_residuals(xy, z, vxy, values, tri, neighbors=nb, outside="project")
    return values, tri, nb, {"n_flips": flips, "residuals": error_summary(res)}


def compare_triangulations(xy, z, vertices_xy, values, triangulations: Mapping[str, np.ndarray],
                           *, refit: bool = False, truth=None, outside: str = "project",
                           ) -> dict[str, dict]:
    """Error table of LIN surfaces on several triangulations of the same vertices.

    Parameters
    ----------
    xy : (n, 2) float
        Data points, fitting frame.
    z : (n,) float
        Data heights.
    vertices_xy : (v, 2) float
        The common vertices.
    values : (v,) float
        Vertex heights (used as they are, or as the initial values with ``refit``).
    triangulations : mapping of str to (m, 3) int
        Named triangulations, e.g. ``{'delaunay': r.triangles, 'data-dependent': flipped}``
        (compact indices, counter-clockwise).
    refit : bool
        Fit the heights by least squares on each triangulation first.
    truth : (n,) float, optional
        Noise-free heights at the data points: adds ``truth_max`` / ``truth_rms`` (errors of
        the surface against the truth).
    outside : {'project', 'extrapolate', 'drop'}
        How the residuals count points outside the domain (:func:`locate_points`); a refit
        always uses 'extrapolate'.

    Returns
    -------
    dict of str to dict
        Per triangulation: ``max``, ``rms``, ``sse``, ``n`` of the residuals against the
        data (:func:`error_summary`), plus ``truth_max``, ``truth_rms`` if ``truth`` is
        given.
    """
    xy, z = _check_data(xy, z)
    out = {}
    for name, tri in triangulations.items():
        u = values
        if refit:
            u, _ = fit_vertex_values(xy, z, vertices_xy, tri, initial_values=values)
        row = error_summary(surface_residuals(xy, z, vertices_xy, u, tri, outside=outside))
        if truth is not None:
            tz = check_array(truth, "truth", (len(z),))
            e = error_summary(surface_residuals(xy, tz, vertices_xy, u, tri, outside=outside))
            row["truth_max"], row["truth_rms"] = e["max"], e["rms"]
        out[name] = row
    return out
