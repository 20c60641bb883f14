"""The denoiser's numba kernels against their definitions, computed directly with numpy: the
weighted local quadratic fits at several bandwidths (estimate, slope, variance, self-influence),
the minimum and kernel-mean fields, the k-nearest-neighbour medians of the local noise; and
the surface's shortcuts (the ICI fits taken for the data points' fits, a pass taking the
previous one's bandwidth field) against the paths they replace."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial import cKDTree

import leafsurf.fitting._mls_kernels as mk
import leafsurf.fitting.denoise as dn
from leafsurf.scans.synthetic import synthetic_leaf
from common import SCAN_DIR

CUT = 2.0


@pytest.fixture(scope="module")
def leaf():
    """A noisy cupped leaf (4000 points) with robust weights in [0, 1], some of them 0."""
    pts = synthetic_leaf("ovate", "cupped", n=4000, noise=0.05, seed=5).points
    rng = np.random.default_rng(5)
    w = np.where(rng.random(len(pts)) < 0.05, 0.0, rng.random(len(pts)) ** 0.2)
    return pts, w


def reference_fit(pts, w, xq, yq, h):
    """The weighted quadratic fit at (xq, yq), bandwidth h, by its definition: (est, gx, gy,
    lnorm2, g0), NaN if fewer than 6 points weigh in."""
    d = pts[:, :2] - (xq, yq)
    t2 = np.sum(d * d, axis=1) / h ** 2
    ec = np.exp(-0.5 * CUT ** 2)
    k = np.where(t2 < CUT ** 2, (np.exp(-0.5 * t2) - ec) / (1 - ec), 0.0) * w
    use = k > 0
    if use.sum() < 6:
        return (np.nan,) * 5
    u, v = d[use, 0] / h, d[use, 1] / h
    X = np.column_stack([np.ones_like(u), u, v, u * u, u * v, v * v])
    A = X.T @ (k[use, None] * X)
    Ainv = np.linalg.inv(A)
    c = Ainv @ (X.T @ (k[use] * pts[use, 2]))
    ell = k[use] * (X @ Ainv[:, 0])                # the equivalent kernel of c0
    return c[0], c[1] / h, c[2] / h, float(ell @ ell), Ainv[0, 0]


def kernel_fits(pts, w, qx, qy, scales, variance=True, reach=None, noise=None,
                gamma=2.5, atol=1e-9):
    """The kernel's fits (est, gx, gy, lnorm2 (NaN unless ``variance``), g0), over a grid for
    searches within ``reach`` (default the largest support); with ``noise`` (a float or one
    per query), also its ICI picks."""
    h = np.atleast_2d(scales)
    gr = dn._build_grid(pts[:, :2], CUT * h.max() if reach is None else reach)
    o = gr.order
    px, py, pz = (np.ascontiguousarray(pts[o, i]) for i in range(3))
    # (not NaN: the kernel must write every entry of the rows it visits, NaN included)
    out = np.full((5 if variance else 4, len(qx), h.shape[1]), -7.0)
    rms = np.empty(0) if noise is None else np.atleast_1d(np.asarray(noise, float))
    pick = np.full(len(qx) if noise is not None else 0, -1, np.int64)
    dn._mls_multiscale(np.ascontiguousarray(qx), np.ascontiguousarray(qy),
                       np.arange(len(qx)), px, py, pz, np.ascontiguousarray(w[o]),
                       gr.cell_start, gr.x0, gr.y0, gr.cell, gr.nx, gr.ny,
                       np.ascontiguousarray(h), CUT, dn._RANK_RTOL, out, rms, gamma, atol, pick)
    lnorm2 = out[4] if variance else np.full(out[0].shape, np.nan)
    fits = (out[0], out[1], out[2], lnorm2, out[3])
    return fits if noise is None else (fits, pick)


def test_multiscale_fits_equal_their_definition(leaf):
    pts, w = leaf
    s = dn.noise_estimate(pts).spacing
    bw = np.array([1.25, 1.75, 2.5, 3.5, 5.0, 7.0]) * s
    rng = np.random.default_rng(1)
    # data points, points just off the blade, and one far outside it
    qx = np.concatenate([pts[rng.choice(len(pts), 150, replace=False), 0],
                         rng.uniform(pts[:, 0].min(), pts[:, 0].max(), 40), [1e3]])
    qy = np.concatenate([pts[rng.choice(len(pts), 150, replace=False), 1],
                         rng.uniform(pts[:, 1].min(), pts[:, 1].max(), 40), [1e3]])
    scales = np.broadcast_to(bw, (len(qx), len(bw))).copy()
    scales[::7] = scales[::7, ::-1]                # the kernel sorts each query's scales
    got = kernel_fits(pts, w, qx, qy, scales)
    want = np.array([[reference_fit(pts, w, qx[q], qy[q], scales[q, m])
                      for m in range(len(bw))] for q in range(len(qx))])   # (nq, M, 5)
    posed = want[..., 3] < 1.0             # the estimate's variance below the noise's
    for i, name in enumerate(("est", "gx", "gy", "lnorm2", "g0")):
        a, b = got[i], want[..., i]
        ok = np.isfinite(b) & np.isfinite(a)
        assert ok.sum() > 0.8 * a.size, name
        # the fits the kernel calls rank deficient are those with too few points or a
        # pivot below _RANK_RTOL; where it made one, it is the definition's to rounding:
        # to 1e-10 where the fit is well posed, and 1e-7 where it barely is (off the blade,
        # variances up to 10^6 noise variances: the rounding of either way grows with them)
        scale = np.abs(b[ok]).max()
        well = ok & posed
        assert np.max(np.abs(a[well] - b[well])) <= 1e-10 * np.abs(b[well]).max(), name
        assert np.max(np.abs(a[ok] - b[ok])) <= 1e-7 * scale, name
    assert np.all(np.isnan(got[0][-1]))            # nothing within reach of (1e3, 1e3)


def test_single_bandwidth_fits_equal_the_multiscale_ones(leaf):
    """The evaluation pass (one bandwidth per query) and the ICI pass (all of them) make the
    same fit at the same bandwidth over the same grid, to rounding (their sums run in
    another order; where the fit is well posed 1e-12, the slopes 1e-10, and 1e-9 where it
    barely is, at the margin at the smallest bandwidth): the surface takes one for the
    other."""
    pts, w = leaf
    s = dn.noise_estimate(pts).spacing
    bw = np.array([1.25, 2.5, 5.0, 7.0]) * s
    qx, qy = pts[::10, 0], pts[::10, 1]
    multi = kernel_fits(pts, w, qx, qy, np.broadcast_to(bw, (len(qx), len(bw))))
    for m in range(len(bw)):
        one = kernel_fits(pts, w, qx, qy, np.full((len(qx), 1), bw[m]), variance=False,
                          reach=CUT * bw.max())
        posed = multi[3][:, m] < 1.0           # the estimate's variance below the noise's
        for i in (0, 1, 2, 4):
            a, b = one[i][:, 0], multi[i][:, m]
            assert np.array_equal(np.isfinite(a), np.isfinite(b))
            scale = np.nanmax(np.abs(b))
            tol = 1e-10 if i in (1, 2) else 1e-12
            np.testing.assert_allclose(a[posed], b[posed], rtol=tol, atol=tol * scale)
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * scale)


@pytest.mark.parametrize("per_query", [False, True])
def test_kernel_ici_picks_equal_ici_select(leaf, per_query):
    """The picks the multiscale kernel makes itself are :func:`_ici_select`'s of its own
    estimates and variances, bit for bit: with one noise level or one per query, and where
    some fits are rank deficient (queries off the blade)."""
    pts, w = leaf
    s = dn.noise_estimate(pts).spacing
    bw = np.array([1.25, 1.75, 2.5, 3.5, 5.0, 7.0]) * s
    rng = np.random.default_rng(4)
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    q = np.concatenate([pts[::5, :2], rng.uniform(lo, hi, (300, 2))])
    noise = rng.uniform(0.02, 0.2, len(q)) if per_query else 0.05
    (est, _, _, lnorm2, _), pick = kernel_fits(pts, w, q[:, 0], q[:, 1], bw, noise=noise,
                                               gamma=2.5, atol=1e-9)
    rms = noise[:, None] if per_query else noise
    want = dn._ici_select(est, rms * np.sqrt(lnorm2), 2.5, 1e-9)
    assert np.isnan(est).any() and (want < len(bw) - 1).sum() > 20   # not only top picks
    np.testing.assert_array_equal(pick, want)


def test_selection_and_medians_equal_numpy():
    """The in-place k-th smallest and median of the k-NN medians, and the neighbourhood
    medians of the robust weights, give numpy's values (duplicates, NaN, odd and even
    counts)."""
    rng = np.random.default_rng(6)
    for n in (1, 2, 3, 12, 47, 48, 300):
        for kind in range(3):
            a = [rng.random(n), rng.integers(0, 3, n).astype(float), np.sort(rng.random(n))][kind]
            k = int(rng.integers(0, n))
            b = np.concatenate([a, np.full(8, -1.0)])
            assert mk._kth_smallest(b, n, k) == np.partition(a, k)[k]
            assert np.all(b[n:] == -1.0)                       # nothing past n touched
            assert mk._median_inplace(a.copy(), n) == np.median(a)
    val = np.abs(rng.normal(size=3000))
    val[rng.random(3000) < 0.2] = np.nan
    idx = rng.integers(0, 3000, (5000, 12))
    idx[::50] = np.flatnonzero(np.isnan(val))[0]               # rows of NaN only
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        want = np.nanmedian(val[idx], axis=1)
    np.testing.assert_array_equal(mk._neighbour_medians(val, idx), want)


@pytest.mark.parametrize("minimum", [True, False])
def test_fields_equal_their_definition(leaf, minimum):
    pts, _ = leaf
    rng = np.random.default_rng(2)
    val = rng.normal(size=len(pts))
    val[rng.random(len(pts)) < 0.1] = np.nan
    radius = 1.3
    gr = dn._build_grid(pts[:, :2], radius)
    o = gr.order
    qx = np.concatenate([pts[::17, 0], [1e3]])
    qy = np.concatenate([pts[::17, 1], [1e3]])
    got = dn._field_reduce(qx, qy, np.arange(len(qx)), np.ascontiguousarray(pts[o, 0]),
                           np.ascontiguousarray(pts[o, 1]), np.ascontiguousarray(val[o]),
                           gr.cell_start, gr.x0, gr.y0, gr.cell, gr.nx, gr.ny, radius, minimum)
    d2 = (pts[None, :, 0] - qx[:, None]) ** 2 + (pts[None, :, 1] - qy[:, None]) ** 2
    use = (d2 < radius ** 2) & np.isfinite(val)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        if minimum:
            want = np.min(np.where(use, val, np.inf), axis=1)
            want[~np.isfinite(want)] = np.nan
        else:
            ec = np.exp(-2.0)
            k = np.where(use, (np.exp(-2.0 * d2 / radius ** 2) - ec) / (1 - ec), 0.0)
            want = np.sum(k * np.where(use, val, 0.0), axis=1) / np.sum(k, axis=1)
    assert np.array_equal(np.isnan(got), np.isnan(want)) and np.isnan(got[-1])
    if minimum:
        np.testing.assert_array_equal(got, want)
    else:
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def knn_nanmedian(xy, val, k):
    _, nb = cKDTree(xy).query(xy, k=k)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmedian(val[nb], axis=1)


@pytest.mark.parametrize("case", ["scan", "cluster", "line", "tiny"])
def test_knn_median_equals_cKDTree_and_nanmedian(case):
    rng = np.random.default_rng(3)
    if case == "scan":
        xy = np.loadtxt(SCAN_DIR / "soybean_ando_3.xyz", usecols=(0, 1))
    elif case == "cluster":            # a dense blob in a sparse field: density varies 100x
        xy = np.concatenate([rng.normal(size=(2000, 2)) * 0.05, rng.random((500, 2)) * 10])
    elif case == "line":               # nearly collinear: the cells' rings grow along it
        xy = np.column_stack([np.linspace(0, 50, 800), rng.normal(size=800) * 1e-3])
    else:
        xy = rng.random((30, 2))
    val = np.abs(rng.normal(size=len(xy)))
    val[rng.random(len(xy)) < 0.1] = np.nan
    k = min(dn._LOCAL_K, len(xy))
    np.testing.assert_array_equal(dn._knn_median(xy, val, k), knn_nanmedian(xy, val, k))


def test_surface_shortcuts_equal_the_paths_they_replace(leaf):
    """The data points' heights taken from the ICI fits equal a fresh fit at the field's
    bandwidth; a surface taking the previous pass's bandwidth field (like=) equals one that
    makes it again from the same picks."""
    pts, w = leaf
    s = dn.noise_estimate(pts).spacing
    kw = dict(bandwidths=np.array([1.25, 2.5, 5.0, 7.0]) * s, sigma=0.05, spacing=s,
              gamma=2.5, cutoff=CUT, method="ici")
    first = dn.DenoisedSurface(pts, weights=w, **kw)
    fresh = first._evaluate(pts[:, 0], pts[:, 1])            # no ICI fits to take
    np.testing.assert_allclose(first.z_smooth, fresh[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(first.gradients, fresh[1], rtol=0, atol=1e-10)
    w2 = np.clip(w * 1.1, 0, 1)
    made = dn.DenoisedSurface(pts, weights=w2, **kw, picks=first.scale_index)
    taken = dn.DenoisedSurface(pts, weights=w2, **kw, like=first)
    np.testing.assert_array_equal(taken.bandwidth, made.bandwidth)
    np.testing.assert_array_equal(taken.z_smooth, made.z_smooth)
    with pytest.raises(ValueError, match="like"):
        dn.DenoisedSurface(pts[:100], weights=w[:100], **kw, like=first)
    # a surface sharing the first one's grid (support=) equals one that sorts the points again
    shared = dn.DenoisedSurface(pts, weights=w2, **kw, picks=first.scale_index,
                                support=first._support)
    np.testing.assert_array_equal(shared.z_smooth, made.z_smooth)
    np.testing.assert_array_equal(shared.gradients, made.gradients)
    with pytest.raises(ValueError, match="support"):
        dn.DenoisedSurface(pts[:100], weights=w[:100], **kw, support=first._support)


def test_denoise_takes_a_given_noise_estimate(leaf):
    """denoise(noise=noise_estimate(points)) (as a fit calls it: the estimate made first,
    with the fit's z-range) equals denoise(points), bit for bit; a foreign estimate is
    refused."""
    pts, _ = leaf
    want = dn.denoise(pts)
    est = dn.noise_estimate(pts, z_range=2.0 * np.ptp(pts[:, 2]))
    got = dn.denoise(pts, noise=est)
    for a in ("z_smooth", "scale_index", "weights", "crease_points", "bandwidth", "leverage"):
        np.testing.assert_array_equal(getattr(got, a), getattr(want, a), err_msg=a)
    assert got.sigma == want.sigma and got.noise_rms == want.noise_rms
    with pytest.raises(ValueError, match="noise"):
        dn.denoise(pts[:-1], noise=est)
    with pytest.raises(ValueError, match="noise"):
        dn.denoise(pts, noise=dn.noise_estimate(pts, k=16))


def test_robust_weights_kernel_and_numpy_medians_agree(monkeypatch):
    """_robust_weights takes its neighbourhood medians from a kernel on large inputs and from
    numpy on small ones: the same weights, NaN residuals (unsupported points) included."""
    rng = np.random.default_rng(8)
    n = 4000
    resid = rng.normal(size=n)
    resid[::97] = np.nan
    lev = rng.random(n) * 0.3
    idx = rng.integers(0, n, (n, 12))
    idx[:, 0] = np.arange(n)
    idx[::97] = np.arange(0, n, 97)[:, None]               # rows of NaN only
    monkeypatch.setattr(dn, "_LARGE_CLOUD", 10 ** 9)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                    # (no all-NaN warning either)
        numpy_path = dn._robust_weights(resid, lev, idx, 0.5, 4.685)
    assert np.all(numpy_path[::97] == 0.0)
    monkeypatch.setattr(dn, "_LARGE_CLOUD", 0)
    np.testing.assert_array_equal(dn._robust_weights(resid, lev, idx, 0.5, 4.685), numpy_path)


@pytest.mark.parametrize("variant", ["picks", "some NaN", "many low"])
def test_erosion_spread_equals_the_minimum_field(leaf, variant, monkeypatch):
    """The surface's erosion of the picks (the few values below the largest spread over their
    discs) equals the minimum field gathered at every point, bit for bit: with NaN values
    (points without a pick) and with a tenth of the points below the largest."""
    pts, w = leaf
    s = dn.noise_estimate(pts).spacing
    surf = dn.DenoisedSurface(pts, weights=w, bandwidths=np.array([1.25, 2.5, 5.0, 7.0]) * s,
                              sigma=0.05, spacing=s, gamma=2.5, cutoff=CUT, method="ici")
    sel = surf.scale_index[surf._grid.order]
    v = np.where(sel >= 0, np.log(surf.bandwidths[np.maximum(sel, 0)]), np.nan)
    rng = np.random.default_rng(9)
    if variant == "some NaN":
        v[rng.random(len(v)) < 0.02] = np.nan
    elif variant == "many low":
        v[rng.random(len(v)) < 0.1] = np.log(surf.bandwidths[1])
    radius = dn._EROSION * surf.bandwidths.max()
    monkeypatch.setattr(dn, "_LARGE_CLOUD", 0)                 # (the spread on any cloud)
    want = surf._field(surf._sorted[0], surf._sorted[1], v, minimum=True, radius=radius,
                       order=np.arange(len(v)))
    np.testing.assert_array_equal(surf._erosion(v, radius), want)
