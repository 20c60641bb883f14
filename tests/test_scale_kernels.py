"""The kernels that make a fit of a million points fast, each against the path it replaced,
on real scans and synthetic clouds:

* ``leafsurf.fitting._distance.mesh_distances`` (the 3D statistics): equal to the brute-force
  minimum over every triangle (trimesh's own closest point on a triangle), never more than
  what trimesh's r-tree search (the old path) found, right for points far off the mesh;
* ``leafsurf.fitting._locate.find_triangles`` (point location): matplotlib's trapezoid map's
  triangles;
* ``leafsurf.fitting._frame_kernels.normal_z`` (the fold check's steep points): numpy's
  ``einsum`` + ``eigh``, to rounding (Jacobi rotations), the same steep points;
* ``leafsurf.scans._knn.knn_query`` and ``SortedTree`` (neighbour queries in grid order, trees
  built in it): scipy's plain query, bitwise (indices: ties aside);
* the outline's inside test: shapely's ``covers`` of every point.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from scipy.spatial import cKDTree

from common import leaf_in_3d, scan_path
from leafsurf import clean, read_scan
from leafsurf.scans._knn import SortedTree, knn_query
from leafsurf.fitting._distance import mesh_distances
from leafsurf.fitting._frame_kernels import normal_z
from leafsurf.fitting._locate import find_triangles
from leafsurf.fitting.fit import _outline_and_inside, distances_3d, fit_leaf
from leafsurf.fitting.frame import fit_plane_frame
from leafsurf.fitting.interpolate import LinearInterpolant


def _brute(vertices, faces, points) -> np.ndarray:
    """Distance to the nearest triangle, every triangle tried (trimesh's exact per-triangle
    closest point)."""
    tri = vertices[faces]
    out = np.empty(len(points))
    for i, p in enumerate(points):
        cp = trimesh.triangles.closest_point(tri, np.repeat(p[None], len(tri), axis=0))
        out[i] = np.linalg.norm(cp - p, axis=1).min()
    return out


@pytest.fixture(scope="module", params=[("soybean_ando_1", "lin"), ("soybean_ando_1", "cub"),
                                        ("sugarbeet_ando_2", "lin")],
                ids=["soybean-lin", "soybean-cub", "sugarbeet-midrib"])
def real_fit(request):
    name, method = request.param
    return fit_leaf(scan_path(name), method=method, rule="max", accuracy="5%")


def test_real_fits_equal_brute_force_and_trimesh(real_fit):
    verts, faces = real_fit.mesh_arrays(
        resolution=4 if real_fit.curved_between_vertices else None)
    pts = real_fit.to_scan(real_fit.data)
    rng = np.random.default_rng(0)
    # the fitted points, and points off the surface (up to 3 leaf widths: outside the grid)
    width = float(np.ptp(pts, axis=0).max())
    off = pts[rng.integers(0, len(pts), 20)] + rng.normal(0, 1, (20, 3)) * width
    sub = np.vstack([pts[rng.integers(0, len(pts), 30)], off])
    np.testing.assert_allclose(mesh_distances(verts, faces, sub), _brute(verts, faces, sub),
                               rtol=0, atol=1e-12)
    # against the old path on every fitted point: never farther, and the same but where
    # trimesh's candidate search missed the nearest triangle (5e-8 on soybean CUB)
    new = distances_3d(real_fit, pts)
    old = trimesh.proximity.closest_point(real_fit.mesh(
        resolution=4 if real_fit.curved_between_vertices else None), pts)[1]
    assert np.all(new <= old + 1e-12)
    np.testing.assert_allclose(new, old, rtol=0, atol=1e-6)
    assert np.mean(np.abs(new - old) < 1e-12) > 0.99


@pytest.mark.parametrize("seed", [0, 1])
def test_synthetic_meshes_equal_brute_force(seed):
    """A crumpled sheet with slivers and zero-area triangles, points near and far."""
    rng = np.random.default_rng(seed)
    g = np.linspace(0, 10, 9)
    x, y = np.meshgrid(g, g)
    z = np.sin(x) * np.cos(y) + rng.normal(0, 0.3, x.shape)
    v = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    idx = np.arange(81).reshape(9, 9)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    f = np.vstack([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    # degenerate: a zero-area triangle (a repeated vertex) and a collinear one, far off
    v = np.vstack([v, [[20, 20, 5], [21, 21, 5], [22, 22, 5]]])
    f = np.vstack([f, [[81, 81, 82], [81, 82, 83]]])
    pts = np.vstack([rng.uniform(-2, 12, (150, 3)) * [1, 1, 0.3],
                     rng.uniform(-40, 60, (50, 3)), [[21.5, 21.5, 6.0]]])
    np.testing.assert_allclose(mesh_distances(v, f, pts), _brute(v, f, pts), rtol=0,
                               atol=1e-12)
    # the visiting order changes nothing, bit for bit; a non-permutation is refused
    d0 = mesh_distances(v, f, pts)
    assert np.array_equal(mesh_distances(v, f, pts, order=rng.permutation(len(pts))), d0)
    assert np.array_equal(mesh_distances(v, f, pts, order=np.arange(len(pts))), d0)
    with pytest.raises(ValueError, match="order"):
        mesh_distances(v, f, pts, order=np.zeros(len(pts), int))


def test_single_triangle_and_bad_input():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    f = np.array([[0, 1, 2]])
    d = mesh_distances(v, f, np.array([[0.2, 0.2, 3.0], [2.0, 0.0, 0.0], [-1, -1, 0]]))
    np.testing.assert_allclose(d, [3.0, 1.0, np.sqrt(2.0)], atol=1e-15)
    assert mesh_distances(v, f, np.empty((0, 3))).shape == (0,)
    with pytest.raises(ValueError, match="faces"):
        mesh_distances(v, np.array([[0, 1, 3]]), v)
    with pytest.raises(ValueError, match="points"):
        mesh_distances(v, f, np.zeros((2, 2)))


def test_point_location_equals_the_trapezoid_map(real_fit):
    """Every fitted point, points outside, and a clockwise copy of the triangles."""
    vxy, tri = real_fit.vertices[:, :2], real_fit.triangles
    rng = np.random.default_rng(1)
    lo, hi = vxy.min(axis=0), vxy.max(axis=0)
    q = np.vstack([real_fit.data[:, :2], rng.uniform(lo - 2, hi + 2, (3000, 2)),
                   vxy[:50] + 1e-3])
    old = LinearInterpolant(vxy, np.zeros(len(vxy)), tri).find_triangle(q)
    new = find_triangles(vxy, tri, q[:, 0], q[:, 1])
    assert np.array_equal(new, old)
    assert np.array_equal(find_triangles(vxy, tri[:, ::-1], q[:, 0], q[:, 1]), old)


@pytest.mark.parametrize("name", ["soybean_ando_1", "sugarbeet_ando_2", "maize_4dplantreg_0313_leaf1"])
def test_normals_and_neighbour_queries_equal_the_old_path(name):
    pts = clean(read_scan(scan_path(name)))[0].points
    q = fit_plane_frame(pts).to_local(pts)
    tree = cKDTree(q)
    d0, nb0 = tree.query(q, k=12, workers=-1)
    d1, nb1 = knn_query(tree, q, 12)
    assert np.array_equal(d0, d1) and np.array_equal(nb0, nb1)
    nbp = q[nb0] - q[nb0].mean(axis=1, keepdims=True)
    _, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", nbp, nbp))
    nz = normal_z(np.ascontiguousarray(q), nb0)
    assert np.allclose(np.abs(nz), np.abs(vec[:, 2, 0]), rtol=0, atol=1e-12)
    assert np.array_equal(np.abs(nz) < 0.2, np.abs(vec[:, 2, 0]) < 0.2)
    d2, nb2 = SortedTree(q).self_knn(12)
    assert np.array_equal(d2, d0)
    assert np.mean(nb2 == nb0) > 0.999          # (the rest: neighbours at equal distances)


def test_neighbour_query_of_a_large_random_cloud_and_the_inside_test():
    """Above knn_query's threshold (grid order used); the inside test against covers."""
    import shapely

    pts = leaf_in_3d("ovate", "cupped", 30_000, seed=4)
    pts = pts[np.random.default_rng(0).permutation(len(pts))]
    tree = cKDTree(pts)
    for kw in ({}, {"distance_upper_bound": 0.2}):
        d0, i0 = tree.query(pts, k=9, workers=-1, **kw)
        d1, i1 = knn_query(tree, pts, 9, **kw)
        assert np.array_equal(d0, d1) and np.array_equal(i0, i1)
        d2, i2 = SortedTree(pts).self_knn(9, **kw)   # (random coordinates: no ties)
        assert np.array_equal(d0, d2) and np.array_equal(i0, i2)
    st = SortedTree(pts)
    x = pts[::97] + 0.01
    d3, i3 = st.query(x, 5)
    d0, i0 = tree.query(x, k=5)
    assert np.array_equal(d0, d3) and np.array_equal(i0, i3)
    balls = st.ball(x, 0.3)
    assert all(np.array_equal(np.sort(b), sorted(a)) for a, b in
               zip(tree.query_ball_point(x, 0.3), balls))
    pairs = st.to_input(st.tree.query_pairs(0.05, output_type="ndarray"))
    assert set(map(tuple, np.sort(pairs, axis=1).tolist())) == tree.query_pairs(0.05)
    xy = fit_plane_frame(pts).to_local(pts)[:, :2]
    from leafsurf.fitting.outline import leaf_outline

    _, inside = _outline_and_inside(xy)
    outline = leaf_outline(xy)
    old = shapely.covers(outline.polygon.buffer(0.5 * outline.alpha / 2.5), shapely.points(xy))
    old[outline.indices] = True
    assert np.array_equal(inside, old)
