"""The ray engine that ``engine='auto'`` picks: Embree when embreex is installed, else the
z-buffer, with the same interception; ``engine='embree'`` without embreex is a clear
MissingDependencyError. The case without embreex runs in a subprocess that blocks the import
(``sys.modules['embreex'] = None``), so it is tested whether or not embreex is installed."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import trimesh

from leafsurf.canopy.light import intercept

REPO = Path(__file__).resolve().parents[1]
HAVE_EMBREE = importlib.util.find_spec("embreex") is not None


def _two_squares() -> list[trimesh.Trimesh]:
    def square(x0, z):
        v = [[x0, 0, z], [x0 + 1, 0, z], [x0 + 1, 1, z], [x0, 1, z]]
        return trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)
    return [square(0.0, 1.0), square(0.5, 0.0)]


_WITHOUT_EMBREEX = textwrap.dedent("""
    import json, sys
    sys.modules["embreex"] = None              # as if embreex were not installed
    import trimesh
    from leafsurf._errors import MissingDependencyError
    from leafsurf.canopy.light import intercept

    def square(x0, z):
        v = [[x0, 0, z], [x0 + 1, 0, z], [x0 + 1, 1, z], [x0, 1, z]]
        return trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)

    r = intercept([square(0.0, 1.0), square(0.5, 0.0)], sun=(60, 270), rays=100_000)
    try:
        intercept(square(0.0, 0.0), sun=(90, 0), rays=1000, engine="embree")
        error = None
    except MissingDependencyError as exc:
        error = str(exc)
    print(json.dumps({"engine": r.engine, "area": r.area.tolist(), "error": error}))
""")


def test_auto_without_embreex_falls_back_to_the_zbuffer():
    res = subprocess.run([sys.executable, "-c", _WITHOUT_EMBREEX], capture_output=True,
                         text=True, env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["engine"] == "zbuffer"
    # the same exact shading as in-process (test_light: the lower square loses the overlap)
    here = intercept(_two_squares(), sun=(60, 270), rays=100_000, engine="zbuffer")
    assert out["area"] == pytest.approx(here.area.tolist(), rel=1e-12)
    assert out["error"] == ("engine='embree' needs embreex: pip install embreex "
                            "(or pip install 'leafsurf[ray]')")


@pytest.mark.skipif(not HAVE_EMBREE, reason="embreex is not installed (pip install embreex)")
def test_auto_with_embreex_uses_embree_and_agrees_with_the_zbuffer():
    auto = intercept(_two_squares(), sun=(60, 270), rays=100_000)
    zbuf = intercept(_two_squares(), sun=(60, 270), rays=100_000, engine="zbuffer")
    assert auto.engine == "embree"
    assert auto.area == pytest.approx(zbuf.area, abs=0.01)


def test_auto_picks_what_is_installed():
    r = intercept(_two_squares(), sun=(90, 0), rays=10_000)
    assert r.engine == ("embree" if HAVE_EMBREE else "zbuffer")


# --- the instanced engine's two-level BVH (scattering without world triangles) ------------------

def _random_instanced_canopy(seed: int = 0):
    """30 leaves of 2 curved shapes, rotated, scaled unevenly and overlapping, with stems."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    from leafsurf.canopy.scene import from_interpretations
    from test_export import leaf_mesh

    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(15):
        m = np.eye(4)
        m[:3, :3] = Rotation.from_euler("zyx", rng.uniform(-60, 60, 3), degrees=True).as_matrix()
        m[:3, 3] = rng.uniform([-3, -3, 1], [3, 3, 6])
        frames.append(m)
    return from_interpretations(
        [frames, frames[::-1]], [leaf_mesh(9, 7), leaf_mesh(5, 11)],
        positions=[[0, 0, 0], [2.5, 1.0, 0]], rotations=[0.0, 1.0],
        prototype=lambda m: int(m[0, 3] > 0), scale=(0.8, 1.3, 0.6),
        stems=[[((0, 0, 0), (0, 0, 6), 0.2)]] * 2, units="cm")


