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

from ._crease_kernels import strip_scores
from ._mls_kernels import _build_grid


def _keep_line_features(pts: np.ndarray, surf, w: np.ndarray, kw: dict, scale: float,
                        s2: np.ndarray | None = None, idx: np.ndarray | None = None,
                        floor: float = 0.0):
    """``surf`` (a :class:`~leafsurf.fitting.denoise.DenoisedSurface`) with the line
    features it smoothed away put back (see :func:`~leafsurf.fitting.denoise.denoise`,
    **Creases**): a new surface of its type made with ``kw``; ``surf`` itself where there
    are none.

    ``w`` are the robust weights of its last pass, ``kw`` its other arguments, ``scale``
    the noise RMS the features' residuals are first measured in (:func:`_crease_free_rms`),
    scan units. With the per-point variances ``s2`` and neighbourhoods ``idx`` of that
    estimate (input indices), once features are found the scale is measured again without
    them (a valley narrower than the estimate's neighbourhoods spoils every one that
    straddles it, and so the first scale), never below ``floor`` nor above ``scale``."""
    sig, s = scale, surf.spacing
    pn = kw.get("point_noise")
    local = 1.0 if pn is None else pn / kw["noise_rms"]     # the local noise's factor, >= 1

    def found(resid, sig, near=None, only=None):
        return (_line_features(pts, resid, sig, s)
                | _strip_features(pts, resid, sig * local, s, near, only))

    feat = found(surf.residuals, sig)
    if not feat.any():
        return surf
    # second layers of the scan found as features (:func:`_layers`) are left out of the
    # smooth surfaces below and of the features, whatever joins them later
    xy_tree = cKDTree(pts[:, :2])
    layer = _layers(pts, feat, s, xy_tree)
    feat &= ~layer
    # the smooth surface without the feature's points (they pulled it over a kernel's
    # width); its residuals show the rest of the feature, and so on: new lined-up runs,
    # and large residuals next to the feature found so far (its ends and its edges, where
    # the support of a line is one-sided)
    for _ in range(_LINE_ROUNDS):
        if s2 is not None:
            sig = max(floor, min(sig, _crease_free_rms(s2, idx, exclude=feat | layer)))
        again = type(surf)(pts, weights=np.where(feat | layer, 0.0, w), **kw)
        resid = pts[:, 2] - again.z_smooth
        if feat.any():
            near = _within(pts, feat, _LINE_STEP * s)
            more = (found(resid, sig, near, _within(pts, feat, _STRIP_L * s) & ~feat)
                    | _next_to(pts, feat, resid, sig, s))
        else:                   # (all that was found is a layer: look again without it)
            more = found(resid, sig)
        more &= ~(feat | layer)
        if not more.any():
            break
        layer |= _layers(pts, feat | more, s, xy_tree)
        feat = (feat | more) & ~layer
    if not feat.any():
        return surf
    # the points beside the features: their smooth heights' kernels still reach across;
    # their one-sided planes replace them only where the two differ by more than the noise
    zone = _within(pts, feat, _ZONE * s) & ~feat & np.isfinite(again.z_smooth)
    heights = np.empty(len(pts))
    heights[feat] = _feature_heights(pts, np.flatnonzero(feat), sig, xy_tree)
    smooth = again.z_smooth[zone]
    one = _feature_heights(pts, np.flatnonzero(zone), sig, xy_tree, smooth, _ZONE_K)
    beside = np.zeros(len(pts), bool)
    beside[np.flatnonzero(zone)[np.abs(one - smooth) > _ZONE_DIFF * sig]] = True
    heights[beside] = one[beside[zone]]
    kept = feat | beside
    again._set_feature_heights(kept, heights[kept])
    return again


#: the mean over the points of the least per-point noise variance of the 12-neighbour
#: quadric fits that contain a point (:func:`_crease_free_rms`), for Gaussian noise of unit
#: variance: 0.450-0.460 measured on scattered leaves of 3000-20000 points, noise 0.05-1
#: (synthetic_leaf('ovate', 'cupped'); measured on the branch ``crease``)
_MIN_S2_GAUSS = 0.453


