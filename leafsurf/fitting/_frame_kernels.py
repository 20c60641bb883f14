"""numba kernels of :func:`leafsurf.fitting.frame.check_height_field` (imported on use)."""

from __future__ import annotations

import numba
import numpy as np

#: Jacobi sweeps stop once the off-diagonal part is below this fraction of the matrix
_JACOBI_RTOL = 1e-15
#: at most this many sweeps (Jacobi converges quadratically: a few suffice)
_JACOBI_SWEEPS = 50


@numba.njit(cache=True, inline="always")
def _rotate(a, v, p, q):
    """One Jacobi rotation zeroing ``a[p, q]`` of the symmetric 3x3 ``a`` (both triangles
    kept), accumulated into the eigenvector columns ``v``."""
    apq = a[p, q]
    if apq == 0.0:
        return
    theta = (a[q, q] - a[p, p]) / (2.0 * apq)
    t = np.copysign(1.0, theta) / (abs(theta) + np.sqrt(theta * theta + 1.0))
    c = 1.0 / np.sqrt(t * t + 1.0)
    s = t * c
    for r in range(3):                 # columns p, q of a
        arp, arq = a[r, p], a[r, q]
        a[r, p] = c * arp - s * arq
        a[r, q] = s * arp + c * arq
    for r in range(3):                 # rows p, q
        apr, aqr = a[p, r], a[q, r]
        a[p, r] = c * apr - s * aqr
        a[q, r] = s * apr + c * aqr
    for r in range(3):
        vrp, vrq = v[r, p], v[r, q]
        v[r, p] = c * vrp - s * vrq
        v[r, q] = s * vrp + c * vrq


@numba.njit(cache=True)
def smallest_eigvec_z(a: np.ndarray, v: np.ndarray) -> float:
    """z component of the unit eigenvector of the smallest eigenvalue of the symmetric 3x3
    ``a`` (overwritten; ``v`` a 3x3 work array), by cyclic Jacobi rotations: accurate to
    rounding relative to the eigenvalue gap, as LAPACK's ``dsyevd`` (sign arbitrary)."""
    for r in range(3):
        for c in range(3):
            v[r, c] = 1.0 if r == c else 0.0
    scale = abs(a[0, 0]) + abs(a[1, 1]) + abs(a[2, 2]) + abs(a[0, 1]) + abs(a[0, 2]) + abs(a[1, 2])
    for _ in range(_JACOBI_SWEEPS):
        off = abs(a[0, 1]) + abs(a[0, 2]) + abs(a[1, 2])
        if off <= _JACOBI_RTOL * scale:
            break
        _rotate(a, v, 0, 1)
        _rotate(a, v, 0, 2)
        _rotate(a, v, 1, 2)
    j = 0
    if a[1, 1] < a[j, j]:
        j = 1
    if a[2, 2] < a[j, j]:
        j = 2
    return v[2, j]


@numba.njit(parallel=True, cache=True)
def normal_z(q: np.ndarray, nb: np.ndarray) -> np.ndarray:
    """z component of each point's local normal: the eigenvector of the smallest eigenvalue
    of the covariance of its neighbours ``q[nb[i]]`` (sign arbitrary).

    The covariance as ``q[nb] - q[nb].mean(axis=1)`` and ``einsum('nki,nkj->nij')`` compute
    it, without the (n, k, 3) temporaries; its eigenvector by Jacobi rotations
    (:func:`smallest_eigvec_z`), which agrees with ``np.linalg.eigh`` to rounding
    (``tests/test_scale_kernels.py``) without its call and allocations per 3x3 matrix: about
    1.1 s of CPU instead of 3.0 s for a million points in random order (measured at load 7).
    """
    n, k = nb.shape
    out = np.empty(n)
    block = 4096
    for b in numba.prange((n + block - 1) // block):
        m = np.empty(3)
        cov = np.empty((3, 3))
        vec = np.empty((3, 3))
        for i in range(b * block, min(n, (b + 1) * block)):
            m[:] = 0.0
            for a in range(k):
                for c in range(3):
                    m[c] += q[nb[i, a], c]
            for c in range(3):
                m[c] /= k
            cov[:, :] = 0.0
            for a in range(k):
                d0 = q[nb[i, a], 0] - m[0]
                d1 = q[nb[i, a], 1] - m[1]
                d2 = q[nb[i, a], 2] - m[2]
                cov[0, 0] += d0 * d0
                cov[0, 1] += d0 * d1
                cov[0, 2] += d0 * d2
                cov[1, 1] += d1 * d1
                cov[1, 2] += d1 * d2
                cov[2, 2] += d2 * d2
            cov[1, 0] = cov[0, 1]
            cov[2, 0] = cov[0, 2]
            cov[2, 1] = cov[1, 2]
            out[i] = smallest_eigvec_z(cov, vec)
    return out
