"""Tests of leafsurf.fitting.frame (least-squares plane frame, fold check) and leafsurf.fitting.outline
(alpha-shape outline, its simplification to the initial points).

From the mathematics: the frame is a rigid motion (exact round trip, orthonormal axes, z the
signed distance to the least-squares plane) and does not depend on where the scanner stood
(up to its documented sign conventions). The outline keeps every re-entrant sinus of a lobed
leaf, passes through data points, and survives scan-line striping.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from common import (DEGENERATE, FOLDED_SCANS, HEIGHT_FIELD_SCANS, PLANES, leaf_in_3d,
                    leaf_points, lobed_sinus_directions, random_rotation, scan_height_field,
                    scan_path, striped_points, true_polygon)
from leafsurf import FittingError, clean, read_scan
from leafsurf.fitting.frame import PlaneFrame, check_height_field, fit_plane_frame
from leafsurf.fitting.outline import Outline, auto_alpha, leaf_outline, simplify_outline


# =========================================================================== plane frame
@pytest.mark.parametrize("height", ["flat", "tilted", "saddle", "cupped"])
@pytest.mark.parametrize("seed", [0, 1])
def test_frame_round_trip_is_rigid(height, seed):
    rng = np.random.default_rng(seed)
    pts = leaf_in_3d("ovate", height, 800, seed=seed, rotation=random_rotation(rng),
                     offset=rng.uniform(-1e3, 1e3, 3))
    fr = fit_plane_frame(pts)
    np.testing.assert_allclose(fr.axes @ fr.axes.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(fr.axes) == pytest.approx(1.0, abs=1e-14)
    local = fr.to_local(pts)
    np.testing.assert_allclose(fr.to_scan(local), pts, rtol=0, atol=1e-10)
    # rigid: pairwise distances are unchanged
    i, j = rng.integers(0, len(pts), (2, 200))
    np.testing.assert_allclose(np.linalg.norm(local[i] - local[j], axis=1),
                               np.linalg.norm(pts[i] - pts[j], axis=1), rtol=1e-12, atol=1e-10)
    # round trip from the frame side too
    q = rng.normal(size=(50, 3)) * 30
    np.testing.assert_allclose(fr.to_local(fr.to_scan(q)), q, atol=1e-10)


@pytest.mark.parametrize("height", ["tilted", "saddle", "cupped"])
def test_frame_z_is_signed_distance_to_least_squares_plane(height):
    rng = np.random.default_rng(7)
    pts = leaf_in_3d("ovate", height, 1000, seed=3, rotation=random_rotation(rng),
                     offset=[10.0, -4.0, 2.5])
    fr = fit_plane_frame(pts)
    local = fr.to_local(pts)
    np.testing.assert_allclose(local[:, 2], (pts - fr.origin) @ fr.normal, atol=1e-12)
    # the plane passes through the centroid, its normal is the direction of least variance
    np.testing.assert_allclose(fr.origin, pts.mean(axis=0), atol=1e-12)
    w, v = np.linalg.eigh(np.cov((pts - pts.mean(axis=0)).T))
    assert abs(abs(v[:, 0] @ fr.normal) - 1.0) < 1e-10
    assert abs(local[:, 2].mean()) < 1e-10
    # the x axis is the main axis: largest extent, then y
    rms = np.sqrt(np.mean(local ** 2, axis=0))
    assert rms[0] > rms[1] > rms[2]
    np.testing.assert_allclose(fr.singular_values, rms, rtol=1e-10, atol=1e-12 * rms[0])
    # sign conventions: z toward the scanner's +z, wider end toward -x (third moment > 0)
    assert fr.normal[2] >= 0
    assert np.mean(local[:, 0] ** 3) > 0


@pytest.mark.parametrize("name", sorted(PLANES))
def test_planar_leaf_has_zero_height(name):
    rng = np.random.default_rng(11)
    pts = leaf_in_3d("ovate", name, 600, seed=5, rotation=random_rotation(rng))
    local = fit_plane_frame(pts).to_local(pts)
    assert np.ptp(local[:, 2]) < 1e-10 * np.ptp(local[:, 0])


def test_frame_invariant_under_translation_and_rotation_about_scanner_z():
    base = leaf_in_3d("ovate", "cupped", 1000, seed=2)
    tilt = random_rotation(np.random.default_rng(3))
    if tilt[2, 2] < 0.3:         # keep the leaf facing the scanner's +z
        tilt = np.diag([1.0, -1.0, -1.0]) @ tilt
    pts = base @ tilt.T
    ref = fit_plane_frame(pts).to_local(pts)
    for ang, off in [(0.0, [1e3, -2e3, 5.0]), (1.1, [0.0, 0.0, 0.0]), (-2.7, [3.0, 4.0, -5.0])]:
        c, s = np.cos(ang), np.sin(ang)
        rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        moved = pts @ rz.T + off
        np.testing.assert_allclose(fit_plane_frame(moved).to_local(moved), ref, atol=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_frame_invariant_under_any_rigid_motion_up_to_signs(seed):
    rng = np.random.default_rng(100 + seed)
    pts = leaf_in_3d("ovate", "saddle", 1000, seed=seed)
    ref = fit_plane_frame(pts).to_local(pts)
    moved = pts @ random_rotation(rng).T + rng.uniform(-100, 100, 3)
    got = fit_plane_frame(moved).to_local(moved)
    signs = np.sign(np.sum(got * ref, axis=0))
    np.testing.assert_allclose(got * signs, ref, atol=1e-9)
    # the x sign is intrinsic (third moment), and the frame stays right-handed
    assert signs[0] == 1
    assert np.prod(signs) == 1


@pytest.mark.parametrize("kind", sorted(DEGENERATE))
def test_degenerate_clouds_raise_fitting_error(kind):
    with pytest.raises(FittingError):
        fit_plane_frame(DEGENERATE[kind])


def test_frame_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"points: expected shape \(n, 3\)"):
        fit_plane_frame(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        fit_plane_frame(np.array([[0, 0, 0], [1, 0, 0], [0, 1, np.nan]], float))


def test_frame_dict_round_trip():
    pts = leaf_in_3d("ovate", "cupped", 300, seed=1, rotation=random_rotation(np.random.default_rng(1)))
    fr = fit_plane_frame(pts)
    back = PlaneFrame.from_dict(fr.to_dict())
    for a in ("origin", "axes", "singular_values"):
        np.testing.assert_array_equal(getattr(back, a), getattr(fr, a))


# =========================================================================== fold check
def _cleaned_local(name):
    cloud, _ = clean(read_scan(scan_path(name)))
    fr = fit_plane_frame(cloud.points)
    return fr.to_local(cloud.points)


@pytest.mark.parametrize("name", HEIGHT_FIELD_SCANS)
def test_height_field_scans_pass_fold_check(name):
    fc = check_height_field(_cleaned_local(name))
    assert fc.is_height_field, str(fc)
    assert "single-valued" in str(fc)


@pytest.mark.parametrize("name", FOLDED_SCANS)
def test_folded_scans_are_flagged(name):
    fc = check_height_field(_cleaned_local(name))
    assert not fc.is_height_field
    assert "FOLDS" in str(fc)


def test_synthetic_fold_is_flagged_and_flat_leaf_is_not():
    xy, z = leaf_points("ovate", "flat", 3000, seed=4)
    flat = np.column_stack([xy, z])
    assert check_height_field(flat).is_height_field
    # fold the tip (x > 35) back over the blade, 6 units above it
    tip = flat[:, 0] > 35
    folded = flat.copy()
    folded[tip, 0] = 70 - folded[tip, 0]
    folded[tip, 2] = 6.0
    fc = check_height_field(folded)
    assert not fc.is_height_field
    assert fc.fold_fraction > 0.15


# =========================================================================== outline
def _covered_fraction(poly, xy):
    return float(np.mean(shapely.intersects_xy(poly.buffer(1e-9 * np.ptp(xy)), xy[:, 0], xy[:, 1])))


def _check_outline_invariants(o: Outline, xy: np.ndarray):
    assert len(np.unique(o.indices)) == len(o.indices) >= 3
    np.testing.assert_array_equal(o.xy, xy[o.indices])      # vertices are data points
    assert o.polygon.is_valid and o.polygon.exterior.is_simple
    assert shapely.LinearRing(o.xy).is_ccw
    assert o.alpha > 0


@pytest.mark.parametrize("grid", [True, False], ids=["grid", "scattered"])
def test_lobed_outline_keeps_every_sinus(grid):
    xy, _ = leaf_points("lobed", "cupped", 6000, grid=grid, seed=3)
    o = leaf_outline(xy)
    _check_outline_invariants(o, xy)
    truth = true_polygon("lobed")
    assert o.area == pytest.approx(truth.area, rel=0.05)
    assert _covered_fraction(o.polygon, xy) == 1.0
    centre, dirs, tip = lobed_sinus_directions()
    radius = 40.0
    assert len(dirs) == 6         # 4 sinuses between lobes, 2 at the petiole side
    for d in dirs:
        # the outline reaches down to within a few alpha of the sinus tip ...
        assert shapely.Point(centre + tip * d).distance(o.polygon.exterior) < 3 * o.alpha
        # ... and a test point in the sinus, alpha away from both lobes, is outside it
        for r in np.arange(tip, radius, 0.05):
            q = shapely.Point(centre + r * d)
            if not truth.contains(q) and truth.exterior.distance(q) >= o.alpha:
                break
        assert r < tip + 0.5 * (radius - tip), "test point not near the sinus tip"
        assert not o.polygon.contains(q)


@pytest.mark.parametrize("outline", ["ovate", "lobed"])
@pytest.mark.parametrize("height", ["flat", "grooved"])
def test_outline_is_simple_through_data_points(outline, height):
    xy, _ = leaf_points(outline, height, 2500, seed=9)
    o = leaf_outline(xy)
    _check_outline_invariants(o, xy)
    assert o.length == pytest.approx(o.polygon.exterior.length)
    assert o.area == pytest.approx(true_polygon(outline).area, rel=0.08)
    assert o.alpha == pytest.approx(auto_alpha(xy))


def test_outline_of_largest_piece_only():
    xy, _ = leaf_points("ovate", "flat", 2000, seed=1)
    far = xy[:40] + [500.0, 0.0]                     # a detached fragment
    both = np.vstack([xy, far])
    ref = leaf_outline(xy)
    o = leaf_outline(both, alpha=ref.alpha)
    assert o.indices.max() < len(xy)
    np.testing.assert_array_equal(o.indices, ref.indices)


STRIPES = [
    pytest.param("ovate", 0.0, None, id="ovate-0"),
    pytest.param("lobed", 0.0, None, id="lobed-0"),
    pytest.param("ovate", 0.0, 1, id="ovate-0-offset"),
    pytest.param("lobed", 0.0, 1, id="lobed-0-offset"),
    pytest.param("ovate", 1.1, None, id="ovate-1.1"),
    pytest.param("lobed", 0.7, 1, id="lobed-0.7-offset"),
    # regressions: Qhull's flat triangles on rotated scan lines (|cross| ~ 1e-15) used to
    # unbalance the boundary walk and lose most of the leaf
    pytest.param("ovate", 0.7, None, id="ovate-0.7"),
    pytest.param("lobed", 0.3, 1, id="lobed-0.3-offset"),
]


@pytest.mark.parametrize("outline, angle, seed", STRIPES)
def test_outline_robust_to_scan_line_striping(outline, angle, seed):
    truth = true_polygon(outline)
    xy = striped_points(truth, 0.5, ratio=2.0, angle=angle, seed=seed)
    o = leaf_outline(xy)
    _check_outline_invariants(o, xy)
    assert _covered_fraction(o.polygon, xy) > 0.99        # one loop around the whole leaf
    assert o.area == pytest.approx(truth.area, rel=0.05)
    # alpha comes from the spacing across the lines (about 2x the along-line spacing)
    assert 2 * 0.5 * 2.0 < o.alpha < 4 * 0.5 * 2.0


def test_outline_errors():
    xy, _ = leaf_points("ovate", "flat", 200, seed=0)
    with pytest.raises(ValueError, match="alpha"):
        leaf_outline(xy, alpha=0.0)
    with pytest.raises(FittingError, match="no outline"):
        leaf_outline(xy, alpha=1e-6)
    with pytest.raises(ValueError, match=r"xy: expected shape \(n, 2\)"):
        leaf_outline(np.zeros((10, 3)))


# =========================================================================== simplify_outline
@pytest.fixture(scope="module")
def scattered_outline():
    xy, _ = leaf_points("lobed", "cupped", 4000, seed=5)
    return leaf_outline(xy)


@pytest.mark.parametrize("method", ["fewest", "douglas-peucker"])
@pytest.mark.parametrize("tolerance", [0.0, 0.05, 0.3, 1.0, 3.0])
def test_simplify_by_tolerance(scattered_outline, tolerance, method):
    o = scattered_outline
    pos = simplify_outline(o, tolerance=tolerance, method=method)
    assert np.all(np.diff(pos) > 0) and pos[0] >= 0 and pos[-1] < len(o)
    assert len(pos) >= 3
    simple = shapely.Polygon(o.xy[pos])
    assert simple.is_valid
    assert shapely.hausdorff_distance(simple.exterior, o.polygon.exterior) <= tolerance + 1e-9
    if tolerance == 0.0:
        assert len(pos) == len(o)          # scattered points: no collinear vertices


def _chord_within(xy: np.ndarray, a: int, b: int, tolerance: float) -> bool:
    """The outline vertices strictly between ``a`` and ``b`` (going forward) lie within
    ``tolerance`` of the chord from ``a`` to ``b``."""
    n = len(xy)
    dropped = xy[(a + np.arange(1, (b - a) % n)) % n]
    chord = shapely.LineString([xy[a], xy[b]])
    return not len(dropped) or shapely.distance(chord, shapely.points(dropped)).max() <= tolerance


def _chords_within(xy: np.ndarray, pos: np.ndarray, tolerance: float) -> bool:
    """Every outline vertex dropped lies within ``tolerance`` of the chord that replaces it."""
    return all(_chord_within(xy, a, b, tolerance) for a, b in zip(pos, np.roll(pos, -1)))


def _fewest_by_brute_force(xy: np.ndarray, tolerance: float) -> int:
    """The fewest vertices of a simplification within ``tolerance``, over every start."""
    n = len(xy)
    valid = [[d for d in range(1, n) if _chord_within(xy, i, (i + d) % n, tolerance)]
             for i in range(n)]
    best = n
    for s in range(n):
        count = [0] + [n + 1] * n
        for a in range(n):
            for d in valid[(s + a) % n]:
                if a + d <= n:
                    count[a + d] = min(count[a + d], count[a] + 1)
        best = min(best, count[n])
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fewest_simplification_is_minimal(seed):
    """On small random star-shaped polygons the 'fewest' simplification has the fewest
    vertices any cycle of valid chords can have (brute force over every start; ours tries a
    few starts and matches it on these), and 0-36 % fewer than Douglas-Peucker's."""
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, 40))
    xy = np.column_stack([np.cos(ang), np.sin(ang)]) * rng.uniform(8, 10, (40, 1))
    o = Outline(np.arange(40), xy, 1.0)
    for tol in (0.3, 0.8):
        pos = simplify_outline(o, tolerance=tol)
        assert _chords_within(xy, pos, tol) and shapely.Polygon(xy[pos]).is_valid
        assert len(pos) == _fewest_by_brute_force(xy, tol)
        assert len(pos) <= len(simplify_outline(o, tolerance=tol, method="douglas-peucker"))