def _crease_free_rms(s2: np.ndarray, idx: np.ndarray,
                     exclude: np.ndarray | None = None) -> float:
    """The noise RMS (tails included) from each point's best-fitting neighbourhood, scan
    units: for point ``i`` the least per-point variance ``s2_j``
    (:func:`~leafsurf.fitting.denoise.noise_estimate`) over the neighbourhoods ``idx[j]``
    that contain it, averaged over the points (but those ``exclude``, (n,) bool, if
    given) and divided by ``_MIN_S2_GAUSS``.

    A crease raises the residuals of every neighbourhood that straddles it, but a point
    near it also belongs to a neighbourhood on its own side that fits; an outlier spoils
    every neighbourhood it is in. So this counts heavy tails as noise and resolved creases
    not (the V-fold of :func:`leafsurf.scans.synthetic.creased_leaf` with 0.1 % noise:
    :attr:`~leafsurf.fitting.denoise.NoiseEstimate.rms` 4.0x the true noise, this 1.4x;
    sugarbeet_ando_3, whose noise is heavy-tailed: 2.2x and 2.3x its robust sigma)."""
    val = np.where(np.isfinite(s2), s2, np.inf)
    best = np.full(len(s2), np.inf)
    np.minimum.at(best, idx.ravel(), np.repeat(val, idx.shape[1]))
    ok = np.isfinite(best) if exclude is None else np.isfinite(best) & ~exclude
    return float(np.sqrt(np.mean(best[ok]) / _MIN_S2_GAUSS)) if ok.any() else 0.0


# --------------------------------------------------------------------------- creases
#: line features (:func:`_line_features`): a residual counts as large beyond
#: ``_LINE_T * sigma``; its same-sign neighbours within ``_LINE_R`` spacings of at least
#: ``_LINE_REL`` of its size must number ``_LINE_N`` and lie along a line (across / along
#: spread below ``_LINE_RATIO``, along spread above a quarter of the radius); the feature
#: is then every large residual connected to such a one by steps of ``_LINE_STEP``
#: spacings.
#: Chosen on the synthetic creased leaves and the eight shared scans (see
#: :func:`~leafsurf.fitting.denoise.denoise`; over 5 spacings instead of 7 the fold of the
#: clean V-fold's tapering tip, where fewer residuals are large, went undetected in its
#: plane frame: 5.5 % of the z-range off there).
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
#: within this many noise variances (else the point keeps its own height). An unbiased
#: plane's is about one; with 4 (before), at 3 % noise the flat's plane passed on a
#: valley's upper walls: valley3's default LIN 1 % fit 0.73 x the noise RMS off the truth,
#: 0.61 x with 2 (1.5: 0.58 x at the surface, 2: 0.60 x; measured on the branch crease5)
_FEATURE_FIT = 2.0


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
    out[cand] = _lined_up(pts[cand, :2], np.sign(r[cand]), np.abs(r[cand]), spacing)
    if not out.any():
        return out
    # the whole of each feature: the connected sets of large residuals within _LINE_STEP
    # spacings of each other that contain a lined-up one (of either sign: a rounded crease
    # leaves residuals of one sign along it and of the other beside it)
    _, label = _components(pts[cand, :2], _LINE_STEP * spacing)
    out[cand] = np.isin(label, np.unique(label[out[cand]]))
    return out


