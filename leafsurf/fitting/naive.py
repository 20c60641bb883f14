"""The reference greedy reduction: re-fit from scratch after every insertion.

O(n) per step, kept as the oracle that the incremental :class:`~leafsurf.fitting.reduce.Reducer`
must agree with (the tests compare their sequences of points, LIN and CUB). It lives apart from
:mod:`~leafsurf.fitting.reduce` because it needs :mod:`~leafsurf.fitting.triangulation`, which
itself builds on the reducer.
"""

from __future__ import annotations

import numpy as np

from .._errors import FittingError
from .interpolate import CloughTocherInterpolant, LinearInterpolant
from .reduce import snap_xy
from .triangulation import triangulate

__all__ = ["naive_reduce"]


def naive_reduce(xy, z, ring, *, method: str = "lin", gradients=None, threshold: float = 0.0,
                 max_points: int | None = None) -> np.ndarray:
    """The reference greedy: after every insertion, re-triangulate from scratch, rebuild the
    interpolant (:mod:`leafsurf.fitting.interpolate`) and re-evaluate every point. O(n) per step;
    kept as the oracle that :class:`Reducer` must agree with. Requires every point to lie
    inside the initial ring (no outline growth). Returns the inserted point ids in order.
    """
    z = np.asarray(z, float)
    n = len(z)
    budget = n if max_points is None else int(max_points)
    ring = np.asarray(ring, np.int64)
    _, fxy = snap_xy(xy)
    chosen: list[int] = []
    is_vertex = np.zeros(n, bool)
    is_vertex[ring] = True
    while len(ring) + len(chosen) < budget:
        tri = triangulate(xy, ring, interior=chosen)
        if method == "lin":
            f = LinearInterpolant(fxy, z, tri.triangles)
        else:
            f = CloughTocherInterpolant(fxy, z, tri.triangles, gradients, edge_rule="mean")
        err = np.abs(z - f(fxy[:, 0], fxy[:, 1]))
        if np.any(np.isnan(err[~is_vertex])):
            raise FittingError("naive_reduce: a point lies outside the initial outline")
        err[is_vertex] = -1.0
        p = int(np.argmax(err))
        if err[p] <= threshold:
            break
        chosen.append(p)
        is_vertex[p] = True
    return np.asarray(chosen, np.int64)
