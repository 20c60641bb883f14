"""Tests of leafsurf.fitting.interpolate and leafsurf.fitting._ct_kernels, from the mathematics.

LIN reproduces planes, CUB reproduces quadratics given exact gradients (both edge rules),
CUB is C0 and C1 across every outer and inner edge, equals scipy's Clough–Tocher on the same
triangulation and gradients, is invariant under rigid motions (mean rule), and a non-convex
(lobed) domain gives NaN in its sinuses.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import shapely
from scipy.interpolate import CloughTocher2DInterpolator, LinearNDInterpolator
from scipy.spatial import Delaunay

from leafsurf.fitting import _ct_kernels as K
from leafsurf._errors import FittingError, NumericalWarning
from leafsurf.fitting.interpolate import (
    CloughTocherInterpolant,
    LinearInterpolant,
    local_quadratic_gradients,
    triangle_neighbors,
    triangulation_gradients,
)
from leafsurf.scans.synthetic import HEIGHTS, lobed_outline, synthetic_leaf

RULES = ("mean", "scipy")


# ----------------------------------------------------------------------------------------
# analytic fixtures: (height, exact gradient), on the synthetic leaves' scale (~60 units)
# ----------------------------------------------------------------------------------------

def _const_grad(gx, gy):
    return lambda x, y: np.stack(np.broadcast_arrays(np.full_like(np.asarray(x, float), gx),
                                                     np.full_like(np.asarray(y, float), gy)), -1)


def _general(x, y):
    return 2.0 + 0.1 * x - 0.3 * y + 0.002 * x * x - 0.005 * x * y + 0.004 * y * y


def _general_grad(x, y):
    return np.stack([0.1 + 0.004 * x - 0.005 * y, -0.3 - 0.005 * x + 0.008 * y], -1)


def _saddle_grad(x, y):
    return np.stack([0.008 * (np.asarray(x) - 30.0), -0.012 * np.asarray(y)], -1)


PLANES = {
    "flat": (HEIGHTS["flat"], _const_grad(0.0, 0.0)),
    "tilted": (HEIGHTS["tilted"], _const_grad(0.3, -0.2)),
}
QUADRATICS = {
    **PLANES,
    "saddle": (HEIGHTS["saddle"], _saddle_grad),
    "general": (_general, _general_grad),
}


def _smooth(x, y):
    """A non-polynomial smooth surface on the leaf scale."""
    return 3.0 * np.sin(x / 9.0) * np.cos(y / 7.0) + 0.01 * x * y


def _leaf_triangulation(n=300, seed=0):
    """Scattered points in an ovate leaf and their Delaunay triangles (convex hull)."""
    xy = synthetic_leaf("ovate", "flat", n=n, seed=seed).points[:, :2]
    return xy, Delaunay(xy).simplices


def _inside_points(xy, tris, n, seed):
    """n random points strictly inside random triangles (barycentric sampling)."""
    rng = np.random.default_rng(seed)
    t = rng.integers(0, len(tris), n)
    b = rng.dirichlet([1.0, 1.0, 1.0], n) * 0.98 + 0.02 / 3
    return np.einsum("nj,njk->nk", b, xy[tris[t]])


@pytest.fixture(scope="module")
def leaf():
    return _leaf_triangulation()


def _random_data(n, seed):
    rng = np.random.default_rng(seed)
    return rng.normal(size=n), rng.normal(scale=0.3, size=(n, 2))


# ----------------------------------------------------------------------------------------
# interpolation, reproduction
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["lin", "mean", "scipy"])
def test_exact_at_every_vertex(leaf, kind):
    xy, tris = leaf
    z, g = _random_data(len(xy), 1)
    f = (LinearInterpolant(xy, z, tris) if kind == "lin"
         else CloughTocherInterpolant(xy, z, tris, g, edge_rule=kind))
    np.testing.assert_allclose(f(xy), z, rtol=0, atol=1e-14)
    if kind != "lin":     # CUB also interpolates the vertex gradients
        np.testing.assert_allclose(f.gradient(xy), g, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", list(PLANES))
def test_lin_reproduces_planes(leaf, name):
    xy, tris = leaf
    fn, grad = PLANES[name]
    f = LinearInterpolant(xy, fn(xy[:, 0], xy[:, 1]), tris)
    q = _inside_points(xy, tris, 2000, 2)
    np.testing.assert_allclose(f(q), fn(q[:, 0], q[:, 1]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(f.gradient(q), grad(q[:, 0], q[:, 1]), rtol=0, atol=1e-12)


@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("name", list(QUADRATICS))
def test_cub_reproduces_quadratics_with_exact_gradients(leaf, name, rule):
    xy, tris = leaf
    fn, grad = QUADRATICS[name]
    f = CloughTocherInterpolant(xy, fn(xy[:, 0], xy[:, 1]), tris, grad(xy[:, 0], xy[:, 1]),
                                edge_rule=rule)
    q = _inside_points(xy, tris, 3000, 3)
    np.testing.assert_allclose(f(q), fn(q[:, 0], q[:, 1]), rtol=0, atol=1e-11)
    np.testing.assert_allclose(f.gradient(q), grad(q[:, 0], q[:, 1]), rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", list(QUADRATICS))
def test_mean_and_scipy_rules_agree_on_quadratics(leaf, name):
    xy, tris = leaf
    fn, grad = QUADRATICS[name]
    z, g = fn(xy[:, 0], xy[:, 1]), grad(xy[:, 0], xy[:, 1])
    q = _inside_points(xy, tris, 2000, 4)
    a = CloughTocherInterpolant(xy, z, tris, g, edge_rule="mean")(q)
    b = CloughTocherInterpolant(xy, z, tris, g, edge_rule="scipy")(q)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-11)


def test_rules_differ_on_general_data(leaf):
    """Guards against the 'scipy' option silently using the mean rule (or vice versa)."""
    xy, tris = leaf
    z, g = _random_data(len(xy), 5)
    q = _inside_points(xy, tris, 500, 5)
    a = CloughTocherInterpolant(xy, z, tris, g, edge_rule="mean")(q)
    b = CloughTocherInterpolant(xy, z, tris, g, edge_rule="scipy")(q)
    assert np.max(np.abs(a - b)) > 1e-3


# ----------------------------------------------------------------------------------------
# continuity and C1, from each side of every edge
# ----------------------------------------------------------------------------------------

def _edge_samples(p, a, b, s):
    return p[a][None, :] + s[:, None] * (p[b] - p[a])[None, :]


@pytest.mark.parametrize("rule", RULES)
def test_c0_and_c1_across_every_interior_edge(leaf, rule):
    xy, tris = leaf
    z, g = _random_data(len(xy), 6)
    f = CloughTocherInterpolant(xy, z, tris, g, edge_rule=rule)
    s = np.linspace(0.05, 0.95, 7)
    gscale = np.abs(g).max()
    nchecked = 0
    for t in range(len(tris)):
        for k in range(3):
            nb = f.neighbors[t, k]
            if nb < t:            # each interior edge once; skips the boundary (-1)
                continue
            va, vb = tris[t, (k + 1) % 3], tris[t, (k + 2) % 3]
            pts = _edge_samples(xy, va, vb, s)
            pt, pn = xy[tris[t]], xy[tris[nb]]
            for x, y in pts:
                v1, gx1, gy1 = K.ct_eval_grad(pt, f.control[t], x, y)
                v2, gx2, gy2 = K.ct_eval_grad(pn, f.control[nb], x, y)
                assert abs(v1 - v2) <= 1e-12 * (1 + abs(v1))
                assert abs(gx1 - gx2) <= 1e-10 * gscale and abs(gy1 - gy2) <= 1e-10 * gscale
            nchecked += 1
    assert nchecked > 300


@pytest.mark.parametrize("rule", RULES)
def test_c1_across_the_inner_spokes(leaf, rule):
    """The three micro-patches of a macro-triangle join C1 along centroid-vertex spokes."""
    xy, tris = leaf
    z, g = _random_data(len(xy), 7)
    f = CloughTocherInterpolant(xy, z, tris, g, edge_rule=rule)
    gscale = np.abs(g).max()
    for t in range(0, len(tris), 3):
        p = xy[tris[t]]
        c = p.mean(axis=0)
        for i in range(3):       # spoke C -> V_i separates micro-patches i+1 and i+2
            for s in (0.2, 0.5, 0.8):
                x, y = c + s * (p[i] - c)
                r1 = K.ct_eval_grad_micro(p, f.control[t], x, y, (i + 1) % 3)
                r2 = K.ct_eval_grad_micro(p, f.control[t], x, y, (i + 2) % 3)
                assert abs(r1[0] - r2[0]) <= 1e-12 * (1 + abs(r1[0]))
                np.testing.assert_allclose(r1[1:], r2[1:], rtol=0, atol=1e-10 * gscale)


def test_lin_is_continuous_across_edges(leaf):
    xy, tris = leaf
    z, _ = _random_data(len(xy), 8)
    nbr = triangle_neighbors(tris)
    t, k = np.nonzero(nbr >= 0)
    va, vb = tris[t, (k + 1) % 3], tris[t, (k + 2) % 3]
    mid = 0.37 * xy[va] + 0.63 * xy[vb]
    v1 = K.lin_eval_many(xy, tris.astype(np.int64), z, t.astype(np.int64), mid[:, 0], mid[:, 1])
    v2 = K.lin_eval_many(xy, tris.astype(np.int64), z, nbr[t, k], mid[:, 0], mid[:, 1])
    np.testing.assert_allclose(v1, v2, rtol=0, atol=1e-13)


# ----------------------------------------------------------------------------------------
# agreement with scipy on its own Delaunay triangulation
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("data", ["random", "smooth"])
def test_scipy_rule_matches_scipy_clough_tocher(data):
    rng = np.random.default_rng(9)
    xy = rng.uniform(0, 60, size=(500, 2))
    z = rng.normal(size=500) if data == "random" else _smooth(xy[:, 0], xy[:, 1])
    ref = CloughTocher2DInterpolator(xy, z)
    f = CloughTocherInterpolant(xy, z, ref.tri.simplices, ref.grad[:, 0, :],
                                neighbors=ref.tri.neighbors, edge_rule="scipy")
    q = rng.uniform(-3, 63, size=(20000, 2))
    a, b = f(q), ref(q)
    inside = ~np.isnan(b)
    assert inside.sum() > 15000
    # away from the hull the two locators agree on inside/outside
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(a[inside], b[inside], rtol=0, atol=1e-12 * np.abs(z).max())
    # computed neighbours give the same surface
    g = CloughTocherInterpolant(xy, z, ref.tri.simplices, ref.grad[:, 0, :], edge_rule="scipy")
    np.testing.assert_array_equal(g.control, f.control)


def test_lin_matches_scipy_linear():
    rng = np.random.default_rng(10)
    xy = rng.uniform(0, 60, size=(400, 2))
    z = _smooth(xy[:, 0], xy[:, 1])
    ref = LinearNDInterpolator(xy, z)
    f = LinearInterpolant(xy, z, ref.tri.simplices)
    q = rng.uniform(0, 60, size=(5000, 2))
    a, b = f(q), ref(q)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    ok = ~np.isnan(b)
    np.testing.assert_allclose(a[ok], b[ok], rtol=0, atol=1e-12)


def test_triangle_neighbors_match_qhull():
    xy, _ = _leaf_triangulation(n=200, seed=3)
    d = Delaunay(xy)
    np.testing.assert_array_equal(triangle_neighbors(d.simplices), d.neighbors)


# ----------------------------------------------------------------------------------------
# non-convex domain
# ----------------------------------------------------------------------------------------

def test_lobed_leaf_sinuses_are_outside():
    outline = lobed_outline()
    poly = shapely.Polygon(outline)
    sample = synthetic_leaf(outline, "saddle", n=1500, seed=11).points
    xy = np.vstack([outline, sample[:, :2]])
    tris = Delaunay(xy).simplices
    cen = xy[tris].mean(axis=1)
    tris = tris[shapely.contains_xy(poly, cen[:, 0], cen[:, 1])]
    fn, grad = QUADRATICS["saddle"]
    f = CloughTocherInterpolant(xy, fn(xy[:, 0], xy[:, 1]), tris, grad(xy[:, 0], xy[:, 1]))
    lin = LinearInterpolant(xy, fn(xy[:, 0], xy[:, 1]), tris)

    domain = shapely.union_all(shapely.polygons(xy[tris]))
    hull = shapely.convex_hull(domain)
    rng = np.random.default_rng(12)
    minx, miny, maxx, maxy = domain.bounds
    q = rng.uniform([minx, miny], [maxx, maxy], size=(20000, 2))
    pts = shapely.points(q)
    inside = shapely.contains(domain.buffer(-1e-7), pts)
    outside = ~shapely.contains(domain.buffer(1e-7), pts)
    sinus = outside & shapely.contains(hull, pts)
    assert sinus.sum() > 500                           # the test does probe the sinuses
    for surf in (f, lin):
        v = surf(q)
        assert np.all(np.isnan(v[outside]))
        assert np.all(np.isfinite(v[inside]))
        assert np.all(np.isnan(surf.gradient(q)[outside]))
    np.testing.assert_allclose(f(q[inside]), fn(q[inside, 0], q[inside, 1]), atol=1e-11)


# ----------------------------------------------------------------------------------------
# invariance, orientation, call conventions
# ----------------------------------------------------------------------------------------

def test_mean_rule_is_invariant_under_rigid_motion(leaf):
    xy, tris = leaf
    z, g = _random_data(len(xy), 13)
    th = 0.7
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    shift = np.array([-120.0, 35.5])
    f = CloughTocherInterpolant(xy, z, tris, g)
    h = CloughTocherInterpolant(xy @ rot.T + shift, z, tris, g @ rot.T)
    q = _inside_points(xy, tris, 3000, 13)
    np.testing.assert_allclose(h(q @ rot.T + shift), f(q), rtol=0, atol=1e-11)
    # thin hull triangles with random data give gradients ~100: relative tolerance
    np.testing.assert_allclose(h.gradient(q @ rot.T + shift), f.gradient(q) @ rot.T,
                               rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("rule", RULES)
def test_clockwise_triangles_give_the_same_surface(leaf, rule):
    xy, tris = leaf
    z, g = _random_data(len(xy), 14)
    q = _inside_points(xy, tris, 1000, 14)
    a = CloughTocherInterpolant(xy, z, tris, g, edge_rule=rule)(q)
    b = CloughTocherInterpolant(xy, z, tris[:, ::-1], g, edge_rule=rule)(q)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_call_conventions_broadcast_like_scipy(leaf):
    xy, tris = leaf
    z, g = _random_data(len(xy), 15)
    f = CloughTocherInterpolant(xy, z, tris, g)
    x = np.linspace(10, 40, 4)
    y = np.linspace(-5, 5, 3)[:, None]
    v = f(x, y)
    assert v.shape == (3, 4)
    grid = np.stack(np.broadcast_arrays(x, y), -1)
    np.testing.assert_array_equal(f(grid), v)
    assert f.gradient(x, y).shape == (3, 4, 2)
    assert f.gradient(grid).shape == (3, 4, 2)
    assert np.ndim(f(20.0, 1.0)) == 0 and f.gradient(20.0, 1.0).shape == (2,)
    assert np.isnan(f(np.nan, 0.0)) and np.isnan(f(1e6, 0.0))
    np.testing.assert_array_equal(f.find_triangle(grid) >= 0, np.isfinite(v))


def test_kernels_agree_with_the_interpolant(leaf):
    """The lead's entry points: per-triangle mean-rule kernels and ct_eval_many."""
    xy, tris = leaf
    z, g = _random_data(len(xy), 16)
    f = CloughTocherInterpolant(xy, z, tris, g)
    q = _inside_points(xy, tris, 500, 16)
    ti = f.find_triangle(q)
    many = K.ct_eval_many(f.points, f.triangles, f.values, f.gradients, ti, q[:, 0], q[:, 1])
    np.testing.assert_allclose(many, f(q), rtol=0, atol=1e-13)
    for i in range(0, 500, 25):
        t = ti[i]
        p = np.ascontiguousarray(xy[tris[t]])
        c = K.ct_control_points_mean(p, z[tris[t]], np.ascontiguousarray(g[tris[t]]))
        np.testing.assert_array_equal(c, f.control[t])
        assert K.ct_eval(p, c, q[i, 0], q[i, 1]) == pytest.approx(f(q[i]), abs=1e-13)
        assert K.plane_eval(p, z[tris[t]], q[i, 0], q[i, 1]) == pytest.approx(
            LinearInterpolant(xy, z, tris)(q[i]), abs=1e-13)