#: residuals averaged along lines (:func:`_strip_features`): strips ``_STRIP_W`` spacings
#: either side of a line through a point, ``_STRIP_L`` spacings either way along it, in
#: ``_STRIP_DIRS`` directions over a half turn; flanking strips ``_STRIP_F`` spacings to
#: either side; a residual counts ``_STRIP_CLIP`` local noise RMS at most (an outlier
#: moves a strip's mean by that over its count); points with residuals beyond
#: ``_STRIP_CAND`` noise RMS are tried; a line is a strip mean ``_STRIP_Z`` standard
#: errors from zero. Chosen on the synthetic creased leaves, the eight shared scans and the
#: real maize leaves (measured on the branch crease5, in the frames their default fits
#: use: the V-fold's crease at 0.5 % noise scores 10.2 at the median, 70 % of it 9 or
#: more; the largest score that passes the shape tests is 4.0 on the shared scans (with
#: the global noise RMS instead of the local one: 9.6 and 9.7 on soybean_ando_2 and _3, at
#: seams between scan passes), 8.3 and 7.9 on maize leaf1 and leaf2 (along single scan
#: lines; strips 12 spacings either way at 7 found 27 feature points on leaf1))
_STRIP_L = 16.0
_STRIP_W = 0.5
_STRIP_F = 1.25
_STRIP_DIRS = 16
_STRIP_CLIP = 4.0
_STRIP_CAND = 1.5
_STRIP_Z = 9.0
#: strip hits lined up with a point's (itself included) that make it a line
_STRIP_N = 4


