"""Tests of leafsurf.fitting.approximate: least-squares vertex values and data-dependent flips.

From the mathematics: exact data on a plane (LIN) or a quadratic (CUB, exact gradients) is
reproduced; the design matrix is the interpolants' basis; on a noisy synthetic leaf the
least-squares surface is closer to the truth than the one through the noisy vertex samples;
weights, data-free triangles and outside points behave. Flips: a ridge oblique to the Delaunay
edges is fitted better, the result is a valid triangulation with the same outline, and a
second call flips nothing.
"""

from __future__ import annotations


import numpy as np
import pytest

from common import auto_ring
from leafsurf._errors import FittingError
from leafsurf.fitting.approximate import (compact_triangulation, compare_triangulations,
                                  data_dependent_flips, design_matrix, error_summary,
                                  fit_vertex_values, locate_points, refine_lin,
                                  surface_residuals)
from leafsurf.fitting.interpolate import (CloughTocherInterpolant, LinearInterpolant,
                                  _signed_double_areas, local_quadratic_gradients,
                                  triangle_neighbors)
from leafsurf.fitting.reduce import Reducer
from leafsurf.scans.synthetic import HEIGHTS, synthetic_leaf
from leafsurf.fitting.triangulation import triangulate


# ----------------------------------------------------------------------------------------
# fixtures
# ----------------------------------------------------------------------------------------

def _saddle_grad(x, y):
    return np.column_stack([0.008 * (np.asarray(x) - 30.0), -0.012 * np.asarray(y)])


def _general(x, y):
    return 2.0 + 0.1 * x - 0.3 * y + 0.002 * x * x - 0.005 * x * y + 0.004 * y * y


def _general_grad(x, y):
    return np.column_stack([0.1 + 0.004 * x - 0.005 * y, -0.3 - 0.005 * x + 0.008 * y])


def _ridge(x, y):
    """A ridge 2 units wide along x - y = 10, oblique to everything."""
    return np.exp(-((np.asarray(x) - np.asarray(y) - 10.0) / 2.0) ** 2)


def _random_mesh(height, *, n=3000, nv=150, noise=0.0, seed=0):
    """Synthetic ovate leaf; a CDT of its pipeline ring plus random interior points.

    Returns (xy snapped (n, 2), z (n,), vertex ids (v,), vertices_xy (v, 2), triangles (m, 3)).
    """
    leaf = synthetic_leaf("ovate", height, n=n, noise=noise, seed=seed)
    xy, z = leaf.points[:, :2], leaf.points[:, 2]
    ring, _ = auto_ring(xy)
    rng = np.random.default_rng(seed)
    interior = rng.choice(np.setdiff1d(np.arange(n), ring), nv - len(ring), replace=False)
    tr = triangulate(xy, ring, interior=interior)
    ids, tris = compact_triangulation(tr.triangles)
    return tr.points, z, ids, tr.points[ids], tris


def _greedy_mesh(leaf, max_points):
    """The greedy reduction's (interpolating) triangulation of a synthetic leaf."""
    xy, z = leaf.points[:, :2], leaf.points[:, 2]
    ring, _ = auto_ring(xy)
    r = Reducer(xy, z, ring, max_points=max_points).run()
    ids, tris = compact_triangulation(r.triangles)
    return r, ids, r.xy[ids], tris


def _square_grid(k=5):
    """Vertices of a k x k grid on [0, 1]^2 and its CCW triangles."""
    g = np.linspace(0.0, 1.0, k)
    gx, gy = np.meshgrid(g, g)
    v = np.column_stack([gx.ravel(), gy.ravel()])
    tris = []
    for i in range(k - 1):
        for j in range(k - 1):
            a, b, c, d = i * k + j, i * k + j + 1, (i + 1) * k + j + 1, (i + 1) * k + j
            tris += [[a, b, c], [a, c, d]]
    return v, np.array(tris)


@pytest.fixture(scope="module")
def noisy_leaf():
    return synthetic_leaf("ovate", "cupped", noise=0.2, n=5000, seed=3)


