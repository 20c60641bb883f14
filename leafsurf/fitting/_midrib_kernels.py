"""numba kernel of :meth:`leafsurf.fitting.midrib._Spine.project` (imported on use): the
closest-point solve on a cubic spline in arc length, extended linearly past its ends, one
point at a time (the numpy form evaluated the spline ~50 times over all points: 1.6 s of a
2.1 s midrib search on a 7,344-point leaf, measured).

The spline is given as scipy's ``PPoly`` pieces: ``breaks`` (k,) and the coefficients of the
curve, its first and its second derivative, ``(order, k - 1, 3)``, highest power first."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _piece(breaks, x):
    """The piece of ``x`` (clipped into [breaks[0], breaks[-1]]): breaks[i] <= x < breaks[i+1],
    the last piece for x = breaks[-1], as ``PPoly`` takes them."""
    i = np.searchsorted(breaks, x, side="right") - 1
    return min(max(i, 0), len(breaks) - 2)


@numba.njit(cache=True, inline="always")
def _eval(coef, breaks, i, x, out):
    """The 3D value of the pieces ``coef`` (order, pieces, 3) at ``x`` in piece ``i``
    (Horner), into ``out`` (3,)."""
    dx = x - breaks[i]
    for d in range(3):
        v = coef[0, i, d]
        for k in range(1, coef.shape[0]):
            v = v * dx + coef[k, i, d]
        out[d] = v


@numba.njit(cache=True, inline="always")
def _plane_offset(p, s, breaks, c, dc, end_c, end_t, cv, d1):
    """(p - c(s)) . T(s): zero where p lies in the curve's normal plane at s."""
    lo, hi = breaks[0], breaks[-1]
    if s < lo or s > hi:
        e = 0 if s < lo else 1
        ref = lo if s < lo else hi
        for d in range(3):
            cv[d] = end_c[e, d] + (s - ref) * end_t[e, d]
            d1[d] = end_t[e, d]
    else:
        i = _piece(breaks, s)
        _eval(c, breaks, i, s, cv)
        _eval(dc, breaks, i, s, d1)
        n = np.sqrt(d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2])
        for d in range(3):
            d1[d] /= n
    return ((p[0] - cv[0]) * d1[0] + (p[1] - cv[1]) * d1[1] + (p[2] - cv[2]) * d1[2])


@numba.njit(cache=True)
def project_points(p, s0, step, breaks, c, dc, ddc, end_c, end_t, width, n_newton):
    """Arc length of each point's foot on the extended curve, (m,).

    ``p`` (m, 3) points, ``s0`` (m,) the arc length of the nearest dense curve sample, ``step``
    the dense samples' spacing. The root of f(s) = (p - c(s)) . T(s) next to ``s0``: bracketed
    1.5 steps either side (each side moved out by the bracket's width, up to 30 times, while
    it misses the root), bisected until the bracket is at most ``width`` wide (at most 60
    times), then ``n_newton`` Newton steps with f' = -|c'| + (p - c) . dT/ds, each kept inside
    the bracket. Newton converges quadratically there: from a bracket of step / 128, three
    steps reach the root to 1e-13 of a step on the shared scans (measured against 60
    bisections), where bisection alone needs 40 steps."""
    m = p.shape[0]
    out = np.empty(m)
    cv = np.empty(3)
    d1 = np.empty(3)
    d2 = np.empty(3)
    lo_s, hi_s = breaks[0], breaks[-1]
    for j in range(m):
        pj = p[j]
        lo = s0[j] - 1.5 * step
        hi = s0[j] + 1.5 * step
        flo = _plane_offset(pj, lo, breaks, c, dc, end_c, end_t, cv, d1)
        fhi = _plane_offset(pj, hi, breaks, c, dc, end_c, end_t, cv, d1)
        for _ in range(30):                       # widen a bracket that misses the root
            if flo >= 0 and fhi <= 0:
                break
            w = hi - lo
            move_lo, move_hi = flo < 0, fhi > 0
            if move_lo:
                lo -= w
                flo = _plane_offset(pj, lo, breaks, c, dc, end_c, end_t, cv, d1)
            if move_hi:
                hi += w
                fhi = _plane_offset(pj, hi, breaks, c, dc, end_c, end_t, cv, d1)
        for _ in range(60):
            if hi - lo <= width:
                break
            mid = 0.5 * (lo + hi)
            if _plane_offset(pj, mid, breaks, c, dc, end_c, end_t, cv, d1) >= 0:
                lo = mid
            else:
                hi = mid
        s = 0.5 * (lo + hi)
        for _ in range(n_newton):
            if s < lo_s or s > hi_s:              # on the linear extension: T constant
                e = 0 if s < lo_s else 1
                ref = lo_s if s < lo_s else hi_s
                f = 0.0
                for d in range(3):
                    f += (pj[d] - (end_c[e, d] + (s - ref) * end_t[e, d])) * end_t[e, d]
                df = -1.0
            else:
                i = _piece(breaks, s)
                _eval(c, breaks, i, s, cv)
                _eval(dc, breaks, i, s, d1)
                _eval(ddc, breaks, i, s, d2)
                speed = np.sqrt(d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2])
                for d in range(3):
                    d1[d] /= speed
                d2t = d2[0] * d1[0] + d2[1] * d1[1] + d2[2] * d1[2]
                f = 0.0
                ddt = 0.0
                for d in range(3):
                    diff = pj[d] - cv[d]
                    f += diff * d1[d]
                    ddt += diff * (d2[d] - d2t * d1[d]) / speed
                df = -speed + ddt
            st = -f / df if df < 0 else 0.0
            s = min(max(s + st, lo), hi)
        out[j] = s
    return out