def test_fewest_simplification_of_real_outlines():
    """One point spacing on the shared scans' outlines: fewer vertices than Douglas-Peucker
    (in the fits: 25 vs 33 on soybean_ando_1, 38 vs 52 on sugarbeet_ando_4), the same
    guarantee.
    On sugarbeet_ando_4 the shortest cycle of chords crosses itself where two parts of the
    outline come within two tolerances; those chords are forbidden and the cycle searched
    again."""
    from leafsurf.fitting._simplify import shortcuts, shortest_cycle
    from common import default_fit

    for name in ("soybean_ando_1", "sugarbeet_ando_4"):
        o = leaf_outline(default_fit(name).data[:, :2])
        tol = o.alpha / 2.5                    # fit_leaf's default: one point spacing
        pos = simplify_outline(o, tolerance=tol)
        assert len(pos) <= 0.85 * len(simplify_outline(o, tolerance=tol,
                                                       method="douglas-peucker"))
        assert _chords_within(o.xy, pos, tol) and shapely.Polygon(o.xy[pos]).is_valid
    # the outline the sugar beet fit simplified, at 0.6 mm (the fit's tolerance: 0.63 mm)
    xy = np.ascontiguousarray(default_fit("sugarbeet_ando_4").outline)
    cuts = shortcuts(xy, 0.6)
    first, _ = shortest_cycle(len(xy), *cuts, np.ones(len(cuts[1]), bool), 0)
    assert not shapely.Polygon(xy[first]).is_valid       # the case the retry is for
    pos = simplify_outline(Outline(np.arange(len(xy)), xy, 1.5), tolerance=0.6)
    assert _chords_within(xy, pos, 0.6) and shapely.Polygon(xy[pos]).is_valid
    assert len(pos) <= len(first) + 2


