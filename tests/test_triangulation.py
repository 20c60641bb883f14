"""Tests of leafsurf.fitting.triangulation (constrained Delaunay inside the outline) and the exact
predicates of leafsurf.fitting._tin.

Every triangulation checked here is counter-clockwise, tiles the outline polygon exactly (the
doubled areas are summed in integers on the snapped grid), keeps every outline edge, and is
constrained Delaunay (checked in rational arithmetic); on inputs without ties it is unique,
so it does not depend on insertion order and equals scipy's Delaunay for a convex outline.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from scipy.spatial import ConvexHull, Delaunay

from common import (canonical_triangles, doubled_area_int, doubled_polygon_area_int,
                    incircle_exact, integer_circle_points, leaf_points, orient_exact,
                    restrict_to_ring, auto_ring)
from leafsurf import FittingError
from leafsurf.fitting._tin import incircle, orient
from leafsurf.fitting.outline import leaf_outline
from leafsurf.fitting.reduce import snap_xy
from leafsurf.fitting.triangulation import (MAX_ANISOTROPY, Triangulation, is_constrained_delaunay,
                                    lin_metric, triangulate)


def _on_closed_segment(ixy, a, b, p) -> bool:
    pa, pb, pp = ixy[a].tolist(), ixy[b].tolist(), ixy[p].tolist()
    if orient_exact(pa, pb, pp) != 0:
        return False
    return (min(pa[0], pb[0]) <= pp[0] <= max(pa[0], pb[0])
            and min(pa[1], pb[1]) <= pp[1] <= max(pa[1], pb[1]))


def check_triangulation(tri: Triangulation, xy: np.ndarray, ring, interior, *,
                        delaunay: bool = True):
    """The invariants every triangulation inside an outline must satisfy (and, unless
    ``delaunay=False``, the empty-circle property)."""
    ring = np.asarray(ring)
    ixy, fxy = snap_xy(xy)
    np.testing.assert_array_equal(tri.points, fxy)
    T = tri.triangles
    # counter-clockwise, exactly (integer grid), and so positive float areas
    p = ixy[T].astype(object)
    cross = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - \
            (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])
    assert all(c > 0 for c in cross)
    assert np.all(tri.areas > 0)
    # the triangles tile the polygon: exact area, Euler count, every point used
    assert doubled_area_int(ixy, T) == doubled_polygon_area_int(ixy, ring)
    assert tri.area == pytest.approx(shapely.Polygon(fxy[ring]).area, rel=1e-12)
    used = set(np.unique(T).tolist())
    assert used == set(ring.tolist()) | set(np.asarray(interior, int).tolist())
    # neighbours are mutual, -1 only on the outline
    for t, nb in enumerate(tri.neighbors.tolist()):
        for k, u in enumerate(nb):
            if u >= 0:
                assert t in tri.neighbors[u]
                shared = set(T[t].tolist()) - {int(T[t, k])}
                assert shared <= set(T[u].tolist())
    # every outline edge is made of boundary edges (split only at points lying on it)
    bnd = [tuple(e) for e in tri.boundary_edges.tolist()]
    assert len(set(bnd)) == len(bnd)
    covered = {i: [] for i in range(len(ring))}
    for a, b in bnd:
        hits = [i for i in range(len(ring)) if _on_closed_segment(ixy, ring[i], ring[(i + 1) % len(ring)], a)
                and _on_closed_segment(ixy, ring[i], ring[(i + 1) % len(ring)], b)]
        assert len(hits) == 1, f"boundary edge {(a, b)} is not on the outline"
        covered[hits[0]].append((a, b))
    for i, edges in covered.items():
        u, v = ring[i], ring[(i + 1) % len(ring)]
        # the pieces chain from u to v in the outline's direction
        nxt = dict(edges)
        w, steps = u, 0
        while w != v:
            w = nxt[w]
            steps += 1
        assert steps == len(edges)
    if delaunay:
        assert is_constrained_delaunay(tri)
    return ixy


# --------------------------------------------------------------------------- leaves
def _grid_leaf():
    xy, z = leaf_points("ovate", "flat", 1500, grid=True, seed=0)
    o = leaf_outline(xy)
    xy, _, ring, _ = restrict_to_ring(xy, z, o.indices)
    return xy, ring


def test_regular_grid_leaf():
    """Many co-circular quadruples and collinear triples: still a valid, exact CDT."""
    xy, ring = _grid_leaf()
    interior = np.setdiff1d(np.arange(len(xy)), ring)
    tri = triangulate(xy, ring, interior=interior)
    check_triangulation(tri, xy, ring, interior)
    # with no point on an outline edge, the boundary is exactly the ring
    assert set(map(tuple, tri.boundary_edges.tolist())) == \
        {(int(ring[i]), int(ring[(i + 1) % len(ring)])) for i in range(len(ring))}
    assert len(tri.triangles) == 2 * len(xy) - len(ring) - 2


@pytest.mark.parametrize("seed", [0, 1])
def test_lobed_leaf_no_triangle_bridges_lobes(seed):
    xy, z = leaf_points("lobed", "cupped", 2500, seed=seed)
    ring, _ = auto_ring(xy)
    xy, _, ring, _ = restrict_to_ring(xy, z, ring)
    interior = np.setdiff1d(np.arange(len(xy)), ring)
    tri = triangulate(xy, ring, interior=interior)
    check_triangulation(tri, xy, ring, interior)
    poly = shapely.Polygon(tri.points[ring])
    c = tri.points[tri.triangles].mean(axis=1)
    assert shapely.contains_xy(poly, c[:, 0], c[:, 1]).all()
    # and the ring alone (ear clipping + flips) too
    tri0 = triangulate(xy, ring)
    check_triangulation(tri0, xy, ring, [])
    c0 = tri0.points[tri0.triangles].mean(axis=1)
    assert shapely.contains_xy(poly, c0[:, 0], c0[:, 1]).all()
    assert len(tri0.triangles) == len(ring) - 2


def _square_with_points_on_edges():
    corners = [(0, 0), (8, 0), (8, 8), (0, 8)]
    on_edges = [(2, 0), (5, 0), (7, 0), (8, 3), (8, 4), (4, 8), (1, 8), (0, 6), (0, 1)]
    on_diagonal = [(1, 1), (2, 2), (4, 4), (6, 6), (7, 7), (3, 5), (5, 3)]
    xy = np.array(corners + on_edges + on_diagonal, float)
    return xy, np.arange(4), np.arange(4, len(xy))


@pytest.mark.parametrize("order", ["given", "reversed", "shuffled"])
def test_points_exactly_on_outline_edges_and_diagonal(order):
    xy, ring, interior = _square_with_points_on_edges()
    if order == "reversed":
        interior = interior[::-1]
    elif order == "shuffled":
        interior = np.random.default_rng(3).permutation(interior)
    tri = triangulate(xy, ring, interior=interior)
    check_triangulation(tri, xy, ring, interior)
    # the outline is split exactly at the points on it: 4 + 9 boundary edges
    assert len(tri.boundary_edges) == 4 + 9
    assert tri.area == 64.0


def test_rotated_ring_start_gives_same_triangulation():
    xy, z = leaf_points("ovate", "saddle", 800, seed=4)
    ring, _ = auto_ring(xy)
    xy, _, ring, _ = restrict_to_ring(xy, z, ring)
    interior = np.setdiff1d(np.arange(len(xy)), ring)
    a = triangulate(xy, ring, interior=interior)
    b = triangulate(xy, np.roll(ring, 7), interior=interior)
    assert canonical_triangles(a.triangles) == canonical_triangles(b.triangles)


@pytest.mark.parametrize("outline, seed", [("lobed", 5), ("ovate", 6)])
def test_insertion_order_independence(outline, seed):
    xy, z = leaf_points(outline, "cupped", 1500, seed=seed)
    ring, _ = auto_ring(xy)
    xy, _, ring, _ = restrict_to_ring(xy, z, ring)
    interior = np.setdiff1d(np.arange(len(xy)), ring)
    rng = np.random.default_rng(seed)
    sets = []
    for _ in range(2):
        tri = triangulate(xy, ring, interior=rng.permutation(interior))
        sets.append(canonical_triangles(tri.triangles))
    check_triangulation(tri, xy, ring, interior)
    assert sets[0] == sets[1]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_convex_ring_equals_scipy_delaunay(seed):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-20, 30, size=(600, 2))
    _, fxy = snap_xy(xy)
    ring = ConvexHull(fxy).vertices            # counter-clockwise in 2-D
    interior = np.setdiff1d(np.arange(len(xy)), ring)
    tri = triangulate(xy, ring, interior=interior)
    check_triangulation(tri, xy, ring, interior)
    ref = Delaunay(tri.points).simplices
    p = tri.points[ref]
    cw = ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
          - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])) < 0
    ref[cw] = ref[cw][:, [0, 2, 1]]
    assert canonical_triangles(tri.triangles) == canonical_triangles(ref)


def test_is_constrained_delaunay_detects_a_flipped_edge():
    xy = np.array([[0.0, 0.0], [4.0, 0.0], [4.5, 3.0], [0.0, 3.5]])
    tri = triangulate(xy, [0, 1, 2, 3])
    assert is_constrained_delaunay(tri)
    (a, b, c), (d, e, f) = tri.triangles.tolist()
    shared = sorted(set((a, b, c)) & set((d, e, f)))
    other = sorted(set(range(4)) - set(shared))
    # the other diagonal, both triangles counter-clockwise
    t1 = [other[0], shared[0], other[1]]
    t2 = [other[1], shared[1], other[0]]
    flipped = []
    for t in (t1, t2):
        q = tri.points[t]
        cr = (q[1, 0] - q[0, 0]) * (q[2, 1] - q[0, 1]) - (q[1, 1] - q[0, 1]) * (q[2, 0] - q[0, 0])
        flipped.append(t if cr > 0 else t[::-1])
    nb = np.array([[-1, -1, -1], [-1, -1, -1]])
    for i, t in enumerate(flipped):
        for k in range(3):
            if set(t) - {t[k]} == set(other):
                nb[i, k] = 1 - i
    bad = Triangulation(tri.points, np.array(flipped), nb)
    assert not is_constrained_delaunay(bad)


def test_triangulate_input_errors():
    xy, ring, _ = _square_with_points_on_edges()
    with pytest.raises(FittingError, match="at least 3"):
        triangulate(xy, [0, 1])
    with pytest.raises(FittingError, match="distinct"):
        triangulate(xy, [0, 1, 1, 2])
    with pytest.raises(FittingError, match="simple counter-clockwise"):
        triangulate(xy, [0, 3, 2, 1])                 # clockwise
    with pytest.raises(ValueError, match=r"xy: expected shape \(n, 2\)"):
        triangulate(np.zeros((5, 3)), [0, 1, 2])


# --------------------------------------------------------------------------- predicates
N = 1 << 20


def _check_orient(a, b, c):
    assert orient(*a, *b, *c) == orient_exact(a, b, c), (a, b, c)


def _check_incircle(a, b, c, d):
    if orient_exact(a, b, c) < 0:
        b, c = c, b
    if orient_exact(a, b, c) == 0:
        return
    assert incircle(*a, *b, *c, *d) == incircle_exact(a, b, c, d), (a, b, c, d)


def test_predicates_random_integer_points():
    rng = np.random.default_rng(0)
    v = rng.integers(0, N + 1, size=(3000, 8)).tolist()
    for a0, a1, b0, b1, c0, c1, d0, d1 in v:
        _check_orient((a0, a1), (b0, b1), (c0, c1))
        _check_incircle((a0, a1), (b0, b1), (c0, c1), (d0, d1))


def test_orient_collinear_and_near_collinear():
    rng = np.random.default_rng(1)
    for _ in range(2000):
        a = rng.integers(0, N // 2, 2)
        step = rng.integers(-(N // 8), N // 8, 2)
        t, s = rng.integers(1, 4, 2)
        b, c = a + t * step, a + (t + s) * step
        if np.any(np.concatenate([b, c]) < 0) or np.any(np.concatenate([b, c]) > N):
            continue
        a, b, c = (tuple(int(x) for x in p) for p in (a, b, c))
        assert orient(*a, *b, *c) == 0
        for dx, dy in ((1, 0), (0, 1), (-1, 0), (0, -1)):
            c2 = (c[0] + dx, c[1] + dy)
            if 0 <= c2[0] <= N and 0 <= c2[1] <= N:
                _check_orient(a, b, c2)


@pytest.mark.parametrize("radius", [5525, 480675])
def test_incircle_exactly_cocircular_and_near(radius):
    """Lattice points on a circle of Pythagorean radius: exactly co-circular quadruples
    (result 0), and the fourth point moved by one grid step (the exact sign)."""
    pts = integer_circle_points(radius)
    assert len(pts) >= 36
    centre = (N // 2, N // 2)
    P = [(centre[0] + x, centre[1] + y) for x, y in pts]
    assert all(0 <= c <= N for p in P for c in p)
    rng = np.random.default_rng(radius)
    for _ in range(1500):
        i, j, k, m = np.sort(rng.choice(len(P), 4, replace=False))
        a, b, c, d = P[i], P[j], P[k], P[m]           # a, b, c counter-clockwise by angle
        assert orient_exact(a, b, c) == 1
        assert incircle(*a, *b, *c, *d) == 0
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1)):
            _check_incircle(a, b, c, (d[0] + dx, d[1] + dy))


def test_incircle_at_grid_extremes():
    corners = [(0, 0), (N, 0), (N, N), (0, N)]
    assert incircle(*corners[0], *corners[1], *corners[2], *corners[3]) == 0
    assert incircle(*corners[0], *corners[1], *corners[2], N // 2, N // 2) == 1
    assert incircle(*corners[0], *corners[1], *corners[2], N - 1, N) == 1
    assert incircle(0, 0, N, 0, N, N, 0, N - 1) == 1
    _check_incircle((0, 0), (N, 1), (N, N), (0, N))
    # near-degenerate slivers across the whole grid
    rng = np.random.default_rng(9)
    for _ in range(2000):
        x = rng.integers(0, N + 1, 4)
        a, b, c = (int(x[0]), 0), (N, int(x[1])), (int(x[2]), N)
        d = (0, int(x[3]))
        _check_incircle(a, b, c, d)
        _check_orient(a, b, d)


# --------------------------------------------------------------------------- anisotropic metric
def _tensor(m):
    return np.array([[m[0], m[1]], [m[1], m[2]]])


@pytest.mark.parametrize("name, z, big", [
    ("rolled", lambda x, y: 0.02 * y ** 2, [0, 1]),          # straight along x
    ("rolled diagonally", lambda x, y: 0.01 * (x + y) ** 2, [1, 1]),
    ("bowl", lambda x, y: 0.01 * (x ** 2 + y ** 2), None),
    ("saddle", lambda x, y: 0.01 * (x ** 2 - y ** 2), None),   # |H| is round
    ("plane", lambda x, y: 0.3 * x - 0.1 * y, None),
])
def test_lin_metric_of_known_surfaces(name, z, big):
    rng = np.random.default_rng(3)
    xy = rng.uniform(-20, 20, (800, 2))
    m = lin_metric(xy, z(*xy.T))
    assert m.shape == (800, 3)
    for t in m[::37]:
        M = _tensor(t)
        assert np.linalg.det(M) == pytest.approx(1.0, rel=1e-9)
        lam, vec = np.linalg.eigh(M)
        if big is None:
            np.testing.assert_allclose(lam, [1, 1], rtol=1e-6)
        else:
            assert lam[1] / lam[0] == pytest.approx(MAX_ANISOTROPY, rel=1e-6)
            d = np.asarray(big, float) / np.linalg.norm(big)
            assert abs(vec[:, 1] @ d) == pytest.approx(1.0, abs=1e-6)
    assert np.allclose(lin_metric(xy, z(*xy.T), max_anisotropy=1.0), [1, 0, 1])


def test_lin_metric_bad_input():
    xy = np.random.default_rng(0).random((50, 2))
    for bad in (0.5, float("nan"), "x"):
        with pytest.raises(ValueError, match="max_anisotropy"):
            lin_metric(xy, xy[:, 0], max_anisotropy=bad)
    with pytest.raises(ValueError, match=r"z: expected shape \(50,\), got \(49,\)"):
        lin_metric(xy, xy[:-1, 0])


def _rolled_leaf(n=3000, seed=0):
    xy, _ = leaf_points("ovate", "flat", n, seed=seed)
    z = 0.02 * (xy[:, 1]) ** 2 + 0.001 * xy[:, 0] ** 2
    ring, _ = auto_ring(xy)
    xy, z, ring, _ = restrict_to_ring(xy, z, ring)
    return xy, z, ring


def _edges(tri):
    T = tri.triangles
    e = np.vstack([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
    return tri.points[e[:, 1]] - tri.points[e[:, 0]]


def test_metric_triangulation_is_valid_and_follows_the_metric():
    """Under the metric of a leaf rolled about its midrib the triangles are long along it,
    and still a valid triangulation of the outline (not Euclidean-Delaunay)."""
    xy, z, ring = _rolled_leaf()
    inner = np.setdiff1d(np.arange(len(xy)), ring)[::10]
    met = lin_metric(xy, z)
    aniso = triangulate(xy, ring, interior=inner, metric=met)
    check_triangulation(aniso, xy, ring, inner, delaunay=False)
    iso = triangulate(xy, ring, interior=inner)
    assert not is_constrained_delaunay(aniso)

    def along_over_across(tri):
        d = np.abs(_edges(tri))
        return np.median(d[:, 0]) / np.median(d[:, 1])

    assert along_over_across(aniso) > 2 * along_over_across(iso)


def test_identity_metric_is_delaunay():
    rng = np.random.default_rng(4)
    xy = rng.random((400, 2))
    ring = ConvexHull(xy).vertices
    inner = np.setdiff1d(np.arange(len(xy)), ring)
    a = triangulate(xy, ring, interior=inner, metric=np.tile([1.0, 0.0, 1.0], (400, 1)))
    b = triangulate(xy, ring, interior=inner)
    assert canonical_triangles(a.triangles) == canonical_triangles(b.triangles)


# --------------------------------------------------------------------------- fast paths
def _denoised_scan(name: str, with_ring: bool = False):
    """A shared scan's points inside their initial ring and its denoised heights (the
    reduction's input: smooth, as the metric wants)."""
    from common import scan_height_field
    from leafsurf.fitting.denoise import denoise

    xy, z = scan_height_field(name)
    ring, _ = auto_ring(xy)
    xy, z, ring, _ = restrict_to_ring(xy, z, ring)
    smooth = denoise(np.column_stack([xy, z])).z_smooth
    z = np.where(np.isfinite(smooth), smooth, z)
    return (xy, z, ring) if with_ring else (xy, z)


