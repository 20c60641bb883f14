"""The interpolating cubic spline of the midrib's curves (not-a-knot ends), as piecewise
cubics in the layout of scipy's ``PPoly``, without importing :mod:`scipy.interpolate`.

Why not ``scipy.interpolate.CubicSpline``: importing :mod:`scipy.interpolate` imports
:mod:`scipy.optimize` and :mod:`scipy.special` with it, 0.15-0.2 s of a command's start-up
(``python -X importtime``), for the one spline type a midrib-frame fit uses. The spline is the
same one, computed in the same order of operations: the tests compare it with
``CubicSpline(x, y, axis=0)``, whose coefficients, values and derivatives it gives to the bit.
"""

from __future__ import annotations

import numpy as np


class CubicPieces:
    """A piecewise polynomial in one variable with values in R^d.

    Parameters
    ----------
    x : (k,) float
        Increasing breaks.
    c : (order, k - 1, d) float
        Coefficients of each piece in powers of ``s - x[i]``, highest power first (scipy's
        ``PPoly.c`` layout, which :func:`leafsurf.fitting._midrib_kernels.project_points`
        reads).

    Calling it evaluates it; past the ends, the end pieces' polynomials go on (as ``PPoly``
    with ``extrapolate=True``).
    """

    def __init__(self, x: np.ndarray, c: np.ndarray):
        self.x = np.ascontiguousarray(x, dtype=float)
        self.c = np.ascontiguousarray(c, dtype=float)

    def __call__(self, s, nu: int = 0) -> np.ndarray:
        """(m,) -> (m, d): the values at ``s``, or of the ``nu``-th derivative.

        The sum of the pieces' terms lowest power first, the powers by repeated products,
        the ``nu``-th derivative's factors applied last: ``PPoly``'s own order of operations,
        so that the values are its values to the bit."""
        s = np.asarray(s, dtype=float)
        i = np.clip(np.searchsorted(self.x, s, side="right") - 1, 0, len(self.x) - 2)
        dx = (s - self.x[i])[:, None]
        order = self.c.shape[0]
        out = np.zeros((len(s), self.c.shape[2]))
        z = np.ones_like(dx)
        for p in range(nu, order):                 # the term of dx**p, differentiated nu times
            factor = float(np.prod(np.arange(p, p - nu, -1))) if nu else 1.0
            out += self.c[order - p - 1, i] * z * factor
            if p < order - 1:
                z = z * dx
        return out

    def derivative(self) -> "CubicPieces":
        """The derivative, one order lower (a constant piece stays, as zero)."""
        order = self.c.shape[0]
        if order == 1:
            return CubicPieces(self.x, np.zeros_like(self.c))
        power = np.arange(order - 1, 0, -1, dtype=float)[:, None, None]
        return CubicPieces(self.x, self.c[:-1] * power)


def cubic_spline(x: np.ndarray, y: np.ndarray) -> CubicPieces:
    """The C2 cubic through ``(x[i], y[i])``, not-a-knot at both ends (the third derivative
    continuous at ``x[1]`` and ``x[-2]``); a parabola through 3 points, a line through 2.

    Parameters
    ----------
    x : (n,) float
        Strictly increasing, n >= 2.
    y : (n, d) float
        Values.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float).reshape(len(x), -1)
    if len(x) < 2 or not np.all(np.diff(x) > 0):
        raise ValueError("cubic_spline: x must be strictly increasing, with 2 values or more")
    h = np.diff(x)[:, None]
    slope = np.diff(y, axis=0) / h
    n = len(x)
    if n == 2:
        m = np.vstack([slope, slope])
    elif n == 3:
        m = _parabola_slopes(h, slope)
    else:
        m = _not_a_knot_slopes(x, h, slope)
    # Hermite form of each piece from its end values and slopes
    t = (m[:-1] + m[1:] - 2 * slope) / h
    c = np.stack([t / h, (slope - m[:-1]) / h - t, m[:-1], y[:-1]])
    return CubicPieces(x, c)


def _parabola_slopes(h: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """The slopes at 3 nodes of the parabola through them (both not-a-knot conditions are
    then one): the slopes' end rows and the C2 row as a 3 x 3 system."""
    from scipy.linalg import solve

    a = np.array([[1.0, 1.0, 0.0],
                  [h[1, 0], 2 * (h[0, 0] + h[1, 0]), h[0, 0]],
                  [0.0, 1.0, 1.0]])
    b = np.stack([2 * slope[0], 3 * (h[0] * slope[1] + h[1] * slope[0]), 2 * slope[1]])
    return solve(a, b, overwrite_a=True, overwrite_b=True, check_finite=False)


def _not_a_knot_slopes(x: np.ndarray, h: np.ndarray, slope: np.ndarray) -> np.ndarray:
    """The slopes at the n >= 4 nodes: C2 at the interior nodes, a tridiagonal system with the
    not-a-knot rows at both ends (solved by LAPACK's banded solver)."""
    from scipy.linalg import solve_banded

    n = len(x)
    hv = h[:, 0]
    ab = np.zeros((3, n))                          # rows: upper, main, lower diagonal
    rhs = np.empty((n, slope.shape[1]))
    ab[1, 1:-1] = 2 * (hv[:-1] + hv[1:])
    ab[0, 2:] = hv[:-1]
    ab[2, :-2] = hv[1:]
    rhs[1:-1] = 3 * (h[1:] * slope[:-1] + h[:-1] * slope[1:])
    d0, d1 = x[2] - x[0], x[-1] - x[-3]
    ab[1, 0], ab[0, 1] = hv[1], d0
    rhs[0] = ((hv[0] + 2 * d0) * hv[1] * slope[0] + hv[0] ** 2 * slope[1]) / d0
    ab[1, -1], ab[2, -2] = hv[-2], d1
    rhs[-1] = (hv[-1] ** 2 * slope[-2] + (2 * d1 + hv[-1]) * hv[-2] * slope[-1]) / d1
    return solve_banded((1, 1), ab, rhs, check_finite=False)
