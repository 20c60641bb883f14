"""numba kernel of :func:`leafsurf.fitting.denoise.noise_estimate`'s local fits.

Per neighbourhood, the vertical least-squares fit of ``z = f(u, v)`` (plane or quadric in
the local coordinates scaled by their RMS distance from the centre) by Householder QR
(LAPACK ``dgeqr2``'s reflectors), its residual sum of squares the squared norm of the
trailing part of ``Q^T z``. numpy's batched ``qr`` on the same (m, k, p) designs gives the
same RSS to rounding (``tests/test_denoise.py`` compares them on the shared scans) but needs
the (m, k, 3) gather and the (m, k, p) ``Q`` in memory (its ``qr`` alone took 3.6 s of a
million points' 8.5 s of noise estimate; the kernel 1.1 s of CPU, measured at load 7).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _monomials(u: float, v: float, p: int, row: np.ndarray) -> None:
    row[0] = 1.0
    row[1] = u
    row[2] = v
    if p == 6:
        row[3] = u * u
        row[4] = u * v
        row[5] = v * v


@numba.njit(cache=True)
def _rss_one(points, nbr, p, rtol, A, z) -> float:
    """RSS of one neighbourhood ``nbr`` (k,) (column 0 the centre); NaN if rank deficient.
    ``A`` (k, p) and ``z`` (k,) are work arrays."""
    k = nbr.shape[0]
    c = nbr[0]
    cx, cy, cz = points[c, 0], points[c, 1], points[c, 2]
    ss = 0.0
    for a in range(k):
        dx = points[nbr[a], 0] - cx
        dy = points[nbr[a], 1] - cy
        ss += dx * dx + dy * dy
    scale = np.sqrt(ss / k)
    if scale == 0.0:
        scale = 1.0
    for a in range(k):
        _monomials((points[nbr[a], 0] - cx) / scale, (points[nbr[a], 1] - cy) / scale, p, A[a])
        z[a] = points[nbr[a], 2] - cz
    dmin = np.inf
    dmax = 0.0
    for j in range(p):
        alpha = A[j, j]
        xnorm2 = 0.0
        for a in range(j + 1, k):
            xnorm2 += A[a, j] * A[a, j]
        if xnorm2 == 0.0:                  # nothing to eliminate: H = I
            beta = alpha
        else:
            beta = -np.copysign(np.sqrt(alpha * alpha + xnorm2), alpha)
            tau = (beta - alpha) / beta
            inv = 1.0 / (alpha - beta)
            for a in range(j + 1, k):      # v = (1, A[j+1:, j] / (alpha - beta))
                A[a, j] *= inv
            for col in range(j + 1, p):    # A[j:, col] -= tau v (v . A[j:, col])
                dot = A[j, col]
                for a in range(j + 1, k):
                    dot += A[a, j] * A[a, col]
                dot *= tau
                A[j, col] -= dot
                for a in range(j + 1, k):
                    A[a, col] -= dot * A[a, j]
            dot = z[j]                     # the same reflector on z
            for a in range(j + 1, k):
                dot += A[a, j] * z[a]
            dot *= tau
            z[j] -= dot
            for a in range(j + 1, k):
                z[a] -= dot * A[a, j]
        d = abs(beta)
        dmin = min(dmin, d)
        dmax = max(dmax, d)
    if not dmin > rtol * dmax:
        return np.nan
    rss = 0.0
    for a in range(p, k):
        rss += z[a] * z[a]
    return rss


@numba.njit(parallel=True, cache=True)
def local_rss(points: np.ndarray, idx: np.ndarray, p: int, rtol: float) -> np.ndarray:
    """RSS of the vertical least-squares fit of ``p`` monomials over each neighbourhood.

    Parameters
    ----------
    points : (n, 3) float
        Height-field frame, scan units.
    idx : (m, k) int
        Neighbour indices into ``points``, column 0 the centre point.
    p : int
        3 (plane) or 6 (quadric).
    rtol : float
        A neighbourhood is rank deficient when its smallest ``|R_jj|`` is at most ``rtol``
        times its largest.

    Returns
    -------
    (m,) float
        RSS, scan units squared; NaN for rank-deficient neighbourhoods.
    """
    m, k = idx.shape
    out = np.empty(m)
    block = 4096
    for b in numba.prange((m + block - 1) // block):
        A = np.empty((k, p))
        z = np.empty(k)
        for i in range(b * block, min(m, (b + 1) * block)):
            out[i] = _rss_one(points, idx[i], p, rtol, A, z)
    return out