def test_bvh_hits_are_the_nearest_world_triangle():
    """Random rays in all directions through the instanced canopy: the two-level BVH hits the
    instance and the point that trimesh's ray-triangle test finds on the world triangles."""
    import numpy as np
    from trimesh.ray.ray_triangle import RayMeshIntersector

    from leafsurf.canopy._bvh import build, cast
    from leafsurf.canopy._instanced import from_canopy
    from leafsurf.canopy.light import _scene

    c = _random_instanced_canopy()
    sc = from_canopy(c)
    world = _scene(c)
    mesh = trimesh.Trimesh(world.triangles.reshape(-1, 3),
                           np.arange(3 * len(world.triangles)).reshape(-1, 3), process=False)
    rng = np.random.default_rng(1)
    n = 4000
    o = rng.uniform(sc.lo - 1, sc.hi + 1, (n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    inst, loc, normal, _ = cast(build(sc), o, d)
    tri, ray, where = RayMeshIntersector(mesh).intersects_id(o, d, multiple_hits=False,
                                                             return_locations=True)
    expect = np.full(n, -2)
    expect[ray] = world.leaf[tri]                          # -1 for stems
    got = np.where(inst < 0, -2, sc.inst_leaf[np.maximum(inst, 0)])
    assert (expect >= -1).sum() > 500                       # enough rays hit something
    agree = got == expect
    assert agree.mean() > 0.998, agree.mean()               # rays grazing an edge only
    both = np.zeros(n, bool)
    both[ray] = True
    both &= agree & (inst >= 0)
    exp_loc = np.full((n, 3), np.nan)
    exp_loc[ray] = where
    np.testing.assert_allclose(loc[both], exp_loc[both], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(normal[inst >= 0], axis=1), 1.0)


def test_instanced_scatter_is_the_leaf_soil_series():
    """One wide horizontal leaf (a prototype scaled up) just above the soil, vertical sun,
    engine='instanced' with scattering: the exact series of the leaf-soil bounces."""
    import numpy as np

    from leafsurf.canopy.scatter import Optics
    from leafsurf.canopy.scene import from_interpretations

    sq = trimesh.Trimesh([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]],
                         [[0, 1, 2], [0, 2, 3]], process=False)
    m = np.eye(4)
    m[2, 3] = 0.01
    c = from_interpretations([[m]], [sq], positions=[[0, 0, 0]], scale=100.0)
    o = Optics(0.3, 0.4, 0.5)
    r = intercept(c, sun=(90, 0), rays=200_000, scatter=True, optics=o, seed=1,
                  engine="instanced", stems=False)
    a, rr, t, s = o.absorptance, o.reflectance, o.transmittance, o.soil
    assert r.engine == "instanced"
    assert r.absorbed[0] == pytest.approx(a * (1 + t * s / (1 - rr * s)), abs=0.004)
    assert r.scatter["soil_absorbed"] == pytest.approx((1 - s) * t / (1 - rr * s), abs=0.004)


@pytest.mark.skipif(not HAVE_EMBREE, reason="embreex is not installed")
def test_instanced_scatter_equals_embree_on_world_triangles():
    """The same canopy, rays and seed: the instanced BVH's random walks are Embree's, leaf
    by leaf (same hits in the same order, so the same random numbers)."""
    import numpy as np

    from leafsurf.canopy.scatter import SpectralOptics

    c = _random_instanced_canopy(2)
    for band in ("par", "nir"):
        kw = dict(sun=(50, 120), rays=40_000, scatter=True, seed=3, optics=SpectralOptics(),
                  band=band)
        a = intercept(c, engine="instanced", **kw)
        b = intercept(c, engine="embree", **kw)
        np.testing.assert_array_equal(a.hits, b.hits)
        np.testing.assert_allclose(a.absorbed, b.absorbed, rtol=1e-6)
        assert a.scatter["scattered_rays"] == b.scatter["scattered_rays"]


def test_the_bvh_engine_hits_what_trimesh_hits_on_world_triangles():
    """engine='bvh' (numba, any direction; scattering without Embree): first hits of the
    world triangles of a canopy with stems are trimesh's own ray-triangle hits, for a high
    and a low sun and from below."""
    import numpy as np

    from leafsurf.canopy import light

    tris = light.prepare(_random_instanced_canopy(1)).scene.triangles
    bvh, name = light._intersector(tris, "bvh")
    tri, _ = light._intersector(tris, "triangle")
    assert name == "bvh"
    rng = np.random.default_rng(4)
    for d in ([0.1, 0.2, -1.0], [0.9, -0.3, -0.2], [0.2, 0.1, 1.0]):
        d = np.asarray(d) / np.linalg.norm(d)
        origins = rng.uniform([-5, -5, -2], [6, 5, 9], (3000, 3)) - 12 * d
        dirs = np.tile(d, (3000, 1))
        first = bvh.intersects_first(origins, dirs)
        assert 200 < (first >= 0).sum() < 2900
        np.testing.assert_array_equal(first, tri.intersects_first(origins, dirs))
        t_b, r_b, loc_b = bvh.intersects_id(origins, dirs, return_locations=True)
        np.testing.assert_array_equal(r_b, np.flatnonzero(first >= 0))
        np.testing.assert_array_equal(t_b, first[r_b])
        np.testing.assert_allclose(np.einsum("ij,ij->i", loc_b - origins[r_b], dirs[r_b])[:, None]
                                   * dirs[r_b] + origins[r_b], loc_b, atol=1e-9)


def test_scattering_without_embreex_is_traced_by_the_bvh(tmp_path):
    """Without Embree, 'auto' scatters through the numba BVH: the same random walks as
    Embree's when it is there (same hits in the same order), and trimesh's 'triangle'
    engine (other hit order, so other random numbers) within Monte Carlo error; a batch of
    rays that all miss (the triangle engine's batches) is no error."""
    import numpy as np

    c = _random_instanced_canopy(2)
    kw = dict(sun=(35, 200), rays=4000, scatter=True, seed=5)
    b = intercept(c, engine="bvh", **kw)
    assert b.engine == "bvh" and b.scatter["scattered_rays"] > 300
    if HAVE_EMBREE:
        e = intercept(c, engine="embree", **kw)
        np.testing.assert_array_equal(b.hits, e.hits)
        np.testing.assert_allclose(b.absorbed, e.absorbed, rtol=1e-9)
    from leafsurf.canopy import light

    lit = light.prepare(c, engine="triangle", scatter=True)
    lit.intersector.batch = 50                     # many batches: some of misses only
    t = intercept(lit, **kw)
    np.testing.assert_array_equal(t.hits, b.hits)  # the primary rays' first hits
    assert t.absorbed.sum() == pytest.approx(b.absorbed.sum(), rel=0.03)
    script = _WITHOUT_EMBREEX.split("def square")[0] + textwrap.dedent("""
        import sys
        sys.path.insert(0, %r)
        from test_light_engines import _random_instanced_canopy
        r = intercept(_random_instanced_canopy(2), **%r)
        print(json.dumps({"engine": r.engine, "absorbed": r.absorbed.tolist()}))
    """) % (str(REPO / "tests"), kw)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["engine"] == "bvh"
    np.testing.assert_allclose(out["absorbed"], b.absorbed, rtol=1e-9)


def test_the_triangle_engine_traces_in_batches_with_the_same_hits():
    """trimesh's pure-Python intersector holds every (ray, candidate) pair, and a low sun's
    rays have nearly every triangle as a candidate (a 30-leaf canopy at 5 degrees took 3.2 MB
    a ray and ran out of memory): the engine gives it batches bounded by
    TRIANGLE_BATCH_BYTES, with the hits of one call over all the rays."""
    import numpy as np
    from trimesh.ray.ray_triangle import RayMeshIntersector

    from leafsurf.canopy import light

    squares = [trimesh.creation.box(extents=(1, 1, 0.01)).subdivide().subdivide()
               .apply_translation((x, 0, z)) for x, z in [(0, 1), (0.5, 0)]]
    tris = np.vstack([m.triangles for m in squares])
    engine, name = light._intersector(tris, "triangle")
    assert name == "triangle"
    assert engine.batch * light.TRIANGLE_PAIR_BYTES * len(tris) <= light.TRIANGLE_BATCH_BYTES
    engine.batch = 37                                   # several batches, one ragged
    rng = np.random.default_rng(0)
    origins = np.column_stack([rng.uniform(-1, 2, 500), rng.uniform(-1, 1, 500),
                               np.full(500, 3.0)])
    directions = np.tile([0.3, 0.1, -1.0], (500, 1))
    whole = RayMeshIntersector(trimesh.Trimesh(tris.reshape(-1, 3),
                                               np.arange(3 * len(tris)).reshape(-1, 3),
                                               process=False))
    first = engine.intersects_first(origins, directions)
    np.testing.assert_array_equal(first, whole.intersects_first(origins, directions))
    assert (first >= 0).sum() > 50
    tri, ray, loc = engine.intersects_id(origins, directions, multiple_hits=False,
                                         return_locations=True)
    tri0, ray0, loc0 = whole.intersects_id(origins, directions, multiple_hits=False,
                                           return_locations=True)
    order, order0 = np.argsort(ray), np.argsort(ray0)
    np.testing.assert_array_equal(ray[order], ray0[order0])
    np.testing.assert_array_equal(tri[order], tri0[order0])
    np.testing.assert_allclose(loc[order], loc0[order0])


def test_progress_is_reported_after_each_direction():
    """progress(done, total) after every direction of a sky, for the world-triangle and the
    instanced engines, with and without scattering (a long sky run shows that it goes on)."""
    c = _random_instanced_canopy(3)
    for engine, scatter in (("zbuffer", False), ("bvh", True), ("instanced", False),
                            ("instanced", True)):
        calls = []
        r = intercept(c, sky="uoc", sky_n=5, rays=500, engine=engine, scatter=scatter,
                      progress=lambda done, total, calls=calls: calls.append((done, total)))
        assert calls == [(k, 5) for k in range(1, 6)], (engine, scatter)
        assert r.total > 0
