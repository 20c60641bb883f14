"""Line features of a denoised height field: creases and narrow valleys that a local
quadratic rounds, found among its residuals and kept (:func:`leafsurf.fitting.denoise.denoise`,
**Creases**).

Frame: the height-field frame of :mod:`leafsurf.fitting.denoise` ((x, y) in the leaf's
plane, z the height over it, scan units).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree


def _keep_line_features(pts: np.ndarray, surf, w: np.ndarray, kw: dict, scale: float):
    """``surf`` (a :class:`~leafsurf.fitting.denoise.DenoisedSurface`) with the line
    features it smoothed away put back (see :func:`~leafsurf.fitting.denoise.denoise`,
    **Creases**): a new surface of its type made with ``kw``; ``surf`` itself where there
    are none. ``w`` are the robust weights of its last pass, ``kw`` its other arguments, ``scale`` the noise RMS the features'
    residuals are measured in (:func:`_crease_free_rms`), scan units."""
    sig, s = scale, surf.spacing
    feat = _line_features(pts, surf.residuals, sig, s)
    if not feat.any():
        return surf
    # the smooth surface without the feature's points (they pulled it over a kernel's
    # width); its residuals show the rest of the feature, and so on: new lined-up runs,
    # and large residuals next to the feature found so far (its ends and its edges, where
    # the support of a line is one-sided)
    for _ in range(_LINE_ROUNDS):
        again = type(surf)(pts, weights=np.where(feat, 0.0, w), **kw)
        resid = pts[:, 2] - again.z_smooth
        more = (_line_features(pts, resid, sig, s) | _next_to(pts, feat, resid, sig, s)) & ~feat
        if not more.any():
            break
        feat |= more
    again._set_feature_heights(feat, _feature_heights(pts, np.flatnonzero(feat), surf.sigma))
    return again


#: the mean over the points of the least per-point noise variance of the 12-neighbour
#: quadric fits that contain a point (:func:`_crease_free_rms`), for Gaussian noise of unit
#: variance: 0.450-0.460 measured on scattered leaves of 3000-20000 points, noise 0.05-1
#: (synthetic_leaf('ovate', 'cupped'); measured on the branch ``crease``)
_MIN_S2_GAUSS = 0.453


def _crease_free_rms(s2: np.ndarray, idx: np.ndarray) -> float:
    """The noise RMS (tails included) from each point's best-fitting neighbourhood, scan
    units: for point ``i`` the least per-point variance ``s2_j`` (:func:`~leafsurf.fitting.denoise.noise_estimate`)
    over the neighbourhoods ``idx[j]`` that contain it, averaged over the points and
    divided by ``_MIN_S2_GAUSS``.

    A crease raises the residuals of every neighbourhood that straddles it, but a point
    near it also belongs to a neighbourhood on its own side that fits; an outlier spoils
    every neighbourhood it is in. So this counts heavy tails as noise and resolved creases
    not (the V-fold of :func:`leafsurf.scans.synthetic.creased_leaf` with 0.1 % noise:
    :attr:`leafsurf.fitting.denoise.NoiseEstimate.rms` 4.0x the true noise, this 1.4x; sugarbeet_ando_3, whose noise
    is heavy-tailed: 2.2x and 2.3x its robust sigma)."""
    val = np.where(np.isfinite(s2), s2, np.inf)
    best = np.full(len(s2), np.inf)
    np.minimum.at(best, idx.ravel(), np.repeat(val, idx.shape[1]))
    ok = np.isfinite(best)
    return float(np.sqrt(np.mean(best[ok]) / _MIN_S2_GAUSS)) if ok.any() else 0.0


# --------------------------------------------------------------------------- creases
#: line features (:func:`_line_features`): a residual counts as large beyond
#: ``_LINE_T * sigma``; its same-sign neighbours within ``_LINE_R`` spacings of at least
#: ``_LINE_REL`` of its size must number ``_LINE_N`` and lie along a line (across / along
#: spread below ``_LINE_RATIO``, along spread above a quarter of the radius); the feature
#: is then every large residual connected to such a one by steps of ``_LINE_STEP``
#: spacings.
#: Chosen on the synthetic creased leaves and the eight shared scans (see :func:`~leafsurf.fitting.denoise.denoise`;
#: over 5 spacings instead of 7 the fold of the clean V-fold's tapering tip, where fewer
#: residuals are large, went undetected in its plane frame: 5.5 % of the z-range off there).
_LINE_T = 7.0
_LINE_R = 7.0
_LINE_REL = 0.3
_LINE_N = 8
_LINE_STEP = 2.5
#: the residual, in the same units, beyond which a point next to a feature joins it
#: (:func:`_next_to`; the low threshold of a hysteresis)
_NEXT_T = 3.5
#: rounds of smoothing without the features found so far and looking for more (the clean
#: V-fold of :func:`leafsurf.scans.synthetic.creased_leaf` still adds a few points in the
#: 8th, 1-2 of its 6000)
_LINE_ROUNDS = 8
_LINE_RATIO = 0.35
#: a one-sided plane replaces a feature point's height where its mean square residual is
#: within this many noise variances (else the point keeps its own height)
_FEATURE_FIT = 4.0


def _line_features(pts: np.ndarray, resid: np.ndarray, sigma: float,
                   spacing: float) -> np.ndarray:
    """The points whose residuals from a smooth surface are large, of one sign and lined
    up with their neighbours' -- a crease or a narrow valley the surface rounded, not an
    outlier (alone), nor a noisier patch (residuals of both signs, over an area). (n,) bool.

    Parameters
    ----------
    pts : (n, 3) float
        Height-field frame, scan units.
    resid : (n,) float
        ``z - z_smooth``, scan units (NaN where the surface has none).
    sigma : float
        Robust noise level, scan units (> 0).
    spacing : float
        Point spacing, scan units.
    """
    n = len(pts)
    out = np.zeros(n, bool)
    r = np.where(np.isfinite(resid), resid, 0.0)
    big = np.abs(r) > _LINE_T * sigma
    cand = np.flatnonzero(big)
    if len(cand) < _LINE_N:
        return out
    tree = cKDTree(pts[cand, :2])                     # the large residuals only
    sgn = np.sign(r)
    for i, nb in zip(cand, tree.query_ball_point(pts[cand, :2], _LINE_R * spacing,
                                                 workers=-1)):
        j = cand[np.asarray(nb, np.int64)]
        j = j[(sgn[j] == sgn[i]) & (np.abs(r[j]) >= _LINE_REL * abs(r[i]))]
        if len(j) < _LINE_N:
            continue
        xy = pts[j, :2] - pts[j, :2].mean(axis=0)
        lo, hi = np.linalg.eigvalsh(xy.T @ xy / len(j))
        if hi > 0 and lo < _LINE_RATIO ** 2 * hi and hi > (0.25 * _LINE_R * spacing) ** 2:
            out[i] = True
    if not out.any():
        return out
    # the whole of each feature: the connected sets of large residuals within _LINE_STEP
    # spacings of each other that contain a lined-up one (of either sign: a rounded crease
    # leaves residuals of one sign along it and of the other beside it)
    pairs = tree.query_pairs(_LINE_STEP * spacing, output_type="ndarray")
    m = len(cand)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    _, label = connected_components(graph, directed=False)
    out[cand] = np.isin(label, np.unique(label[out[cand]]))
    return out


def _next_to(pts: np.ndarray, feat: np.ndarray, resid: np.ndarray, sigma: float,
             spacing: float) -> np.ndarray:
    """The points with large residuals (beyond ``_NEXT_T * sigma``) within ``_LINE_STEP``
    spacings of a feature point ``feat``: a line feature's continuation, which needs no
    support of its own (hysteresis, as in edge tracking). (n,) bool."""
    r = np.where(np.isfinite(resid), resid, 0.0)
    big = np.flatnonzero((np.abs(r) > _NEXT_T * sigma) & ~feat)
    out = np.zeros(len(pts), bool)
    if len(big) == 0 or not feat.any():
        return out
    d, _ = cKDTree(pts[feat, :2]).query(pts[big, :2], k=1, workers=-1)
    out[big[d <= _LINE_STEP * spacing]] = True
    return out


def _feature_heights(pts: np.ndarray, idx: np.ndarray, sigma: float) -> np.ndarray:
    """Heights at the line-feature points ``idx``: the best one-sided plane's
    (:func:`_one_sided` over ``_CREASE_K`` neighbours) where it fits its half-disc within
    ``_FEATURE_FIT`` noise variances -- a point beside a V-fold's crease --, else the
    point's own height (the bottom of a valley narrower than any kernel). (m,) float."""
    k = min(_CREASE_K, len(pts))
    _, nb = cKDTree(pts[:, :2]).query(pts[idx, :2], k=k, workers=-1)
    z = pts[idx, 2].copy()
    for start in range(0, len(idx), _CREASE_CHUNK):
        sl = slice(start, start + _CREASE_CHUNK)
        one, score = _one_sided(pts, nb[sl], idx[sl])
        ok = score <= _FEATURE_FIT * sigma ** 2
        z[sl] = np.where(ok, one, z[sl])
    return z


