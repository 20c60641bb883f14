"""Cleaning a leaf scan: duplicates, statistical outliers and detached fragments.

Each step is a small pure function on an ``(n, 3)`` array returning a boolean keep-mask
(:func:`duplicate_mask`, :func:`fragment_mask`, :func:`outlier_mask`); :func:`clean` runs the
enabled ones in that order on a :class:`~leafsurf.scans.cloud.PointCloud` and returns the cleaned
cloud with a :class:`CleanReport` saying what each step removed and why.

Distances are in the cloud's own units; the thresholds are relative to the median
nearest-neighbour spacing (:func:`median_spacing`), so the defaults work whatever the units.

Examples
--------
>>> import numpy as np
>>> from leafsurf.scans.synthetic import synthetic_leaf
>>> pts = synthetic_leaf(n=2000, grid=True).points
>>> blade = len(pts)
>>> stray = pts.mean(axis=0) + [0.0, 0.0, 40.0]         # one point far off the blade
>>> cloud, report = clean(np.vstack([pts, pts[:5], stray]))
>>> len(cloud) == blade, report.removed
(True, 6)
>>> [(s.name, s.removed) for s in report.steps]
[('duplicates', 5), ('fragments', 1), ('outliers', 0)]
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from scipy.spatial import cKDTree

from ._knn import SortedTree, knn_query
from .._validate import check_array, check_choice
from .cloud import PointCloud

__all__ = [
    "median_spacing",
    "duplicate_mask",
    "outlier_mask",
    "fragment_mask",
    "CleanStep",
    "CleanReport",
    "clean",
    "OUTLIER_METHODS",
]

#: methods of :func:`outlier_mask`
OUTLIER_METHODS = ("pcl", "mad")
#: MAD -> standard deviation for normally distributed data
_MAD_TO_SD = 1.4826
#: neighbours per point in the first, fast pass of :func:`fragment_mask`'s linking
_LINK_K = 12


def _as_points(points) -> np.ndarray:
    if isinstance(points, PointCloud):
        return points.points
    return check_array(points, "points", (None, 3))


def median_spacing(points) -> float:
    """Median nearest-neighbour distance of a point cloud.

    For every distinct point, the distance to the nearest *other distinct* point; exact
    duplicates are ignored so that they cannot drag the spacing to zero.

    Parameters
    ----------
    points : (n, 3) float or PointCloud
        Points, scan units.

    Returns
    -------
    float
        The median spacing, in the points' units.

    Raises
    ------
    ValueError
        Fewer than 2 distinct points.

    Examples
    --------
    >>> g = np.mgrid[0:5, 0:5, 0:1].reshape(3, -1).T * 0.5      # 0.5 mm grid
    >>> median_spacing(g)
    0.5
    """
    pts = _as_points(points)
    dist = _nn_distance(pts)
    if len(pts) and not np.all(dist > 0):
        pts = np.unique(pts, axis=0)
        dist = _nn_distance(pts)
    if len(pts) < 2:
        raise ValueError(f"points: need at least 2 distinct points, got {len(pts)}")
    return float(np.median(dist))


def _spacing_of(pts: np.ndarray, knn: tuple[np.ndarray, np.ndarray] | None) -> float:
    """:func:`median_spacing` of ``pts``, from ``knn`` (a query of these points for at least
    2 neighbours) where no point coincides with another."""
    if knn is not None and knn[0].shape[1] >= 2 and len(pts) >= 2 and np.all(knn[0][:, 1] > 0):
        return float(np.median(knn[0][:, 1]))
    return median_spacing(pts)


def _nn_distance(pts: np.ndarray) -> np.ndarray:
    if len(pts) < 2:
        return np.zeros(len(pts))
    dist, _ = knn_query(cKDTree(pts), pts, 2)
    return dist[:, 1]


# --------------------------------------------------------------------------------------------
# duplicates
# --------------------------------------------------------------------------------------------

def _pairs_within(pts: np.ndarray, radius: float,
                  knn: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """The pairs ``(i, j)``, ``i < j``, of points at most ``radius`` apart: what
    ``cKDTree(pts).query_pairs(radius)`` returns, read off ``knn`` (a query of these points,
    no distance bound) where every point's farthest listed neighbour is farther than
    ``radius``, so that its list holds all the points within it."""
    if knn is not None:
        dist, idx = knn
        if dist.shape[1] >= len(pts) or (len(dist) and dist[:, -1].min() > radius):
            rows = np.broadcast_to(np.arange(len(pts))[:, None], idx.shape)
            m = (dist <= radius) & (idx > rows)
            return np.column_stack([rows[m], idx[m]])
    return cKDTree(pts).query_pairs(radius, output_type="ndarray")


def _duplicates(pts: np.ndarray, near: float, spacing: float | None,
                knn: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, dict]:
    """(``knn``: a query of these points, no distance bound, when the caller has it.)"""
    n = len(pts)
    keep = np.ones(n, dtype=bool)
    radius = 0.0
    if near > 0 and n > 1:
        try:
            spacing = median_spacing(pts) if spacing is None else float(spacing)
        except ValueError:                     # all points coincide
            spacing = 0.0
        radius = near * spacing
    if n < 2:
        return keep, {"exact": 0, "near": 0, "radius": radius}
    pairs = _pairs_within(pts, radius, knn)
    exact = 0
    if len(pairs):
        # greedy in input order: j goes if an earlier point within the radius is kept; every
        # pair (i, j), i < j, is visited after all pairs ending at i, so i's fate is final.
        pairs = pairs[np.lexsort((pairs[:, 0], pairs[:, 1]))]
        same = np.all(pts[pairs[:, 0]] == pts[pairs[:, 1]], axis=1)
        is_exact = np.zeros(n, dtype=bool)
        for (i, j), eq in zip(pairs.tolist(), same.tolist()):
            if keep[i]:
                if keep[j]:
                    keep[j] = False
                    is_exact[j] = eq
                elif eq:
                    is_exact[j] = True
        exact = int(np.count_nonzero(is_exact & ~keep))
    removed = int(np.count_nonzero(~keep))
    return keep, {"exact": exact, "near": removed - exact, "radius": radius}


def duplicate_mask(points, *, near: float = 0.05, spacing: float | None = None) -> np.ndarray:
    """Keep-mask removing exact and near-duplicate points, keeping the first of each.

    A point is a near-duplicate if it lies closer than ``near * spacing`` to an earlier point
    that is kept (greedy, in input order).

    Parameters
    ----------
    points : (n, 3) float or PointCloud
        Points, scan units.
    near : float
        Near-duplicate radius as a fraction of the median spacing; 0 removes exact
        duplicates only.
    spacing : float or None
        Median nearest-neighbour spacing (scan units); computed if None.

    Returns
    -------
    (n,) bool
        True for the points to keep.
    """
    return _duplicates(_as_points(points), float(near), spacing)[0]


# --------------------------------------------------------------------------------------------
# statistical outliers
# --------------------------------------------------------------------------------------------

def _outliers(pts: np.ndarray, k: int, n_sigma: float, method: str, floor: float,
              knn: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, dict]:
    """(``knn``: the (distances, indices) of a query of these points for at least k + 1
    neighbours, when the caller has it.)"""
    check_choice(method, "method", OUTLIER_METHODS)
    n = len(pts)
    k = min(int(k), n - 1)
    if k < 1:
        return np.ones(n, dtype=bool), {"k": k, "threshold": np.inf, "median": np.nan}
    if knn is not None and knn[0].shape[1] >= k + 1:
        dist = knn[0][:, :k + 1]
    else:
        dist, _ = knn_query(cKDTree(pts), pts, k + 1)
    mean_d = dist[:, 1:].mean(axis=1)
    med = float(np.median(mean_d))
    if method == "pcl":
        threshold = float(mean_d.mean() + n_sigma * mean_d.std())
    else:
        mad = float(np.median(np.abs(mean_d - med)))
        threshold = med + n_sigma * _MAD_TO_SD * mad
    threshold = max(threshold, floor * med)
    return mean_d <= threshold, {"k": k, "threshold": threshold, "median": med}


def outlier_mask(points, *, k: int = 8, n_sigma: float = 3.0, method: str = "pcl",
                 floor: float = 2.5) -> np.ndarray:
    """Keep-mask removing statistical outliers (sparse points away from the surface).

    For every point, ``d`` is the mean distance to its ``k`` nearest neighbours. A point is
    an outlier if ``d`` exceeds the threshold

    * ``'pcl'``: mean(d) + n_sigma * std(d), as PCL's ``StatisticalOutlierRemoval``;
    * ``'mad'``: median(d) + n_sigma * 1.4826 * MAD(d), which one huge outlier cannot inflate;

    and also exceeds ``floor * median(d)``. The floor keeps the leaf margin: on the shared real
    scans the margin points have ``d`` up to about 2 times the median, and plain mean + 3 sd
    would trim 1-3 % of a clean leaf's edge.

    Parameters
    ----------
    points : (n, 3) float or PointCloud
        Points, scan units. Remove exact duplicates first (they shrink ``d``).
    k : int
        Number of neighbours.
    n_sigma : float
        Multiplier of the spread.
    method : {'pcl', 'mad'}
        Spread estimate.
    floor : float
        Never flag a point whose ``d`` is within ``floor`` times the median ``d``; 0 disables.

    Returns
    -------
    (n,) bool
        True for the points to keep.
    """
    return _outliers(_as_points(points), k, float(n_sigma), method, float(floor))[0]


# --------------------------------------------------------------------------------------------
# detached fragments
# --------------------------------------------------------------------------------------------

def _components(pts: np.ndarray, radius: float,
                knn: tuple[np.ndarray, np.ndarray] | None = None,
                ball: Callable[[np.ndarray, float], list] | None = None) -> np.ndarray:
    """Labels of the connected components of the graph linking points within ``radius``.

    Exact, without listing every pair: first the components of the sub-graph of edges to the
    :data:`_LINK_K` nearest neighbours (a fast, parallel query); then every point outside
    the largest of those components looks for all its neighbours within ``radius``. A
    radius-graph edge that the first pass missed and that joins two different components
    has an end outside the largest one, so the second pass finds it.

    ``knn`` and ``ball``: a query of these points for at least :data:`_LINK_K` + 1
    neighbours (no distance bound), and ``ball(which, r)``, the indices of the points within
    ``r`` of each of ``pts[which]``, when the caller has them (the outlier step reuses the
    query). The neighbours closer than ``radius`` are what a query bounded by it returns
    (scipy's bound is strict).
    """
    from . import _components as uf

    n = len(pts)
    k = min(_LINK_K, n - 1)
    if knn is not None and ball is not None and knn[0].shape[1] >= k + 1:
        dist, nbr = knn[0][:, :k + 1], knn[1][:, :k + 1]
    else:
        tree = cKDTree(pts)
        dist, nbr = knn_query(tree, pts, k + 1, distance_upper_bound=radius)

        def ball(which, r):
            return tree.query_ball_point(pts[which], r, workers=-1, return_sorted=False)
    parent = np.arange(n)
    uf.union_knn(parent, np.ascontiguousarray(dist), np.ascontiguousarray(nbr), float(radius))
    labels = uf.labels(parent)
    sizes = np.bincount(labels)
    out = np.flatnonzero(labels != np.argmax(sizes))
    if len(out):
        found = ball(out, radius)
        counts = np.fromiter(map(len, found), dtype=np.intp, count=len(out))
        extra_cols = np.concatenate([np.asarray(f, dtype=np.intp) for f in found])
        uf.union_edges(parent, np.repeat(out, counts), extra_cols)
        labels = uf.labels(parent)
    return labels


def _fragments(pts: np.ndarray, radius_factor: float, spacing: float | None,
               keep_fraction: float, knn=None, ball=None) -> tuple[np.ndarray, dict]:
    n = len(pts)
    if n < 2:
        return np.ones(n, dtype=bool), {"radius": 0.0, "sizes": []}
    spacing = median_spacing(pts) if spacing is None else float(spacing)
    radius = radius_factor * spacing
    labels = _components(pts, radius, knn, ball)
    sizes = np.bincount(labels)
    kept = sizes >= keep_fraction * sizes.max()
    dropped = np.sort(sizes[~kept])[::-1]
    return kept[labels], {"radius": radius, "sizes": dropped.tolist(),
                          "kept_components": int(kept.sum())}


def fragment_mask(points, *, radius_factor: float = 4.0, spacing: float | None = None,
                  keep_fraction: float = 1.0) -> np.ndarray:
    """Keep-mask removing fragments detached from the leaf.

    Points closer than ``radius_factor * spacing`` are linked; the connected components of
    that graph are the pieces of the scan. The largest is the leaf and is kept, together with
    any component at least ``keep_fraction`` times as large.

    Parameters
    ----------
    points : (n, 3) float or PointCloud
        Points, scan units.
    radius_factor : float
        Link radius as a multiple of the median spacing. A gap wider than this separates a
        fragment from the leaf; 4 bridges the sparse patches of the shared real scans.
    spacing : float or None
        Median nearest-neighbour spacing (scan units); computed if None.
    keep_fraction : float
        Also keep components with at least this fraction of the largest one's points (e.g.
        0.2 keeps both halves of a leaf split by an occlusion gap); 1 keeps only the largest.

    Returns
    -------
    (n,) bool
        True for the points to keep.
    """
    return _fragments(_as_points(points), float(radius_factor), spacing,
                      float(keep_fraction))[0]


# --------------------------------------------------------------------------------------------
# the pipeline and its report
# --------------------------------------------------------------------------------------------

@dataclass
class CleanStep:
    """What one cleaning step did.

    Attributes
    ----------
    name : str
        'duplicates', 'outliers' or 'fragments'.
    enabled : bool
        False if the step was switched off.
    removed : int
        Number of points it removed.
    reason : str
        Human-readable why, with the thresholds in scan units.
    params : dict
        The step's parameters (and derived thresholds), JSON-compatible.
    """

    name: str
    enabled: bool
    removed: int
    reason: str
    params: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class CleanReport:
    """What :func:`clean` did to a cloud.

    Attributes
    ----------
    n_input, n_output : int
        Point counts before and after.
    spacing : float
        Median nearest-neighbour spacing of the input, scan units.
    units : str or None
        Units of the cloud.
    source : str or None
        File the cloud came from.
    steps : list of CleanStep
        In the order run.
    keep : (n_input,) bool
        Keep-mask on the input points.
    knn : ((n_output, k) float, (n_output, k) int) or None
        The nearest neighbours (k = 13 with the default ``k``) of each kept point among the
        kept points, itself first, in 3D: distances (scan units, increasing along rows)
        and indices into the cleaned cloud; what ``cKDTree(cleaned).query(cleaned, k)``
        gives, ties aside. None when no step ran. (The fit's fold check reuses it.)
    """

    n_input: int
    n_output: int
    spacing: float
    units: str | None
    source: str | None
    steps: list[CleanStep]
    keep: np.ndarray = field(repr=False)
    knn: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False, compare=False)

    @property
    def removed(self) -> int:
        """Total number of points removed."""
        return self.n_input - self.n_output

    def __str__(self) -> str:
        u = f" {self.units}" if self.units else ""
        pct = 100.0 * self.removed / self.n_input if self.n_input else 0.0
        head = (f"cleaning{' ' + self.source if self.source else ''}: {self.n_input} -> "
                f"{self.n_output} points ({self.removed} removed, {pct:.1f} %); "
                f"median spacing {self.spacing:.4g}{u}")
        lines = [head]
        for s in self.steps:
            lines.append(f"  {s.name:<11} removed {s.removed:>7}  {s.reason}")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible summary (without the keep-mask)."""
        return {"source": self.source, "units": self.units, "n_input": self.n_input,
                "n_output": self.n_output, "removed": self.removed, "spacing": self.spacing,
                "steps": [s.to_dict() for s in self.steps]}


class _Neighbours:
    """The ``k`` nearest neighbours of each point of a shrinking subset of a cloud, from one
    tree over the whole cloud: one query serves every cleaning step (and the fold check of
    a fit after it), instead of a tree and a query per step.

    When a step removes points, the rows whose listed neighbours all survive keep them
    (renumbered); the other rows, few unless many points go, are asked again of the
    whole cloud's tree for more neighbours, the removed ones dropped. The lists are then
    those of a query of the subset itself: the same distances, indices differing only in
    the order of neighbours at exactly equal distances.

    Attributes
    ----------
    dist : (m, k) float
        Distances to the current points' neighbours, increasing along rows, scan units.
    idx : (m, k) int
        Their indices among the current points (column 0 normally the point itself).
    """

    def __init__(self, pts: np.ndarray, k: int):
        self.pts = pts
        self.tree = SortedTree(pts)
        self.k = min(int(k), len(pts))
        self.dist, self.idx = self.tree.self_knn(self.k)
        self.index = np.arange(len(pts))            # input index of each current point

    @property
    def knn(self) -> tuple[np.ndarray, np.ndarray]:
        return self.dist, self.idx

    def restrict(self, keep: np.ndarray) -> None:
        """Keep only the current points where ``keep`` (m,) bool is True."""
        if keep.all():
            return
        m = int(np.count_nonzero(keep))
        new_id = np.cumsum(keep) - 1
        new_id[~keep] = -1
        k = min(self.k, m)
        hit = ~keep[self.idx].all(axis=1) | (k < self.k)
        dist = self.dist[keep][:, :k]
        idx = new_id[self.idx[keep][:, :k]]
        self.index = self.index[keep]
        redo = np.flatnonzero(hit[keep])
        if len(redo):
            cur_of_input = np.full(len(self.pts), -1, dtype=np.intp)
            cur_of_input[self.index] = np.arange(m)
            dist[redo], idx[redo] = self._requery(self.pts[self.index[redo]], k, cur_of_input)
        self.dist, self.idx = dist, idx

    def _requery(self, x: np.ndarray, k: int, cur_of_input: np.ndarray):
        """The ``k`` nearest current points to each of ``x``: distances and current indices."""
        n_all = len(self.pts)
        dist = np.empty((len(x), k))
        idx = np.empty((len(x), k), dtype=np.intp)
        todo = np.arange(len(x))
        kk = min(2 * self.k, n_all)
        while len(todo):
            d, i = self.tree.query(x[todo], kk)
            d, i = d.reshape(len(todo), kk), i.reshape(len(todo), kk)
            c = cur_of_input[i]
            alive = c >= 0
            done = alive.sum(axis=1) >= k
            if kk == n_all:
                done[:] = True                       # (every current point is listed)
            for r in np.flatnonzero(done):
                sel = np.flatnonzero(alive[r])[:k]
                dist[todo[r]] = d[r, sel]
                idx[todo[r]] = c[r, sel]
            todo = todo[~done]
            kk = min(2 * kk, n_all)
        return dist, idx

    def ball(self, which: np.ndarray, r: float) -> list[np.ndarray]:
        """The current points within ``r`` (at most) of each current point ``which``."""
        cur_of_input = np.full(len(self.pts), -1, dtype=np.intp)
        cur_of_input[self.index] = np.arange(len(self.index))
        out = []
        for f in self.tree.ball(self.pts[self.index[which]], r):
            c = cur_of_input[f]
            out.append(c[c >= 0])
        return out


_STEP_PARAMS = {
    "duplicates": {"near": 0.05},
    "fragments": {"radius_factor": 4.0, "keep_fraction": 1.0},
    "outliers": {"k": 8, "n_sigma": 3.0, "method": "pcl", "floor": 2.5},
}
#: fragments before outliers: removing the sparse points first can cut a thin, sparsely
#: scanned part of the leaf off the blade (seen on sugarbeet_ando_4, a 42-point piece).
_ORDER = ("duplicates", "fragments", "outliers")


def _check_params(params: dict) -> None:
    """The step options of :func:`clean` of the right kind (OptionError naming the option):
    ``k`` an integer >= 1, ``method`` a string (checked by :func:`outlier_mask`), the
    others finite numbers, ``n_sigma`` and ``radius_factor`` > 0, ``keep_fraction`` in
    [0, 1] (0 keeps every piece), ``near``, ``floor`` and ``spacing`` >= 0."""
    from .._errors import OptionError
    from .._validate import check_count, check_number

    for name, value in params.items():
        if name == "k":
            check_count(value, "k")
        elif name != "method":
            v = check_number(value, name)
            lo, hi, want = ((0.0, 1.0, "in [0, 1]") if name == "keep_fraction" else
                            (None, math.inf, "> 0") if name in ("n_sigma", "radius_factor")
                            else (0.0, math.inf, ">= 0"))
            if not (math.isfinite(v) and (v > 0 if lo is None else v >= lo) and v <= hi):
                raise OptionError(f"{name}: expected a finite number {want}, got {value!r}")


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def clean(cloud: PointCloud | np.ndarray, *, duplicates: bool = True, outliers: bool = True,
          fragments: bool = True, **params) -> tuple[PointCloud, CleanReport]:
    """Clean a scan: remove duplicates, then detached fragments, then statistical outliers.

    Fragments go before outliers because removing sparse points first can cut a thinly
    scanned part of the leaf off the blade.

    Parameters
    ----------
    cloud : PointCloud or (n, 3) float
        The scan, scan units.
    duplicates, outliers, fragments : bool
        Switch each step on or off.
    **params
        Options of the steps, by the names of their functions: ``near`` (:func:`duplicate_mask`),
        ``k``, ``n_sigma``, ``method``, ``floor`` (:func:`outlier_mask`), ``radius_factor``,
        ``keep_fraction`` (:func:`fragment_mask`), and ``spacing`` (median spacing, scan units;
        computed from the input if not given).

    Returns
    -------
    cloud : PointCloud
        The kept points, same metadata.
    report : CleanReport
        Per step: points removed, why, parameters; and the keep-mask on the input.

    Raises
    ------
    TypeError
        An unknown keyword in ``params``.
    """
    if not isinstance(cloud, PointCloud):
        cloud = PointCloud(cloud)
    known = {k for p in _STEP_PARAMS.values() for k in p} | {"spacing"}
    unknown = sorted(set(params) - known)
    if unknown:
        raise TypeError(f"clean() got unknown option(s) {', '.join(unknown)}; "
                        f"valid: {', '.join(sorted(known))}")
    _check_params(params)
    opts = {name: {k: params.get(k, v) for k, v in defaults.items()}
            for name, defaults in _STEP_PARAMS.items()}
    pts = cloud.points
    n = len(pts)
    spacing = params.get("spacing")
    enabled = {"duplicates": duplicates, "outliers": outliers, "fragments": fragments}
    # one tree and one neighbour query of the input serve the spacing and every step
    # (_Neighbours): 3 trees, 2 queries and a pair search before
    nbrs = None
    if n > 1 and (spacing is None or any(enabled.values())):
        nbrs = _Neighbours(pts, max(_LINK_K, int(opts["outliers"]["k"])) + 1)
    if spacing is None:
        try:
            spacing = _spacing_of(pts, None if nbrs is None else nbrs.knn)
        except ValueError:                      # fewer than 2 distinct points
            spacing = 0.0
    spacing = float(spacing)
    u = f" {cloud.units}" if cloud.units else ""
    index = np.arange(n)                      # input index of each current point
    steps: list[CleanStep] = []
    for name in _ORDER:
        o = dict(opts[name])
        if not enabled[name]:
            steps.append(CleanStep(name, False, 0, "skipped (switched off)", o))
            continue
        cur = pts[index]
        knn = None if nbrs is None or len(cur) < 2 else nbrs.knn
        if name == "duplicates":
            keep, info = _duplicates(cur, float(o["near"]), spacing or None, knn)
            reason = (f"{info['exact']} exact, {info['near']} closer than "
                      f"{_fmt(info['radius'])}{u} ({_fmt(o['near'])} x spacing) to an "
                      "earlier point")
            o["radius"] = info["radius"]
        elif name == "outliers":
            keep, info = _outliers(cur, int(o["k"]), float(o["n_sigma"]), o["method"],
                                   float(o["floor"]), knn)
            spread = "mean + n_sigma sd" if o["method"] == "pcl" else "median + n_sigma MAD-sd"
            reason = (f"mean distance to {info['k']} nearest neighbours above "
                      f"{_fmt(info['threshold'])}{u} ({o['method']}: {spread}, n_sigma "
                      f"{_fmt(o['n_sigma'])}, floor {_fmt(o['floor'])} x median "
                      f"{_fmt(info['median'])}{u})")
            o["threshold"] = info["threshold"]
        else:
            keep, info = _fragments(cur, float(o["radius_factor"]), spacing or None,
                                    float(o["keep_fraction"]), knn,
                                    None if knn is None else nbrs.ball)
            sizes = info["sizes"]
            shown = ", ".join(map(str, sizes[:5])) + (", ..." if len(sizes) > 5 else "")
            reason = (f"{len(sizes)} detached piece(s)"
                      + (f" of {shown} points" if sizes else "")
                      + f", gap wider than {_fmt(info['radius'])}{u} "
                      f"({_fmt(o['radius_factor'])} x spacing)")
            o["radius"] = info["radius"]
            o["dropped_sizes"] = sizes
        steps.append(CleanStep(name, True, int(np.count_nonzero(~keep)), reason, o))
        index = index[keep]
        if nbrs is not None and len(index) > 1:
            nbrs.restrict(keep)
        elif len(index) < 2:
            nbrs = None
    mask = np.zeros(n, dtype=bool)
    mask[index] = True
    report = CleanReport(n, len(index), spacing, cloud.units, cloud.source, steps, mask,
                         None if nbrs is None else nbrs.knn)
    return cloud.subset(index), report
