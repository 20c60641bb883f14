"""Light interception: projected areas under a vertical and an oblique sun, exact shading of
a leaf under another, sky weights, convergence with the number of rays, engines agreeing,
canopy input, CSV and PNG output."""

from __future__ import annotations

import csv
import importlib.util

import matplotlib.image
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from leafsurf import LimitError
from leafsurf.canopy.scene import from_interpretations, layout
from leafsurf.canopy.light import (intercept, plot_light, sky_directions, sun_direction,
                            write_light_csv)
from test_export import leaf_mesh

#: embreex is in the 'test' extra; without it the Embree tests skip (the z-buffer ones run)
needs_embree = pytest.mark.skipif(importlib.util.find_spec("embreex") is None,
                                  reason="embreex is not installed (pip install embreex)")


def square(x0=0.0, y0=0.0, z=0.0, size=1.0) -> trimesh.Trimesh:
    v = [[x0, y0, z], [x0 + size, y0, z], [x0 + size, y0 + size, z], [x0, y0 + size, z]]
    return trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)


def tilted_leaf() -> trimesh.Trimesh:
    """A curved leaf lying upper side up (a height field over xy), tilted by 20 degrees."""
    leaf = leaf_mesh(25, 15)
    rot = Rotation.from_euler("y", -90, degrees=True) * Rotation.from_euler("x", 20,
                                                                           degrees=True)
    leaf.vertices = rot.apply(leaf.vertices)
    return leaf


def projected_area(mesh: trimesh.Trimesh) -> float:
    t = mesh.triangles[:, :, :2]
    a, b = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    signed = 0.5 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    assert np.all(signed > 0) or np.all(signed < 0)          # no fold: shadow = sum
    return float(np.abs(signed).sum())


# --- directions --------------------------------------------------------------------------------

def test_azimuth_convention():
    np.testing.assert_allclose(sun_direction(0, 0), [0, 1, 0], atol=1e-15)     # north = +y
    np.testing.assert_allclose(sun_direction(0, 90), [1, 0, 0], atol=1e-15)    # east = +x
    np.testing.assert_allclose(sun_direction(90, 123), [0, 0, 1], atol=1e-15)


@pytest.mark.parametrize("sky", ["uoc", "soc"])
def test_sky_weights(sky):
    el, az, w = sky_directions(sky, 46)
    assert len(el) == 46 and np.all((el > 0) & (el < 90)) and np.all((az >= 0) & (az < 360))
    assert w.sum() == pytest.approx(1.0, abs=1e-12) and np.all(w > 0)
    # equal solid angles: the weights integrate L sin(el) over the hemisphere; for uoc the
    # mean of sin(el) under the weights is 2/3 (int sin^2 / int sin over d(sin el))
    if sky == "uoc":
        assert np.sum(w * np.sin(np.radians(el))) == pytest.approx(2 / 3, rel=1e-3)
    else:                                                     # soc is brighter at the zenith
        uoc = sky_directions("uoc", 46)[2]
        assert w[-1] > uoc[-1] and w[0] < uoc[0]


# --- analytic checks ---------------------------------------------------------------------------

@pytest.mark.parametrize("sun", [(90, 0), (40, 30), (20, 250)])
def test_horizontal_leaf_intercepts_its_area(sun):
    """A horizontal unit square casts a shadow of area 1 on the ground under any sun."""
    r = intercept(square(z=0.3), sun=sun, rays=400_000)
    assert r.area[0] == pytest.approx(1.0, rel=0.01)
    assert r.fraction[0] == pytest.approx(1.0, rel=0.01)      # ground = its footprint
    assert r.relative_irradiance[0] == pytest.approx(1.0, rel=0.01)


def test_curved_leaf_under_vertical_sun_intercepts_projected_area():
    leaf = tilted_leaf()
    r = intercept(leaf, sun=(90, 0), rays=400_000)
    assert r.area[0] == pytest.approx(projected_area(leaf), rel=0.01)
    assert r.area[0] < leaf.area


@pytest.mark.parametrize("sun, lower", [((90, 0), 0.5), ((60, 270), 1 - (1.5 - 1 / np.sqrt(3))),
                                        ((60, 90), 1.0)])
