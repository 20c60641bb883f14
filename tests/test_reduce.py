"""Tests of leafsurf.fitting.reduce: the incremental greedy reduction and its naive oracle.

The stop rules hold on the returned reducer; ``step()`` inserts the ``k`` points of largest
error; the errors it keeps are those of an interpolant rebuilt from its triangles; the
incremental greedy picks the identical sequence as ``naive_reduce`` (re-fit from scratch after
every insertion) for LIN and CUB on synthetic and real leaves; LIN reproduces planes and CUB
quadratics, so neither needs any insertion there.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from common import (CURVED, QUADRATICS, auto_ring, inside_outline, leaf_points,
                    restrict_to_ring, scan_height_field)
from leafsurf import FittingError
from leafsurf.fitting.interpolate import (CloughTocherInterpolant, LinearInterpolant,
                                  local_quadratic_gradients)
from leafsurf.fitting.naive import naive_reduce
from leafsurf.fitting.reduce import Reducer, p99, snap_xy


@functools.lru_cache(maxsize=None)
def _leaf(outline, height, n=2500, seed=0):
    xy, z = leaf_points(outline, height, n, seed=seed)
    ring, _ = auto_ring(xy)
    return xy, z, ring


def _reducer(outline="lobed", height="cupped", method="lin", *, n=2500, seed=0, acc=0.01, **kw):
    xy, z, ring = _leaf(outline, height, n, seed)
    g = local_quadratic_gradients(xy, z, xy) if method == "cub" else None
    return Reducer(xy, z, ring, method=method, gradients=g, threshold=acc * np.ptp(z), **kw)


def _surface(r: Reducer):
    if r.method == "lin":
        return LinearInterpolant(r.xy, r.z, r.triangles)
    return CloughTocherInterpolant(r.xy, r.z, r.triangles, r.gradients, edge_rule="mean")


# --------------------------------------------------------------------------- stop rules
@pytest.mark.parametrize("method", ["lin", "cub"])
@pytest.mark.parametrize("outline, height", [("lobed", "cupped"), ("lobed", "grooved"),
                                             ("ovate", "saddle"), ("ovate", "grooved")])
def test_max_rule_holds_on_the_returned_reducer(outline, height, method):
    r = _reducer(outline, height, method).run()
    assert r.done()
    ok = ~r.blocked_mask
    assert r.errors[ok].max() <= r.threshold
    assert r.n_vertices == len(r.vertices) == len(r.ring) + len(r.inserted)
    assert len(np.unique(r.vertices)) == r.n_vertices
    # the history ends where the reducer is
    h = r.history
    assert h.n_points[0] == len(r.ring) and h.n_points[-1] == r.n_vertices
    assert h.rms_error[-1] == pytest.approx(r.rms_error, rel=1e-9)
    assert np.all(np.diff(h.n_points) == 1)              # k = 1


@pytest.mark.parametrize("method", ["lin", "cub"])
@pytest.mark.parametrize("height", CURVED)
def test_errors_are_those_of_the_rebuilt_interpolant(height, method):
    r = _reducer("lobed", height, method, acc=0.02).run()
    f = _surface(r)
    e = r.errors
    np.testing.assert_array_equal(e[r.vertices], 0.0)
    inside = ~r.outside
    direct = np.abs(r.z - f(r.xy[:, 0], r.xy[:, 1]))
    ok = inside & np.isfinite(direct)
    assert ok.sum() > 0.9 * len(e)     # the others lie outside the ring, within a spacing
    np.testing.assert_allclose(e[ok], direct[ok], rtol=0, atol=1e-9 * np.ptp(r.z))
    # outside points are measured at their projection onto the outline: never NaN
    assert np.isfinite(e).all()


@pytest.mark.parametrize("rule", ["rms", "p99"])
@pytest.mark.parametrize("method", ["lin", "cub"])
def test_rms_and_p99_rules_stop_at_the_threshold(rule, method):
    r = _reducer("lobed", "grooved", method, acc=0.002, rule=rule)
    measure = (lambda e: float(np.sqrt(np.mean(e ** 2)))) if rule == "rms" else p99
    before = []
    while not r.done():
        before.append(measure(r.errors))
        r.step()
    assert len(before) > 5
    assert measure(r.errors) <= r.threshold
    assert all(b > r.threshold for b in before)      # it stopped the first time it held
    if rule == "rms":
        assert r.rms_error == pytest.approx(measure(r.errors))
    else:
        assert r.p99_error == p99(r.errors)
        assert np.count_nonzero(r.errors > r.threshold) <= int(np.floor(0.01 * len(r.errors)))


def test_p99_definition():
    e = np.arange(1000, dtype=float)[::-1].copy()
    # at most 1 % (10 points) may exceed it
    assert p99(e) == 989.0
    assert np.count_nonzero(e > p99(e)) == 10
    assert p99(np.array([3.0, 1.0, 2.0])) == 3.0
    assert p99(np.arange(100.0)) == 98.0


# --------------------------------------------------------------------------- step and done
@pytest.mark.parametrize("k", [1, 3, 16])
def test_step_inserts_k_points_and_grows_history_by_one(k):
    r = _reducer("lobed", "grooved", "lin", acc=0.001, k=k)
    for _ in range(6):
        n0, h0 = len(r.inserted), len(r.history.n_points)
        err = r.errors
        cand = np.where(r.blocked_mask, -np.inf, err)
        cand[r.vertices] = -np.inf
        first = int(np.argmax(cand))              # the point of largest error (lowest id on ties)
        assert not r.done()
        r.step()
        assert len(r.inserted) == n0 + k
        assert len(r.history.n_points) == h0 + 1
        assert r.history.n_points[-1] == r.n_vertices
        new = r.inserted[n0:]
        assert len(set(new.tolist())) == k
        if k == 1:
            assert new[0] == first
        else:
            assert first in new
            # each pick had an error above the threshold, and was not a vertex
            assert np.all(err[new] > r.threshold)
        np.testing.assert_array_equal(r.errors[r.vertices], 0.0)


def test_k_greater_than_one_runs_to_the_rule():
    r1 = _reducer("ovate", "grooved", "lin", k=1).run()
    r8 = _reducer("ovate", "grooved", "lin", k=8).run()
    assert r8.errors[~r8.blocked_mask].max() <= r8.threshold
    assert np.all(np.diff(r8.history.n_points) <= 8)
    assert np.all(np.diff(r8.history.n_points)[:-1] == 8)
    # inserting 8 at a time cannot beat one at a time by much, and needs fewer steps
    assert len(r8.history.n_points) < len(r1.history.n_points)
    assert r8.n_vertices >= 0.9 * r1.n_vertices


def test_done_and_step_when_nothing_to_do():
    r = _reducer("ovate", "cupped", "lin", acc=1.0)
    assert r.done()
    h = len(r.history.n_points)
    r.step()
    r.run()
    assert len(r.inserted) == 0 and len(r.history.n_points) == h
    assert r.n_vertices == len(r.ring)


@pytest.mark.parametrize("method", ["lin", "cub"])
def test_run_to_goes_on_as_one_run_to_the_smaller_threshold(method):
    """``run_to`` lowers the threshold and goes on from where the greedy stopped: the same
    insertions, in the same order, as one run to the smaller threshold (the default rule's
    greedy goes on so on creased scans)."""
    once = _reducer("ovate", "grooved", method, acc=0.005).run()
    r = _reducer("ovate", "grooved", method, acc=0.01).run()
    n = r.n_vertices
    r.run_to(0.5 * r.threshold)
    assert r.n_vertices > n and r.max_error <= r.threshold
    np.testing.assert_array_equal(r.inserted, once.inserted)
    with pytest.raises(ValueError, match="threshold: must be finite and between 0"):
        r.run_to(2 * r.threshold)


@pytest.mark.parametrize("k", [1, 7])
@pytest.mark.parametrize("budget_extra", [1, 50, 123])
def test_max_points_budget(k, budget_extra):
    xy, z, ring = _leaf("lobed", "grooved")
    m = len(ring) + budget_extra
    r = Reducer(xy, z, ring, threshold=0.0, k=k, max_points=m).run()
    assert r.done()
    assert r.n_vertices == m
    assert r.errors[~r.blocked_mask].max() > 0.0     # the budget stopped it, not the rule


def test_insert_by_hand():
    r = _reducer("ovate", "saddle", "lin")
    p = int(np.argmax(r.errors))
    assert r.insert(p)
    assert not r.insert(p)                             # already a vertex
    assert not r.insert(int(r.ring[0]))
    assert r.errors[p] == 0.0
    np.testing.assert_array_equal(r.inserted, [p])


# --------------------------------------------------------------------------- exactness
@pytest.mark.parametrize("name", sorted(QUADRATICS))
@pytest.mark.parametrize("grad_source", ["exact", "local_quadratic"])
def test_cub_reproduces_quadratics_without_insertion(name, grad_source):
    fn, grad = QUADRATICS[name]
    xy, _ = leaf_points("lobed", "flat", 2000, seed=2)
    z = fn(xy[:, 0], xy[:, 1])
    ring, _ = auto_ring(xy)
    xy, z, ring, _ = restrict_to_ring(xy, z, ring)
    _, fxy = snap_xy(xy)
    z = fn(fxy[:, 0], fxy[:, 1])                       # exact on the snapped points
    g = grad(fxy[:, 0], fxy[:, 1]) if grad_source == "exact" else local_quadratic_gradients(fxy, z, fxy)
    scale = max(np.ptp(z), 1.0)
    r = Reducer(xy, z, ring, method="cub", gradients=g, threshold=1e-9 * scale).run()
    assert len(r.inserted) == 0
    assert r.max_error <= 1e-9 * scale


@pytest.mark.parametrize("name", ["flat", "tilted"])
def test_lin_reproduces_planes_without_insertion(name):
    fn, _ = QUADRATICS[name]
    xy, _ = leaf_points("lobed", "flat", 2000, seed=3)
    ring, _ = auto_ring(xy)
    xy, _, ring, _ = restrict_to_ring(xy, np.zeros(len(xy)), ring)
    _, fxy = snap_xy(xy)
    z = fn(fxy[:, 0], fxy[:, 1])
    r = Reducer(xy, z, ring, threshold=1e-10 * max(np.ptp(z), 1.0)).run()
    assert len(r.inserted) == 0
    # and a curved surface does need insertions
    r2 = Reducer(xy, 0.01 * fxy[:, 0] ** 2, ring, threshold=1e-3).run()
    assert len(r2.inserted) > 10


# --------------------------------------------------------------------------- the naive oracle
def _same_sequence(xy, z, ring, method, *, threshold, max_points):
    g = local_quadratic_gradients(xy, z, xy) if method == "cub" else None
    r = Reducer(xy, z, ring, method=method, gradients=g, threshold=threshold,
                max_points=max_points).run()
    naive = naive_reduce(xy, z, ring, method=method, gradients=g, threshold=threshold,
                         max_points=max_points)
    assert len(naive) > 20
    np.testing.assert_array_equal(r.inserted, naive)
    return r


@pytest.mark.parametrize("method", ["lin", "cub"])
@pytest.mark.parametrize("height", ["cupped", "grooved"])
def test_incremental_equals_naive_on_synthetic_lobed_leaves(height, method):
    xy, z = leaf_points("lobed", height, 3000, seed=1)
    xy, z, ring = inside_outline(xy, z)
    _same_sequence(xy, z, ring, method, threshold=0.002 * np.ptp(z),
                   max_points=len(ring) + 250)


@pytest.mark.parametrize("method", ["lin", "cub"])
@pytest.mark.parametrize("name", ["soybean_ando_1", "sugarbeet_ando_3"])
def test_incremental_equals_naive_on_real_scans(name, method):
    xy, z = scan_height_field(name)
    xy, z, ring = inside_outline(xy, z)
    assert len(xy) > 2500
    _same_sequence(xy, z, ring, method, threshold=0.0, max_points=len(ring) + 300)


def test_naive_refuses_points_outside_the_ring():
    xy, z, ring = _leaf("ovate", "cupped")
    with pytest.raises(FittingError, match="outside the initial outline"):
        naive_reduce(xy, z, ring, max_points=len(ring) + 5)


# --------------------------------------------------------------------------- history
def test_history_max_excludes_blocked_points():
    """History.max_error is the stop rule's maximum: over the points that can still be
    inserted; blocked points count in Reducer.max_error only."""
    xy, z = scan_height_field("sugarbeet_ando_3")
    ring, _ = auto_ring(xy)
    g = local_quadratic_gradients(xy, z, xy)
    r = Reducer(xy, z, ring, method="cub", gradients=g, threshold=0.01 * np.ptp(z)).run()
    if r.n_blocked == 0:
        pytest.skip("no point was blocked on this input")
    assert r.history.max_error[-1] == r.errors[~r.blocked_mask].max()
    assert r.history.max_error[-1] <= r.max_error


def test_history_max_matches_when_nothing_is_blocked():
    r = _reducer("ovate", "grooved", "cub").run()
    assert r.n_blocked == 0
    assert r.history.max_error[-1] == r.max_error
    assert r.history.max_error[0] == pytest.approx(
        Reducer(r.xy, r.z, r.ring, method="cub", gradients=r.gradients).max_error)


# --------------------------------------------------------------------------- snapping
def test_snap_xy_grid():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-3, 7, size=(500, 2))
    ixy, fxy = snap_xy(xy)
    assert ixy.min() == 0 and ixy.max() == 1 << 20
    unit = np.ptp(xy, axis=0).max() / (1 << 20)
    assert np.abs(fxy - xy).max() <= 0.5 * unit * (1 + 1e-9)
    ixy2, fxy2 = snap_xy(fxy)                       # idempotent
    np.testing.assert_array_equal(ixy2, ixy)
    with pytest.raises(FittingError, match="same"):
        snap_xy(np.ones((5, 2)))


# --------------------------------------------------------------------------- bad parameters
@pytest.fixture(scope="module")
def small():
    xy, z = leaf_points("ovate", "cupped", 300, seed=8)
    ring, _ = auto_ring(xy)
    return xy, z, ring


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"method": "quad"}, ValueError, r"method: 'quad' is not one of 'lin', 'cub'"),
    ({"rule": "mean"}, ValueError, r"rule: 'mean' is not one of 'max', 'rms', 'p99'"),
    ({"k": 0}, ValueError, "k: must be at least 1"),
    ({"threshold": -0.5}, ValueError, "threshold"),
    ({"threshold": float("nan")}, ValueError, "threshold"),
    ({"threshold": float("inf")}, ValueError, "threshold"),
    ({"method": "cub"}, ValueError, "gradients: required"),
    ({"max_points": 3}, ValueError, "max_points"),
    ({"gradients": np.zeros((5, 2))}, ValueError, r"gradients: expected shape \(300, 2\)"),
])
def test_bad_parameters(small, kwargs, exc, match):
    xy, z, ring = small
    with pytest.raises(exc, match=match):
        Reducer(xy, z, ring, **kwargs)


@pytest.mark.parametrize("make_ring, match", [
    (lambda r: r[:2], "at least 3"),
    (lambda r: np.concatenate([r, r[:1]]), "distinct"),
    (lambda r: np.concatenate([r[:-1], [10 ** 6]]), "distinct point indices"),
    (lambda r: np.concatenate([r[:-1], [-1]]), "distinct point indices"),
    (lambda r: r[::-1], "simple counter-clockwise"),
])
def test_bad_rings(small, make_ring, match):
    xy, z, ring = small
    with pytest.raises(FittingError, match=match):
        Reducer(xy, z, make_ring(ring))


def test_duplicate_xy_after_snapping(small):
    xy, z, ring = small
    xy = xy.copy()
    inner = np.setdiff1d(np.arange(len(xy)), ring)
    xy[inner[1]] = xy[inner[0]] + 1e-12               # far below the grid step
    with pytest.raises(FittingError, match="merge duplicates"):
        Reducer(xy, z, ring)


def _rolled(n=3000):
    """A leaf rolled about its midrib (x): straight along it, curved across."""
    xy, _ = leaf_points("ovate", "flat", n, seed=2)
    z = 0.02 * xy[:, 1] ** 2 + 0.001 * xy[:, 0] ** 2
    ring, _ = auto_ring(xy)
    return xy, z, ring


def test_metric_triangles_need_fewer_lin_points_and_errors_stay_exact():
    """LIN greedy with the Hessian metric: the incremental errors are still those of the
    LIN surface on its triangles, and a rolled leaf needs far fewer points."""
    from leafsurf.fitting.triangulation import lin_metric

    xy, z, ring = _rolled()
    thr = 0.01 * np.ptp(z)
    iso = Reducer(xy, z, ring, threshold=thr).run()
    aniso = Reducer(xy, z, ring, threshold=thr, metric=lin_metric(xy, z)).run()
    assert aniso.max_error <= thr and iso.max_error <= thr
    assert aniso.n_vertices < 0.75 * iso.n_vertices
    f = LinearInterpolant(aniso.xy, aniso.z, aniso.triangles)
    direct = np.abs(aniso.z - f(aniso.xy[:, 0], aniso.xy[:, 1]))
    ok = ~aniso.outside & np.isfinite(direct)
    assert ok.sum() > 0.95 * len(z)
    np.testing.assert_allclose(aniso.errors[ok], direct[ok], rtol=0, atol=1e-9 * np.ptp(z))


@pytest.mark.parametrize("metric, match", [
    (np.zeros((300, 3)), "positive definite"),
    (np.tile([1.0, 2.0, 1.0], (300, 1)), "positive definite"),
    (np.ones((299, 3)), r"metric: expected shape \(300, 3\)"),
])
def test_bad_metric(small, metric, match):
    xy, z, ring = small
    with pytest.raises(ValueError, match=match):
        Reducer(xy, z, ring, metric=metric)


def test_bad_array_shapes(small):
    xy, z, ring = small
    with pytest.raises(ValueError, match=r"z: expected shape \(300,\), got \(299,\)"):
        Reducer(xy, z[:-1], ring)
    with pytest.raises(ValueError, match=r"xy: expected shape \(n, 2\)"):
        Reducer(np.column_stack([xy, z]), z, ring)
    bad = z.copy()
    bad[5] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        Reducer(xy, bad, ring)