def test_simplify_count_decreases_with_tolerance(scattered_outline):
    counts = [len(simplify_outline(scattered_outline, tolerance=t))
              for t in (0.0, 0.1, 0.3, 1.0, 3.0, 10.0)]
    assert counts == sorted(counts, reverse=True)
    assert counts[0] > counts[-1]


@pytest.mark.parametrize("count", [3, 4, 10, 17, 40, 100])
def test_simplify_by_count(scattered_outline, count):
    pos = simplify_outline(scattered_outline, count=count)
    # Douglas-Peucker can skip counts: exact for small counts, 'about' for larger ones
    if count <= 17:
        assert len(pos) == count
    else:
        assert 0.95 * count <= len(pos) <= count
    assert np.all(np.diff(pos) > 0)
    assert shapely.Polygon(scattered_outline.xy[pos]).is_valid


def test_simplify_count_at_least_the_outline_keeps_all(scattered_outline):
    n = len(scattered_outline)
    for count in (n, n + 10):
        np.testing.assert_array_equal(simplify_outline(scattered_outline, count=count), np.arange(n))


def test_simplify_by_count_reaches_the_tolerance_zero_count():
    """Regression: count=c must try tolerance 0 (only exactly collinear vertices dropped)."""
    truth = true_polygon("ovate")
    xy = striped_points(truth, 0.5, ratio=1.0, angle=0.3)
    o = leaf_outline(xy)
    c = len(simplify_outline(o, tolerance=0.0))
    assert c < len(o)
    assert len(simplify_outline(o, count=c)) == c


