"""numba union-find of :func:`leafsurf.scans.clean.fragment_mask`'s linking graph (imported
on use).

The components and their labels are scipy's ``connected_components(..., directed=False)``
of the same edges: scipy numbers the components in the order of their smallest point index,
and so does :func:`labels` (each root is its component's smallest index). Without the
(n, k) row/column arrays and the sparse matrix conversions (0.6 s of CPU for the
12-neighbour graph of a million points in random order, measured at load 7).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _find(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]          # path halving
        i = parent[i]
    return i


@numba.njit(cache=True, inline="always")
def _union(parent: np.ndarray, a: int, b: int) -> None:
    ra = _find(parent, a)
    rb = _find(parent, b)
    if ra < rb:
        parent[rb] = ra
    elif rb < ra:
        parent[ra] = rb


@numba.njit(cache=True)
def union_knn(parent: np.ndarray, dist: np.ndarray, nbr: np.ndarray, radius: float) -> None:
    """Join each point ``i`` with its listed neighbours ``nbr[i, 1:]`` closer than
    ``radius`` (``dist`` their distances; inf or an index past the points: none)."""
    n, k = nbr.shape
    for i in range(n):
        for c in range(1, k):
            if dist[i, c] < radius:
                _union(parent, i, nbr[i, c])


@numba.njit(cache=True)
def union_edges(parent: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> None:
    """Join ``rows[e]`` with ``cols[e]`` for every edge ``e``."""
    for e in range(len(rows)):
        _union(parent, rows[e], cols[e])


@numba.njit(cache=True)
def labels(parent: np.ndarray) -> np.ndarray:
    """Component label of each point, components numbered by their smallest index."""
    n = len(parent)
    out = np.empty(n, np.int32)
    count = 0
    for i in range(n):
        r = _find(parent, i)
        if r == i:
            out[i] = count
            count += 1
        else:
            out[i] = out[r]                    # (r < i: labelled already)
    return out