#: neighbours of the one-sided plane fits of :func:`_feature_heights`
_CREASE_K = 24
#: directions of the one-sided stencils
_CREASE_DIRS = 8
#: points per batch of one-sided fits
_CREASE_CHUNK = 20_000


def _one_sided(pts: np.ndarray, nb: np.ndarray,
               idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The best one-sided plane fit at points ``idx`` over their neighbours ``nb`` (m, k):
    (height at each point, scan units; the plane's weighted mean square residual over its
    half-disc, scan units squared)."""
    q = pts[nb]                                        # (m, k, 3)
    d = q[:, :, :2] - pts[idx, None, :2]
    zz = q[:, :, 2]
    A = np.concatenate([np.ones(d.shape[:2] + (1,)), d], axis=2)     # (m, k, 3)
    dist2 = np.sum(d ** 2, axis=2)
    h2 = np.median(dist2[:, -1]) + 1e-300
    g = np.exp(-dist2 / h2)
    # one-sided stencils (as ENO schemes choose them): the half-discs through the point in
    # _CREASE_DIRS directions; the one a crease does not cross fits a plane best
    ang = np.linspace(0.0, 2.0 * np.pi, _CREASE_DIRS, endpoint=False)
    dirs = np.column_stack([np.cos(ang), np.sin(ang)])
    side = np.einsum("mkj,dj->mdk", d, dirs) >= -1e-12 * np.sqrt(h2)  # (m, D, k)
    w = side * g[:, None, :]
    AtW = A[:, None, :, :] * w[..., None]                            # (m, D, k, 3)
    M = np.einsum("mdki,mkj->mdij", AtW, A) + 1e-9 * h2 * np.eye(3)
    b = np.einsum("mdki,mk->mdi", AtW, zz)
    c = np.linalg.solve(M, b[..., None])[..., 0]                      # (m, D, 3)
    res = zz[:, None, :] - np.einsum("mki,mdi->mdk", A, c)
    wsum = np.maximum(w.sum(axis=2), 1e-300)
    ok = side.sum(axis=2) >= 6
    score = np.where(ok, np.sum(w * res ** 2, axis=2) / wsum, np.inf)
    best = np.argmin(score, axis=1)
    rows = np.arange(len(idx))
    return c[rows, best, 0], score[rows, best]
