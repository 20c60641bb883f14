"""numba kernels of :func:`leafsurf.fitting.frame.check_height_field` (imported on use)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(parallel=True, cache=True)
def normal_z(q: np.ndarray, nb: np.ndarray) -> np.ndarray:
    """z component of each point's local normal: the eigenvector of the smallest eigenvalue
    of the covariance of its neighbours ``q[nb[i]]`` (sign arbitrary).

    The same arithmetic as ``q[nb] - q[nb].mean(axis=1)``, ``einsum('nki,nkj->nij')`` and
    ``np.linalg.eigh`` (LAPACK's symmetric solver per matrix), without the (n, k, 3)
    temporaries: 0.3 s instead of 8 s for a million points.
    """
    n, k = nb.shape
    out = np.empty(n)
    for i in numba.prange(n):
        m = np.zeros(3)
        for a in range(k):
            for c in range(3):
                m[c] += q[nb[i, a], c]
        for c in range(3):
            m[c] /= k
        cov = np.zeros((3, 3))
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
        _, vec = np.linalg.eigh(cov)
        out[i] = vec[2, 0]
    return out
