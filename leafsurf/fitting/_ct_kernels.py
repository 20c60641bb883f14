"""Numba kernels for the piecewise linear (LIN) and Clough–Tocher (CUB) leaf surfaces,
and for the local least-squares vertex gradients.

Every function here is ``@njit(cache=True)`` and takes only float64 scalars and small
float64/int64 arrays, so it can be called from other numba code (the greedy reduction
calls the per-triangle kernels with the ``'mean'`` edge rule) as well as from Python.

Frames and conventions
----------------------
All coordinates are in the fitting frame (x, y) of the height field ``z = f(x, y)``.
A triangle is given as ``p : (3, 2) float64``, its vertices ``V0, V1, V2`` in rows (either
orientation works; leafsurf triangulations are counter-clockwise). ``z : (3,)`` are the
vertex heights, ``g : (3, 2)`` the vertex gradients ``(dz/dx, dz/dy)``.

The Clough–Tocher macro-element
-------------------------------
The triangle is split at its centroid ``C`` into three micro-triangles; micro-triangle ``m``
is the one *opposite* vertex ``Vm``, i.e. ``(Va, Vb, C)`` with ``a = m+1, b = m+2 (mod 3)``.
On each micro-triangle the surface is a cubic in Bernstein–Bézier form. The 19 distinct
Bézier ordinates of the macro-element are stored in a ``(19,)`` array ``c`` in this layout
(``i`` = vertex index, ``k`` = edge index, edge ``k`` being the edge opposite ``Vk``)::

    c[0 + i]   A_i  vertex ordinate                      (= z_i)
    c[3 + i]   B_i  on edge Vi -> V(i+1), next to Vi     (= z_i + g_i.(V(i+1) - Vi) / 3)
    c[6 + i]   C_i  on edge Vi -> V(i-1), next to Vi     (= z_i + g_i.(V(i-1) - Vi) / 3)
    c[9 + i]   D_i  on spoke Vi -> C, next to Vi          (mean of A_i, B_i, C_i)
    c[12 + k]  E_k  inner ordinate of micro-triangle k    (set by the cross-edge rule)
    c[15 + i]  F_i  on spoke Vi -> C, next to C           (mean of D_i, E_(i+1), E_(i+2))
    c[18]      G    centroid ordinate                     (mean of F_0, F_1, F_2)

``D``, ``F`` and ``G`` are the C1 conditions across the three inner spokes. ``E_k`` fixes the
derivative across edge ``k`` in a direction ``d_k = (C - Va) + w_k (Vb - Va)``: the cubic's
derivative along ``d_k`` is made *linear* along the edge. Two triangles sharing an edge that
use parallel directions therefore agree on the cross-edge derivative: the surface is C1.
The edge weights ``w`` choose the direction:

* ``'mean'`` rule (:func:`ct_edge_weights_mean`): ``d_k`` is the edge normal, so the normal
  derivative is linear along the edge (its midpoint value is the mean of the end values).
  The element depends only on its own three vertices: what the greedy reduction needs.
* ``'scipy'`` rule (:func:`ct_edge_weight_toward`): ``d_k`` points to the neighbour's
  centroid (affine invariant); on a boundary edge, where there is no neighbour, toward the
  triangle's own centroid from the edge midpoint: ``w_k = -1/2``
  (:data:`CT_BOUNDARY_WEIGHT`, as in current scipy and the installed 1.17; older scipy
  releases used -2/3, a direction parallel to ``Vk - Vb`` that depends on vertex order).

Evaluation uses the extended barycentric coordinates: with ``b`` the macro barycentric
coordinates of the point and ``m = argmin b``, the point lies in micro-triangle ``m`` with
coordinates ``(b_a - b_m, b_b - b_m, 3 b_m)``. Points outside the triangle are extrapolated
by the polynomial of the nearest micro-patch (no check is made here).

References: P. Alfeld, CAGD 1 (1984) 169; G. Farin, CAGD 3 (1986) 83; the edge rules follow
scipy's ``CloughTocher2DInterpolator`` (``_clough_tocher_2d_single``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "CT_NCONTROL",
    "CT_RULE_MEAN",
    "CT_RULE_SCIPY",
    "CT_BOUNDARY_WEIGHT",
    "barycentric",
    "plane_eval",
    "plane_grad",
    "lin_eval_many",
    "lin_grad_many",
    "ct_edge_weights_mean",
    "ct_edge_weight_toward",
    "ct_control_points",
    "ct_control_points_mean",
    "ct_eval",
    "ct_eval_grad",
    "ct_eval_grad_micro",
    "ct_control_points_all",
    "ct_eval_many",
    "ct_eval_control_many",
    "ct_grad_control_many",
    "lsq_quadratic_fits",
]

#: number of Bézier ordinates of one Clough–Tocher macro-element
CT_NCONTROL = 19
#: rule codes of :func:`ct_control_points_all`
CT_RULE_MEAN = 0
CT_RULE_SCIPY = 1
#: scipy's edge weight on a boundary edge (no neighbour): the cross-edge direction runs
#: from the edge midpoint through the centroid
CT_BOUNDARY_WEIGHT = -0.5


# --------------------------------------------------------------------------------------
# geometry
# --------------------------------------------------------------------------------------

@njit(cache=True)
def _bary(x0, y0, x1, y1, x2, y2, x, y):
    """Barycentric coordinates (b0, b1, b2) of (x, y) in triangle (V0, V1, V2)."""
    det = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    b1 = ((x - x0) * (y2 - y0) - (x2 - x0) * (y - y0)) / det
    b2 = ((x1 - x0) * (y - y0) - (x - x0) * (y1 - y0)) / det
    return 1.0 - b1 - b2, b1, b2


@njit(cache=True)
def _bary_grad(x0, y0, x1, y1, x2, y2):
    """Gradients of b0, b1, b2 with respect to (x, y): six floats (b0x, b0y, b1x, ...)."""
    det = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    b1x = (y2 - y0) / det
    b1y = -(x2 - x0) / det
    b2x = -(y1 - y0) / det
    b2y = (x1 - x0) / det
    return -b1x - b2x, -b1y - b2y, b1x, b1y, b2x, b2y


@njit(cache=True)
def barycentric(p, x, y):
    """Barycentric coordinates of a point in a triangle.

    Parameters
    ----------
    p : (3, 2) float64
        Triangle vertices.
    x, y : float
        The point.

    Returns
    -------
    (b0, b1, b2) : tuple of float
        ``x = b0 V0 + b1 V1 + b2 V2``, ``b0 + b1 + b2 = 1``; all >= 0 inside.
    """
    return _bary(p[0, 0], p[0, 1], p[1, 0], p[1, 1], p[2, 0], p[2, 1], x, y)


# --------------------------------------------------------------------------------------
# LIN: one plane per triangle
# --------------------------------------------------------------------------------------

@njit(cache=True)
def plane_grad(p, z):
    """Gradient of the plane through three points.

    Parameters
    ----------
    p : (3, 2) float64
        Triangle vertices.
    z : (3,) float64
        Heights at the vertices.

    Returns
    -------
    (gx, gy) : tuple of float
    """
    b0x, b0y, b1x, b1y, b2x, b2y = _bary_grad(p[0, 0], p[0, 1], p[1, 0], p[1, 1],
                                              p[2, 0], p[2, 1])
    return (z[0] * b0x + z[1] * b1x + z[2] * b2x, z[0] * b0y + z[1] * b1y + z[2] * b2y)


@njit(cache=True)
def plane_eval(p, z, x, y):
    """Height at (x, y) of the plane through three points (extrapolates outside).

    Parameters
    ----------
    p : (3, 2) float64
        Triangle vertices.
    z : (3,) float64
        Heights at the vertices.
    x, y : float
        The point.

    Returns
    -------
    float
    """
    b0, b1, b2 = barycentric(p, x, y)
    return b0 * z[0] + b1 * z[1] + b2 * z[2]


@njit(cache=True)
def lin_eval_many(points, triangles, values, tri_index, x, y):
    """LIN surface at many points whose triangles are known.

    Parameters
    ----------
    points : (n, 2) float64
    triangles : (m, 3) int64
    values : (n,) float64
    tri_index : (k,) int64
        Triangle containing each query point, -1 outside (gives NaN).
    x, y : (k,) float64
        Query points.

    Returns
    -------
    (k,) float64
    """
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        t = tri_index[i]
        if t < 0:
            out[i] = np.nan
            continue
        i0, i1, i2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        b0, b1, b2 = _bary(points[i0, 0], points[i0, 1], points[i1, 0], points[i1, 1],
                           points[i2, 0], points[i2, 1], x[i], y[i])
        out[i] = b0 * values[i0] + b1 * values[i1] + b2 * values[i2]
    return out


@njit(cache=True)
def lin_grad_many(points, triangles, values, tri_index):
    """Gradient of the LIN surface (constant per triangle) for many query points.

    Parameters
    ----------
    points : (n, 2) float64
    triangles : (m, 3) int64
    values : (n,) float64
    tri_index : (k,) int64
        Triangle of each query point, -1 outside (gives NaN).

    Returns
    -------
    (k, 2) float64
    """
    out = np.empty((tri_index.shape[0], 2))
    for i in range(tri_index.shape[0]):
        t = tri_index[i]
        if t < 0:
            out[i, 0] = np.nan
            out[i, 1] = np.nan
            continue
        i0, i1, i2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        b0x, b0y, b1x, b1y, b2x, b2y = _bary_grad(points[i0, 0], points[i0, 1],
                                                  points[i1, 0], points[i1, 1],
                                                  points[i2, 0], points[i2, 1])
        out[i, 0] = values[i0] * b0x + values[i1] * b1x + values[i2] * b2x
        out[i, 1] = values[i0] * b0y + values[i1] * b1y + values[i2] * b2y
    return out


# --------------------------------------------------------------------------------------
# CUB: Clough–Tocher macro-element
# --------------------------------------------------------------------------------------

@njit(cache=True)
def _normal_weight(xa, ya, xb, yb, xc, yc):
    """w such that (C - Va) + w (Vb - Va) is normal to the edge Va Vb."""
    ex = xb - xa
    ey = yb - ya
    return -((xc - xa) * ex + (yc - ya) * ey) / (ex * ex + ey * ey)


@njit(cache=True)
def ct_edge_weights_mean(p):
    """Edge weights of the ``'mean'`` rule (cross-edge direction = edge normal).

    Parameters
    ----------
    p : (3, 2) float64
        Triangle vertices.

    Returns
    -------
    (3,) float64
        ``w[k]`` for edge k (opposite vertex k), see the module docstring.
    """
    cx = (p[0, 0] + p[1, 0] + p[2, 0]) / 3.0
    cy = (p[0, 1] + p[1, 1] + p[2, 1]) / 3.0
    w = np.empty(3)
    for k in range(3):
        a = (k + 1) % 3
        b = (k + 2) % 3
        w[k] = _normal_weight(p[a, 0], p[a, 1], p[b, 0], p[b, 1], cx, cy)
    return w


@njit(cache=True)
def ct_edge_weight_toward(p, k, qx, qy):
    """Edge weight of the ``'scipy'`` rule: cross-edge direction toward a point.

    Parameters
    ----------
    p : (3, 2) float64
        Triangle vertices.
    k : int
        Edge index (the edge opposite vertex k).
    qx, qy : float
        The neighbour's centroid across edge k. (On a boundary edge scipy uses
        :data:`CT_BOUNDARY_WEIGHT` instead.)

    Returns
    -------
    float
        ``w`` with ``(C - Va) + w (Vb - Va)`` parallel to ``Q - C``, where ``a = k+1``,
        ``b = k+2``. Written in the barycentric coordinates ``c`` of Q, so it is affine
        invariant: ``w = (c_b - c_k) / (3 c_k - 1)``.
    """
    c = barycentric(p, qx, qy)
    b = (k + 2) % 3
    return (c[b] - c[k]) / (3.0 * c[k] - 1.0)


@njit(cache=True)
def _ct_fill(out, x0, y0, x1, y1, x2, y2, z0, z1, z2, gx0, gy0, gx1, gy1, gx2, gy2,
             w0, w1, w2):
    """Write the 19 Bézier ordinates (layout in the module docstring) into ``out``."""
    xs = (x0, x1, x2)
    ys = (y0, y1, y2)
    zs = (z0, z1, z2)
    gxs = (gx0, gx1, gx2)
    gys = (gy0, gy1, gy2)
    ws = (w0, w1, w2)
    for i in range(3):
        j = (i + 1) % 3
        h = (i + 2) % 3
        out[i] = zs[i]
        out[3 + i] = zs[i] + (gxs[i] * (xs[j] - xs[i]) + gys[i] * (ys[j] - ys[i])) / 3.0
        out[6 + i] = zs[i] + (gxs[i] * (xs[h] - xs[i]) + gys[i] * (ys[h] - ys[i])) / 3.0
    for i in range(3):
        out[9 + i] = (out[i] + out[3 + i] + out[6 + i]) / 3.0
    for k in range(3):
        a = (k + 1) % 3
        b = (k + 2) % 3
        aa, ba, cb, ab = out[a], out[3 + a], out[6 + b], out[b]
        # derivative along (C - Va) + w (Vb - Va) linear along the edge Va Vb
        out[12 + k] = 0.5 * (ws[k] * (-aa + 3.0 * ba - 3.0 * cb + ab)
                             + (-aa + 2.0 * ba - cb + out[9 + b] + out[9 + a]))
    for i in range(3):
        out[15 + i] = (out[9 + i] + out[12 + (i + 1) % 3] + out[12 + (i + 2) % 3]) / 3.0
    out[18] = (out[15] + out[16] + out[17]) / 3.0


@njit(cache=True)
def ct_control_points(p, z, g, w):
    """Bézier ordinates of one Clough–Tocher macro-element, for given edge weights.

    Parameters
    ----------
    p : (3, 2) float64
        Triangle vertices.
    z : (3,) float64
        Heights at the vertices.
    g : (3, 2) float64
        Gradients at the vertices.
    w : (3,) float64
        Edge weights (:func:`ct_edge_weights_mean` or :func:`ct_edge_weight_toward`).

    Returns
    -------
    (19,) float64
        Ordinates, layout in the module docstring.
    """
    out = np.empty(CT_NCONTROL)
    _ct_fill(out, p[0, 0], p[0, 1], p[1, 0], p[1, 1], p[2, 0], p[2, 1], z[0], z[1], z[2],
             g[0, 0], g[0, 1], g[1, 0], g[1, 1], g[2, 0], g[2, 1], w[0], w[1], w[2])
    return out


@njit(cache=True)
def ct_control_points_mean(p, z, g):
    """Bézier ordinates of one macro-element with the ``'mean'`` edge rule.

    Depends only on this triangle's vertices, heights and gradients.

    Parameters
    ----------
    p : (3, 2) float64
        Triangle vertices.
    z : (3,) float64
        Heights at the vertices.
    g : (3, 2) float64
        Gradients at the vertices.

    Returns
    -------
    (19,) float64
    """
    return ct_control_points(p, z, g, ct_edge_weights_mean(p))


@njit(cache=True)
def _ct_micro(c, x0, y0, x1, y1, x2, y2, x, y, m):
    """Value and gradient of micro-patch m (opposite vertex m) at (x, y)."""
    bb = _bary(x0, y0, x1, y1, x2, y2, x, y)
    gb = _bary_grad(x0, y0, x1, y1, x2, y2)
    a = (m + 1) % 3
    b = (m + 2) % 3
    u = bb[a] - bb[m]
    v = bb[b] - bb[m]
    t = 3.0 * bb[m]
    aa, ab, g = c[a], c[b], c[18]
    ba, cb = c[3 + a], c[6 + b]
    da, db = c[9 + a], c[9 + b]
    fa, fb = c[15 + a], c[15 + b]
    e = c[12 + m]
    val = (aa * u * u * u + ab * v * v * v + g * t * t * t
           + 3.0 * (ba * u * u * v + cb * u * v * v + da * u * u * t + fa * u * t * t
                    + db * v * v * t + fb * v * t * t)
           + 6.0 * e * u * v * t)
    pu = 3.0 * (aa * u * u + 2.0 * ba * u * v + cb * v * v + 2.0 * da * u * t + fa * t * t
                + 2.0 * e * v * t)
    pv = 3.0 * (ab * v * v + ba * u * u + 2.0 * cb * u * v + 2.0 * db * v * t + fb * t * t
                + 2.0 * e * u * t)
    pt = 3.0 * (g * t * t + da * u * u + 2.0 * fa * u * t + db * v * v + 2.0 * fb * v * t
                + 2.0 * e * u * v)
    gmx, gmy = gb[2 * m], gb[2 * m + 1]
    gx = pu * (gb[2 * a] - gmx) + pv * (gb[2 * b] - gmx) + pt * 3.0 * gmx
    gy = pu * (gb[2 * a + 1] - gmy) + pv * (gb[2 * b + 1] - gmy) + pt * 3.0 * gmy
    return val, gx, gy


@njit(cache=True)
def _argmin3(b0, b1, b2):
    if b0 <= b1 and b0 <= b2:
        return 0
    if b1 <= b2:
        return 1
    return 2


@njit(cache=True)
def _ct_point(c, x0, y0, x1, y1, x2, y2, x, y):
    b0, b1, b2 = _bary(x0, y0, x1, y1, x2, y2, x, y)
    return _ct_micro(c, x0, y0, x1, y1, x2, y2, x, y, _argmin3(b0, b1, b2))


@njit(cache=True)
def ct_eval_grad_micro(p, c, x, y, m):
    """Value and gradient of one micro-patch's cubic at (x, y), extrapolated if outside.

    Parameters
    ----------
    p : (3, 2) float64
        Triangle vertices.
    c : (19,) float64
        Ordinates from :func:`ct_control_points`.
    x, y : float
        The point.
    m : int
        Micro-triangle index: the one opposite vertex m.

    Returns
    -------
    (value, gx, gy) : tuple of float
    """
    return _ct_micro(c, p[0, 0], p[0, 1], p[1, 0], p[1, 1], p[2, 0], p[2, 1], x, y, m)


@njit(cache=True)
def ct_eval_grad(p, c, x, y):
    """Value and gradient of the macro-element at (x, y).

    Parameters
    ----------
    p : (3, 2) float64
        Triangle vertices.
    c : (19,) float64
        Ordinates from :func:`ct_control_points`.
    x, y : float
        The point (meant to be inside the triangle; outside it is extrapolated).

    Returns
    -------
    (value, gx, gy) : tuple of float
    """
    return _ct_point(c, p[0, 0], p[0, 1], p[1, 0], p[1, 1], p[2, 0], p[2, 1], x, y)


@njit(cache=True)
def ct_eval(p, c, x, y):
    """Value of the macro-element at (x, y); see :func:`ct_eval_grad`.

    Returns
    -------
    float
    """
    return ct_eval_grad(p, c, x, y)[0]


@njit(cache=True)
def ct_control_points_all(points, triangles, values, gradients, neighbors, rule):
    """Ordinates of every macro-element of a triangulation.

    Parameters
    ----------
    points : (n, 2) float64
    triangles : (m, 3) int64
    values : (n,) float64
    gradients : (n, 2) float64
    neighbors : (m, 3) int64
        Triangle opposite each vertex, -1 on the boundary (used by the scipy rule only).
    rule : int
        :data:`CT_RULE_MEAN` or :data:`CT_RULE_SCIPY`.

    Returns
    -------
    (m, 19) float64
    """
    m = triangles.shape[0]
    out = np.empty((m, CT_NCONTROL))
    w = np.empty(3)
    p = np.empty((3, 2))
    for t in range(m):
        for j in range(3):
            p[j, 0] = points[triangles[t, j], 0]
            p[j, 1] = points[triangles[t, j], 1]
        if rule == CT_RULE_MEAN:
            w[:] = ct_edge_weights_mean(p)
        else:
            for k in range(3):
                nb = neighbors[t, k]
                if nb < 0:
                    w[k] = CT_BOUNDARY_WEIGHT
                else:
                    qx = (points[triangles[nb, 0], 0] + points[triangles[nb, 1], 0]
                          + points[triangles[nb, 2], 0]) / 3.0
                    qy = (points[triangles[nb, 0], 1] + points[triangles[nb, 1], 1]
                          + points[triangles[nb, 2], 1]) / 3.0
                    w[k] = ct_edge_weight_toward(p, k, qx, qy)
        i0, i1, i2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        _ct_fill(out[t], p[0, 0], p[0, 1], p[1, 0], p[1, 1], p[2, 0], p[2, 1],
                 values[i0], values[i1], values[i2],
                 gradients[i0, 0], gradients[i0, 1], gradients[i1, 0], gradients[i1, 1],
                 gradients[i2, 0], gradients[i2, 1], w[0], w[1], w[2])
    return out


@njit(cache=True)
def ct_eval_control_many(points, triangles, control, tri_index, x, y):
    """CUB surface at many points, from precomputed ordinates.

    Parameters
    ----------
    points : (n, 2) float64
    triangles : (m, 3) int64
    control : (m, 19) float64
        From :func:`ct_control_points_all`.
    tri_index : (k,) int64
        Triangle of each query point, -1 outside (gives NaN).
    x, y : (k,) float64
        Query points.

    Returns
    -------
    (k,) float64
    """
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        t = tri_index[i]
        if t < 0:
            out[i] = np.nan
            continue
        i0, i1, i2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        out[i] = _ct_point(control[t], points[i0, 0], points[i0, 1], points[i1, 0],
                           points[i1, 1], points[i2, 0], points[i2, 1], x[i], y[i])[0]
    return out


@njit(cache=True)
def ct_grad_control_many(points, triangles, control, tri_index, x, y):
    """Gradient of the CUB surface at many points, from precomputed ordinates.

    Parameters are those of :func:`ct_eval_control_many`.

    Returns
    -------
    (k, 2) float64
        NaN where ``tri_index < 0``.
    """
    out = np.empty((x.shape[0], 2))
    for i in range(x.shape[0]):
        t = tri_index[i]
        if t < 0:
            out[i, 0] = np.nan
            out[i, 1] = np.nan
            continue
        i0, i1, i2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        _, gx, gy = _ct_point(control[t], points[i0, 0], points[i0, 1], points[i1, 0],
                              points[i1, 1], points[i2, 0], points[i2, 1], x[i], y[i])
        out[i, 0] = gx
        out[i, 1] = gy
    return out


@njit(cache=True)
def ct_eval_many(points, triangles, values, gradients, tri_index, x, y):
    """CUB surface (``'mean'`` rule) at many points, straight from vertex data.

    The ordinates are rebuilt for each query point, which needs no per-triangle storage:
    convenient when triangles change between calls (greedy reduction). For many points
    per triangle prefer :func:`ct_control_points_all` + :func:`ct_eval_control_many`.

    Parameters
    ----------
    points : (n, 2) float64
    triangles : (m, 3) int64
    values : (n,) float64
    gradients : (n, 2) float64
    tri_index : (k,) int64
        Triangle of each query point, -1 outside (gives NaN).
    x, y : (k,) float64
        Query points.

    Returns
    -------
    (k,) float64
    """
    out = np.empty(x.shape[0])
    c = np.empty(CT_NCONTROL)
    for i in range(x.shape[0]):
        t = tri_index[i]
        if t < 0:
            out[i] = np.nan
            continue
        i0, i1, i2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        x0, y0 = points[i0, 0], points[i0, 1]
        x1, y1 = points[i1, 0], points[i1, 1]
        x2, y2 = points[i2, 0], points[i2, 1]
        cx = (x0 + x1 + x2) / 3.0
        cy = (y0 + y1 + y2) / 3.0
        _ct_fill(c, x0, y0, x1, y1, x2, y2, values[i0], values[i1], values[i2],
                 gradients[i0, 0], gradients[i0, 1], gradients[i1, 0], gradients[i1, 1],
                 gradients[i2, 0], gradients[i2, 1],
                 _normal_weight(x1, y1, x2, y2, cx, cy),
                 _normal_weight(x2, y2, x0, y0, cx, cy),
                 _normal_weight(x0, y0, x1, y1, cx, cy))
        out[i] = _ct_point(c, x0, y0, x1, y1, x2, y2, x[i], y[i])[0]
    return out


# --------------------------------------------------------------------------------------
# local least-squares quadratic fits (vertex gradients from the raw scan)
# --------------------------------------------------------------------------------------

@njit(cache=True)
def lsq_quadratic_fits(xy, z, weights, neighbors, at, rtol):
    """Gradients and Hessians at query points from weighted least-squares quadratics on
    their neighbours.

    For query ``i`` the data points ``neighbors[i]`` are fitted by
    ``z ~ a + b u + c v + d u^2 + e u v + f v^2`` with ``(u, v) = (xy - at[i]) / h``, ``h`` the
    largest neighbour distance (so the columns are O(1)), solved by modified Gram–Schmidt QR
    with re-orthogonalisation when a column cancels (not normal equations: no squared condition number). A column
    whose part orthogonal to the previous ones is below ``rtol`` of its norm is dropped
    (coefficient 0): collinear or coincident neighbours then give a finite, lower-order fit.

    Parameters
    ----------
    xy : (n, 2) float64
        Data points.
    z : (n,) float64
        Data heights.
    weights : (n,) float64
        Non-negative weight of each data point.
    neighbors : (m, k) int64
        Indices into ``xy`` of the k neighbours of each query point.
    at : (m, 2) float64
        Query points.
    rtol : float
        Relative size below which a column counts as dependent.

    Returns
    -------
    grad : (m, 2) float64
        ``(dz/dx, dz/dy)`` of the fitted quadratic at each query point.
    hess : (m, 3) float64
        Its second derivatives ``(d2z/dx2, d2z/dxdy, d2z/dy2)``.
    rank : (m,) int64
        Number of columns kept (6 for a full quadratic fit).
    """
    m, k = neighbors.shape
    grad = np.empty((m, 2))
    hess = np.empty((m, 3))
    rank = np.empty(m, np.int64)
    q = np.empty((6, k))
    r = np.zeros((6, 6))
    qtb = np.empty(6)
    keep = np.empty(6, np.bool_)
    rhs = np.empty(k)
    coef = np.empty(6)
    for i in range(m):
        ax = at[i, 0]
        ay = at[i, 1]
        h = 0.0
        for j in range(k):
            d = neighbors[i, j]
            h = max(h, np.hypot(xy[d, 0] - ax, xy[d, 1] - ay))
        if h == 0.0:
            h = 1.0
        for j in range(k):
            d = neighbors[i, j]
            u = (xy[d, 0] - ax) / h
            v = (xy[d, 1] - ay) / h
            s = np.sqrt(weights[d])
            rhs[j] = s * z[d]
            q[0, j] = s
            q[1, j] = s * u
            q[2, j] = s * v
            q[3, j] = s * u * u
            q[4, j] = s * u * v
            q[5, j] = s * v * v
        r[:, :] = 0.0
        nk = 0
        for c in range(6):
            norm0 = 0.0
            for j in range(k):
                norm0 += q[c, j] * q[c, j]
            norm0 = np.sqrt(norm0)
            norm = norm0
            for _ in range(2):                      # "twice is enough" (Kahan/Parlett)
                before = norm
                for p in range(c):
                    if not keep[p]:
                        continue
                    dot = 0.0
                    for j in range(k):
                        dot += q[p, j] * q[c, j]
                    r[p, c] += dot
                    for j in range(k):
                        q[c, j] -= dot * q[p, j]
                norm = 0.0
                for j in range(k):
                    norm += q[c, j] * q[c, j]
                norm = np.sqrt(norm)
                if c == 0 or norm > 0.5 * before:   # little cancellation: no 2nd pass
                    break
            keep[c] = norm0 > 0.0 and norm > rtol * norm0
            if keep[c]:
                nk += 1
                r[c, c] = norm
                for j in range(k):
                    q[c, j] /= norm
                dot = 0.0
                for j in range(k):
                    dot += q[c, j] * rhs[j]
                qtb[c] = dot
        for c in range(5, -1, -1):
            if not keep[c]:
                coef[c] = 0.0
                continue
            s = qtb[c]
            for p in range(c + 1, 6):
                if keep[p]:
                    s -= r[c, p] * coef[p]
            coef[c] = s / r[c, c]
        grad[i, 0] = coef[1] / h
        grad[i, 1] = coef[2] / h
        hess[i, 0] = 2.0 * coef[3] / (h * h)
        hess[i, 1] = coef[4] / (h * h)
        hess[i, 2] = 2.0 * coef[5] / (h * h)
        rank[i] = nk
    return grad, hess, rank