# ----------------------------------------------------------------------------------------
# vertex gradients
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("grid", [False, True], ids=["scattered", "grid"])
@pytest.mark.parametrize("name", list(QUADRATICS))
def test_local_quadratic_gradients_exact_on_quadratics(name, grid):
    fn, grad = QUADRATICS[name]
    pts = synthetic_leaf("ovate", fn, n=1500, grid=grid, seed=17).points
    rng = np.random.default_rng(17)
    at = np.vstack([pts[:200, :2], rng.uniform([5, -10], [55, 10], size=(200, 2))])
    with warnings.catch_warnings():
        warnings.simplefilter("error", NumericalWarning)   # regular grids are not degenerate
        est = local_quadratic_gradients(pts[:, :2], pts[:, 2], at)
    np.testing.assert_allclose(est, grad(at[:, 0], at[:, 1]), rtol=0, atol=1e-9)


def test_local_quadratic_gradients_weights_and_tree():
    from scipy.spatial import cKDTree

    fn, grad = QUADRATICS["general"]
    pts = synthetic_leaf("ovate", fn, n=800, seed=18).points
    w = np.random.default_rng(18).uniform(0.1, 2.0, len(pts))
    est = local_quadratic_gradients(pts[:, :2], pts[:, 2], pts[:50, :2], k=12, weights=w,
                                    tree=cKDTree(pts[:, :2]))
    np.testing.assert_allclose(est, grad(pts[:50, 0], pts[:50, 1]), atol=1e-9)