def _strip_scores(xy: np.ndarray, rs: np.ndarray, cand: np.ndarray, spacing: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Strip means of the clipped, noise-scaled residuals ``rs`` (n,) about the candidate
    points ``cand`` (m,), in the direction where the centre strip's mean has the point's
    sign and the largest score. Returns (score = mean x sqrt(count), signed, (m,); the
    perpendicular strip's mean over the centre's, (m,); the two flanking strips' means
    times the centre's sign, (m, 2); the counts of the centre and of the emptier flank,
    (m, 2)). ``xy`` scan units.

    The strips of a point are over its ``k`` nearest points within ``_STRIP_L`` spacings
    (a uniform cloud has pi L^2 points within L spacings; denser patches' strips are cut
    short, which only lowers their scores), summed in a numba kernel
    (:func:`leafsurf.fitting._crease_kernels.strip_scores`)."""
    ang = np.linspace(0.0, np.pi, _STRIP_DIRS, endpoint=False)
    v = np.column_stack([-np.sin(ang), np.cos(ang)])          # the strips' normals
    half = _STRIP_L * spacing
    k = int(min(len(xy), np.ceil(1.5 * np.pi * _STRIP_L ** 2)))
    grid = _build_grid(xy, half)
    o = grid.order
    out = strip_scores(xy[cand, 0], xy[cand, 1], np.sign(rs[cand]), xy[o, 0], xy[o, 1],
                       rs[o], grid.cell_start, grid.x0, grid.y0, grid.cell, grid.nx,
                       grid.ny, half, k, v[:, 0].copy(), v[:, 1].copy(),
                       _STRIP_W * spacing, _STRIP_F * spacing)
    centre = out[:, 2]
    perp = np.where(centre != 0, out[:, 1] / np.where(centre != 0, centre, 1.0), 1.0)
    flanks = np.sign(centre)[:, None] * out[:, 3:5]
    return out[:, 0], perp, flanks, out[:, 5:7]


def _strip_features(pts: np.ndarray, resid: np.ndarray, noise: np.ndarray,
                    spacing: float, near: np.ndarray | None = None,
                    only: np.ndarray | None = None) -> np.ndarray:
    """The points of a line feature too shallow for its points' residuals to show it one
    by one (:func:`_line_features`), found by averaging the residuals ALONG lines: at a
    point whose residual is beyond ``_STRIP_CAND`` noise RMS, the mean residual over a
    strip a spacing wide through it, in the direction where that is largest, is
    ``_STRIP_Z`` standard errors from zero (a crease rounded by the smoother: its
    residuals have one sign all along it), the strip across it has less than half that
    mean (a line, not a patch), both strips beside it have the other sign (the
    smoother's rounding passes between: a seam between two offset scan passes has one
    sign on each side, a stripe of noisier points the same) and at least half its points
    (a scan line, denser than the space between lines, is offset as a whole by the
    scanner); and such points are lined up with others (:func:`_lined_up`). As the
    anisotropic supports of sharp-feature MLS (Fleishman, Cohen-Or & Silva 2005) average
    along a feature, not across it. Where ``near`` (n,) bool is given (the points next to
    the features found so far), the strips there need not pass the side tests nor line up
    (the continuation of a feature, as :func:`_next_to`); ``only`` (n,) bool restricts
    the points tried. (n,) bool.

    Parameters
    ----------
    pts : (n, 3) float
        Height-field frame, scan units.
    resid : (n,) float
        ``z - z_smooth``, scan units (NaN where the surface has none).
    noise : (n,) float
        Each point's noise RMS (the local noise where it is larger), scan units (> 0).
    spacing : float
        Point spacing, scan units.
    """
    out = np.zeros(len(pts), bool)
    r = np.where(np.isfinite(resid), resid, 0.0)
    rs = np.clip(r / noise, -_STRIP_CLIP, _STRIP_CLIP)
    cand = np.flatnonzero(np.abs(rs) > _STRIP_CAND)
    if len(cand) < _LINE_N:
        return out
    if only is not None:
        cand = cand[only[cand]]
    if len(cand) == 0:
        return out
    score, perp, flanks, count = _strip_scores(pts[:, :2], rs, cand, spacing)
    line = ((np.abs(score) >= _STRIP_Z) & np.all(count >= _LINE_N, axis=1)
            & (count[:, 1] >= 0.5 * count[:, 0]) & (np.abs(perp) < 0.5))
    hit = line & np.all(flanks < 0.0, axis=1)
    found = cand[hit]
    if len(found) >= _LINE_N:
        out[found[_lined_up(pts[found, :2], np.sign(score[hit]), np.abs(score[hit]),
                            spacing, _STRIP_N)]] = True
    if near is not None:
        out[cand[line & near[cand]]] = True
    return out


def _lined_up(xy: np.ndarray, sign: np.ndarray, size: np.ndarray, spacing: float,
              least: int = _LINE_N) -> np.ndarray:
    """Which of the points ``xy`` (m, 2) have at least ``_LINE_N`` of the same ``sign``
    and a ``size`` of at least ``_LINE_REL`` of theirs within ``_LINE_R`` spacings, lying
    along a line (spread across under ``_LINE_RATIO`` of that along, along over a quarter
    of the radius). (m,) bool."""
    out = np.zeros(len(xy), bool)
    tree = cKDTree(xy)
    for i, nb in enumerate(tree.query_ball_point(xy, _LINE_R * spacing, workers=-1)):
        j = np.asarray(nb, np.int64)
        j = j[(sign[j] == sign[i]) & (size[j] >= _LINE_REL * size[i])]
        if len(j) < least:
            continue
        d = xy[j] - xy[j].mean(axis=0)
        lo, hi = np.linalg.eigvalsh(d.T @ d / len(j))
        if hi > 0 and lo < _LINE_RATIO ** 2 * hi and hi > (0.25 * _LINE_R * spacing) ** 2:
            out[i] = True
    return out


#: a line feature is a second layer of the scan, not a crease of the surface
#: (:func:`_layers`), where at least ``_LAYER_SHARE`` of its points have another
#: point within one spacing in (x, y) but more than ``_LAYER_GAP`` spacings above or below
#: (a wall steeper than 76 degrees). Measured in the denoiser's frame and spacing: no point
#: of the synthetic creased leaves (V-fold, valleys 1-3 spacings wide, noise 0-3 %) has such
#: a neighbour; the line features of the real scans that have any -- a tomato cotyledon's
#: stem points under its base (0305 A and 0306 A: 77 % and 66 % of their 123 and 97
#: points) and maize leaf2's margin curled over its base (81 % of 166) -- are one such
#: component each. Kept as a crease, the layer became a cliff that the greedy traced with
#: hundreds of points: 461 CUB points on tomato 0305 A at 1 %, 76 without.
_LAYER_GAP = 4.0
_LAYER_SHARE = 1.0 / 3.0


def _layers(pts: np.ndarray, feat: np.ndarray, spacing: float, xy_tree: cKDTree
            ) -> np.ndarray:
    """The points of ``feat`` (n,) bool in components (points connected by steps of
    ``_LINE_STEP`` spacings in (x, y)) that are second layers of the scan, not line
    features of its surface: a curled-over margin, stem points under the blade
    (:data:`_LAYER_GAP`, :data:`_LAYER_SHARE`). (n,) bool. ``pts`` in the height-field
    frame, ``spacing`` in scan units, ``xy_tree`` the tree of ``pts[:, :2]``."""
    out = np.zeros(len(pts), bool)
    idx = np.flatnonzero(feat)
    if len(idx) == 0:
        return out
    near = xy_tree.query_ball_point(pts[idx, :2], spacing, workers=-1)
    layered = np.array([np.abs(pts[j, 2] - pts[i, 2]).max() > _LAYER_GAP * spacing
                        for i, j in zip(idx, near)])
    if not layered.any():
        return out
    n_comp, label = _components(pts[idx, :2], _LINE_STEP * spacing)
    share = np.bincount(label, weights=layered, minlength=n_comp) / np.bincount(label)
    out[idx[share[label] >= _LAYER_SHARE]] = True
    return out


def _components(xy: np.ndarray, step: float) -> tuple[int, np.ndarray]:
    """The connected sets of the points ``xy`` (m, 2) by steps of at most ``step``: their
    number and each point's label (m,) int."""
    pairs = cKDTree(xy).query_pairs(step, output_type="ndarray")
    m = len(xy)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    return connected_components(graph, directed=False)


def _within(pts: np.ndarray, feat: np.ndarray, radius: float) -> np.ndarray:
    """The points within ``radius`` (scan units) of a point ``feat`` (n,) bool, in (x, y).
    (n,) bool."""
    if not feat.any():
        return np.zeros(len(pts), bool)
    d, _ = cKDTree(pts[feat, :2]).query(pts[:, :2], k=1, workers=-1)
    return d <= radius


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


def _feature_heights(pts: np.ndarray, idx: np.ndarray, sigma: float, xy_tree: cKDTree,
                     fallback: np.ndarray | None = None, k: int = 24) -> np.ndarray:
    """Heights at the line-feature points ``idx`` or beside them: the best one-sided
    plane's (:func:`_one_sided` over ``k`` neighbours) where it fits its half-disc within
    ``_FEATURE_FIT`` noise variances -- a point beside a V-fold's crease, or beside a
    valley --, else ``fallback`` (m,): the point's own height (the bottom of a valley
    narrower than any kernel; the default) or the smooth surface's. (m,) float, scan
    units. ``xy_tree``: the tree of ``pts[:, :2]``.

    (Over 48 neighbours, the features' planes average the noise more but pass the test
    where they straddle a valley's wall: valley3 at 1 % noise 0.56 -> 0.61 x the noise
    RMS off the truth; beside the features, where the smooth surface is the fallback, 48
    do better than 24: the V-fold at 0.5 % noise 0.65 -> 0.63 x.)"""
    z = (pts[idx, 2] if fallback is None else np.asarray(fallback, float)).copy()
    if len(idx) == 0:
        return z
    _, nb = xy_tree.query(pts[idx, :2], k=min(k, len(pts)), workers=-1)
    for start in range(0, len(idx), _CREASE_CHUNK):
        sl = slice(start, start + _CREASE_CHUNK)
        one, score = _one_sided(pts, nb[sl], idx[sl])
        z[sl] = np.where(score <= _FEATURE_FIT * sigma ** 2, one, z[sl])
    return z


#: the points within ``_ZONE`` spacings of a feature take a one-sided plane's height too
#: (over ``_ZONE_K`` neighbours) where one fits and differs from the smooth height by more
#: than ``_ZONE_DIFF`` noise RMS: the smooth surface's kernels there still reach across the
#: feature. (Taking every fitting plane there, the real maize leaf2's CUB 1 % fit took 847
#: points, 777 so, 711 with no such points, 714 on main; the V-fold at 0.5 % noise is 0.40 x
#: the noise RMS off the truth so, 0.39 x with every plane, 0.50 x with none; measured on
#: the branch crease5)
_ZONE = 2.5
_ZONE_K = 48
_ZONE_DIFF = 1.0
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