@pytest.mark.parametrize("engine", [pytest.param("embree", marks=needs_embree), "zbuffer"])
def test_leaf_under_another_is_shaded_by_the_overlap(sun, lower, engine):
    """Top square [0,1]^2 at z=1 over [0.5,1.5]x[0,1] at z=0: the top one's shadow on z=0 is
    shifted by cot(elevation) away from the sun, the lower leaf loses exactly the overlap."""
    r = intercept([square(z=1.0), square(x0=0.5)], sun=sun, rays=400_000, engine=engine)
    assert r.area[0] == pytest.approx(1.0, rel=0.01)
    assert r.area[1] == pytest.approx(lower, abs=0.01)
    assert r.total == pytest.approx(r.fraction.sum())
    assert r.ground_area == pytest.approx(1.5)


def test_uniform_sky_on_a_horizontal_leaf():
    r = intercept(square(), sky="uoc", sky_n=46, rays=50_000)
    assert r.total == pytest.approx(1.0, rel=0.01)
    assert len(r.weights) == 46 and r.rays >= 46 * 50_000
    sub = intercept(square(), sky="uoc", rays=50_000, domain=(0, 0, 2, 2))
    assert sub.total == pytest.approx(0.25, rel=0.01) and sub.area[0] == pytest.approx(1, 0.01)


def test_error_decreases_with_rays():
    leaf = tilted_leaf()
    exact = projected_area(leaf)
    errors = []
    for n in (1_000, 10_000, 100_000):
        e = [abs(intercept(leaf, sun=(90, 0), rays=n, jitter=True, seed=s).area[0] - exact)
             for s in range(8)]
        errors.append(np.mean(e) / exact)
    assert errors[0] > errors[1] > errors[2]
    # stratified sampling: at least the 1/sqrt(N) rate (x10 for 100x the rays)
    assert errors[2] < errors[0] / 10, errors


@needs_embree
@pytest.mark.parametrize("sun", [(90, 0), (55, 10), (25, 200)])
def test_engines_agree(sun):
    """Embree and the z-buffer pick the same first hits (a leaf over a larger square)."""
    meshes = [tilted_leaf(), square(-3, -1, -2, 6)]
    a = intercept(meshes, sun=sun, rays=50_000, engine="embree")
    b = intercept(meshes, sun=sun, rays=50_000, engine="zbuffer")
    assert (a.engine, b.engine) == ("embree", "zbuffer")
    np.testing.assert_allclose(a.fraction, b.fraction, rtol=1e-3)
    c = intercept(meshes[::-1], sun=sun, rays=50_000, engine="zbuffer")   # order-free
    np.testing.assert_allclose(c.fraction[::-1], b.fraction, rtol=1e-12)


def test_bad_options():
    with pytest.raises(ValueError, match="exactly one"):
        intercept(square(), sun=(90, 0), sky="uoc")
    with pytest.raises(ValueError, match="exactly one"):
        intercept(square())
    # the rays limit is on all the rays, the sky's directions together (before the sky
    # of 10^8 directions is made)
    with pytest.raises(LimitError, match=r"rays: 1 per direction x 100000000 direction"):
        intercept(square(), sky="uoc", sky_n=10 ** 8, rays=1)
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="rays: expected an integer >= 1"):
            intercept(square(), sun=(90, 0), rays=bad)
    # (an inverted domain passed, its two negative sides a positive area: fractions of
    # 7000; a sun or domain that is no pair or quadruple of numbers failed in numpy's words)
    for domain in ((1, 1, 0, 0), (2, 2, -2, -2), (0, 0, 1, 0)):
        with pytest.raises(ValueError, match="domain: expected a rectangle of positive area"):
            intercept(square(), sun=(90, 0), rays=100, domain=domain)
    for sun, message in (((60, 180, 1), r"sun \(elevation, azimuth\): expected shape "
                          r"\(2,\), got \(3,\)"),
                         (60, r"sun \(elevation, azimuth\): expected shape \(2,\), got \(\)"),
                         (("a", 180), r"sun \(elevation, azimuth\): expected an array of "
                          r"numbers, got \('a', 180\)")):
        with pytest.raises(ValueError, match=message):
            intercept(square(), sun=sun, rays=100)
    with pytest.raises(ValueError, match="domain: expected an array of numbers, got 'abc'"):
        intercept(square(), sun=(90, 0), rays=100, domain="abc")