def test_local_quadratic_gradients_smooth_noise():
    """On a noisy plane the fit's error is well below the noise / spacing ratio."""
    leaf_ = synthetic_leaf("ovate", "tilted", n=4000, noise=0.05, seed=19)
    est = local_quadratic_gradients(leaf_.points[:, :2], leaf_.points[:, 2],
                                    leaf_.points[:500, :2], k=40)
    err = np.abs(est - [0.3, -0.2])
    spacing = np.sqrt(shapely.Polygon(leaf_.outline).area / 4000)
    assert np.median(err) < 0.5 * 0.05 / spacing


def test_local_quadratic_gradients_collinear_data_warns_and_stays_finite():
    x = np.linspace(0, 10, 50)
    xy = np.column_stack([x, np.zeros_like(x)])
    with pytest.warns(NumericalWarning, match="degenerate"):
        est = local_quadratic_gradients(xy, 2.0 * x + 0.1 * x ** 2, xy[10:20])
    assert np.all(np.isfinite(est))
    np.testing.assert_allclose(est[:, 0], 2.0 + 0.2 * x[10:20], atol=1e-9)


@pytest.mark.parametrize("args, match", [
    ((np.zeros((10, 3)), np.zeros(10), np.zeros((2, 2))), r"xy: expected shape \(n, 2\)"),
    ((np.zeros((10, 2)), np.zeros(9), np.zeros((2, 2))), r"z: expected shape \(10,\)"),
    ((np.zeros((10, 2)), np.zeros(10), np.zeros(2)), r"at: expected shape \(n, 2\)"),
    ((np.full((10, 2), np.nan), np.zeros(10), np.zeros((2, 2))), "non-finite"),
])
def test_local_quadratic_gradients_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        local_quadratic_gradients(*args)