# ----------------------------------------------------------------------------------------
# design matrix and exact reproduction
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("method", ["lin", "cub"])
def test_design_matrix_is_the_interpolants_basis(method):
    xy, z, ids, vxy, tris = _random_mesh("cupped", n=1500, nv=80)
    rng = np.random.default_rng(1)
    u = rng.normal(size=len(vxy))
    g = rng.normal(size=(len(vxy), 2))
    ti, at, out = locate_points(xy, vxy, tris)
    A = design_matrix(vxy, tris, ti, at, method=method)
    inside = ~out
    if method == "lin":
        assert A.shape == (len(xy), len(vxy))
        f = LinearInterpolant(vxy, u, tris)
        got = A @ u
    else:
        assert A.shape == (len(xy), 3 * len(vxy))
        f = CloughTocherInterpolant(vxy, u, tris, g, edge_rule="mean")
        got = A @ np.concatenate([u, g[:, 0], g[:, 1]])
    np.testing.assert_allclose(got[inside], f(xy[inside]), rtol=0, atol=1e-11)
    # rows sum to 1 in the height block (partition of unity)
    np.testing.assert_allclose(np.asarray(A[:, : len(vxy)].sum(axis=1)).ravel(), 1.0, atol=1e-12)


@pytest.mark.parametrize("name", ["flat", "tilted"])
def test_lin_reproduces_planes(name):
    fn = HEIGHTS[name]
    xy, _, ids, vxy, tris = _random_mesh(name)
    z = fn(xy[:, 0], xy[:, 1])
    exact = fn(vxy[:, 0], vxy[:, 1])
    values, grads = fit_vertex_values(xy, z, vxy, tris)
    assert grads is None
    np.testing.assert_allclose(values, exact, atol=1e-10)
    # wrong initial values: exact without regularization, O(regularization) bias with it
    wrong = exact + np.random.default_rng(0).normal(size=len(exact))
    v0, _ = fit_vertex_values(xy, z, vxy, tris, initial_values=wrong, regularization=0.0)
    np.testing.assert_allclose(v0, exact, atol=1e-9)
    v1, _ = fit_vertex_values(xy, z, vxy, tris, initial_values=wrong)
    assert np.max(np.abs(v1 - exact)) < 1e-4


@pytest.mark.parametrize("fn,grad", [(HEIGHTS["saddle"], _saddle_grad), (_general, _general_grad)])
def test_cub_reproduces_quadratics(fn, grad):
    xy, _, ids, vxy, tris = _random_mesh("flat", n=4000, nv=120)
    z = fn(xy[:, 0], xy[:, 1])
    exact_z, exact_g = fn(vxy[:, 0], vxy[:, 1]), grad(vxy[:, 0], vxy[:, 1])
    values, g = fit_vertex_values(xy, z, vxy, tris, method="cub", gradients=exact_g)
    np.testing.assert_allclose(values, exact_z, atol=1e-10)
    np.testing.assert_allclose(g, exact_g, atol=1e-10)
    # from poor starting gradients (zero) the fit still finds the quadratic: the surface
    # everywhere, the gradients wherever the data determine them (a vertex with almost no
    # data in its triangles keeps part of its starting gradient)
    v0, g0 = fit_vertex_values(xy, z, vxy, tris, method="cub", gradients=np.zeros_like(exact_g),
                               regularization=1e-12)
    res = surface_residuals(xy, z, vxy, v0, tris, method="cub", gradients=g0,
                            outside="extrapolate")
    assert np.max(np.abs(res)) < 1e-8
    np.testing.assert_allclose(v0, exact_z, atol=1e-8)
    good = np.all(np.abs(g0 - exact_g) < 1e-8, axis=1)
    assert good.mean() > 0.97, good.mean()
    # heights only, exact gradients kept, wrong starting heights
    wrong = exact_z + 1.0
    v1, g1 = fit_vertex_values(xy, z, vxy, tris, method="cub", gradients=exact_g,
                               fit_gradients=False, initial_values=wrong, regularization=0.0)
    np.testing.assert_allclose(v1, exact_z, atol=1e-9)
    np.testing.assert_array_equal(g1, exact_g)


