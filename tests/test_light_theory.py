"""The ray caster against turbid-medium theory: random layers of small leaves with a known LAI
and leaf inclination distribution intercept 1 - exp(-G LAI / cos theta) of a beam, of a sky,
and of a day's sun and sky, within the sampling error; a clumped row canopy does not; the
scattering estimator against exact sums (a leaf over the soil) and against Goudriaan's
approximation in a deep layer.

Interception is measured where the layer is as good as infinite: a horizontal ground patch
(the inner part of the layer's square, just below it) is one more 'leaf', and the light it
receives is the layer's gap fraction. Its sampling error is the Boolean model's:
``sd = P0 sqrt((exp(m) - 1) a / A)`` for gap fraction P0 = exp(-m), leaf shadows of mean area
``a`` and a patch of area ``A``.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from leafsurf.canopy.light import intercept, prepare, sky_directions
from leafsurf.canopy.scatter import Optics
from leafsurf.canopy.scene import Canopy
from leafsurf.canopy.turbid import LADS, G, gap_fraction, random_layer

WIDTH, LEAF, HEIGHT = 4.0, 0.08, 0.15


def with_patch(canopy: Canopy, side: float) -> Canopy:
    """The canopy plus a horizontal square of ``side`` centred under it, at z = -0.01."""
    m = np.eye(4)
    m[:3, :3] *= side
    m[:3, 3] = (WIDTH / 2, WIDTH / 2, -0.01)
    k = len(canopy)
    return Canopy(canopy.prototypes, canopy.prototype_names, np.append(canopy.proto_index, 0),
                  np.concatenate([canopy.matrix, m[None]]), np.append(canopy.plant_id, -1),
                  np.append(canopy.leaf_id, k), np.append(canopy.rank, k),
                  np.append(canopy.species, "patch"))


def sampling_sd(p0: float, g: float, zenith: float, area: float) -> float:
    m = -np.log(max(p0, 1e-300))
    shadow = g * LEAF * LEAF / np.cos(np.radians(zenith))
    return float(p0 * np.sqrt(np.expm1(m) * shadow / area))


def patch_gap(result) -> float:
    return float(result.area[-1] / result.leaf_area[-1])


@pytest.mark.parametrize("lad", LADS)
def test_beam_follows_beer_lambert(lad):
    """Zenith 0-75 degrees, LAI 0.5 and 5: within 3 sampling sd (+0.003 for the ray grid)."""
    side = WIDTH / 2
    for lai in (0.5, 5.0):
        lit = prepare(with_patch(random_layer(lai, lad, width=WIDTH, leaf=LEAF, height=HEIGHT,
                                              seed=3), side), stems=False)
        for zenith in (0.0, 45.0, 75.0):
            r = intercept(lit, sun=(90 - zenith, 30), rays=300_000)
            g = G(lad, zenith)
            p0 = float(gap_fraction(lai, g, zenith))
            tol = 3 * sampling_sd(p0, g, zenith, side * side) + 0.003
            assert abs(patch_gap(r) - p0) < tol, (lad, lai, zenith, patch_gap(r), p0, tol)


def test_sky_follows_beer_lambert():
    """A standard overcast sky (zenith up to 75 degrees) on spherical and planophile layers:
    the gap fraction is the sky-weighted mean of the beams'."""
    el, az, w = sky_directions("soc", 46)
    keep = el >= 15
    sky = (el[keep], az[keep], w[keep])
    wk = w[keep] / w[keep].sum()
    side = WIDTH / 2
    for lad in ("spherical", "planophile"):
        lit = prepare(with_patch(random_layer(2.0, lad, width=WIDTH, leaf=LEAF, height=HEIGHT,
                                              seed=5), side), stems=False)
        r = intercept(lit, sky=sky, rays=20_000)
        expect = sum(wi * gap_fraction(2.0, G(lad, 90 - e), 90 - e) for wi, e in zip(wk, el[keep]))
        sd = sampling_sd(float(expect), G(lad, 45), 45, side * side)
        assert abs(patch_gap(r) - expect) < 3 * sd + 0.003, (lad, patch_gap(r), expect)