def test_polygon_without_interior_points_is_the_reducers_setup():
    """triangulate() of a polygon alone (the decimation's star polygons) runs the ear
    clipping and flips directly: the same triangles, neighbours and snapped points as the
    Reducer's set-up, and the same errors, on 2,000 random polygons (a third on a coarse
    grid: collinear and duplicate corners)."""
    from leafsurf.fitting.reduce import Reducer

    rng = np.random.default_rng(0)
    n_err = 0
    for trial in range(2000):
        k = int(rng.integers(3, 12))
        a = np.sort(rng.random(k)) * 2 * np.pi
        xy = np.column_stack([np.cos(a), np.sin(a)]) * (0.5 + rng.random((k, 1)))
        xy *= 100 * rng.random()
        if trial % 3 == 0:
            xy = np.round(xy)
        try:
            fast, e_fast = triangulate(xy, np.arange(k)), None
        except FittingError as e:
            fast, e_fast = None, str(e)
        try:
            red, e_red = Reducer(xy, np.zeros(k), np.arange(k), threshold=-1.0), None
        except FittingError as e:
            red, e_red = None, str(e)
        assert e_fast == e_red
        if e_fast:
            n_err += 1
            continue
        np.testing.assert_array_equal(fast.triangles, red.triangles)
        np.testing.assert_array_equal(fast.neighbors, red.neighbors)
        np.testing.assert_array_equal(fast.points, red.xy)
    assert 20 < n_err < 500                          # (both kinds of input were tried)