# ----------------------------------------------------------------------------------------
# noisy data: approximation beats interpolation
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("method", ["lin", "cub"])
@pytest.mark.parametrize("selection", ["greedy", "random"])
def test_least_squares_is_closer_to_truth_than_interpolation(noisy_leaf, method, selection):
    leaf = noisy_leaf
    if selection == "greedy":
        r, ids, vxy, tris = _greedy_mesh(leaf, 300)
        xy = r.xy
    else:
        xy, _, ids, vxy, tris = _random_mesh("cupped", n=5000, nv=300, noise=0.2, seed=3)
        np.testing.assert_allclose(xy, leaf.points[:, :2], atol=1e-4)   # same leaf, snapped
    z = leaf.points[:, 2]
    truth = leaf.truth(xy[:, 0], xy[:, 1])
    g_int = local_quadratic_gradients(xy, z, vxy) if method == "cub" else None
    values, g = fit_vertex_values(xy, z, vxy, tris, method=method, gradients=g_int)
    kw = dict(method=method)
    interp_truth = error_summary(surface_residuals(xy, truth, vxy, z[ids], tris,
                                                   gradients=g_int, **kw))
    lsq_truth = error_summary(surface_residuals(xy, truth, vxy, values, tris, gradients=g, **kw))
    interp_data = error_summary(surface_residuals(xy, z, vxy, z[ids], tris, gradients=g_int, **kw))
    lsq_data = error_summary(surface_residuals(xy, z, vxy, values, tris, gradients=g, **kw))
    # noise 0.2: through the noisy samples the surface carries it, least squares averages it
    assert lsq_truth["rms"] < 0.6 * interp_truth["rms"], (lsq_truth, interp_truth)
    assert lsq_truth["rms"] < 0.12
    assert lsq_data["rms"] < interp_data["rms"]
    assert lsq_data["rms"] < 1.1 * leaf.noise          # about the noise: not overfitted


def test_weights():
    xy, z, ids, vxy, tris = _random_mesh("cupped", n=3000, nv=100, noise=0.1, seed=2)
    base, _ = fit_vertex_values(xy, z, vxy, tris, regularization=0.0)
    # a common factor changes nothing
    scaled, _ = fit_vertex_values(xy, z, vxy, tris, weights=np.full(len(z), 7.0),
                                  regularization=0.0)
    np.testing.assert_allclose(scaled, base, atol=1e-10)
    # zero weight = the point is not there: corrupted points with weight 0 are ignored
    rng = np.random.default_rng(0)
    bad = rng.choice(np.setdiff1d(np.arange(len(z)), ids), 200, replace=False)
    z_bad = z.copy()
    z_bad[bad] += 50.0
    w = np.ones(len(z))
    w[bad] = 0.0
    keep = np.setdiff1d(np.arange(len(z)), bad)
    masked, _ = fit_vertex_values(xy, z_bad, vxy, tris, weights=w, regularization=0.0)
    dropped, _ = fit_vertex_values(xy[keep], z[keep], vxy, tris, regularization=0.0)
    np.testing.assert_allclose(masked, dropped, atol=1e-9)
    # and a larger weight pulls the surface toward a point
    p = keep[10]
    w2 = np.ones(len(z))
    w2[p] = 1e4
    heavy, _ = fit_vertex_values(xy, z_bad, vxy, tris, weights=w2 * w, regularization=0.0)
    r0 = surface_residuals(xy, z, vxy, masked, tris)[p]
    r1 = surface_residuals(xy, z, vxy, heavy, tris)[p]
    assert abs(r1) < 0.1 * abs(r0)
    with pytest.raises(ValueError, match="weights"):
        fit_vertex_values(xy, z, vxy, tris, weights=-w)


@pytest.mark.parametrize("method", ["lin", "cub"])
def test_triangles_without_data_stay_bounded(method):
    v, tris = _square_grid(5)                      # vertex 12 = (0.5, 0.5) is central
    rng = np.random.default_rng(0)
    xy = rng.random((3000, 2))
    hole = np.max(np.abs(xy - 0.5), axis=1) < 0.26     # no data in the 8 triangles at v12
    xy = np.vstack([xy[~hole], v[[0, 4, 20, 24]]])
    z = 1.0 + 0.5 * xy[:, 0] + 0.05 * rng.normal(size=len(xy))
    init = np.full(len(v), 1.25)
    values, g = fit_vertex_values(xy, z, v, tris, method=method, initial_values=init)
    assert np.all(np.isfinite(values))
    assert np.all(np.abs(values - 1.25) < 0.5)
    assert abs(values[12] - 1.25) < 1e-3           # undetermined: stays at its initial value
    if method == "cub":
        assert np.all(np.isfinite(g)) and np.all(np.abs(g) < 5.0)
    with pytest.raises(FittingError, match="singular"):
        fit_vertex_values(xy, z, v, tris, method=method, initial_values=init,
                          regularization=0.0)


