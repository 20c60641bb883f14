"""Tests for leafsurf.fitting.decimate: removing the vertices a LIN band fit does not need keeps every
error within the threshold, keeps the outline, and leaves a valid triangulation."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy.spatial import ConvexHull

from leafsurf import FittingError
from leafsurf.fitting.approximate import surface_residuals
from leafsurf.fitting.decimate import decimate_lin
from leafsurf.fitting.denoise import denoise
from leafsurf.fitting.fit import _prefix_fit
from leafsurf.fitting.reduce import Reducer
from leafsurf.scans.synthetic import synthetic_leaf
from leafsurf.fitting.triangulation import lin_metric


def _areas(vxy, tris):
    p = vxy[tris]
    return 0.5 * ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                  - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))


def _check(xy, target, vxy, tris0, keep, tris, values, thr, outline):
    a = _areas(vxy, tris)
    assert np.all(a > 0)
    assert a.sum() == pytest.approx(_areas(vxy, tris0).sum(), rel=1e-12)
    assert set(np.unique(tris).tolist()) == set(np.flatnonzero(keep).tolist())
    assert keep[outline].all()
    r = surface_residuals(xy, target, vxy, values, tris, method="lin", outside="project")
    assert np.abs(r).max() <= thr * (1 + 1e-9)


def test_a_plane_needs_only_its_outline():
    rng = np.random.default_rng(1)
    xy = rng.random((600, 2)) * [40, 20]
    z = 0.3 * xy[:, 0] - 0.2 * xy[:, 1] + 2.0
    hull = ConvexHull(xy).vertices
    red = Reducer(xy, z, hull, threshold=-1.0)
    for p in rng.choice(np.setdiff1d(np.arange(600), hull), 40, replace=False):
        red.insert(int(p))
    ids, tris0 = np.unique(red.triangles, return_inverse=True)
    tris0 = tris0.reshape(-1, 3)
    vxy = red.xy[ids]
    z = 0.3 * red.xy[:, 0] - 0.2 * red.xy[:, 1] + 2.0        # on the snapped points
    keep, tris, values = decimate_lin(red.xy, z, vxy, z[ids], tris0, threshold=1e-9)
    outline = np.isin(ids, hull)
    assert keep.sum() == outline.sum()                    # every interior vertex went
    _check(red.xy, z, vxy, tris0, keep, tris, values, 1e-9, outline)


@pytest.fixture(scope="module")
def band_fit():
    leaf = synthetic_leaf("ovate", "cupped", n=3000, noise=0.1, seed=7)
    pts = leaf.points
    target = denoise(pts).z_smooth
    hull = ConvexHull(pts[:, :2]).vertices
    thr = 0.01 * np.ptp(target)
    red = Reducer(pts[:, :2], target, hull, method="lin", threshold=thr).run()
    ids, tris, values, _, err = _prefix_fit(red, red.n_vertices, pts[:, :2], target, "lin", thr)
    assert err <= thr
    return red, target, thr, ids, tris, values, np.isin(ids, hull)


@pytest.mark.parametrize("with_metric,tries", [(False, None), (True, None), (True, 1)])
def test_decimation_keeps_the_band(band_fit, with_metric, tries):
    red, target, thr, ids, tris0, values0, outline = band_fit
    vxy = red.xy[ids]
    metric = lin_metric(red.xy, target)[ids] if with_metric else None
    keep, tris, values = decimate_lin(red.xy, target, vxy, values0, tris0, threshold=thr,
                                      metric=metric, tries=tries)
    assert keep.sum() < 0.9 * len(ids)                     # the band frees some vertices
    _check(red.xy, target, vxy, tris0, keep, tris, values, thr, outline)
    # the kept domain is the same polygon
    poly = shapely.union_all([shapely.Polygon(vxy[t]) for t in tris])
    assert poly.area == pytest.approx(_areas(vxy, tris0).sum(), rel=1e-9)


def test_decimation_order_and_errors(band_fit):
    red, target, thr, ids, tris0, values0, outline = band_fit
    vxy = red.xy[ids]
    # an order that names only a few vertices removes at most those
    some = np.flatnonzero(~outline)[:5]
    keep, _, _ = decimate_lin(red.xy, target, vxy, values0, tris0, threshold=thr, order=some)
    assert set(np.flatnonzero(~keep).tolist()) <= set(some.tolist())
    with pytest.raises(ValueError, match="exceed the threshold"):
        decimate_lin(red.xy, target, vxy, values0, tris0, threshold=0.5 * thr)


def test_polygon_triangulations():
    from math import comb

    from leafsurf.fitting.decimate import _polygon_triangulations

    for k in range(3, 9):                    # a convex k-gon has Catalan(k - 2) of them
        a = 2 * np.pi * np.arange(k) / k
        p = np.column_stack([np.cos(a), np.sin(a)])
        got = list(_polygon_triangulations(p, 10_000))
        assert len(got) == comb(2 * (k - 2), k - 2) // (k - 1)
        assert len({frozenset(map(tuple, map(sorted, t.tolist()))) for t in got}) == len(got)
        for t in got:
            assert _areas(p, t).min() > 0 and _areas(p, t).sum() == pytest.approx(
                shapely.Polygon(p).area)
    # a non-convex (star-shaped) polygon: only the triangulations inside it
    dart = np.array([[0, 0], [2, 1], [4, 0], [2, 3]], float)
    got = list(_polygon_triangulations(dart, 100))
    assert [sorted(map(sorted, t.tolist())) for t in got] == [[[0, 1, 3], [1, 2, 3]]]
    assert len(list(_polygon_triangulations(p, 5))) == 5          # the limit


def test_more_star_triangulations_free_more_vertices(monkeypatch):
    """Trying other triangulations of a star than its Delaunay one (edge-collapse fans and
    the rest) removes more vertices, within the same band (the whole fit of soybean_ando_4:
    98 points with Delaunay alone, 84 with the default, measured)."""
    import leafsurf.fitting.decimate as dec
    from leafsurf.fitting.fit import fit_leaf

    from common import default_fit, scan_path

    default = default_fit("soybean_ando_4").stats
    monkeypatch.setattr(dec, "STAR_TRIANGULATIONS", 1)
    delaunay = fit_leaf(scan_path("soybean_ando_4"), method="lin", accuracy="1%").stats
    for s in (default, delaunay):
        assert s["max_error_denoised"] <= s["threshold"] * (1 + 1e-9)
    assert default["n_points"] <= 0.92 * delaunay["n_points"]


def test_exact_solver_changes_no_decimation(band_fit, monkeypatch):
    """With the exact solver switched off (every removal tried decided by HiGHS over the
    points that can bind, as before it) the decimation keeps the same vertices, triangles and
    values: the solver only refuses what HiGHS would refuse."""
    import leafsurf.fitting.decimate as dec

    red, target, thr, ids, tris0, values0, _ = band_fit
    vxy = red.xy[ids]
    with_exact = decimate_lin(red.xy, target, vxy, values0, tris0, threshold=thr)
    monkeypatch.setattr(dec, "_exact_refuses", lambda *args: False)
    highs_only = decimate_lin(red.xy, target, vxy, values0, tris0, threshold=thr)
    for a, b in zip(with_exact, highs_only):
        np.testing.assert_array_equal(a, b)


def test_star_binding_is_binding_points():
    """The cached per-triangle hulls give the rows binding_points gives for the whole star
    (triangles of many points, of few, collinear ones), the second time from the cache."""
    from leafsurf.fitting.approximate import binding_points
    from leafsurf.fitting.decimate import _star_binding

    rng = np.random.default_rng(5)
    at = rng.random((400, 2))
    target = np.sin(3 * at[:, 0]) + 0.05 * rng.normal(size=400)
    at[:30, 1] = 0.5                                       # a collinear group
    target[:30] = 1.0
    cav = np.sort(rng.choice(400, 300, replace=False))
    best = rng.integers(0, 7, len(cav))
    best[np.isin(cav, np.arange(30))] = 7
    best[:5] = 8                                           # a triangle of few points
    cache: dict = {}
    want = binding_points(best, at[cav], target[cav])
    for _ in range(2):
        np.testing.assert_array_equal(_star_binding(best, cav, at, target, cache), want)
    assert len(cache) == len(np.unique(best))


def test_hull_cache_changes_no_decimation(band_fit, monkeypatch):
    """With the hulls recomputed for every triangle of every try (no cache) the decimation
    keeps the same vertices, triangles and values."""
    import leafsurf.fitting.decimate as dec

    red, target, thr, ids, tris0, values0, _ = band_fit
    vxy = red.xy[ids]
    metric = lin_metric(red.xy, target)[ids]
    cached = decimate_lin(red.xy, target, vxy, values0, tris0, threshold=thr, metric=metric)
    uncached_hull = dec._hull_points
    monkeypatch.setattr(dec, "_hull_points",
                        lambda p, at, target, cache: uncached_hull(p, at, target, {}))
    without = decimate_lin(red.xy, target, vxy, values0, tris0, threshold=thr, metric=metric)
    for a, b in zip(cached, without):
        np.testing.assert_array_equal(a, b)


def test_star_locate_is_the_barycentric_argmax():
    """The numba location of a star's points in a re-triangulation gives, bit for bit, the
    triangles and barycentric coordinates of _barycentric and argmax(min) (points inside,
    on edges and vertices, outside by rounding), and the rows of the local program."""
    from leafsurf.fitting._decimate_kernels import local_rows, star_locate
    from leafsurf.fitting.decimate import _barycentric, _retriangulate

    rng = np.random.default_rng(11)
    for _ in range(200):
        k = int(rng.integers(3, 10))
        a = np.sort(rng.random(k)) * 2 * np.pi
        vxy = np.column_stack([np.cos(a), np.sin(a)]) * (0.5 + rng.random((k, 1))) * 30
        try:
            new = _retriangulate(list(range(k)), vxy, None)
        except FittingError:                               # (not a simple polygon)
            continue
        if new is None:
            continue
        w = rng.dirichlet(np.ones(3), 300)
        at = np.einsum("pj,pjd->pd", w, vxy[new[rng.integers(0, len(new), 300)]])
        at[:20] = vxy[rng.integers(0, k, 20)]                       # on vertices
        e = new[rng.integers(0, len(new), 20)]
        at[20:40] = 0.5 * (vxy[e[:, 0]] + vxy[e[:, 1]])             # on edges
        b = _barycentric(at[:, None, :], vxy[new][None])
        want_best = np.argmax(b.min(axis=2), axis=1)
        want_w = b[np.arange(len(at)), want_best]
        col = np.where(rng.random(k) < 0.5, np.arange(k), -1)
        values, target = rng.normal(size=k), rng.normal(size=len(at))
        best = np.empty(len(at), np.int64)
        pv = np.empty((len(at), 3), np.int64)
        pw = np.empty((len(at), 3))
        cols = np.empty((len(at), 3), np.int64)
        rhs = np.empty(len(at))
        star_locate(at, vxy, new, col, values, target, best, pv, pw, cols, rhs)
        np.testing.assert_array_equal(best, want_best)
        np.testing.assert_array_equal(pw, want_w)
        np.testing.assert_array_equal(pv, new[want_best])
        cols2, rhs2 = np.empty_like(cols), np.empty_like(rhs)
        local_rows(pv, pw, col, values, target, cols2, rhs2)
        np.testing.assert_array_equal(cols, cols2)
        np.testing.assert_array_equal(rhs, rhs2)
        np.testing.assert_array_equal(cols, col[pv])