def test_local_quadratic_gradients_bad_k_and_too_few_points():
    xy = np.random.default_rng(0).random((10, 2))
    with pytest.raises(ValueError, match="k: expected an integer >= 6"):
        local_quadratic_gradients(xy, xy[:, 0], xy, k=5)
    with pytest.raises(FittingError, match="at least 6"):
        local_quadratic_gradients(xy[:5], xy[:5, 0], xy)


@pytest.mark.parametrize("name", list(PLANES))
def test_triangulation_gradients_exact_on_planes(leaf, name):
    xy, tris = leaf
    fn, grad = PLANES[name]
    est = triangulation_gradients(xy, fn(xy[:, 0], xy[:, 1]), tris)
    np.testing.assert_allclose(est, grad(xy[:, 0], xy[:, 1]), atol=1e-12)


def test_triangulation_gradients_unused_vertex_is_nan_and_ct_accepts_it(leaf):
    xy, tris = leaf
    xy2 = np.vstack([xy, [[1e3, 1e3]]])
    z = _smooth(xy2[:, 0], xy2[:, 1])
    g = triangulation_gradients(xy2, z, tris)
    assert np.all(np.isnan(g[-1])) and np.all(np.isfinite(g[:-1]))
    f = CloughTocherInterpolant(xy2, z, tris, g)
    np.testing.assert_allclose(f(xy), z[:-1], atol=1e-14)


