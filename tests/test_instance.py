"""Tests for leafsurf.library.instance: scaling, bending, twist, curl, frames and the cache."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from leafsurf.library.instance import (TEMPLATE_TO_SURFACE, FoldError, SharedLeafMesh, SharedMeshError,
                               _deform, cache_info, clear_cache, instance, measured_turning,
                               to_turtle_frame)
from leafsurf.lsystem import interpret
from common import SCAN_DIR

SCANS = str(SCAN_DIR)


@pytest.fixture(scope="session")
def templates():
    from leafsurf.fitting.fit import fit_leaf
    from leafsurf.library.template import template_from_fit

    out = {}
    # the sugar beet at 3 % of its z-range over the plane (13.8 mm): 0.41 mm, about what 5 %
    # of its midrib-frame heights (8.5 mm) was; at 5 % (39 points, 0.69 mm) the combined
    # bend-twist-curl below changes its area by 1.2 % (measured)
    for key, scan, method, acc in [("soy_cub", "soybean_ando_1", "cub", "5%"),
                                   ("soy_lin", "soybean_ando_1", "lin", "5%"),
                                   ("beet_cub", "sugarbeet_ando_4", "cub", "3%")]:
        fit = fit_leaf(f"{SCANS}/{scan}.xyz", method=method, accuracy=acc)
        out[key] = template_from_fit(fit, species=scan.split("_")[0])
    return out


def _res(key):
    return 4 if key.endswith("lin") else None


def _midrib_length(t, L=1.0, **kw):
    """Length of the instanced midrib: relief points (s, 0, h0(s)) placed with the blade."""
    from leafsurf.library.instance import _deform, _midrib_height

    s = np.linspace(0.0, 1.0, 401)
    mid = np.column_stack([s, 0 * s, _midrib_height(t, s)])
    pts, _ = t.flat_mesh(resolution=4)
    a = dict(bend=0.0, twist=0.0, curl=0.0, profile="uniform", bending="keep", width_scale=1.0)
    a.update(kw)
    xyz, _ = _deform(t, np.vstack([pts, mid]), **a)
    return float(np.linalg.norm(np.diff(xyz[len(pts):], axis=0), axis=1).sum())


# --------------------------------------------------------------------------- reference state
@pytest.mark.parametrize("key", ["soy_cub", "soy_lin", "beet_cub"])
@pytest.mark.parametrize("bending", ["keep", "remove"])
def test_no_deformation_is_the_template_mesh(templates, key, bending):
    t = templates[key]
    m = instance(t, 10.0, bending=bending)
    ref = t.mesh(bending=bending, resolution=4 if t.method == "cub" else None)
    assert m.faces.shape == ref.faces.shape
    # the spine is integrated from the measured frames: ~1e-4 of the length at most
    assert np.abs(m.vertices / 10.0 - ref.vertices).max() < 2e-3
    assert m.area / 100.0 == pytest.approx(ref.area, rel=2e-3)


@pytest.mark.parametrize("bending", ["keep", "remove"])
def test_scaling_length_and_width(templates, bending):
    t = templates["soy_cub"]
    a = instance(t, 1.0, bending=bending)
    b = instance(t, 7.5, bending=bending)
    np.testing.assert_allclose(b.vertices, 7.5 * a.vertices, atol=1e-12)
    w = 2.0 * 7.5 * t.aspect
    c = instance(t, 7.5, width=w, bending=bending)       # t scaled only
    # exactly for the leaf as measured; the straightened one has its sections' areas kept
    # (the area correction depends on the width a little)
    tol = 1e-12 if bending == "keep" else 0.01 * 7.5
    np.testing.assert_allclose(c.vertices[:, 1], 2.0 * b.vertices[:, 1], atol=2 * tol)
    np.testing.assert_allclose(c.vertices[:, [0, 2]], b.vertices[:, [0, 2]], atol=tol)
    extent = np.ptp(b.vertices[:, 1])
    assert extent == pytest.approx(7.5 * t.aspect, rel=0.05)   # template width = max width


def test_uvs_and_normals(templates):
    """(v was t / width + 0.5: 0.27-1.31 on soybean_ando_4, whose midrib is off-centre;
    textures wrapped at the margin)"""
    from leafsurf.library.store import Library

    t = templates["soy_cub"]
    m = instance(t, 3.0, bend=40)
    uv = m.visual.uv
    pts, _ = t.flat_mesh(resolution=4)
    np.testing.assert_allclose(uv[:, 0], np.clip(pts[:, 0], 0, 1))
    half = max(np.abs(t.vertices[:, 1]).max(), np.abs(t.outline[:, 1]).max())
    np.testing.assert_allclose(uv[:, 1], 0.5 + pts[:, 1] / (2 * half))
    for tmpl in Library.bundled()["soybean"]:
        uv = tmpl.instance(100.0).visual.uv
        assert uv.min() >= 0 and uv.max() <= 1
        assert min(uv[:, 1].min(), 1 - uv[:, 1].max()) < 0.02     # the farther margin
    assert np.allclose(np.linalg.norm(m.vertex_normals, axis=1), 1.0)
    flat = instance(t, 3.0, bending="remove")
    assert np.mean(flat.vertex_normals[:, 2]) > 0.8        # adaxial side is +z


# --------------------------------------------------------------------------- isometry
AREA_OK = [  # (template, options): blade area within 0.5 % of the undeformed one
    ("soy_lin", dict(bend=30)), ("soy_lin", dict(bend=60)), ("soy_lin", dict(twist=45)),
    ("soy_lin", dict(curl=45)), ("soy_lin", dict(curl=90)),
    ("soy_cub", dict(bend=30)), ("soy_cub", dict(bend=60)), ("soy_cub", dict(twist=45)),
    ("soy_cub", dict(curl=45)), ("soy_cub", dict(curl=90)),
    ("beet_cub", dict(bend=90)), ("beet_cub", dict(bend=-90)), ("beet_cub", dict(twist=90)),
    ("beet_cub", dict(curl=90)), ("beet_cub", dict(bend=60, twist=45)),
    ("beet_cub", dict(bend=115, twist=57, curl=46)),
    # the strongly cupped soybean (margins ~0.2 L above the midrib), bends to 180 degrees
    # (the sections' exact-area correction in leafsurf.library.instance)
    ("soy_lin", dict(bend=90)), ("soy_lin", dict(bend=180)),
    ("soy_lin", dict(bend=180, bend_profile="tip")), ("soy_lin", dict(bend=-90)),
    ("soy_cub", dict(bend=90)), ("soy_cub", dict(bend=180)),
    ("soy_cub", dict(twist=90)), ("soy_cub", dict(bend=-90)),
    ("soy_cub", dict(bend=115, twist=57, curl=46)),
    ("beet_cub", dict(bend=180, bending="remove")),
]


@pytest.mark.parametrize("key,kw", AREA_OK)
def test_area_preserved(templates, key, kw):
    t = templates[key]
    base = instance(t, 2.0, resolution=_res(key), bending=kw.get("bending", "keep"))
    m = instance(t, 2.0, resolution=_res(key), **kw)
    assert abs(m.area / base.area - 1) < 0.005


@pytest.mark.parametrize("key", ["soy_cub", "beet_cub"])
@pytest.mark.parametrize("kw", [dict(bend=np.pi / 2), dict(bend=-np.pi / 2),
                                dict(twist=np.pi / 2), dict(curl=np.pi / 4),
                                dict(bend=2.0, twist=1.0, curl=0.6)])
def test_midrib_length_preserved(templates, key, kw):
    t = templates[key]
    assert _midrib_length(t, **kw) == pytest.approx(_midrib_length(t), rel=1e-3)


def test_bend_angle_of_a_flat_straightened_leaf(templates):
    # uniform 90 degree droop of the straightened LIN leaf: the tip lies ~ on the quarter
    # circle of radius 2/pi (the midrib's relief h0 lifts it a little)
    t = templates["soy_lin"]
    from leafsurf.library.instance import _deform, _midrib_height

    s = np.linspace(0, 1, 201)
    mid = np.column_stack([s, 0 * s, 0 * s + _midrib_height(t, s)])
    pts, _ = t.flat_mesh(resolution=4)
    xyz, _ = _deform(t, np.vstack([pts, mid]), width_scale=1.0, bend=np.pi / 2,
                     profile="uniform", bending="remove", twist=0.0, curl=0.0)
    m = xyz[len(pts):]
    tan_tip = m[-1] - m[-2]
    tan_base = m[1] - m[0]
    ang = np.degrees(np.arccos(tan_tip @ tan_base / np.linalg.norm(tan_tip)
                               / np.linalg.norm(tan_base)))
    assert ang == pytest.approx(90, abs=3)      # the midrib's own slope h0' adds a few
    assert tan_tip[2] < 0                       # droops toward -z


# --------------------------------------------------------------------------- self-intersection
def _segments_hit_triangles(p0, p1, a, b, c, eps=1e-12):
    """Does segment i (p0[i], p1[i]) cross triangle i (a, b, c)? (Moller-Trumbore)"""
    d = p1 - p0
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > eps
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    sv = p0 - a
    u = inv * np.einsum("ij,ij->i", sv, h)
    q = np.cross(sv, e1)
    v = inv * np.einsum("ij,ij->i", d, q)
    tt = inv * np.einsum("ij,ij->i", e2, q)
    return ok & (u > eps) & (v > eps) & (u + v < 1 - eps) & (tt > eps) & (tt < 1 - eps)


def self_intersections(mesh: trimesh.Trimesh) -> int:
    """Number of pairs of triangles sharing no vertex whose interiors cross (broad phase
    by bounding boxes with an r-tree, then edge-triangle tests both ways)."""
    import rtree

    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    tri = v[f]
    lo, hi = tri.min(1), tri.max(1)
    idx = rtree.index.Index(interleaved=True, properties=rtree.index.Property(dimension=3))
    for i in range(len(f)):
        idx.insert(i, (*lo[i], *hi[i]))
    pairs = [(i, j) for i in range(len(f)) for j in idx.intersection((*lo[i], *hi[i]))
             if j > i]
    pairs = np.array(pairs, np.int64).reshape(-1, 2)
    share = (f[pairs[:, 0]][:, :, None] == f[pairs[:, 1]][:, None, :]).any(axis=(1, 2))
    pairs = pairs[~share]
    hit = np.zeros(len(pairs), bool)
    for x, y in ((0, 1), (1, 0)):
        A, B = tri[pairs[:, x]], tri[pairs[:, y]]
        for e0, e1 in ((0, 1), (1, 2), (2, 0)):
            hit |= _segments_hit_triangles(A[:, e0], A[:, e1], B[:, 0], B[:, 1], B[:, 2])
    return int(hit.sum())


@pytest.mark.parametrize("kw", [dict(bend=150), dict(bend=180, bend_profile="tip"),
                                dict(bend=150, twist=60, curl=30),
                                dict(bend=180)])
def test_no_self_intersection_up_to_180(templates, kw):
    m = instance(templates["soy_lin"], 1.0, resolution=3, **kw)
    assert self_intersections(m) == 0


def test_no_self_intersection_midrib_frame_template(templates):
    # 180 degrees in all: the template's own measured bending (already tight at the tip of
    # sugarbeet_ando_4) is replaced, as a modeller asking for a 180 degree droop means
    m = instance(templates["beet_cub"], 1.0, resolution=2, bend=180, bending="remove")
    assert self_intersections(m) == 0


def test_self_intersection_check_detects_a_crossing():
    # two triangles crossing each other
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0],
                  [0.2, 0.2, -0.5], [0.3, 0.2, 0.5], [0.2, 0.3, 0.5]], float)
    assert self_intersections(trimesh.Trimesh(v, [[0, 1, 2], [3, 4, 5]], process=False)) == 1


def test_fold_is_refused(templates):
    with pytest.raises(FoldError):
        instance(templates["soy_cub"], 1.0, curl=170)


# --------------------------------------------------------------------------- frames
def test_template_to_surface_mapping_with_lsystem_placement(templates):
    placement = interpret("F(1) /(30) &(40) +(25) Leaf").leaves[0]
    M = placement.rotation @ TEMPLATE_TO_SURFACE
    np.testing.assert_allclose(M @ [1, 0, 0], placement.heading, atol=1e-12)
    np.testing.assert_allclose(M @ [0, 1, 0], placement.left, atol=1e-12)
    np.testing.assert_allclose(M @ [0, 0, 1], placement.up, atol=1e-12)
    assert np.linalg.det(TEMPLATE_TO_SURFACE) == pytest.approx(1.0)
    # the actual mesh, placed by the placement's matrix
    t = templates["soy_lin"]
    assert t.frame == "plane"       # its measured bending is straight: the leaf is its relief
    m = to_turtle_frame(instance(t, 2.0))
    world = trimesh.transformations.transform_points(m.vertices, placement.matrix)
    pts, _ = t.flat_mesh()
    base = np.argmin(np.abs(pts[:, 0]) + np.abs(pts[:, 1]))
    assert np.linalg.norm(world[base] - placement.position) < 0.05       # base at the turtle
    rel = world - placement.position
    assert rel @ placement.heading == pytest.approx(2.0 * pts[:, 0], abs=1e-9)
    assert rel @ placement.left == pytest.approx(2.0 * pts[:, 1], abs=1e-9)
    assert rel @ placement.up == pytest.approx(2.0 * pts[:, 2], abs=1e-9)
    normals = m.vertex_normals @ placement.rotation.T
    assert np.mean(normals @ placement.up) > 0.8                          # adaxial faces Up


# --------------------------------------------------------------------------- cache
def test_cache_returns_shared_read_only_meshes(templates):
    t = templates["soy_cub"]
    clear_cache()
    a = instance(t, 5.0, bend=30)
    b = instance(t, 5.0 + 1e-12, bend=30.0)
    assert a is b and isinstance(a, SharedLeafMesh) and isinstance(a, trimesh.Trimesh)
    info = cache_info()
    assert info["hits"] == 1 and info["misses"] == 1
    with pytest.raises(SharedMeshError):
        a.apply_translation([1, 0, 0])
    with pytest.raises(SharedMeshError):
        a.vertices = np.zeros((3, 3))
    with pytest.raises(ValueError):
        a.vertices[0, 0] = 1.0
    c = a.copy()
    assert type(c) is trimesh.Trimesh
    c.apply_translation([1, 0, 0])
    assert instance(t, 5.0, bend=30) is a and a.vertices[0, 0] != c.vertices[0, 0]
    d = instance(t, 5.0, bend=30, copy=True)
    assert d is not a and type(d) is trimesh.Trimesh
    np.testing.assert_array_equal(d.vertices, a.vertices)


def test_profiles_and_errors(templates):
    t = templates["soy_lin"]
    arr = instance(t, 1.0, bend=90, bend_profile=np.linspace(0, 2, 11))
    tip = instance(t, 1.0, bend=90, bend_profile="tip")
    fn = instance(t, 1.0, bend=90, bend_profile=lambda s: s)
    np.testing.assert_allclose(arr.vertices, tip.vertices, atol=1e-6)
    np.testing.assert_allclose(fn.vertices, tip.vertices, atol=1e-6)
    with pytest.raises(ValueError, match="bend_profile"):
        instance(t, 1.0, bend=10, bend_profile="middle")
    with pytest.raises(ValueError, match="bending"):
        instance(t, 1.0, bending="straight")
    for bend in (361.0, -720.0):                  # more than a full turn lies over itself
        with pytest.raises(ValueError, match="bend: at most 360 degrees"):
            instance(t, 1.0, bend=bend)
    beet = templates["beet_cub"]                  # a measured midrib: a factor scales it
    turning = measured_turning(beet)
    assert 30 < turning < 180
    instance(beet, 1.0, bending=-2.0)             # under a full turn: placed
    with pytest.raises(ValueError, match="bending: a factor of 1e[+]06 turns the template"):
        instance(beet, 1.0, bending=1e6)
    with pytest.raises(ValueError, match="length"):
        instance(t, -1.0)
    with pytest.raises(ValueError, match="width"):
        instance(t, 1.0, width=0.0)
    for bad in (0, 2.5, True, -1, "4"):
        with pytest.raises(ValueError, match="resolution: expected an integer >= 1"):
            instance(t, 1.0, resolution=bad)
        # the template's own meshes too (0 gave the default mesh, -1 a numpy einsum error)
        with pytest.raises(ValueError, match="resolution: expected an integer >= 1"):
            t.mesh(resolution=bad)
    assert len(instance(t, 1.0, resolution=2.0).faces) == len(instance(t, 1.0, resolution=2).faces)
    half = instance(templates["beet_cub"], 1.0, bending=0.5)
    keep = instance(templates["beet_cub"], 1.0)
    assert not np.allclose(half.vertices, keep.vertices)


def test_options_checked_whatever_the_bend_and_sizes_limited(templates, monkeypatch):
    """An unknown bend profile is refused also without a bend; a length or width over the
    leaf-size limit is refused before the work (raised by its environment variable); an
    instance whose coordinates overflow is a ValueError, not a mesh of inf."""
    from leafsurf import LimitError

    t = templates["soy_lin"]
    with pytest.raises(ValueError, match="bend_profile: 'foo' is not one of"):
        instance(t, 10.0, bend_profile="foo")
    for kw, what in ((dict(length=1e300), "length: 1e\\+300 leaf size is over the limit"),
                     (dict(length=10.0, width=1e7), "width: 10,000,000 leaf size is over")):
        with pytest.raises(LimitError, match=what) as exc:
            instance(t, **kw)
        assert "LEAFSURF_LIMIT_LEAF_SIZE=" in str(exc.value)
    monkeypatch.setenv("LEAFSURF_LIMIT_LEAF_SIZE", "1e308")
    with pytest.raises(ValueError, match="overflow"):
        instance(t, 1e308, width=1e308, bend=30)
    monkeypatch.setenv("LEAFSURF_LIMIT_LEAF_SIZE", "nan")
    with pytest.raises(LimitError, match="LEAFSURF_LIMIT_LEAF_SIZE: expected a positive"):
        instance(t, 10.0)


def test_shared_mesh_metadata_is_read_only_and_options_checked_before_the_cache(templates):
    """The cached mesh's metadata can't be changed under the other leaves using it (a units
    edit changed every later leaf's), a copy's can; a value is refused whatever is cached
    (resolution 2.7 was taken as a cached 2); the template still pickles once used."""
    import pickle

    t = templates["soy_cub"]
    m = instance(t, 12.0, bend=40, resolution=2)
    with pytest.raises(SharedMeshError, match="metadata"):
        m.metadata["leafsurf"]["units"] = "m"
    with pytest.raises(SharedMeshError, match="metadata"):
        m.metadata = {}
    c = m.copy()
    c.metadata["leafsurf"]["units"] = "m"
    assert instance(t, 12.0, bend=40, resolution=2).metadata["leafsurf"]["units"] == t.units
    assert to_turtle_frame(m).metadata["leafsurf"]["frame"] == "turtle"
    for kw, match in ((dict(resolution=2.7), "resolution: expected an integer >= 1"),
                      (dict(resolution=True), "resolution: expected an integer >= 1"),
                      (dict(bend="40"), "bend: expected a number")):
        with pytest.raises(ValueError, match=match):
            instance(t, 12.0, **{"bend": 40, "resolution": 2, **kw})
    for bad in (None, "abc", np.array([12.0]), True):
        with pytest.raises(ValueError, match="length: expected a number"):
            instance(t, bad)
    assert len(pickle.loads(pickle.dumps(t)).mesh().faces) == len(t.mesh().faces)



def test_template_arrays_and_unpickled_shared_meshes_stay_read_only(templates):
    """A template's arrays are its own read-only copies (an in-place edit would leave its
    cached surface and instances stale); a shared mesh sent to another process (pickled)
    is as read-only there; the template's repr is one line."""
    import dataclasses
    import pickle

    t = templates["soy_cub"]
    for name in ("vertices", "triangles", "gradients", "midrib", "outline", "width_profile"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(t, name)[0] = 0
    mine = np.array(t.vertices)
    u = dataclasses.replace(t, vertices=mine)
    mine[0, 2] += 1.0                                  # the caller's array stays the caller's
    assert mine.flags.writeable and u.vertices[0, 2] == t.vertices[0, 2]
    again = pickle.loads(pickle.dumps(u))
    with pytest.raises(ValueError, match="read-only"):
        again.vertices[0] = 0
    r = repr(t)
    assert "\n" not in r and len(r) < 200 and r.startswith("<LeafTemplate 'soybean' CUB")
    assert f"{len(t.vertices)} vertices" in r
    m = instance(t, 7.0, bend=20)
    again = pickle.loads(pickle.dumps(m))
    assert isinstance(again, SharedLeafMesh)
    np.testing.assert_array_equal(again.vertices, m.vertices)
    assert again.metadata == m.metadata
    with pytest.raises(ValueError, match="read-only"):
        again.vertices[0, 0] = 1.0
    with pytest.raises(SharedMeshError, match="metadata"):
        again.metadata["leafsurf"]["units"] = "m"
    with pytest.raises(SharedMeshError):
        again.apply_scale(2.0)
    c = again.copy()
    c.vertices[0, 0] = 1.0
    assert type(c) is trimesh.Trimesh


def test_api_refuses_a_mesh_over_the_triangles_limit(templates, monkeypatch):
    """instance() checks the triangles limit before meshing, as `leafsurf place` does (it
    built 58000 triangles under a limit of 1000; resolution=5000 would allocate billions)."""
    from leafsurf import LimitError

    t = templates["beet_cub"]
    n = len(t.triangles)
    monkeypatch.setenv("LEAFSURF_LIMIT_TRIANGLES", str(n * 16))
    clear_cache()
    assert len(instance(t, 1.0).faces) == n * 16           # the default: at the limit, built
    with pytest.raises(LimitError, match=rf"resolution 5 of .*\({n} triangles x 5\^2\): "
                                         r".* over the limit .*LEAFSURF_LIMIT_TRIANGLES="):
        instance(t, 1.0, resolution=5)
    with pytest.raises(LimitError, match="resolution 5000"):
        t.instance(1.0, resolution=5000)


def test_curl_is_at_most_a_half_turn(templates):
    """A curl beyond 180 degrees winds the margins over each other (-720 was accepted and
    its cross-sections crossed themselves): refused by name, before the work."""
    t = templates["soy_cub"]
    for curl in (180.5, -181.0, -720.0, 1e9):
        with pytest.raises(ValueError, match="curl: at most 180 degrees either way"):
            instance(t, 1.0, curl=curl, bending="remove")
    m = instance(t, 1.0, curl=-180.0, bending="remove")     # a half turn: placed
    assert abs(m.area / instance(t, 1.0, bending="remove").area - 1) < 5e-3


def test_bending_factor_limit_counts_the_arch_of_a_plane_frame_template(templates):
    """A plane-frame template's bending is the arch of its midrib's relief: a factor scales
    it, so the full-turn check counts it (it counted only the straight axis, 0 degrees, and
    bending=100 turned a soybean midrib by ~3959 degrees, losing 25 % of its area)."""
    t = templates["soy_cub"]
    assert t.frame == "plane"
    turning = measured_turning(t)
    # the turning a factor produces: the range of the deformed midrib's direction
    s = np.linspace(0.0, 1.0, 2001)
    sa, a = t.midrib_arch
    flat, _ = t.flat_mesh(resolution=2)
    for f in (1.0, 2.0, -3.0):
        xyz, _ = _deform(t, np.vstack([flat, np.column_stack([s, 0 * s, np.interp(s, sa, a)])]),
                         width_scale=1.0, bend=0.0, profile="uniform", bending=f, twist=0.0,
                         curl=0.0)
        d = np.diff(xyz[len(flat):], axis=0)
        produced = np.degrees(np.ptp(np.unwrap(np.arctan2(d[:, 2], d[:, 0]))))
        assert produced == pytest.approx(abs(f) * turning, rel=0.05, abs=0.5)
    limit = 360.0 / turning
    assert 2 < limit < 30
    instance(t, 1.0, bending=0.95 * limit)                  # under a full turn: placed
    for f in (1.05 * limit, 100.0, -100.0):
        with pytest.raises(ValueError, match="bending: a factor of .* more than a full turn"):
            instance(t, 1.0, bending=f)


def _flat_strip(left: float, right: float, ns: int = 21, nt: int = 41):
    """A flat rectangular LIN template, unit length, from t = -right to t = left."""
    from leafsurf.library.template import LeafTemplate, _width_profile

    s, t = np.linspace(0, 1, ns), np.linspace(-right, left, nt)
    S, T = np.meshgrid(s, t, indexing="ij")
    tri = [[i * nt + j, (i + 1) * nt + j, (i + 1) * nt + j + 1] for i in range(ns - 1)
           for j in range(nt - 1)]
    tri += [[i * nt + j, (i + 1) * nt + j + 1, i * nt + j + 1] for i in range(ns - 1)
            for j in range(nt - 1)]
    outline = np.array([[0, -right], [1, -right], [1, left], [0, left]], float)
    bs = np.linspace(0, 1, 21)
    return LeafTemplate(species="strip", method="lin",
                        vertices=np.column_stack([S.ravel(), T.ravel(), 0 * S.ravel()]),
                        triangles=np.array(tri), gradients=None, bend_s=bs,
                        midrib=np.column_stack([bs, 0 * bs, 0 * bs]), twist=0 * bs,
                        outline=outline, width_profile=_width_profile(outline),
                        area=left + right, length=1.0, width=left + right, units="mm")


@pytest.mark.parametrize("left, right", [(0.15, 0.05), (0.1, 0.1)])
def test_curl_rolls_each_margin_of_the_widest_section_by_the_angle(left, right):
    """Curl rolls both margins by its angle, also when the widest section is off-centre
    (one curvature 2 curl / width rolled the margins of a 0.15 / 0.05 strip by 90 / 30
    degrees for curl 60); a symmetric strip is on one arc of curvature 2 curl / width."""
    t = _flat_strip(left, right)
    curl = math.radians(60.0)
    m = instance(t, 1.0, curl=60.0)
    uv, v = m.visual.uv, m.vertices
    for side, half in ((1, left), (-1, right)):
        k = np.isclose(uv[:, 0], 0.5) & np.isclose(t.vertices[:, 1], side * half)
        assert k.sum() == 1
        kc = curl / half                          # the margin, rolled by the angle asked
        want = [side * math.sin(curl) / kc, (1 - math.cos(curl)) / kc]
        np.testing.assert_allclose(v[k][0, 1:], want, atol=1e-4 * half)
    if left == right:
        kc = 2 * curl / (left + right)
        tt = t.vertices[:, 1]
        np.testing.assert_allclose(v[:, 1], np.sin(kc * tt) / kc, atol=2e-5)
        np.testing.assert_allclose(v[:, 2], (1 - np.cos(kc * tt)) / kc, atol=2e-5)
    assert m.area == pytest.approx(left + right, rel=1e-3)


@pytest.mark.parametrize("kw", [dict(bending="remove", bend=-90, twist=45, curl=40),
                                dict(twist=180, curl=40), dict(bend=150, twist=180, curl=-60)])
def test_bundled_blade_area_kept_under_twist_and_curl(kw):
    """The blade keeps its area within 0.5 % (docs/placing.md) on the bundled soybean_ando_4
    template too: a half-turn twist with a curl lost 2.5 % and bend -90, twist 45, curl 40
    1.9 % (the per-section correction stalled; the mesh's flat triangles cut the curled
    sections' chords); a common factor now brings the mesh's total area back."""
    import leafsurf

    t = next(x for x in leafsurf.Library.bundled().templates("soybean")
             if x.source.startswith("soybean_ando_4"))
    bending = kw.get("bending", "keep")
    a0 = t.instance(100.0, bending=bending).area
    assert t.instance(100.0, **kw).area == pytest.approx(a0, rel=5e-3)


def test_an_instance_records_the_units_of_its_length(templates, tmp_path):
    """(the mesh was tagged with the template's units whatever the length was in: a leaf
    of length 0.12 for metres exported to glTF 0.12 mm long)"""
    import trimesh

    from leafsurf import OptionError
    from leafsurf.export import write
    from leafsurf.library.store import Library

    t = Library.bundled().load("soybean", "soybean_ando_1")             # mm
    assert t.instance(120.0).metadata["leafsurf"]["units"] == "mm"
    m = t.instance(0.12, units="m")
    assert m.metadata["leafsurf"]["units"] == "m"
    write(tmp_path / "leaf.glb", m)
    back = trimesh.load(tmp_path / "leaf.glb")
    assert np.ptp(back.bounds[:, 0]) == pytest.approx(0.12, rel=0.02)   # metres, along x
    with pytest.raises(OptionError, match="units: 'parsec' is not a length unit"):
        t.instance(1.0, units="parsec")