def test_triangulation_of_a_reducers_points_on_its_grid():
    """The prefix meshes of the compact fit (a few of a Reducer's points triangulated on its
    grid) are the triangulations of the same points among all of the scan's (the Reducer
    that built them before): soybean_ando_1, every 7th prefix, under the metric."""
    from leafsurf.fitting.approximate import compact_triangulation
    from leafsurf.fitting.fit import _prefix_mesh
    from leafsurf.fitting.reduce import Reducer

    xy, z = _denoised_scan("soybean_ando_1")
    met = lin_metric(xy, z)
    ring = _denoised_scan("soybean_ando_1", with_ring=True)[2]
    red = Reducer(xy, z, ring, threshold=0.01 * np.ptp(z), metric=met).run()
    assert red.n_vertices > 150
    for n in range(len(ring), red.n_vertices + 1, 7):
        order = red.vertices[:n]
        whole = triangulate(xy, ring, interior=order[len(ring):], metric=met)
        ids, tris = compact_triangulation(whole.triangles)
        got = _prefix_mesh(red, n, xy)
        np.testing.assert_array_equal(got[0], ids)
        np.testing.assert_array_equal(got[1], tris)
        np.testing.assert_array_equal(got[2], whole.points[ids])


def test_metric_computed_on_request_is_lin_metric():
    """LinMetric's rows are lin_metric's bit for bit, whatever rows are asked for together;
    a greedy reduction that asks for them as it inserts points (and its heap's candidates
    in batches) builds the same triangulation as with all of them, from a fraction."""
    from leafsurf.fitting.reduce import Reducer
    from leafsurf.fitting.triangulation import LinMetric

    xy, z, ring = _denoised_scan("sugarbeet_ando_1", with_ring=True)
    full = lin_metric(xy, z)
    lazy = LinMetric(xy, z)
    rng = np.random.default_rng(2)
    for size in (1, 2, 17, 500):
        ids = rng.choice(len(xy), size, replace=False)
        np.testing.assert_array_equal(lazy[ids], full[ids])
        np.testing.assert_array_equal(lazy.row(int(ids[0])), full[ids[0]])
    thr = 0.01 * np.ptp(z)
    whole = Reducer(xy, z, ring, threshold=thr, metric=lin_metric(xy, z)).run()
    lazy = LinMetric(xy, z)
    red = Reducer(xy, z, ring, threshold=thr, metric=lazy).run()
    np.testing.assert_array_equal(red.vertices, whole.vertices)
    np.testing.assert_array_equal(red.triangles, whole.triangles)
    np.testing.assert_array_equal(red.history.max_error, whole.history.max_error)
    assert lazy.n_computed < 0.3 * len(xy)
    np.testing.assert_array_equal(red.metric[red.vertices], whole.metric[red.vertices])
    with pytest.raises(ValueError, match="max_anisotropy"):
        LinMetric(xy, z, max_anisotropy=0.5)