def test_simplify_errors(scattered_outline):
    o = scattered_outline
    with pytest.raises(ValueError, match="exactly one"):
        simplify_outline(o)
    with pytest.raises(ValueError, match="exactly one"):
        simplify_outline(o, tolerance=1.0, count=5)
    with pytest.raises(ValueError, match="count"):
        simplify_outline(o, count=2)
    with pytest.raises(ValueError, match="tolerance"):
        simplify_outline(o, tolerance=-1.0)
    with pytest.raises(ValueError, match="method: 'visvalingam' is not one of"):
        simplify_outline(o, tolerance=1.0, method="visvalingam")


def test_real_scan_outline_through_data_points():
    xy, _ = scan_height_field("soybean_ando_1")
    o = leaf_outline(xy)
    _check_outline_invariants(o, xy)
    assert _covered_fraction(o.polygon, xy) == 1.0


def test_plane_frame_is_frozen_with_read_only_copies():
    """(its arrays were the caller's and writeable: fit.frame.origin[:] += 100 moved a
    fit's mesh); pickling keeps them read-only."""
    import pickle

    pts = leaf_in_3d("ovate", "cupped", 300, seed=2)
    origin, axes, sv = np.zeros(3), np.eye(3), np.ones(3)
    fr = PlaneFrame(origin, axes, sv)
    origin += 5.0
    assert fr.origin.tolist() == [0.0, 0.0, 0.0]
    for frame in (fr, fit_plane_frame(pts), pickle.loads(pickle.dumps(fit_plane_frame(pts)))):
        for name in ("origin", "axes", "singular_values"):
            arr = getattr(frame, name)
            assert not arr.flags.writeable and arr.dtype == np.float64, name
            with pytest.raises(ValueError, match="read-only"):
                arr[...] = 0.0


def test_plane_frame_maps_one_point_or_rows_to_the_same_shape():
    pts = leaf_in_3d("ovate", "cupped", 300, seed=3)
    fr = fit_plane_frame(pts)
    local = fr.to_local(pts)
    assert fr.to_local(pts[7]).shape == (3,) and fr.to_scan(local[7]).shape == (3,)
    np.testing.assert_allclose(fr.to_local(pts[7]), local[7], rtol=0, atol=1e-12)
    np.testing.assert_allclose(fr.to_scan(local[7]), pts[7], rtol=0, atol=1e-9)
    assert fr.to_scan(local[:1]).shape == (1, 3)
    with pytest.raises(ValueError, match=r"points: expected shape \(3,\) or \(n, 3\), got \(2,\)"):
        fr.to_scan([1.0, 2.0])
    with pytest.raises(ValueError, match=r"got \(4, 2\)"):
        fr.to_local(np.zeros((4, 2)))