@pytest.mark.parametrize("method", ["lin", "cub"])
def test_outside_points_are_measured_as_the_reducer_does(method):
    leaf = synthetic_leaf("ovate", "cupped", n=3000, seed=4)
    xy, z = leaf.points[:, :2], leaf.points[:, 2]
    ring, _ = auto_ring(xy)
    grads = local_quadratic_gradients(xy, z, xy) if method == "cub" else None
    r = Reducer(xy, z, ring, method=method, gradients=grads, max_points=200).run()
    assert r.outside.sum() > 0                      # the simplified ring leaves some out
    ids, tris = compact_triangulation(r.triangles)
    g = None if grads is None else grads[ids]
    res = surface_residuals(r.xy, z, r.xy[ids], z[ids], tris, method=method, gradients=g)
    np.testing.assert_allclose(np.abs(res), r.errors, atol=1e-9)
    dropped = surface_residuals(r.xy, z, r.xy[ids], z[ids], tris, method=method, gradients=g,
                                outside="drop")
    # dropped = outside the triangles; the reducer also counts points exactly on the outline
    assert np.all(r.outside[np.isnan(dropped)])
    on_outline = r.outside & ~np.isnan(dropped)
    np.testing.assert_allclose(dropped[on_outline], res[on_outline], atol=1e-9)


def test_input_checks():
    v, tris = _square_grid(3)
    xy = np.random.default_rng(0).random((50, 2))
    with pytest.raises(ValueError, match="clockwise"):
        fit_vertex_values(xy, xy[:, 0], v, tris[:, ::-1])
    with pytest.raises(ValueError, match="method"):
        fit_vertex_values(xy, xy[:, 0], v, tris, method="quintic")
    with pytest.raises(ValueError, match="outside"):
        fit_vertex_values(xy, xy[:, 0], v, tris, outside="ignore")
    with pytest.raises(ValueError, match="z: expected shape"):
        fit_vertex_values(xy, xy[:5, 0], v, tris)
    with pytest.raises(ValueError, match="criterion"):
        data_dependent_flips(xy, xy[:, 0], v, v[:, 0], tris, criterion="rms")


# ----------------------------------------------------------------------------------------
# data-dependent flips
# ----------------------------------------------------------------------------------------

def _edges(tris):
    return {tuple(sorted(e)) for t in np.asarray(tris).tolist()
            for e in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}


def _boundary(tris):
    nb = triangle_neighbors(tris)
    t, k = np.nonzero(nb < 0)
    return set(zip(tris[t, (k + 1) % 3].tolist(), tris[t, (k + 2) % 3].tolist()))


def _assert_valid(vxy, old, new, nb):
    area_old = _signed_double_areas(vxy, old)
    area_new = _signed_double_areas(vxy, new)
    assert new.shape == old.shape
    assert np.all(area_new > 0)                            # CCW, nothing inverted or flat
    assert abs(area_new.sum() - area_old.sum()) < 1e-9 * area_old.sum()
    assert _boundary(new) == _boundary(old)                # outline edges, directed, kept
    np.testing.assert_array_equal(nb, triangle_neighbors(new))
    np.testing.assert_array_equal(np.unique(new), np.unique(old))
    LinearInterpolant(vxy, np.zeros(len(vxy)), new)._trifinder    # no overlaps