def test_clumped_rows_do_not_follow_beer_lambert():
    """The same leaves in strips (half the ground bare) let much more light through."""
    side = WIDTH / 2
    random = intercept(with_patch(random_layer(3.0, "spherical", width=WIDTH, leaf=LEAF,
                                               height=HEIGHT, seed=1), side),
                       sun=(90, 0), rays=300_000, stems=False)
    rows = intercept(with_patch(random_layer(3.0, "spherical", width=WIDTH, leaf=LEAF,
                                             height=HEIGHT, rows=(0.5, 0.5), seed=1), side),
                     sun=(90, 0), rays=300_000, stems=False)
    p0 = float(gap_fraction(3.0, 0.5, 0.0))                    # 0.223
    assert abs(patch_gap(random) - p0) < 3 * sampling_sd(p0, 0.5, 0, side * side) + 0.003
    # rows: strips of LAI 6 half the ground wide (leaves overhang their edges): the gap
    # fraction is far above Beer-Lambert's, below the bare half plus exp(-6) under the strips
    assert p0 + 0.2 < patch_gap(rows) < 0.5 * (1 + np.exp(-6.0))


# --- scattering --------------------------------------------------------------------------------

def square(size: float, z: float) -> trimesh.Trimesh:
    h = size / 2
    return trimesh.Trimesh([[-h, -h, z], [h, -h, z], [h, h, z], [-h, h, z]],
                           [[0, 1, 2], [0, 2, 3]], process=False)


def test_scattering_between_a_leaf_and_the_soil_is_the_geometric_series():
    """A wide horizontal leaf just above the soil, vertical sun: the leaf absorbs
    a (1 + t s / (1 - r s)), the soil (1 - s) t / (1 - r s), the sky gets the rest."""
    o = Optics(0.3, 0.4, 0.5)
    r = intercept(square(100.0, 0.01), sun=(90, 0), rays=200_000, scatter=True, optics=o,
                  seed=1)
    a, rr, t, s = o.absorptance, o.reflectance, o.transmittance, o.soil
    assert r.absorbed[0] == pytest.approx(a * (1 + t * s / (1 - rr * s)), abs=0.004)
    assert r.scatter["soil_absorbed"] == pytest.approx((1 - s) * t / (1 - rr * s), abs=0.004)
    total = r.absorbed.sum() + sum(r.scatter[k] for k in ("soil_absorbed", "stem_absorbed",
                                                          "escaped", "residual"))
    assert total == pytest.approx(r.total, abs=0.005)          # energy is conserved
    black = intercept(square(100.0, 0.01), sun=(90, 0), rays=10_000, optics=o)
    assert black.absorbed[0] == pytest.approx(a * black.fraction[0])    # no scattering


def test_scattering_in_a_deep_layer_follows_goudriaan():
    """Spherical leaves, LAI 3, vertical sun, black soil, PAR optics (sigma = 0.15): the
    light absorbed by the leaves over the inner patch follows Goudriaan's (1977) scattering
    approximation (1 - rho) (1 - exp(-k sqrt(1 - sigma) LAI)) within 0.02, and is above the
    black-leaf (1 - sigma) (1 - exp(-k LAI))."""
    lai, k = 3.0, 0.5
    c = random_layer(lai, "spherical", width=WIDTH, leaf=LEAF, height=HEIGHT, seed=2)
    o = Optics(0.10, 0.05, 0.0)
    r = intercept(c, sun=(90, 0), rays=400_000, scatter=True, optics=o, seed=2, stems=False)
    centre = c.matrix[:, :2, 3]
    inner = np.all(np.abs(centre - WIDTH / 2) < WIDTH / 4, axis=1)
    absorbed = r.absorbed[inner].sum() * r.ground_area / (WIDTH / 2) ** 2
    sigma = o.reflectance + o.transmittance
    root = np.sqrt(1 - sigma)
    rho_h = (1 - root) / (1 + root)
    rho = 1 - np.exp(-2 * rho_h * k / (1 + k))
    expect = (1 - rho) * (1 - np.exp(-k * root * lai))
    black = (1 - sigma) * (1 - np.exp(-k * lai))
    assert absorbed == pytest.approx(expect, abs=0.02), (absorbed, expect, black)
    assert absorbed > black + 0.02