# ----------------------------------------------------------------------------------------
# input validation
# ----------------------------------------------------------------------------------------

def test_interpolant_input_errors(leaf):
    xy, tris = leaf
    z, g = _random_data(len(xy), 20)
    with pytest.raises(ValueError, match=r"points: expected shape \(n, 2\)"):
        LinearInterpolant(np.zeros((5, 3)), np.zeros(5), [[0, 1, 2]])
    with pytest.raises(ValueError, match="triangles: vertex indices"):
        LinearInterpolant(xy, z, tris + len(xy))
    with pytest.raises(ValueError, match="degenerate"):
        LinearInterpolant([[0, 0], [1, 0], [2, 0]], [0, 0, 0], [[0, 1, 2]])
    with pytest.raises(ValueError, match="more than two triangles"):
        LinearInterpolant([[0, 0], [1, 0], [0, 1], [0, -1], [1, 1]], np.zeros(5),
                          [[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    with pytest.raises(ValueError, match="edge_rule: 'affine' is not one of 'mean', 'scipy'"):
        CloughTocherInterpolant(xy, z, tris, g, edge_rule="affine")
    g_bad = g.copy()
    g_bad[tris[0, 0]] = np.nan
    with pytest.raises(ValueError, match="gradients: 1 vertex"):
        CloughTocherInterpolant(xy, z, tris, g_bad)
    with pytest.raises(ValueError, match=r"neighbors: expected shape"):
        LinearInterpolant(xy, z, tris, neighbors=np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"xy: expected shape \(\.\.\., 2\)"):
        LinearInterpolant(xy, z, tris)(np.zeros((4, 3)))


@pytest.mark.parametrize("kind", ["lin", "mean"])
def test_interpolant_owns_read_only_copies_of_its_arrays(leaf, kind):
    """(it kept the caller's arrays: z += 100 after building it moved its surface; scipy's
    interpolators copy); pickling keeps them read-only."""
    import pickle

    xy, tris = leaf
    xy, tris = xy.copy(), np.array(tris, np.int64)
    z = _smooth(xy[:, 0], xy[:, 1])
    grads = np.zeros((len(xy), 2))
    nb = triangle_neighbors(tris)
    f = (LinearInterpolant(xy, z, tris, neighbors=nb) if kind == "lin"
         else CloughTocherInterpolant(xy, z, tris, grads, neighbors=nb, edge_rule=kind))
    q = _inside_points(xy, tris, 200, seed=3)
    before, slope = f(q), f.gradient(q)
    z += 100.0
    xy += 5.0
    grads += 1.0
    tris[:] = tris[:, ::-1]
    nb[:] = -1
    np.testing.assert_array_equal(f(q), before)
    np.testing.assert_array_equal(f.gradient(q), slope)
    names = ["points", "values", "triangles", "neighbors"] + (["gradients"] if kind != "lin"
                                                               else [])
    for g in (f, pickle.loads(pickle.dumps(f))):
        for name in names:
            arr = getattr(g, name)
            assert not arr.flags.writeable, name
            with pytest.raises(ValueError, match="read-only"):
                arr[...] = 0
        np.testing.assert_array_equal(g(q), before)
    assert not any(np.shares_memory(getattr(f, n), a) for n in names
                   for a in (xy, z, tris, nb, grads))