@pytest.mark.parametrize("criterion", ["sse", "max"])
@pytest.mark.parametrize("seed", [0, 1])
def test_flips_fit_an_oblique_ridge_better(criterion, seed):
    xy, z, ids, vxy, tris = _random_mesh(_ridge, n=3000, nv=150, seed=seed)
    new, nb, info = data_dependent_flips(xy, z, vxy, z[ids], tris, criterion=criterion)
    _assert_valid(vxy, tris, new, nb)
    assert info["n_flips"] > 0 and info["converged"]
    before, after = info["before"], info["after"]
    assert after["sse"] < 0.8 * before["sse"], info
    if criterion == "max":          # 'sse' flips may raise the max a little; 'max' ones cannot
        assert after["max"] <= before["max"], info  # seed 1: worst point by the outline
    # the info agrees with an independent evaluation
    table = compare_triangulations(xy, z, vxy, z[ids], {"delaunay": tris, "dd": new})
    assert table["dd"]["sse"] < table["delaunay"]["sse"]
    if criterion == "max":
        assert table["dd"]["max"] <= table["delaunay"]["max"]
    # idempotent: a second call flips nothing
    again, nb2, info2 = data_dependent_flips(xy, z, vxy, z[ids], new, nb, criterion=criterion)
    assert info2["n_flips"] == 0
    np.testing.assert_array_equal(again, new)
    np.testing.assert_array_equal(nb2, nb)


