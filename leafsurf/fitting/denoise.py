"""Noise estimation and robust, feature-preserving smoothing of leaf height fields.

Today's scans carry noise of a few % of the z-range (the shared scans: RMS 1-6 %, with heavy
tails); a greedy reduction that bounds the max vertical error then ends up interpolating
noise. This module

* estimates the noise level of a scan (:func:`noise_estimate`), and
* replaces the raw heights by a robust, locally adaptive moving-least-squares surface
  (:func:`denoise`) whose residuals match the noise, not the shape.

Frame
-----
All functions take ``points : (n, 3) float`` in the *height-field frame*: (x, y) in the
leaf's least-squares plane, z the height over it, in scan units. Noise is measured and
removed along z (vertical residuals), consistent with the vertical error the greedy
reduction bounds.

Examples
--------
>>> from leafsurf.scans.synthetic import synthetic_leaf
>>> leaf = synthetic_leaf("ovate", "cupped", n=4000, noise=0.2, seed=3)
>>> est = noise_estimate(leaf.points)
>>> bool(abs(est.sigma - 0.2) < 0.03)
True
>>> surf = denoise(leaf.points, sigma=est.sigma)
>>> err = surf.z_smooth - leaf.truth(leaf.points[:, 0], leaf.points[:, 1])
>>> bool(np.sqrt(np.mean(err ** 2)) < 0.5 * 0.2)
True
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree
from scipy.special import gammaincinv

from .._tol import tol
from .._validate import check_array, check_choice, check_positive
from ._creases import _crease_free_rms, _keep_line_features
from ._mls_kernels import (_Grid, _build_grid, _field_reduce, _knn_median_kernel,
                           _mls_multiscale, _neighbour_medians, _spread_min)

__all__ = [
    "NoiseEstimate",
    "noise_estimate",
    "DenoisedSurface",
    "denoise",
    "NOISE_MODELS",
    "DENOISE_METHODS",
]

#: local models of :func:`noise_estimate`, with their number of coefficients.
NOISE_MODELS = {"plane": 3, "quadric": 6}
#: methods of :func:`denoise`.
DENOISE_METHODS = ("ici", "fixed")

# Numerical constants of this module. (They belong with the others in ``leafsurf._tol``;
# kept here until that file's owner moves them.)
#: a local least-squares system counts as rank deficient when a pivot (R diagonal in the
#: noise estimate, Cholesky pivot in the smoother) falls below this fraction of its scale.
_RANK_RTOL = 1e-8
#: the noise level used as a robust scale is at least this fraction of the z-range, so that
#: noise-free input does not turn every model-bias residual into an "outlier".
_SIGMA_FLOOR_REL = 1e-3
#: radius of the erosion of the ICI picks, in units of the largest bandwidth (see
#: :class:`DenoisedSurface`): 1 would guarantee the field never exceeds a pick; 0.7 keeps a
#: 1-unit-deep groove to 10 % on the synthetic test leaf while single noisy picks shrink
#: the bandwidth over half the area (0.7^2) -- the shared scans then reach 2-5 % of their
#: points at 1 % (measured with benchmarks/bench_noisy.py)
_EROSION = 0.7
#: local noise (see :func:`_local_noise`): the residual scale at a point is the median of
#: the first pass's absolute residuals over its ``_LOCAL_K`` nearest neighbours, and counts
#: as higher than the scan's where it exceeds the scan's median by ``_LOCAL_RATIO``. For
#: Gaussian noise the median of 48 absolute residuals has a relative standard error of
#: 0.17, so 1.5 is three of them: chance fluctuations stay below it. (Measured: 1.25 lets
#: the synthetic groove of tests/test_denoise.py lose more than 10 % of its depth.)
_LOCAL_K = 48
_LOCAL_RATIO = 1.5
#: rings of grid cells around a point searched first for its k nearest neighbours
#: (:func:`_knn_median`): 3 rings of 7 x 7 cells hold about 120 points for k = 48
_KNN_RINGS = 3
#: points from which the smoother takes two kernels that pay only on large clouds: the
#: neighbourhood medians of :func:`_robust_weights` (:func:`_neighbour_medians`) and the
#: spread erosion of the picks (:meth:`DenoisedSurface._erosion`). Below, numpy and the
#: gathering kernel are about as fast, and a fresh process fitting a small leaf does not load
#: them (15-40 ms each, measured)
_LARGE_CLOUD = 50_000
#: points per batch in the batched least squares of :func:`noise_estimate`.
_CHUNK = 100_000
#: a bandwidth of the field within this relative distance of a candidate bandwidth is that
#: candidate (the field's kernel mean of equal values is them up to a few ulp), so that the
#: data points' fits made for the ICI picks are taken instead of being made again; the
#: surface moves by less than this relative to its slope times the bandwidth
_SAME_BANDWIDTH = 1e-13


# --------------------------------------------------------------------------- noise estimate

@dataclass(frozen=True)
class NoiseEstimate:
    """The noise level of a scan, measured along z in the height-field frame.

    Attributes
    ----------
    sigma : float
        Robust estimate of the standard deviation of the vertical noise, scan units.
    sigma_percent : float
        ``sigma`` as a percentage of ``z_range``.
    z_range : float
        The range the percentages are of, scan units: ``max(z) - min(z)`` unless
        :func:`noise_estimate` was given another (a fit gives the z-range over the leaf's
        plane, :func:`leafsurf.fitting.fit.accuracy_range`).
    k : int
        Neighbourhood size (the point itself included).
    per_point : (n,) float
        Per-point noise ``sqrt(RSS_i / (k - p))`` of the local fit around each point, scan
        units; NaN where the neighbourhood was rank deficient.
    model : str
        The local model, ``'plane'`` or ``'quadric'``.
    spacing : float
        Typical point spacing ``1 / sqrt(density)`` in (x, y), scan units.
    rms : float
        RMS of the noise, tails included: ``sqrt(mean(per_point**2))``, scan units. Since
        ``E[RSS_i] = sigma_i^2 (k - p)`` for any zero-mean noise, not only Gaussian, this is
        an unbiased estimate of the noise variance where the local model holds. It equals
        ``sigma`` for Gaussian noise and exceeds it when the noise has heavy tails (the
        shared scans: 1.1-2.2x); it is the floor of the RMS distance of *any* surface from
        the raw points, so fits are compared with it (``stats['rms_over_noise']``).
    rms_percent : float
        ``rms`` as a percentage of ``z_range``.
    neighbours : (n, k) int
        Each point's ``k`` nearest neighbours in (x, y), indices into the points, the point
        itself first: the neighbourhoods of ``per_point`` (None if the estimate was made
        without them).
    """

    sigma: float
    sigma_percent: float
    z_range: float
    k: int
    per_point: np.ndarray = field(repr=False)
    model: str = "quadric"
    spacing: float = float("nan")
    rms: float = float("nan")
    rms_percent: float = float("nan")
    #: the spatial order the estimate visited the points in, (n,) int, and the
    #: neighbourhoods in it, (n, k) int into that order (:func:`denoise` takes them instead
    #: of searching again)
    _order: np.ndarray | None = field(default=None, repr=False, compare=False)
    _knn: np.ndarray | None = field(default=None, repr=False, compare=False)

    @cached_property
    def neighbours(self) -> np.ndarray | None:
        """(n, k) int: see the class docstring."""
        if self._order is None:
            return None
        inverse = np.empty_like(self._order)
        inverse[self._order] = np.arange(len(self._order))
        return self._order[self._knn[inverse]]


def _local_rss(points: np.ndarray, idx: np.ndarray, p: int) -> np.ndarray:
    """Residual sum of squares of the vertical least-squares fit over each neighbourhood.

    The model is the monomials ``[1, u, v(, u^2, uv, v^2)]`` of the local coordinates
    ``(u, v) = (x - x_c, y - y_c) / r``, ``c`` the centre point and ``r`` the RMS distance
    of the neighbours from it in (x, y) (1 where all coincide), against ``z - z_c``: by
    Householder QR per neighbourhood in a numba kernel
    (:func:`leafsurf.fitting._noise_kernels.local_rss`), which gives numpy's batched ``qr``
    result to rounding without its (m, k, p) temporaries.

    Parameters
    ----------
    points : (n, 3) float
        Height-field frame.
    idx : (m, k) int
        Neighbour indices, column 0 the centre point.
    p : int
        Number of model coefficients (3 or 6).

    Returns
    -------
    (m,) float
        RSS, scan units squared; NaN for rank-deficient neighbourhoods (the smallest
        ``|R_jj|`` at most ``_RANK_RTOL`` times the largest).
    """
    from ._noise_kernels import local_rss

    return local_rss(np.ascontiguousarray(points, dtype=float),
                     np.ascontiguousarray(idx, dtype=np.intp), int(p), _RANK_RTOL)


def _spacing_from_knn(dist: np.ndarray) -> float:
    """Typical spacing ``1/sqrt(density)`` from k-NN distances (column 0 = the point itself).

    For points of density rho, ``pi * rho * d_j^2`` (d_j the distance to the j-th other point)
    has mean j; the median over points makes it robust to margins and clusters.
    """
    j = dist.shape[1] - 1
    return float(np.sqrt(np.median(np.pi * dist[:, -1] ** 2 / j)))


def noise_estimate(points, *, k: int = 12, model: str = "quadric",
                   z_range: float | None = None) -> NoiseEstimate:
    """Estimate the vertical noise of a scan from local least-squares fits.

    Around every point, its ``k`` nearest neighbours in (x, y) -- **the point itself
    included** -- are fitted with a local model ``z = f(x, y)`` by vertical least squares.
    The per-point noise is ``s_i = sqrt(RSS_i / (k - p))``, ``p`` the number of coefficients
    (3 for a plane, 6 for a quadric): dividing by the residual degrees of freedom rather than
    by ``k`` makes ``s_i**2`` unbiased for Gaussian noise when the model holds. The summary is
    ``sigma = sqrt(median(s_i**2) / m_nu)``, ``m_nu = chi2.median(nu) / nu``, ``nu = k - p``:
    the median resists outliers, margins and folds, and ``m_nu`` makes it consistent for
    Gaussian noise (the median of a chi-square is below its mean).

    Parameters
    ----------
    points : (n, 3) float
        Height-field frame, scan units. ``n > k``.
    k : int
        Neighbourhood size including the point, ``k >= p + 2``.
    model : {'quadric', 'plane'}
        Local model. A plane over 12 neighbours counts the surface's curvature as noise:
        on a surface with curvature ``kappa`` over neighbourhoods of radius ``r`` it adds
        roughly ``(kappa r^2 / 8)^2`` to the variance, which is large in a midrib groove or on
        a rolled margin. The quadric absorbs curvature and is the default; its bias comes only
        from third derivatives and is negligible at scan spacing. The quadric has fewer
        degrees of freedom per point (6 instead of 9 for k = 12), which the median over
        thousands of points easily absorbs.
    z_range : float, optional
        The range the percentages are of (default: the extent of ``points`` in z; a fit in
        the midrib frame passes the z-range over the leaf's plane, see
        :func:`leafsurf.fitting.fit.accuracy_range`).

    Returns
    -------
    NoiseEstimate

    Raises
    ------
    ValueError
        Bad shape, non-finite values, unknown model, ``k`` too small or too large.
    """
    pts = check_array(points, "points", (None, 3))
    model = check_choice(model, "model", NOISE_MODELS)
    k = _check_k(k, len(pts), model)
    if z_range is not None and not (np.isfinite(z_range) and z_range >= 0):
        raise ValueError(f"z_range: expected a finite length >= 0, got {z_range!r}")
    order = _spatial_order(pts[:, :2])
    dist, idx = _knn(pts[order], k)
    est = _noise_from_knn(pts[order], dist, idx, model, z_range)
    per_point = np.empty(len(pts))
    per_point[order] = est.per_point
    return dataclasses.replace(est, per_point=per_point, _order=order, _knn=idx)


def _check_k(k, n: int, model: str) -> int:
    """``k`` as an int with ``p + 2 <= k < n`` (``p`` the model's coefficients), or ValueError."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
        raise ValueError(f"k: expected an int, got {k!r}")
    k = int(k)
    p = NOISE_MODELS[model]
    if k < p + 2:
        raise ValueError(f"k: expected k >= {p + 2} for model {model!r}, got {k}")
    if n <= k:
        raise ValueError(f"points: expected more than k = {k} points, got {n}")
    return k


def _spatial_order(xy: np.ndarray, per_cell: float = 16.0) -> np.ndarray:
    """A permutation that sorts ``xy`` (n, 2) by cells of ~``per_cell`` points (row-major).

    Processing neighbourhood queries in this order keeps the gathered neighbours in cache,
    which matters from ~10^5 points on (3x at 10^6).
    """
    from ..scans._knn import cell_order

    return cell_order(xy, per_cell)


def _knn(pts: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest neighbours in (x, y) of every point, the point itself in column 0.

    Returns
    -------
    dist : (n, k) float
        Distances, scan units, increasing along rows.
    idx : (n, k) int
        Indices into ``pts``.
    """
    xy = np.ascontiguousarray(pts[:, :2])
    # (callers pass the points in _spatial_order: the tree is built and queried in it, 3x
    # faster at 1M than in random order)
    dist, idx = cKDTree(xy).query(xy, k=k, workers=-1)
    idx[:, 0] = np.arange(len(pts))        # the centre first, even with duplicated (x, y)
    return dist, idx


def _noise_from_knn(pts: np.ndarray, dist: np.ndarray, idx: np.ndarray,
                    model: str, z_range: float | None = None) -> NoiseEstimate:
    """:func:`noise_estimate` from precomputed neighbourhoods (see :func:`_knn`)."""
    n, k = idx.shape
    p = NOISE_MODELS[model]
    nu = k - p
    s2 = _local_rss(pts, idx, p) / nu
    good = np.isfinite(s2)
    if not np.any(good):
        raise ValueError("points: every neighbourhood is rank deficient (collinear (x, y)?)")
    # chi2.median(nu) = 2 gammaincinv(nu / 2, 1 / 2), as scipy.stats computes it (importing
    # scipy.stats costs a second of start-up)
    sigma = float(np.sqrt(np.median(s2[good]) / (2.0 * gammaincinv(nu / 2, 0.5) / nu)))
    if z_range is None:
        z_range = float(np.ptp(pts[:, 2]))
    spacing = _spacing_from_knn(dist)
    rms = float(np.sqrt(np.mean(s2[good])))
    pct, rms_pct = (100.0 * v / z_range if z_range > 0 else float("nan") for v in (sigma, rms))
    return NoiseEstimate(sigma, pct, z_range, k, np.sqrt(s2), model, spacing, rms, rms_pct)


# --------------------------------------------------------------------------- the smoother
# (its numba kernels: leafsurf.fitting._mls_kernels)


def _visit_order(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """An order to visit query locations in so that consecutive ones share neighbours
    (:func:`_spatial_order`; the identity for a few)."""
    if len(x) <= 1000:
        return np.arange(len(x))
    return _spatial_order(np.column_stack([x, y]))


def _ici_select(est: np.ndarray, std: np.ndarray, gamma: float, atol: float) -> np.ndarray:
    """Intersection-of-confidence-intervals choice of scale (Goldenshluger & Nemirovski;
    Katkovnik's LPA-ICI).

    Scales are ordered small to large. The chosen scale is the largest ``m`` for which the
    intervals ``est_j +- gamma * std_j``, ``j <= m`` (valid ``j`` only), still intersect: the
    larger bandwidths are used as long as they agree with the smaller ones within noise.

    Parameters
    ----------
    est, std : (nq, M) float
        Estimates and their standard deviations; NaN where the fit failed.
    gamma : float
        Interval half-width in standard deviations.
    atol : float
        Absolute slack added to the intersection test (scan units).

    Returns
    -------
    (nq,) int
        Chosen scale index, -1 where no scale is valid.
    """
    valid = np.isfinite(est) & np.isfinite(std)
    lo = np.where(valid, est - gamma * std, -np.inf)
    hi = np.where(valid, est + gamma * std, np.inf)
    L = np.maximum.accumulate(lo, axis=1)
    U = np.minimum.accumulate(hi, axis=1)
    ok = np.logical_and.accumulate(L <= U + atol, axis=1) & valid
    M = est.shape[1]
    # last True in each row, -1 if none
    rev = ok[:, ::-1]
    last = M - 1 - np.argmax(rev, axis=1)
    return np.where(ok.any(axis=1), last, -1)


@dataclass(frozen=True)
class _Support:
    """Points sorted into the grid of a smoother's searches: what every
    :class:`DenoisedSurface` over the same points with the same largest support shares
    (their weights aside).

    Attributes
    ----------
    grid : leafsurf.fitting._mls_kernels._Grid
        Cells of a quarter of ``radius``; ``grid.order`` maps sorted positions to the points.
    x, y, z : (n,) float
        The points' coordinates in grid order, height-field frame, scan units.
    radius : float
        The searches' radius the grid was made for, ``cutoff * max(bandwidths)``, scan units.
    """

    grid: _Grid
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    radius: float

    @classmethod
    def of(cls, points: np.ndarray, radius: float) -> _Support:
        """``points`` (n, 3) sorted into a grid for searches within ``radius``."""
        grid = _build_grid(points[:, :2], radius)
        o = grid.order
        return cls(grid, *(np.ascontiguousarray(points[o, i]) for i in range(3)),
                   float(radius))


def _tukey(t: np.ndarray, c: float) -> np.ndarray:
    """Tukey's biweight ``(1 - (t/c)^2)^2`` for ``|t| < c``, else 0."""
    a = np.clip(1.0 - (t / c) ** 2, 0.0, None)
    return a * a


class DenoisedSurface:
    """A robust, locally adaptive moving-least-squares surface ``z = f(x, y)``.

    Built by :func:`denoise`; evaluate with ``surf(x, y)`` and ``surf.gradient(x, y)``.
    At every location the surface is the value of a weighted local quadratic fit (weights:
    truncated Gaussian kernel times the points' robust weights) at a bandwidth ``h(x, y)``.

    With ``method='ici'`` the bandwidth is a smooth field. At each data point the
    intersection-of-confidence-intervals rule picks one of the ``bandwidths``; each pick is
    lowered to the smallest pick within ``0.7 R`` (a grey-scale erosion, ``R =
    max(bandwidths)``), and the field is the kernel-weighted mean of the log of those values
    over a radius ``R``. A bandwidth that jumped from point to point would give a surface
    with steps as large as the noise it removes, which a greedy reduction bounding the
    maximum error would then chase; the smooth field gives a smooth surface. The erosion
    lets a feature's small bandwidth cover its surroundings, so the blending does not raise
    it much.

    Attributes
    ----------
    points : (n, 3) float
        The input, height-field frame, scan units.
    z_smooth : (n,) float
        Smoothed heights at the data points, scan units.
    weights : (n,) float
        Robust (Tukey) weights in [0, 1]; 0 for points rejected as outliers.
    crease_points : (n,) bool
        Points of a line feature (a crease, a narrow valley) that :func:`denoise` kept: their
        ``z_smooth`` is a one-sided plane's height or their own, not this smooth field's
        (``surf(x, y)`` is the smooth field everywhere; the features' points were left out
        of it).
    scale_index : (n,) int
        The ICI pick at each data point (index into ``bandwidths``; -1 where none).
    bandwidth : (n,) float
        The bandwidth used at each data point, scan units.
    bandwidths : (M,) float
        The candidate bandwidths ``h``, scan units (the kernel vanishes at ``cutoff * h``).
    sigma : float
        Robust noise level used for the outlier weights, scan units.
    noise_rms : float
        Noise RMS (tails included) used for the ICI intervals, scan units.
    point_noise : (n,) float or None
        Per data point, the noise RMS its ICI intervals used where that differs from
        ``noise_rms`` (the local noise of :func:`denoise`), scan units.
    spacing : float
        Point spacing the bandwidths are tied to, scan units.
    gamma, cutoff : float
        ICI interval half-width (in standard deviations) and kernel support (in ``h``).
    method : str
        ``'ici'`` or ``'fixed'``.
    """

    def __init__(self, points: np.ndarray, *, weights: np.ndarray, bandwidths: np.ndarray,
                 sigma: float, spacing: float, gamma: float, cutoff: float, method: str,
                 noise_rms: float | None = None, picks: np.ndarray | None = None,
                 point_noise: np.ndarray | None = None,
                 like: DenoisedSurface | None = None, support: _Support | None = None):
        """Fit the surface (see the class docstring). ``picks``, (n,) int: ICI picks to use
        instead of making them; ``like``: a surface over the same points with the same
        bandwidths and cutoff whose picks and bandwidth field to take (:func:`denoise`'s last
        pass: its weights differ, its picks not); ``support``: the points sorted into the
        grid of the searches (:class:`_Support`, as ``_support`` of a surface over the
        same points with the same largest support), to take instead of sorting them
        again."""
        self.points = points
        self.weights = weights
        self.bandwidths = np.asarray(bandwidths, float)
        self.sigma = float(sigma)
        self.noise_rms = float(sigma if noise_rms is None else noise_rms)
        self.point_noise = point_noise
        self.spacing = float(spacing)
        self.gamma = float(gamma)
        self.cutoff = float(cutoff)
        self.method = method
        radius = self.cutoff * self.bandwidths.max()
        if support is None:
            support = _Support.of(points, radius)
        elif support.radius != radius or len(support.x) != len(points):
            raise ValueError(f"support: expected the grid of {len(points)} points for searches "
                             f"within {radius}, got {len(support.x)} within {support.radius}")
        self._support = support
        self._grid = support.grid
        o = self._grid.order
        self._sorted = (support.x, support.y, support.z, np.ascontiguousarray(weights[o]))
        z_range = float(np.ptp(points[:, 2]))
        self._atol = 1e-9 * max(z_range, 1.0)
        self._log_h = None
        # at the data points everything is computed in grid order (the kernels then read and
        # write their arrays in sequence) and put into the points' order at the end
        px, py = self._sorted[:2]
        grid_order = np.arange(len(o))
        fits = h = None
        if like is not None:
            sel, h = self._take_field(like, picks)
            h = h[o]
        elif len(self.bandwidths) > 1:
            if picks is None:
                noise = self.noise_rms if point_noise is None else point_noise[o]
                sel_o, fits = self._ici_picks(px, py, noise, order=grid_order)
                sel = np.empty_like(sel_o)
                sel[o] = sel_o
            else:
                sel = picks
                sel_o = sel[o]
            logh = np.where(sel_o >= 0, np.log(self.bandwidths[np.maximum(sel_o, 0)]), np.nan)
            self._log_h = self._erosion(logh, _EROSION * self.bandwidths.max())
        else:
            sel = np.zeros(len(points), np.int64)
        res = self._evaluate(px, py, h=h, fits=fits, order=grid_order)
        del fits
        z, g, lev, h = (np.empty_like(a) for a in res)
        for a, a_o in zip((z, g, lev, h), res):
            a[o] = a_o
        self.z_smooth = z
        self._grad = g
        self.scale_index = sel
        self.bandwidth = h
        #: (n,) self-influence ``dz_smooth_i / dz_i`` of each data point.
        self.leverage = lev * weights
        #: (n,) bool: data points of a line feature whose ``z_smooth`` is not this smooth
        #: field's (see :func:`denoise`, **Creases**)
        self.crease_points = np.zeros(len(points), bool)

    def _set_feature_heights(self, feature: np.ndarray, heights: np.ndarray) -> None:
        """Give the line-feature points ``feature`` (n,) bool the data-point heights
        ``heights`` (one per feature point, scan units) instead of this smooth field's, and
        drop what was cached from the old heights."""
        z = self.z_smooth.copy()
        z[feature] = heights
        self.z_smooth = z
        self.crease_points = feature
        for name in ("residuals", "residual_rms"):        # (the cached properties over z)
            self.__dict__.pop(name, None)

    # evaluation ---------------------------------------------------------------------------
    def _fits(self, x: np.ndarray, y: np.ndarray, scales: np.ndarray, *,
              order: np.ndarray | None = None, noise=None, variance: bool = False
              ) -> tuple[np.ndarray, np.ndarray | None]:
        """Local quadratic fits at ``(x, y)`` (1-D), at ``scales`` (1, M) (the same for every
        query) or (len(x), M) (a row per query), by :func:`_mls_multiscale`.

        ``order``: the queries to fit, in the order to visit them (neighbours after
        neighbours; default all of them by the cells of the searches' grid,
        :meth:`_cell_order`); the others' rows stay NaN.
        ``noise``: the noise RMS, a float or one per query (scan units), to make the ICI
        picks with. ``variance``: also return the estimates' variances.

        Returns
        -------
        fits : (4, len(x), M) float, or (5, ...) with ``variance``
            Estimate, slope x, slope y, self-influence per unit weight (and the variance per
            unit noise variance), NaN where rank deficient.
        picks : (len(x),) int or None
            The ICI picks (-1 where none), with ``noise``.
        """
        gr = self._grid
        px, py, pz, pw = self._sorted
        if order is None:
            order = self._cell_order(x, y)
        shape = (5 if variance else 4, len(x), scales.shape[1])
        # (the kernel writes every row it visits, NaN included: the others need filling)
        out = np.empty(shape) if len(order) == len(x) else np.full(shape, np.nan)
        if noise is None:
            rms = np.empty(0)
        else:
            # (a copy: broadcast_to's view is read-only, and numba loads a kernel once per
            # signature, read-only arrays being another; 25 ms a load)
            rms = np.array(np.broadcast_to(noise, (1,) if np.ndim(noise) == 0 else (len(x),)),
                           dtype=float)
        pick = np.full(len(x) if noise is not None else 0, -1, np.int64)
        _mls_multiscale(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(y, dtype=float),
                        np.ascontiguousarray(order, dtype=np.int64), px, py, pz, pw,
                        gr.cell_start, gr.x0, gr.y0, gr.cell, gr.nx, gr.ny,
                        np.ascontiguousarray(scales, dtype=float), self.cutoff, _RANK_RTOL, out,
                        rms, self.gamma, self._atol, pick)
        return out, (pick if noise is not None else None)

    def _cell_order(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The queries ``x, y`` (1-D) by the cell of the searches' grid they fall in (those
        outside it first): the order :func:`_mls_multiscale` shares neighbours in."""
        gr = self._grid
        with np.errstate(invalid="ignore"):
            ix = np.floor((x - gr.x0) / gr.cell)
            iy = np.floor((y - gr.y0) / gr.cell)
        inside = (ix >= 0) & (ix < gr.nx) & (iy >= 0) & (iy < gr.ny)
        key = np.where(inside, np.where(inside, ix, 0) * gr.ny + np.where(inside, iy, 0), -1)
        return np.argsort(key, kind="stable")

    def _ici_picks(self, x: np.ndarray, y: np.ndarray, noise, order: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
        """ICI choice of bandwidth index at ``(x, y)`` (-1 where no fit is well posed) with
        the noise RMS ``noise`` (a float or one per query, scan units), and the fits at every
        bandwidth it was made from (:meth:`_fits`' outputs: (4, len(x), M))."""
        fits, sel = self._fits(x, y, self.bandwidths[None, :], order=order, noise=noise)
        return sel, fits

    def _take_field(self, like: DenoisedSurface, picks: np.ndarray | None
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Take the ICI picks and the bandwidth field of ``like``, a surface over the same
        points with the same bandwidths and cutoff (the field depends on nothing else:
        not on the weights); return the picks and the bandwidth at the points. ``picks``,
        if given, must be ``like``'s."""
        if like.points is not self.points and not np.array_equal(like.points, self.points):
            raise ValueError("like: expected a surface over the same points")
        if picks is not None and picks is not like.scale_index \
                and not np.array_equal(picks, like.scale_index):
            raise ValueError("picks: expected None or the picks of `like`")
        if not np.array_equal(like.bandwidths, self.bandwidths) or like.cutoff != self.cutoff:
            raise ValueError("like: expected a surface with the same bandwidths and cutoff, "
                             f"got {like.bandwidths.tolist()} and {like.cutoff}")
        self._log_h = like._log_h
        return like.scale_index, like.bandwidth

    def bandwidth_at(self, x, y) -> np.ndarray:
        """The bandwidth field h(x, y), scan units (NaN far from the data)."""
        return self._bandwidth_at(np.asarray(x, float).ravel(), np.asarray(y, float).ravel())

    def _bandwidth_at(self, x: np.ndarray, y: np.ndarray, order: np.ndarray | None = None
                      ) -> np.ndarray:
        """:meth:`bandwidth_at` of 1-D ``x, y``, visited in ``order`` (see :meth:`_fits`)."""
        if self._log_h is None:
            return np.full(len(x), self.bandwidths[0])
        return np.exp(self._field(x, y, self._log_h, minimum=False, order=order))

    def _field(self, x, y, sorted_values, *, minimum: bool, radius: float | None = None,
               order: np.ndarray | None = None) -> np.ndarray:
        """Minimum or kernel mean of per-point values (in grid order) within ``radius``
        (default ``max(bandwidths)``) of ``(x, y)``, the queries visited in ``order`` (see
        :meth:`_fits`)."""
        gr = self._grid
        px, py = self._sorted[:2]
        if order is None:
            order = _visit_order(x, y)
        return _field_reduce(
            np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(y, dtype=float),
            np.ascontiguousarray(order, dtype=np.int64), px, py, sorted_values,
            gr.cell_start, gr.x0, gr.y0, gr.cell, gr.nx, gr.ny,
            float(self.bandwidths.max() if radius is None else radius), minimum)

    def _erosion(self, sorted_values: np.ndarray, radius: float) -> np.ndarray:
        """The minimum of the finite per-point values (in grid order) within ``radius`` of
        each data point, in grid order (NaN where none): :meth:`_field` at the points.

        The values are the picks' log-bandwidths, nearly all the largest: on a large cloud
        (:data:`_LARGE_CLOUD`) the few below it spread their value over their disc
        (:func:`_spread_min`; serial, exact: the same distances and test) where they are at
        most a quarter of the points; a point whose own value is NaN is reduced over its
        disc as :meth:`_field` does."""
        fin = np.isfinite(sorted_values)
        if not fin.any():
            return np.full(len(sorted_values), np.nan)
        top = sorted_values[fin].max()
        low = np.flatnonzero(fin & (sorted_values < top))
        if len(low) > len(sorted_values) // 4 or len(sorted_values) < _LARGE_CLOUD:
            return self._field(self._sorted[0], self._sorted[1], sorted_values, minimum=True,
                               radius=radius, order=np.arange(len(sorted_values)))
        gr = self._grid
        px, py = self._sorted[:2]
        out = np.where(fin, top, np.nan)
        _spread_min(px, py, sorted_values, low, gr.cell_start, gr.x0, gr.y0, gr.cell, gr.nx,
                    gr.ny, float(radius), out)
        lone = np.flatnonzero(~fin)                     # (their disc may hold none)
        if len(lone):
            out[lone] = self._field(px, py, sorted_values, minimum=True, radius=radius,
                                    order=lone)[lone]
        return out

    def _evaluate(self, x: np.ndarray, y: np.ndarray, *, h: np.ndarray | None = None,
                  fits: np.ndarray | None = None, order: np.ndarray | None = None):
        """Fit at query locations; returns (z, grad (m, 2), g0, bandwidth).

        ``h``: the bandwidth field at the queries, if known. ``fits``: :meth:`_fits`' outputs
        at the same queries at every bandwidth (same weights); where the field's bandwidth
        is one of them (the field's rounding aside, :data:`_SAME_BANDWIDTH`), that fit is
        taken instead of being made again. ``order``: the order to visit the queries in
        (see :meth:`_fits`)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if h is None:
            h = self._bandwidth_at(x, y, order)
        ok = np.isfinite(h)
        hq = np.where(ok, h, self.bandwidths[0])
        col = np.full(len(x), -1)
        if fits is not None:
            for m, hm in enumerate(self.bandwidths):
                col[(col < 0) & (np.abs(hq - hm) <= _SAME_BANDWIDTH * hm)] = m
        new = col < 0
        # the queries still to fit, in the visiting order if one is given
        if order is None:
            idx = np.flatnonzero(new)
            visit = idx[self._cell_order(x[idx], y[idx])]
        else:
            visit = order[new[order]]
        res = self._fits(x, y, hq[:, None], order=visit)[0][:, :, 0]
        if fits is not None:
            old = np.flatnonzero(~new)
            for k in range(4):
                res[k, old] = fits[k, old, col[old]]
        est, gx, gy, g0 = res
        z = np.where(ok, est, np.nan)
        grad = np.column_stack([gx, gy])
        grad[~ok | ~np.isfinite(z)] = np.nan
        lev = np.where(ok, g0, np.nan)
        return z, grad, lev, h

    def __call__(self, x, y) -> np.ndarray:
        """Smoothed height at ``(x, y)``.

        Parameters
        ----------
        x, y : array_like, broadcastable, scan units (height-field frame)

        Returns
        -------
        ndarray of the broadcast shape
            Heights, scan units; NaN where no bandwidth has a well-posed fit (no or too few
            data points within ``cutoff * max(bandwidths)``, i.e. outside the leaf).
        """
        xb, yb = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        z = self._evaluate(xb.ravel(), yb.ravel())[0]
        return z.reshape(xb.shape)

    def gradient(self, x, y) -> np.ndarray:
        """Slope ``(dz/dx, dz/dy)`` of the local quadratic at ``(x, y)``.

        This is the local-polynomial derivative estimate (the fit's linear coefficients at the
        chosen bandwidth), not the derivative of ``self(x, y)`` including the moving weights;
        the two agree to the fit's accuracy and the former is the statistically better one.

        Returns
        -------
        ndarray of shape ``broadcast(x, y).shape + (2,)``
            Dimensionless (z units per x unit); NaN outside the leaf.
        """
        xb, yb = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        g = self._evaluate(xb.ravel(), yb.ravel())[1]
        return g.reshape(xb.shape + (2,))

    # derived quantities --------------------------------------------------------------------
    @property
    def gradients(self) -> np.ndarray:
        """(n, 2) float: slopes at the data points (vertex gradients for CUB)."""
        return self._grad

    @cached_property
    def residuals(self) -> np.ndarray:
        """(n,) float: ``z - z_smooth``, scan units."""
        return self.points[:, 2] - self.z_smooth

    @cached_property
    def residual_rms(self) -> float:
        """RMS of the residuals of the inliers (not :attr:`outliers`), scan units."""
        r = self.residuals[~self.outliers]
        return float(np.sqrt(np.mean(r * r)))

    @property
    def outliers(self) -> np.ndarray:
        """(n,) bool: points rejected by the robust weighting (weight 0) or unsupported
        (``z_smooth`` NaN: too few neighbours for any bandwidth). Drop these before fitting."""
        return (self.weights <= 0) | ~np.isfinite(self.z_smooth)

    def __repr__(self) -> str:
        return (f"DenoisedSurface(n={len(self.points)}, method={self.method!r}, "
                f"sigma={self.sigma:.4g}, bandwidths={np.round(self.bandwidths, 4).tolist()}, "
                f"outliers={int(self.outliers.sum())})")


def denoise(points, *, method: str = "ici", sigma: float | None = None,
            scales=(1.25, 1.75, 2.5, 3.5, 5.0, 7.0), bandwidth: float | None = None,
            gamma: float = 2.5, cutoff: float = 2.0, robust: bool = True,
            n_iter: int = 2, tukey_c: float = 4.685, k: int = 12,
            local_noise: bool = True, creases: bool = True,
            noise: NoiseEstimate | None = None) -> DenoisedSurface:
    """Smooth a noisy height field with a robust, feature-preserving local quadratic fit.

    The surface at a location is the value of a local quadratic ``z = f(x, y)`` fitted by
    weighted least squares to the points around it, with a Gaussian kernel
    ``exp(-d^2 / 2h^2)`` shifted and truncated to vanish continuously at ``d = cutoff * h``,
    times a robust weight per point.

    **Bandwidth rule** (``method='ici'``, the default). The bandwidths are tied to the point
    spacing ``s = 1/sqrt(density)``: ``h_m = scales[m] * s``. At each data point the fit is
    made at all of them and the largest one whose estimate agrees with all smaller ones is
    picked: the confidence intervals ``est_m +- gamma * rms * ||l_m||`` (``l_m`` the fit's
    equivalent kernel, so ``rms * ||l_m||`` is the estimate's standard deviation for noise of
    RMS ``rms``) must intersect (LPA-ICI, Katkovnik 1999; Goldenshluger & Nemirovski 1997).
    On the smooth blade the large bandwidths agree and the noise is averaged over
    ~``4 (h/s)^2`` points; across a midrib groove or a fold the large bandwidths are biased
    by more than the noise, disagree, and the small ones are kept, so the feature survives.
    The picks are then made into a smooth bandwidth field (see :class:`DenoisedSurface`),
    so that the surface is smooth too. Noise-free input is reproduced up to the quadratic's
    fit error at ``scales[0] * s``. The smallest scale (1.25 s, ~20 points in the support)
    is the least that keeps a quadratic well posed at a one-sided margin; the largest
    (7 s, ~600 points) reduces the noise ~25x, enough that what remains of it is well below
    1 % of a leaf's z-range on today's scans (noise 1-6 % of it). ``gamma = 2.5`` lies in
    Katkovnik's range (1.5-3); ``rms`` is the noise RMS, tails included
    (:attr:`NoiseEstimate.rms`): the scans' noise is heavy-tailed, and intervals from the
    robust ``sigma`` alone would be too narrow, making false small picks that roughen the
    surface.

    **Local noise** (``local_noise=True``, with ``robust``). Where the first pass's residuals
    are well above the scan's typical (their median over 48 neighbours more than 1.5x the
    scan's median; :func:`_local_noise`), the noise there is taken to be that much larger
    and the intervals of the next passes widen by the same factor, so that a noisier patch
    of the scan (grazing incidence, a misregistered overlap) is smoothed as much as its noise
    needs. On the shared scans this takes the default LIN fit from 921 to 822 points summed
    over the eight (soybean_ando_3 195 -> 161) with the fit's RMS still within 1.06x the
    noise; the synthetic groove keeps its depth exactly (benchmarks/bench_noisy.py,
    tests/test_denoise.py).

    **Creases** (``creases=True``, the default, with ``robust``; the functions are in
    ``leafsurf.fitting._creases``). A local quadratic cannot follow a crease (a V-fold
    along a midrib) nor a valley narrower than its kernel: at its smallest bandwidth it
    still rounds them, and the Tukey weights reject a narrow valley's bottom as outliers.
    A crease and an outlier differ in their neighbours: an outlier stands alone, a noisier
    patch has residuals of both signs over an area, a rounded crease leaves residuals of
    one sign *along* it, and of the other on both sides. Two detectors find them:
    (1) large residuals lined up (``_line_features``: beyond 7 times the noise RMS without
    the creases' share, ``_crease_free_rms``; at least 8 of one sign and comparable size
    within 7 spacings, their spread across the line under 0.35 of that along it);
    (2) residuals averaged ALONG lines, for a crease too shallow for its residuals to show
    one by one (``_strip_features``; as the anisotropic supports of sharp-feature MLS,
    Fleishman, Cohen-Or & Silva 2005, average along a feature and not across it): through
    a point whose residual is beyond 1.5 local noise RMS, the mean residual (each clipped
    at 4) over a strip 1 spacing wide and 32 long, in the best of 16 directions, is 9
    standard errors from zero, the strip across it has under half that mean, and the two
    strips 1.25 spacings to either side have the other sign and at least half its points
    (a seam between offset scan passes has one sign on each side; a scan line's own offset
    is denser than the strips beside it); lined up with 3 other such points. A feature
    that is a second layer of the scan is none (``_layers``: a third of its points or more
    have another point within one spacing across (x, y) but more than 4 spacings above or
    below; stem points under a blade, a margin curled over it): its points are left out of
    the features and of the smoothings that follow. Where there are features, the noise
    RMS is measured again without them (a valley narrower than the estimate's
    neighbourhoods spoilt all those across it), the surface is smoothed
    again without their points, and what its residuals then show is added: new features,
    strips that score next to the features so far (without the side test), and the
    residuals beyond 3.5 times that noise RMS within 2.5 spacings of them (a line's ends
    and edges: the low threshold of a hysteresis; ``_next_to``), up to 8 rounds. The
    feature points keep the height of their best one-sided plane over 24 neighbours (the
    half-disc that the crease does not cross, as in ENO stencils and the piecewise fits of
    sharp-feature MLS) where its weighted mean square residual is within 2 robust noise
    variances, else their own (the seed rule's value, only there); the points within 2.5
    spacings of a feature take their best one-sided plane over 48 neighbours where it
    fits so and differs from the smooth value by more than the noise RMS (the smooth
    surface's kernels there still reach across the feature). Measured
    (tests/test_creases.py, surface against the truth, % of the z-range,
    ``creases=False`` -> default): clean V-fold 0.42 -> 0.001 RMS, 5.7 -> 0.07 max; 0.1 %
    noise 0.47 -> 0.040 RMS; 0.5 % noise 0.90 -> 0.40 x the noise RMS; clean valleys 2 and
    3 spacings wide 10.4 -> 0.04 and 9.7 -> 0.003 RMS (max 2.7 %, by the tip's margin, and
    0.17 %); at 3 % noise 2.4 -> 0.45 x and 1.5 -> 0.60 x the noise RMS.
    At 3 % noise a V-fold's rounding is not found, and the surface is the plain one (0.43 x
    the noise RMS). None of the eight shared scans has such a feature: their surfaces are
    unchanged, bit for bit (benchmarks/creases_shared.py). ``creases=False`` smooths over
    every feature.

    ``method='fixed'`` uses one bandwidth everywhere: ``bandwidth`` (scan units), default
    ``2 * s``.

    **Robustness.** The fit is iteratively reweighted ``n_iter`` times with Tukey's biweight of
    the leave-one-out residual ``(z_i - z_smooth_i) / (1 - leverage_i)`` in units of ``sigma``
    (constant ``tukey_c``); points beyond ``tukey_c * sigma`` get weight 0 and no longer pull
    the surface.

    Parameters
    ----------
    points : (n, 3) float
        Height-field frame (z = height over the leaf's plane), scan units.
    method : {'ici', 'fixed'}
        Locally adaptive or single bandwidth.
    sigma : float or None
        Robust noise standard deviation along z, scan units; default
        ``noise_estimate(points, k=k).sigma`` (quadric model). The ICI intervals use it
        times the estimate's ``rms / sigma`` (the weight of the noise's tails).
    scales : sequence of float
        Bandwidths of ``'ici'`` in units of the spacing, increasing, positive.
    bandwidth : float or None
        Bandwidth of ``'fixed'``, scan units.
    gamma : float
        ICI interval half-width, standard deviations.
    cutoff : float
        Kernel support radius in bandwidths (> 1).
    robust : bool
        Reweight against outliers.
    n_iter : int
        Number of reweighting passes (>= 0; ignored if not ``robust``).
    tukey_c : float
        Tukey constant, in units of ``sigma`` (4.685: 95 % efficiency on Gaussian noise).
    k : int
        Neighbourhood size of the noise and spacing estimates.
    local_noise : bool
        Widen the ICI intervals where the scan is locally noisier (see above).
    creases : bool
        Keep the line features the data resolves (default; see above;
        :attr:`DenoisedSurface.crease_points`).
    noise : NoiseEstimate or None
        ``noise_estimate(points, k=k)`` (any ``z_range``), if already made: its noise levels
        and neighbourhoods are taken instead of being found again (a fit makes it first; the
        neighbour search and the local fits are a tenth of the CPU time of ``denoise`` at
        10^6 points). ``sigma`` defaults to its.

    Returns
    -------
    DenoisedSurface

    Raises
    ------
    ValueError
        Bad shapes, non-finite values or parameters out of range (the message names them).

    Notes
    -----
    Cost: one pass over the neighbours within ``cutoff * max(h)`` per location, all
    bandwidths at once (twice: without and with the robust weights), then one at the chosen
    bandwidth per reweighting, in a parallel numba kernel over a uniform grid; ``n_iter + 1`` passes
    in total. Near the margin the neighbourhood is one-sided; the quadratic reproduces
    quadratic surfaces exactly there (no first-order bias, unlike kernel averaging), and the
    larger variance of the one-sided fit is part of the ICI interval.
    """
    pts = check_array(points, "points", (None, 3))
    method = check_choice(method, "method", DENOISE_METHODS)
    gamma = check_positive(gamma, "gamma")
    cutoff = check_positive(cutoff, "cutoff")
    if cutoff <= 1.0:
        raise ValueError(f"cutoff: expected a number > 1, got {cutoff!r}")
    tukey_c = check_positive(tukey_c, "tukey_c")
    if isinstance(n_iter, bool) or not isinstance(n_iter, (int, np.integer)) or n_iter < 0:
        raise ValueError(f"n_iter: expected an int >= 0, got {n_iter!r}")
    k = _check_k(k, len(pts), "quadric")
    if noise is None:
        order = _spatial_order(pts[:, :2])
        dist, idx = _knn(pts[order], k)
        est = _noise_from_knn(pts[order], dist, idx, "quadric")
        per_point = est.per_point                      # (in `order`)
        del dist
    else:
        est, order, idx = _given_noise(noise, pts, k)
        per_point = est.per_point[order]
    inverse = np.empty_like(order)
    inverse[order] = np.arange(len(order))
    crease_free = _crease_free_rms(per_point ** 2, idx)
    idx = order[idx[inverse]]                          # neighbourhoods in the input's indices
    s = est.spacing
    if sigma is None:
        sigma = est.sigma
    else:
        try:
            sigma = float(sigma)
        except (TypeError, ValueError):
            raise ValueError(f"sigma: expected a number >= 0, got {sigma!r}") from None
        if not np.isfinite(sigma) or sigma < 0:
            raise ValueError(f"sigma: expected a number >= 0, got {sigma!r}")
    if not s > 0:
        raise ValueError("points: (x, y) are degenerate (zero spacing)")
    if method == "ici":
        sc = np.asarray(scales, float)
        if sc.ndim != 1 or sc.size < 1 or not np.all(np.isfinite(sc)) or np.any(sc <= 0) \
                or np.any(np.diff(sc) <= 0):
            raise ValueError(f"scales: expected increasing positive numbers, got {scales!r}")
        h = sc * s
    else:
        h = np.array([2.0 * s if bandwidth is None else check_positive(bandwidth, "bandwidth")])
    # the floor is a fraction of the z-range; a perfectly flat leaf (z-range 0) gets one of
    # the (x, y) extent at rounding level instead, so that no scale is zero
    floor = _SIGMA_FLOOR_REL * max(est.z_range,
                                   tol.degenerate * float(np.ptp(pts[:, :2], axis=0).max()))
    sig = max(sigma, floor)
    # the variance of a linear smoother's estimate is (noise RMS)^2 ||l||^2 for any noise;
    # with heavy tails that RMS exceeds the robust sigma by the estimate's ratio of the two
    # (noise-free input: the "noise" the estimate sees is model bias, below the floor)
    tails = max(1.0, est.rms / max(est.sigma, floor))
    w = np.ones(len(pts))
    kw = dict(bandwidths=h, sigma=sig, spacing=s, gamma=gamma, cutoff=cutoff, method=method,
              noise_rms=sig * tails)
    surf = DenoisedSurface(pts, weights=w, **kw)
    kw["support"] = surf._support        # (every later surface: the same points and grid)
    for i in range(n_iter if robust else 0):
        w = _robust_weights(pts[:, 2] - surf.z_smooth, surf.leverage, idx, sig, tukey_c)
        if i == 0 and method == "ici" and local_noise:
            kw["point_noise"] = _local_noise(pts, pts[:, 2] - surf.z_smooth, sig) * sig * tails
        # the bandwidths are picked again once, with the outliers down-weighted (and the
        # local noise); the last pass keeps those picks (the multiscale fits are most of
        # the cost)
        surf = DenoisedSurface(pts, weights=w, **kw, like=surf if i > 0 else None,
                               picks=None if i == 0 else surf.scale_index)
    if creases and robust:
        surf = _keep_line_features(pts, surf, w, kw, max(sig, crease_free),
                                   (est.per_point ** 2)[inverse], idx, sig)
    return surf


def _given_noise(noise, pts: np.ndarray, k: int
                 ) -> tuple[NoiseEstimate, np.ndarray, np.ndarray]:
    """:func:`denoise`'s ``noise``, checked against its points and ``k``, with its z-range
    that of the points (as :func:`denoise` measures it), and the spatial order and the
    neighbourhoods (in that order) it was made with."""
    if not isinstance(noise, NoiseEstimate) or noise._order is None:
        raise ValueError("noise: expected the NoiseEstimate of noise_estimate(points), got "
                         f"{type(noise).__name__}")
    if noise.k != k or noise.model != "quadric" or len(noise.per_point) != len(pts):
        raise ValueError(f"noise: expected the quadric estimate of these {len(pts)} points "
                         f"with k = {k}, got {noise.model!r} of {len(noise.per_point)} points "
                         f"with k = {noise.k}")
    z_range = float(np.ptp(pts[:, 2]))
    est = dataclasses.replace(noise, z_range=z_range)
    return est, noise._order, noise._knn


def _local_noise(pts: np.ndarray, resid: np.ndarray, sigma: float) -> np.ndarray:
    """How much noisier than the scan's typical the residuals are around each point: the
    median absolute residual over the point's ``_LOCAL_K`` nearest neighbours over the scan's
    median absolute residual (at least ``0.6745 * sigma``, the value for Gaussian noise of
    that sigma), where that exceeds ``_LOCAL_RATIO``; else 1. (n,) float, >= 1.

    Scanner noise is not the same everywhere: it grows at grazing incidence and where two
    views overlap misregistered (soybean_ando_3 has patches of 2-4 mm scatter; the scan's
    robust noise sigma is 0.84 mm). With one noise level for the whole scan the ICI intervals are
    too narrow in such patches, the small bandwidths are picked there and the surface follows
    the scatter. The residuals are those of the first, feature-preserving pass, so a groove
    or a margin the first pass followed does not count as noise."""
    a = np.abs(resid)
    local = _knn_median(pts[:, :2], a, min(_LOCAL_K, len(pts)))
    ref = max(float(np.nanmedian(a)), 0.6745 * sigma)
    ratio = np.where(np.isfinite(local), local / ref, 1.0)
    return np.where(ratio > _LOCAL_RATIO, ratio, 1.0)


def _knn_median(xy: np.ndarray, val: np.ndarray, k: int) -> np.ndarray:
    """For each point of ``xy`` (n, 2), the median of the finite ``val`` (n,) over its ``k``
    nearest points in (x, y), itself included (``np.nanmedian`` of ``val[nb]``, ``nb`` the
    rows of ``cKDTree(xy).query(xy, k)``; which of several points at exactly the k-th
    distance is taken may differ); NaN where none is finite. (n,) float.

    A grid and a numba kernel: each point's neighbours are the k closest of the
    ``_KNN_RINGS`` rings of cells around its own, which cover 1.2 times the k-th neighbour's
    typical distance (from the density over the occupied cells); one more ring where those
    hold fewer than k within the distance they cover."""
    n = len(xy)
    if n == 0:
        return np.empty(0)
    rk = float(np.sqrt(k / (np.pi * _occupied_density(xy))))
    gr = _build_grid(xy, 1.2 * rk, subdiv=_KNN_RINGS)
    o = gr.order
    out = np.empty(n)
    out[o] = _knn_median_kernel(np.ascontiguousarray(xy[o, 0]), np.ascontiguousarray(xy[o, 1]),
                                np.ascontiguousarray(val[o]), gr.cell_start, gr.x0, gr.y0,
                                gr.cell, gr.nx, gr.ny, k, _KNN_RINGS)
    return out


def _occupied_density(xy: np.ndarray, per_cell: float = 16.0) -> float:
    """Points per unit area of (x, y) over the cells (of ~``per_cell`` points on average over
    the bounding box) that hold any: the leaf's density, not the box's. > 0."""
    from ..scans._knn import grid_cells

    ij, cell = grid_cells(xy, per_cell)
    # (a count of the distinct cells: np.unique sorted all the keys, 0.3 s at 10^6 points)
    occupied = np.count_nonzero(np.bincount(ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]))
    return len(xy) / (occupied * cell * cell)


def _robust_weights(resid: np.ndarray, leverage: np.ndarray, idx: np.ndarray, sigma: float,
                    c: float) -> np.ndarray:
    """Tukey weights of the leave-one-out residuals, standardized by a *local* robust scale.

    The scale at point ``i`` is ``max(sigma, 1.4826 * median_j |e_j|)`` over its neighbours
    ``j`` (``idx[i]``, the point included): an isolated outlier stands out from its
    neighbours, whereas a patch where the fit is biased (a feature sharper than the
    bandwidth, nearly noise-free data) raises its own scale and is not rejected wholesale.

    Parameters
    ----------
    resid : (n,) float
        ``z - z_smooth``, scan units (NaN where the fit failed).
    leverage : (n,) float
        Self-influence of each point on its own fit.
    idx : (n, k) int
        Neighbourhoods.
    sigma : float
        Global noise level, scan units (> 0).
    c : float
        Tukey constant in units of the scale.

    Returns
    -------
    (n,) float
        Weights in [0, 1]; 0 where the fit failed (unsupported points).
    """
    lev = np.where(np.isfinite(leverage), leverage, 0.0)
    e = resid / np.clip(1.0 - lev, 0.05, None)
    ok = np.isfinite(e)
    ae = np.where(ok, np.abs(e), np.nan)
    # np.nanmedian(ae[idx], axis=1), NaN for all-NaN rows (isolated points)
    if len(idx) >= _LARGE_CLOUD:                       # the same values, 2x at 10^6 points
        local = 1.4826 * _neighbour_medians(ae, np.ascontiguousarray(idx, dtype=np.int64))
    elif ok.all():                                     # (np.median: 4x faster than nanmedian)
        local = 1.4826 * np.median(ae[idx], axis=1)
    else:
        vals = ae[idx]
        some = np.isfinite(vals).any(axis=1)           # (nanmedian warns on the others)
        local = np.full(len(vals), np.nan)
        local[some] = 1.4826 * np.nanmedian(vals[some], axis=1)
    scale = np.fmax(sigma, local)
    w = _tukey(np.where(ok, e, np.inf) / scale, c)
    return np.where(ok, w, 0.0)
