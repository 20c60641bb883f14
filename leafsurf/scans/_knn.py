"""k-nearest-neighbour queries of large clouds in a cache-friendly order.

scipy's ``cKDTree.query`` walks the tree once per query point; over a million points in
random order (a synthetic cloud, merged scans) each walk misses the cache. Querying them
sorted into grid cells and putting the answers back in place gives the same arrays, 3x
faster (1M points, k = 12: 31.8 s against 10.4 s on a loaded machine, bitwise equal).
:class:`SortedTree` also builds the tree over the points in that order (a third of the time
of building it over a million points in random order), for queries of the points' own
neighbours (:meth:`SortedTree.self_knn`) and of balls around them.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["knn_query", "SortedTree"]

#: below this many query points the order is not worth computing
_MIN_SORTED = 20_000
#: points per grid cell of the query order
_PER_CELL = 64
#: below this many query points a query runs in the calling thread: starting scipy's worker
#: threads cost more than they save (k = 20 in 6,000 points, measured idle: 5 queries 0.03 ms
#: in one thread against 0.44 ms with ``workers=-1``, 500 1.3 against 1.7 ms, 2,000 5.3
#: against 4.7 ms); the answers are the same either way
PARALLEL_QUERIES = 2048


def query_workers(m: int) -> int:
    """The ``workers`` argument of a ``cKDTree`` query of ``m`` points:
    all cores (-1) from :data:`PARALLEL_QUERIES` points, else 1."""
    return -1 if m >= PARALLEL_QUERIES else 1


def coherent_order(pts: np.ndarray) -> np.ndarray:
    """A permutation of ``pts`` (n, d) that visits them cell by cell of a square grid over
    their two widest axes (cells of about :data:`_PER_CELL` points)."""
    ax = np.argsort(np.ptp(pts, axis=0))[::-1][:2]
    return cell_order(pts[:, ax], _PER_CELL)


def cell_order(xy: np.ndarray, per_cell: float) -> np.ndarray:
    """A permutation that sorts ``xy`` (n, 2) by the cells of :func:`grid_cells` (row-major
    over the cells)."""
    return row_major_order(grid_cells(xy, per_cell)[0])


def grid_cells(xy: np.ndarray, per_cell: float) -> tuple[np.ndarray, float]:
    """The square cells of about ``per_cell`` points (on average over the bounding box) that
    hold the points ``xy`` (n, 2): each point's cell indices (n, 2) int >= 0, and the side."""
    ext = np.maximum(np.ptp(xy, axis=0), 1e-300)
    cell = max(float(np.sqrt(ext[0] * ext[1] * per_cell / len(xy))), float(ext.max()) * 1e-6)
    return np.floor((xy - xy.min(axis=0)) / cell).astype(np.int64), cell


def row_major_order(ij: np.ndarray) -> np.ndarray:
    """``np.lexsort((ij[:, 1], ij[:, 0]))`` for cell indices ``ij`` (n, 2) int >= 0: one
    stable argsort of ``ij[:, 0] * (max(ij[:, 1]) + 1) + ij[:, 1]``: the same permutation
    (:func:`coherent_order` of a million points 0.24 s of CPU instead of 0.36)."""
    span = int(ij[:, 1].max()) + 1 if len(ij) else 1
    if len(ij) and int(ij[:, 0].max()) >= np.iinfo(np.int64).max // span:  # pragma: no cover
        return np.lexsort((ij[:, 1], ij[:, 0]))
    return np.argsort(ij[:, 0] * span + ij[:, 1], kind="stable")


def knn_query(tree, pts: np.ndarray, k: int, **kwargs) -> tuple[np.ndarray, np.ndarray]:
    """``tree.query(pts, k=k, workers=-1, **kwargs)`` (a scipy ``cKDTree``), with the same
    result, the query points visited in :func:`coherent_order`."""
    pts = np.asarray(pts, dtype=float)
    if len(pts) < _MIN_SORTED or pts.ndim != 2:
        return tree.query(pts, k=k, workers=query_workers(len(pts)), **kwargs)
    order = coherent_order(pts)
    d, i = tree.query(pts[order], k=k, workers=-1, **kwargs)
    dist = np.empty_like(d)
    idx = np.empty_like(i)
    dist[order] = d
    idx[order] = i
    return dist, idx


class SortedTree:
    """A ``cKDTree`` over ``pts`` (n, d) stored in :func:`coherent_order`, answering in the
    points' own indices.

    Query answers are those of ``cKDTree(pts)``: the same distances bit for bit (the same
    coordinate differences, summed in the same order); indices differ only in the order of
    neighbours at exactly equal distances.

    Parameters
    ----------
    pts : (n, d) float
        Points, any units.
    """

    def __init__(self, pts: np.ndarray):
        pts = np.asarray(pts, dtype=float)
        self.n = len(pts)
        self.order = coherent_order(pts) if self.n >= _MIN_SORTED and pts.ndim == 2 else None
        self.sorted_points = pts if self.order is None else pts[self.order]
        self.tree = cKDTree(self.sorted_points)
        # sorted position -> input index, with the tree's "no neighbour" index n kept as n
        self._back = None if self.order is None else np.append(self.order, self.n)

    def to_input(self, idx: np.ndarray) -> np.ndarray:
        """Indices into the sorted points (the tree's) -> indices into ``pts``."""
        return idx if self._back is None else self._back[idx]

    def self_knn(self, k: int, **kwargs) -> tuple[np.ndarray, np.ndarray]:
        """Each point's ``k`` nearest points (itself among them): ``cKDTree(pts).query(pts,
        k=k, workers=-1, **kwargs)``, rows in input order.

        Returns
        -------
        dist : (n, k) float
            Distances, increasing along rows (inf past ``distance_upper_bound``).
        idx : (n, k) int
            Indices into ``pts`` (``n`` where there is no neighbour).
        """
        d, i = self.tree.query(self.sorted_points, k=k, workers=-1, **kwargs)
        if self.order is None:
            return d, i
        dist = np.empty_like(d)
        idx = np.empty_like(i)
        dist[self.order] = d
        idx[self.order] = self._back[i]
        return dist, idx

    def query(self, x: np.ndarray, k: int, **kwargs) -> tuple[np.ndarray, np.ndarray]:
        """The ``k`` nearest points of ``pts`` to each of ``x`` (m, d): distances and indices
        into ``pts``."""
        d, i = self.tree.query(x, k=k, workers=query_workers(len(x)), **kwargs)
        return d, self.to_input(i)

    def ball(self, x: np.ndarray, r: float) -> list[np.ndarray]:
        """For each of ``x`` (m, d), the indices into ``pts`` of the points within distance
        ``r`` (at most ``r``, unsorted)."""
        found = self.tree.query_ball_point(x, r, workers=query_workers(len(x)),
                                           return_sorted=False)
        return [self.to_input(np.asarray(f, dtype=np.intp)) for f in found]