def test_flips_keep_constrained_edges_and_planes():
    xy, z, ids, vxy, tris = _random_mesh(_ridge, n=3000, nv=150, seed=0)
    free, _, info_free = data_dependent_flips(xy, z, vxy, z[ids], tris)
    lost = sorted(_edges(tris) - _edges(free))        # edges the free run flipped away
    keep = np.array(lost[: len(lost) // 2])
    new, nb, info = data_dependent_flips(xy, z, vxy, z[ids], tris, constrained=keep[:, ::-1])
    _assert_valid(vxy, tris, new, nb)
    assert {tuple(e) for e in keep.tolist()} <= _edges(new)
    assert info["after"]["sse"] < info["before"]["sse"]
    # nothing to gain on a plane: no flips; max_passes=0: no flips
    plane = HEIGHTS["tilted"](xy[:, 0], xy[:, 1])
    same, _, info_p = data_dependent_flips(xy, plane, vxy, plane[ids], tris)
    assert info_p["n_flips"] == 0
    np.testing.assert_array_equal(same, tris)
    _, _, info0 = data_dependent_flips(xy, z, vxy, z[ids], tris, max_passes=0)
    assert info0["n_flips"] == 0 and not info0["converged"]


def test_flips_converge_on_a_large_mesh():
    xy, z, ids, vxy, tris = _random_mesh(_ridge, n=10000, nv=1000, seed=5)
    new, nb, info = data_dependent_flips(xy, z, vxy, z[ids], tris)
    _assert_valid(vxy, tris, new, nb)
    assert info["n_flips"] > 100 and info["converged"]


def _min_angles(vxy, tris):
    p = vxy[tris]
    out = []
    for k in range(3):
        u, w = p[:, (k + 1) % 3] - p[:, k], p[:, (k + 2) % 3] - p[:, k]
        out.append(np.degrees(np.arctan2(np.abs(u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]),
                                         np.sum(u * w, axis=1))))
    return np.min(out, axis=0)


def test_flips_within_a_band_and_without_new_slivers():
    """``band``: no flip takes an error past it (the default LIN fit's flips keep its
    accuracy); ``min_angle``: no new angle sharper than that (and than the pair's)."""
    verts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    square = np.array([[0, 1, 2], [0, 2, 3]])
    pts = np.array([[0.56, 0.13], [0.4, 0.12], [0.48, 0.44], [0.43, 0.58], [0.16, 0.89],
                    [0.67, 0.79]])
    z = np.array([0.9, 0.58, 0.04, 0.71, 0.57, 0.83])
    values = np.array([0.0, 1.0, 0.0, 1.0])
    _, _, free = data_dependent_flips(pts, z, verts, values, square)
    assert free["n_flips"] == 1 and free["after"]["sse"] < free["before"]["sse"]
    assert free["after"]["max"] > 1.2 * free["before"]["max"]       # lower SSE, higher max
    kept, _, info = data_dependent_flips(pts, z, verts, values, square,
                                         band=free["before"]["max"])
    assert info["n_flips"] == 0
    np.testing.assert_array_equal(kept, square)
    # slivers
    xy, z, ids, vxy, tris = _random_mesh(_ridge, n=3000, nv=150, seed=0)
    loose, _, _ = data_dependent_flips(xy, z, vxy, z[ids], tris)
    floor = min(10.0, _min_angles(vxy, tris).min())
    assert _min_angles(vxy, loose).min() < floor      # unbounded flips make sharper ones here
    shaped, nb, info = data_dependent_flips(xy, z, vxy, z[ids], tris, min_angle=10.0)
    _assert_valid(vxy, tris, shaped, nb)
    assert info["n_flips"] > 0 and _min_angles(vxy, shaped).min() >= floor - 1e-9
    assert info["after"]["sse"] < info["before"]["sse"]
    for bad in ({"band": -1.0}, {"band": np.nan}, {"min_angle": 60.0}, {"min_angle": -1}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            data_dependent_flips(xy, z, vxy, z[ids], tris, **bad)


def test_refine_lin_beats_each_step_alone():
    leaf = synthetic_leaf("ovate", _ridge, n=3000, noise=0.02, seed=6)
    xy, _, ids, vxy, tris = _random_mesh(_ridge, n=3000, nv=150, noise=0.02, seed=6)
    z = leaf.points[:, 2]
    truth = leaf.truth(xy[:, 0], xy[:, 1])
    values, new, nb, info = refine_lin(xy, z, vxy, tris, initial_values=z[ids])
    _assert_valid(vxy, tris, new, nb)
    table = compare_triangulations(xy, z, vxy, z[ids], {"delaunay": tris, "dd": new},
                                   refit=True, truth=truth)
    assert info["residuals"]["rms"] == pytest.approx(table["dd"]["rms"], rel=1e-6)
    assert table["dd"]["rms"] < table["delaunay"]["rms"]
    assert table["dd"]["truth_rms"] < table["delaunay"]["truth_rms"]


# ------------------------------------------------------------------ minimax values
def _lin_problem(n=4000, seed=3, located=False):
    from leafsurf.fitting.approximate import design_matrix, locate_points

    rng = np.random.default_rng(seed)
    vxy = np.vstack([[[0, 0], [1, 0], [1, 1], [0, 1]], rng.random((40, 2))])
    from scipy.spatial import Delaunay

    tris = Delaunay(vxy).simplices
    xy = rng.random((n, 2))
    z = np.sin(3 * xy[:, 0]) * np.cos(2 * xy[:, 1]) + 0.05 * rng.standard_normal(n)
    ti, at, _ = locate_points(xy, vxy, tris)
    A = design_matrix(vxy, tris, ti, at, method="lin")
    return (A, z, ti, at) if located else (A, z)


def test_minimax_values():
    from leafsurf.fitting.approximate import minimax_values

    A, z = _lin_problem()
    x, e = minimax_values(A, z)
    assert np.abs(z - A @ x).max() == pytest.approx(e)
    # the minimax error is below the least-squares fit's maximum, and a feasible point of
    # the program: no values do better (checked against a small perturbation)
    ls = np.linalg.lstsq(A.toarray(), z, rcond=None)[0]
    assert e < np.abs(z - A @ ls).max()
    rng = np.random.default_rng(0)
    for _ in range(5):
        assert np.abs(z - A @ (x + 1e-3 * rng.standard_normal(len(x)))).max() > e


def test_minimax_values_limit_is_a_count_of_iterations():
    """The solver's limit is simplex iterations, not seconds, so a fit's result does not
    depend on the machine's load: a limit too small gives None whatever the speed, a
    sufficient one the same answer as none."""
    from leafsurf.fitting.approximate import minimax_values

    A, z = _lin_problem()
    assert minimax_values(A, z, max_iterations=1) is None
    x, e = minimax_values(A, z)
    x2, e2 = minimax_values(A, z, max_iterations=10 * A.shape[0])
    assert e2 == e and np.array_equal(x2, x)


def test_large_band_fit_stays_in_the_band(monkeypatch):
    """On a large scan the least-absolute-error refinement is replaced by least squares
    moved into the band: still within it, and closer to the data than the minimax values."""
    import leafsurf.fitting.approximate as approx
    from leafsurf.fitting.fit import _lin_band_fit
    from leafsurf.fitting.reduce import Reducer
    from leafsurf.scans.synthetic import synthetic_leaf
    from leafsurf.fitting.approximate import compact_triangulation
    from scipy.spatial import ConvexHull

    leaf = synthetic_leaf("ovate", "cupped", n=3000, noise=0.1, seed=7)
    xy, z = leaf.points[:, :2], leaf.points[:, 2]
    red = Reducer(xy, z, ConvexHull(xy).vertices, threshold=0.3).run()
    ids, tris = compact_triangulation(red.triangles)
    vxy = red.xy[ids]
    thr = 0.3
    small = _lin_band_fit(red.xy, z, vxy, ids, tris, thr)
    e_small = _lin_band_fit(red.xy, z, vxy, ids, tris, thr, refine=False)[4]
    import leafsurf.fitting.fit as fitmod

    monkeypatch.setattr(fitmod, "LAE_MAX_POINTS", 500)
    big = _lin_band_fit(red.xy, z, vxy, ids, tris, thr)
    mm = _lin_band_fit(red.xy, z, vxy, ids, tris, thr, refine=False)
    assert mm[4] == pytest.approx(e_small, rel=1e-6)            # the same minimax error
    for fit in (small, big):
        r = approx.surface_residuals(red.xy, z, vxy, fit[2], tris, method="lin",
                                     outside="project")
        assert np.abs(r).max() <= thr
    rms = lambda v: np.sqrt(np.mean(approx.surface_residuals(
        red.xy, z, vxy, v, tris, method="lin", outside="project") ** 2))
    assert rms(big[2]) < rms(mm[2])


def test_binding_points_set_every_planes_maximum():
    """The lifted hull's vertices per triangle carry the maximum deviation from any plane,
    so a minimax program on them alone is exact."""
    from leafsurf.fitting.approximate import binding_points, minimax_values

    A, z, ti, at = _lin_problem(n=6000, located=True)
    rows = binding_points(ti, at, z)
    assert len(rows) < 0.5 * len(z)
    rng = np.random.default_rng(9)
    for _ in range(20):
        c = rng.standard_normal(3)
        dev = z - (c[0] + at @ c[1:])
        for g in np.unique(ti)[:10]:
            inside = np.flatnonzero(ti == g)
            kept = inside[np.isin(inside, rows)]
            assert dev[kept].max() == dev[inside].max()
            assert dev[kept].min() == dev[inside].min()
    x_all, e_all = minimax_values(A, z)
    x_sub, e_sub = minimax_values(A[rows], z[rows])
    assert e_sub == pytest.approx(e_all, rel=1e-7)
    assert np.abs(z - A @ x_sub).max() == pytest.approx(e_all, rel=1e-7)
    # collinear points (measured on an outline edge): all kept
    line = np.column_stack([np.linspace(0, 1, 20), np.zeros(20)])
    assert len(binding_points(np.zeros(20, int), line, np.sin(line[:, 0]))) == 20


def test_binding_points_cache_gives_the_same_rows():
    """A hull cache shared by calls (the compact fit's bisection) gives the rows of an
    uncached call, and a triangle whose points moved is not taken from it."""
    from leafsurf.fitting.approximate import binding_points

    _, z, ti, at = _lin_problem(n=6000, located=True)
    cache: dict = {}
    want = binding_points(ti, at, z)
    np.testing.assert_array_equal(binding_points(ti, at, z, cache=cache), want)
    n_hulls = len(cache)
    assert n_hulls > 0
    np.testing.assert_array_equal(binding_points(ti, at, z, cache=cache), want)
    assert len(cache) == n_hulls                               # all from the cache
    moved = z.copy()
    moved[ti == ti[0]] *= -1.0                                 # one triangle's heights flipped
    np.testing.assert_array_equal(binding_points(ti, at, moved, cache=cache),
                                  binding_points(ti, at, moved))


def test_minimax_rows_are_the_sparse_stacking():
    """minimax_values's CSC rows, built directly, are the arrays of the sparse stacking they
    replace (data, indices and pointers; explicit zeros kept, as HiGHS got them)."""
    import scipy.sparse as sp

    from leafsurf.fitting.approximate import _minimax_rows

    rng = np.random.default_rng(0)
    for _ in range(100):
        n, k = int(rng.integers(1, 200)), int(rng.integers(1, 25))
        A = sp.csr_matrix(np.round(rng.random((n, k)) * (rng.random((n, k)) < 0.2), 2))
        A.data[::3] = 0.0                                    # explicit zeros
        col = sp.csr_matrix(np.ones((n, 1)))
        want = sp.vstack([sp.hstack([A, -col]), sp.hstack([-A, -col])]).tocsc()
        got = _minimax_rows(A)
        assert got.shape == want.shape
        for name in ("indptr", "indices", "data"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