def test_a_long_thin_canopy_gets_the_rays_asked_for():
    """A row of leaves 10^4 times as long as wide: one row of cells, not round(sqrt(rays x
    10^4)) > rays of them."""
    row = trimesh.util.concatenate([square(x0=10.0 * i) for i in range(1000)])
    row.vertices[:, 1] *= 0.01
    res = intercept(row, sun=(90, 0), rays=100_000, jitter=True)
    assert res.rays == 100_000
    assert res.total == pytest.approx(0.1, rel=0.05)
    with pytest.raises(ValueError, match="elevation"):
        intercept(square(), sun=(-5, 0))
    with pytest.raises(ValueError, match="sky"):
        intercept(square(), sky="clear")


# --- canopies and output -----------------------------------------------------------------------

@pytest.fixture
def canopy():
    return small_canopy()


def small_canopy():
    """4 plants x 4 leaves on 2 rows, species a and b, stems, in cm."""
    blade = leaf_mesh(9, 7)
    frames = []
    for h in range(4):
        m = np.eye(4)
        m[:3, :3] = Rotation.from_euler("zy", [90 * h, 60], degrees=True).as_matrix()
        m[:3, 3] = (0, 0, 2.0 + 2 * h)
        frames.append(m)
    pos, rot = layout(4, rows=2, spacing=8.0, seed=2)
    return from_interpretations([frames] * 4, [blade], positions=pos, rotations=rot,
                                stems=[[((0, 0, 0), (0, 0, 9), 0.3)]] * 4,
                                species=["a", "b", "a", "b"], units="cm")


def test_canopy_equals_its_leaves_as_meshes(canopy):
    tris, lab = canopy.world_triangles()
    meshes = [trimesh.Trimesh(tris[lab.instance == i].reshape(-1, 3),
                              np.arange(3 * (lab.instance == i).sum()).reshape(-1, 3),
                              process=False) for i in range(len(canopy))]
    a = intercept(canopy, sun=(50, 120), rays=100_000, stems=False)
    b = intercept(meshes, sun=(50, 120), rays=100_000)
    np.testing.assert_allclose(a.fraction, b.fraction, rtol=1e-9)
    np.testing.assert_allclose(a.leaf_area, canopy.leaf_areas())
    with_stems = intercept(canopy, sun=(50, 120), rays=100_000)
    assert with_stems.stem_fraction > 0
    assert with_stems.total <= a.total + 1e-12               # stems only take light away
    assert set(with_stems.labels["species"]) == {"a", "b"}


def test_light_csv(tmp_path, canopy):
    r = intercept(canopy, sky="soc", sky_n=16, rays=20_000)
    path = write_light_csv(tmp_path / "light.csv", r)
    rows = list(csv.DictReader(path.read_text().splitlines()))
    assert len(rows) == len(canopy)
    assert list(rows[0]) == ["leaf", "plant_id", "leaf_id", "rank", "species", "leaf_area",
                             "intercepted_area", "fraction", "relative_irradiance",
                             "absorbed_area", "relative_absorbed", "rays_hit"]
    # without scattering a leaf absorbs (1 - r - t) of what it intercepts (PAR: 0.85)
    np.testing.assert_allclose([float(row["absorbed_area"]) for row in rows], 0.85 * r.area)
    np.testing.assert_array_equal([float(row["fraction"]) for row in rows], r.fraction)
    assert [int(row["plant_id"]) for row in rows] == canopy.plant_id.tolist()


@pytest.mark.parametrize("view", ["top", "oblique"])
def test_plot_light_png(tmp_path, canopy, view):
    r = intercept(canopy, sun=(60, 180), rays=20_000)
    path = plot_light(tmp_path / f"{view}.png", canopy, r, view=view, size=(640, 480), dpi=80)
    image = matplotlib.image.imread(path)
    assert image.shape[:2] == (480, 640)
    assert image[..., :3].std() > 0.05                       # not blank
    assert len(np.unique(image[..., :3].reshape(-1, 3), axis=0)) > 20


# --- the instanced engine ----------------------------------------------------------------------

@pytest.mark.parametrize("sun", [(90, 0), (35, 250)])
def test_instanced_engine_equals_the_zbuffer(tmp_path, canopy, sun):
    """Prototypes + transforms rasterized as they are (never expanded) give the z-buffer's
    hits on the world triangles, from the Canopy and from its USD PointInstancer."""
    from leafsurf.canopy._instanced import read_usd_instanced
    from leafsurf.canopy.usd import read_usd_canopy_triangles, write_usd_canopy
    a = intercept(canopy, sun=sun, rays=50_000, engine="zbuffer")
    b = intercept(canopy, sun=sun, rays=50_000, engine="instanced")
    assert b.engine == "instanced"
    np.testing.assert_array_equal(a.hits, b.hits)
    np.testing.assert_allclose(a.fraction, b.fraction, rtol=1e-12)
    assert b.stem_fraction == pytest.approx(a.stem_fraction, rel=1e-12)
    np.testing.assert_allclose(b.leaf_area, canopy.leaf_areas(), rtol=1e-12)
    np.testing.assert_allclose(b.absorbed, 0.85 * b.fraction)
    path = write_usd_canopy(tmp_path / "c.usdc", canopy)
    c = intercept(read_usd_instanced(path, stems=False), sun=sun, rays=50_000,
                  engine="instanced")
    d = intercept(read_usd_canopy_triangles(path), sun=sun, rays=50_000, engine="zbuffer")
    np.testing.assert_allclose(c.fraction, d.fraction, rtol=1e-6)      # the same file's leaves
    assert c.labels["species"].tolist() == canopy.species.tolist()
    with pytest.raises(ValueError, match="parallel rays only"):
        intercept(canopy, sun=sun, engine="zbuffer", scatter=True)
    e = intercept(canopy, sun=sun, rays=5_000, engine="instanced", scatter=True)
    assert e.engine == "instanced" and e.absorbed.sum() > 0.85 * e.total


# --- few rays, a path, the azimuth, the CSV's units -------------------------------------------

def test_total_of_one_flat_square_is_not_beyond_the_ground():
    from leafsurf.canopy.light import beyond_ground
    r = intercept(square(z=1.0), sun=(90, 0), rays=10_000)
    assert r.total == pytest.approx(1.0, abs=1e-6) and not beyond_ground(r)
    # a tall thin wall at a low sun takes far more than its footprint's light
    wall = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 0.01, 5], [0, 0.01, 5]],
                           [[0, 1, 2], [0, 2, 3]])
    assert beyond_ground(intercept(wall, sun=(10, 0), rays=10_000))


def test_too_few_rays_for_the_leaves_warn(canopy):
    from leafsurf.canopy.light import SamplingWarning
    with pytest.warns(SamplingWarning, match=r"fewer than 10 a leaf.*raise rays=2"):
        intercept(canopy, sun=(60, 0), rays=2)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error", SamplingWarning)
        intercept(canopy, sun=(60, 0), rays=20_000)


def test_intercept_reads_a_usd_path_and_refuses_a_bad_azimuth(tmp_path, canopy):
    from leafsurf.canopy.usd import write_usd_canopy
    usd = write_usd_canopy(tmp_path / "c.usdc", canopy)
    a = intercept(str(usd), sun=(60, 180), rays=20_000)
    b = intercept(canopy, sun=(60, 180), rays=20_000)
    np.testing.assert_allclose(a.fraction, b.fraction, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(intercept(usd, sun=(60, -180), rays=20_000).fraction,
                               a.fraction, rtol=1e-6, atol=1e-12)
    with pytest.raises(ValueError, match=r"azimuth 400 is out of range \[-360, 360\]"):
        intercept(canopy, sun=(45, 400), rays=100)
    with pytest.raises(LimitError, match="LEAFSURF_LIMIT_SKY_DIRECTIONS"):
        intercept(canopy, sky="soc", sky_n=1_000_000, rays=1)


def test_light_csv_in_square_metres(tmp_path, canopy):
    r = intercept(canopy, sun=(60, 30), rays=20_000)
    path = write_light_csv(tmp_path / "light.csv", r, meters_per_unit=0.01)
    rows = list(csv.DictReader(path.read_text().splitlines()))
    assert list(rows[0])[5:7] == ["leaf_area_m2", "intercepted_area_m2"]
    assert "absorbed_area_m2" in rows[0]
    np.testing.assert_allclose([float(x["leaf_area_m2"]) for x in rows], r.leaf_area * 1e-4)
    np.testing.assert_allclose([float(x["intercepted_area_m2"]) for x in rows], r.area * 1e-4)
