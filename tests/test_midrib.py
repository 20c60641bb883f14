"""Tests of leafsurf.fitting.midrib: bent synthetic leaves with known geometry, petioles, real scans."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import trapezoid
from scipy.spatial.transform import Rotation

from leafsurf.scans.clean import clean
from leafsurf.fitting.frame import PlaneFrame, check_height_field, fit_plane_frame
from leafsurf.fitting.midrib import MidribFrame, choose_frame, find_midrib
from leafsurf.scans.cloud import read_scan
from leafsurf.scans.synthetic import ovate_outline, synthetic_leaf
from common import SCAN_DIR

SCANS = SCAN_DIR
#: the Ando scans and the tomato cotyledons (the maize blades, 32k-109k points, have their own
#: subsampled tests in test_grass.py)
ALL_SCANS = sorted(p.name for p in SCANS.glob("*.xyz") if not p.name.startswith("maize"))
WIDTH = 36.0


def halfwidth(x: np.ndarray) -> np.ndarray:
    """Half-width of the ovate outline at x."""
    o = ovate_outline()
    up = o[o[:, 1] >= 0]
    up = up[np.argsort(up[:, 0])]
    return np.interp(x, up[:, 0], up[:, 1])


def section_mean_z(height: str, x: np.ndarray) -> np.ndarray:
    """Mean height of the cross-section at x (the midrib runs through section centroids)."""
    if height == "flat":
        return np.zeros_like(x)
    return 4 * np.sin(np.pi * np.clip(x / 60, 0, 1)) + 0.01 * halfwidth(x) ** 2 / 3


def bend(pts: np.ndarray, angle_deg: float, twist_deg: float, height: str, seed: int = 0):
    """Bend a synthetic leaf (blade along +x, 0..60) isometrically onto a circular arc of
    ``angle_deg`` about its section-centroid line, twist it by ``twist_deg`` from base to tip,
    move it rigidly. Returns the scan points and the true (s, t, h)."""
    x, y, z = pts.T
    h = z - section_mean_z(height, x)
    r = 60 / np.radians(angle_deg)
    th = np.radians(twist_deg) * x / 60
    c = np.column_stack([r * np.sin(x / r), 0 * x, r * (1 - np.cos(x / r))])
    ey = np.array([0.0, 1, 0])
    nb = np.column_stack([-np.sin(x / r), 0 * x, np.cos(x / r)])
    lat = np.cos(th)[:, None] * ey + np.sin(th)[:, None] * nb
    nor = -np.sin(th)[:, None] * ey + np.cos(th)[:, None] * nb
    p = c + y[:, None] * lat + h[:, None] * nor
    return Rotation.random(random_state=seed).apply(p) + [10.0, -5, 3], np.column_stack([x, y, h])


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a ** 2)))


@pytest.fixture(scope="module")
def scans():
    return {n: clean(read_scan(SCANS / n))[0].points for n in ALL_SCANS}


@pytest.mark.parametrize("height", ["flat", "cupped"])
@pytest.mark.parametrize("angle", [90, 180, 200])
def test_bent_twisted_leaf_is_recovered(height, angle):
    """The smoothed centre line cuts the corner of a tight bend a little, so the blade comes
    out short and s is checked as a fraction of it (as a template divides it by L): traced
    from the tip, 59.4 long at 90 degrees, 58.4-58.7 at 180-200, and 57.5 for the cupped
    leaf at 200 (s RMS 2.17, 1.53 as a fraction of L times 60). Traced from the base, these
    six came out 58.3-59.4 long with s RMS 0.2-1.0, but over more bends and orientations the
    line was farther from the true one (benchmarks/explore_midrib.py)."""
    leaf = synthetic_leaf("ovate", height, n=3000, seed=2).points
    p, truth = bend(leaf, angle, 30, height, seed=angle)
    rib = find_midrib(p)
    assert rib.length == pytest.approx(60.0, rel=0.05)
    assert rib.petiole_length == 0.0
    frame = MidribFrame(rib)
    q = frame.to_local(p)
    sign = np.sign(np.sum(q[:, 1] * truth[:, 1]))         # (t, h) -> (-t, -h) is allowed
    assert rms(q[:, 0] * 60.0 / rib.length - truth[:, 0]) < 0.05 * WIDTH
    assert rms(q[:, 1] - sign * truth[:, 1]) < 0.05 * WIDTH
    assert rms(q[:, 2] - sign * truth[:, 2]) < 0.05 * WIDTH
    assert np.abs(frame.to_scan(q) - p).max() < 1e-9 * np.abs(p).max()
    assert check_height_field(q).is_height_field
    # turning (t, h) to (-t, -h) is a half turn about T: the twist keeps its sign
    assert np.degrees(rib.twist[-1]) == pytest.approx(30.0, abs=10.0)
    t, lat, nor = rib.tangent, rib.lateral, rib.normal         # right-handed orthonormal
    assert np.allclose(np.cross(t, lat), nor, atol=1e-9)
    assert np.allclose(np.einsum("ij,ij->i", t, lat), 0, atol=1e-9)


def test_folded_leaf_fails_over_its_plane_but_not_in_the_midrib_frame():
    # a 180 degree bend is still a graph over the plane through its two arms; 270 folds over it
    leaf = synthetic_leaf("ovate", "flat", n=3000, seed=2).points
    p, _ = bend(leaf, 270, 30, "flat", seed=3)
    assert not check_height_field(fit_plane_frame(p).to_local(p)).is_height_field
    frame, reason = choose_frame(p)
    assert isinstance(frame, MidribFrame), reason
    assert check_height_field(frame.to_local(p)).is_height_field
    assert frame.length == pytest.approx(60.0, rel=0.1)


def test_flat_leaf_chooses_the_plane():
    frame, reason = choose_frame(synthetic_leaf("ovate", "cupped", n=2000).points)
    assert isinstance(frame, PlaneFrame) and "plane" in reason


def with_petiole(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    blade = synthetic_leaf("ovate", "flat", n=3000, seed=seed).points
    x = rng.uniform(-30, 0, 150)
    stalk = np.column_stack([x, rng.uniform(-1, 1, 150), -0.01 * x ** 2])
    return np.vstack([blade, stalk]), np.r_[np.ones(len(blade), bool), np.zeros(150, bool)]


def test_petiole_is_detected_and_masked():
    p, is_blade = with_petiole()
    rib = find_midrib(p)
    stalk = trapezoid(np.sqrt(1 + (0.02 * np.linspace(-30, 0, 301)) ** 2), dx=0.1)  # 31.6
    assert rib.petiole_length == pytest.approx(stalk, rel=0.15)
    assert "petiole" in rib.base_reason
    assert np.mean(rib.blade_mask[~is_blade]) < 0.1            # the stalk is left out
    assert np.mean(rib.blade_mask[is_blade]) > 0.97
    # known bias: the attachment is where the width first reaches petiole_width x the blade's
    # width, a few units into a narrow ovate base (petiole ~+4.7, blade ~-3.6 here)
    assert rib.length == pytest.approx(60.0, rel=0.08)
    assert rib.petiole_direction @ [-1.0, 0, 0] > 0.8


@pytest.mark.parametrize("end", [0, 1])
def test_base_option_picks_the_named_end(end):
    p = synthetic_leaf("ovate", "flat", n=2000, seed=4).points
    named = np.array([[0.0, 0, 0], [60.0, 0, 0]])[end]
    rib = find_midrib(p, base=named)
    assert np.linalg.norm(rib.base - named) < 3.0
    assert "base= point" in rib.base_reason
    auto = find_midrib(p, base="auto")
    assert np.linalg.norm(auto.base - [0.0, 0, 0]) < 3.0     # widest below the middle


def test_frame_dict_round_trip():
    p, _ = bend(synthetic_leaf("ovate", "cupped", n=2000).points, 120, 20, "cupped")
    frame = MidribFrame(find_midrib(p))
    back = MidribFrame.from_dict(json.loads(json.dumps(frame.to_dict())))
    assert np.allclose(back.to_local(p), frame.to_local(p), atol=1e-9)
    # the unrefined line the refined one was checked against is kept, not stored
    plain = find_midrib(p, refine=0)
    np.testing.assert_array_equal(frame.midrib.unrefined.curve, plain.curve)
    assert plain.unrefined is None and back.midrib.unrefined is None



def test_a_corrupt_midrib_frame_is_refused_naming_its_field():
    """(a flat curve, a twist of another length or a null coordinate loaded and failed when
    the fit was used, in scipy's words)"""
    from leafsurf._atomic import FieldError

    p, _ = bend(synthetic_leaf("ovate", "cupped", n=2000).points, 120, 20, "cupped")
    good = MidribFrame(find_midrib(p)).to_dict()
    for change, message in [
            (lambda m: m.update(curve=[1, 2, 3]), r"frame.midrib.curve: expected shape "
             r"\(n, 3\), got \(3,\)"),
            (lambda m: m.update(twist=[0.0]), "frame.midrib.twist: 1 samples, the curve has"),
            (lambda m: m["curve"][0].__setitem__(0, None), "frame.midrib.curve: non-finite"),
            (lambda m: m.update(length="x"), 'frame.midrib.length: expected a number, got "x"'),
            (lambda m: m.update(petiole_direction=[1, 0]),
             "frame.midrib.petiole_direction: expected 3 numbers, got 2")]:
        d = json.loads(json.dumps(good))
        change(d["midrib"])
        with pytest.raises(FieldError, match=message):
            MidribFrame.from_dict(d)


def test_bad_input_names_the_parameter():
    with pytest.raises(ValueError, match="points"):
        find_midrib(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="frame"):
        choose_frame(np.zeros((10, 3)), frame="cylinder")


def test_real_scans(scans, capsys):
    rows = []
    for name, p in scans.items():
        rib = find_midrib(p)
        frame = MidribFrame(rib)
        blade = p[rib.blade_mask]
        q = frame.to_local(blade)
        assert np.abs(frame.to_scan(q) - blade).max() < 1e-9 * np.abs(blade).max()
        before = check_height_field(fit_plane_frame(p).to_local(p)).fold_fraction
        after = check_height_field(q)
        rows.append((name, rib.length, rib.petiole_length, before, after.fold_fraction))
        if name in ("sugarbeet_ando_2.xyz", "sugarbeet_ando_4.xyz"):
            assert after.is_height_field, name
        if name == "sugarbeet_ando_1.xyz":
            assert 15 < rib.petiole_length < 45
            assert rib.blade_mask.mean() > 0.8
        if name.startswith("soybean"):
            assert rib.petiole_length < 5, name
    with capsys.disabled():
        print("\nscan                   blade L  petiole  fold plane  fold midrib")
        for r in rows:
            print(f"{r[0]:22s} {r[1]:7.1f} {r[2]:8.1f} {r[3]:11.3f} {r[4]:12.3f}")


@pytest.mark.parametrize("angles", [(30, -50, 110), (0, 90, 0), (170, 10, -80)])
def test_midrib_does_not_depend_on_the_scan_orientation(angles):
    """Rotating and moving the cloud moves its midrib with it. Regression: the cross-section
    coordinates used a basis per point from the world axis least aligned with its tangent,
    which switched inside a section for some orientations (sugarbeet_ando_4 at (30, -50,
    110) degrees: petiole 43.5 instead of 42.2, blade 49.9 instead of 51.3 long)."""
    pts = clean(read_scan(SCAN_DIR / "sugarbeet_ando_4.xyz"))[0].points
    R = Rotation.from_euler("xyz", angles, degrees=True).as_matrix()
    move = np.array([5.0, -3.0, 100.0])
    ref, got = find_midrib(pts), find_midrib(pts @ R.T + move)
    assert got.length == pytest.approx(ref.length, rel=1e-6)
    assert got.petiole_length == pytest.approx(ref.petiole_length, rel=1e-6)
    np.testing.assert_array_equal(got.blade_mask, ref.blade_mask)
    np.testing.assert_allclose((got.curve - move) @ R, ref.curve, atol=1e-6 * ref.length)


def test_refinement_that_wanders_from_the_unrefined_line_is_dropped():
    """Regression: on this cupped leaf bent by 90 degrees the refinement passes turned the
    centre line into an S, 0.49 of the blade's width from the unrefined line and 4.85 (RMS)
    from the true one, without stretching it enough for the length check; the unrefined line
    (0.73 from the truth) is now kept."""
    from scipy.spatial import cKDTree

    leaf = synthetic_leaf("ovate", "cupped", n=3000, seed=8).points
    p, _ = bend(leaf, 90, 30, "cupped", seed=90)
    r = 60 / np.radians(90)
    x = np.linspace(0, 60, 2001)
    true = Rotation.random(random_state=90).apply(
        np.column_stack([r * np.sin(x / r), 0 * x, r * (1 - np.cos(x / r))])) + [10.0, -5, 3]
    rib = find_midrib(p)
    assert "away from the unrefined line" in rib.base_reason and rib.unrefined is None
    assert rms(cKDTree(true).query(rib.curve)[0]) < 1.0
    assert rib.length == pytest.approx(60.0, rel=0.03)


@pytest.mark.parametrize("name", ["soybean_ando_4", "sugarbeet_ando_4"])
def test_midrib_does_not_depend_on_the_order_of_the_points(scans, name):
    """Regression: the ends' sweeps started at the cloud's first point and the centre line was
    binned by graph distance from the first end found, so shuffling the points moved the
    midrib (soybean_ando_4: blade 53.0 instead of 77.8 long and the other end as base;
    sugarbeet_ando_4 traced from its other end: petiole 43.5 instead of 42.2)."""
    pts = scans[f"{name}.xyz"]
    perm = np.random.default_rng(1).permutation(len(pts))
    ref, got = find_midrib(pts), find_midrib(pts[perm])
    assert got.length == pytest.approx(ref.length, rel=1e-6)
    assert got.petiole_length == pytest.approx(ref.petiole_length, rel=1e-6, abs=1e-9)
    np.testing.assert_array_equal(got.blade_mask, ref.blade_mask[perm])
    np.testing.assert_allclose(got.curve, ref.curve, atol=1e-6 * ref.length)
    assert got.base_reason == ref.base_reason


def test_a_scan_written_twice_has_a_midrib():
    """Every point duplicated (a scan saved twice, fitted with --no-clean): the spacing
    ignores the exact duplicates, so the midrib is the single scan's, not "all points
    coincide"."""
    pts = read_scan(SCAN_DIR / "sugarbeet_ando_4.xyz").points
    once, twice = find_midrib(pts), find_midrib(np.vstack([pts, pts]))
    assert twice.length == pytest.approx(once.length, rel=1e-12)
    assert len(twice.blade_mask) == 2 * len(pts)
    np.testing.assert_array_equal(twice.blade_mask, np.tile(once.blade_mask, 2))


def test_midrib_frame_is_frozen_and_maps_one_point_like_the_plane_frame():
    """The midrib's arrays are read-only copies (editing them moved a fit in its frame),
    also after pickling; to_local/to_scan take a single (3,) point (they refused it, where
    PlaneFrame took it) and give the shape they were given."""
    import dataclasses
    import pickle

    p, _ = with_petiole(seed=1)
    rib = find_midrib(p)
    frame = MidribFrame(rib)
    local = frame.to_local(p)
    back = pickle.loads(pickle.dumps(frame))
    for m in (rib, back.midrib):
        for name in m._ARRAYS:
            arr = getattr(m, name)
            assert not arr.flags.writeable, name
            with pytest.raises(ValueError, match="read-only"):
                arr[...] = 0
    assert rib.blade_mask.dtype == bool and rib.blade_mask.shape == (len(p),)
    np.testing.assert_allclose(back.to_local(p), local, rtol=0, atol=1e-9)
    curve = np.array(rib.curve)
    other = dataclasses.replace(rib, curve=curve)
    curve += 100.0                                  # the caller's copy, not the midrib's
    np.testing.assert_array_equal(other.curve, rib.curve)
    for i in (0, 1234):
        one = frame.to_local(p[i])
        assert one.shape == (3,)
        np.testing.assert_allclose(one, local[i], rtol=0, atol=1e-9)
        assert frame.to_scan(local[i]).shape == (3,)
        np.testing.assert_allclose(frame.to_scan(local[i]), p[i], rtol=0, atol=1e-9)
    assert frame.to_scan(local[:2]).shape == (2, 3)
    with pytest.raises(ValueError, match=r"local: expected shape \(3,\) or \(n, 3\), got \(2,\)"):
        frame.to_scan([1.0, 2.0])
    with pytest.raises(ValueError, match="non-finite"):
        frame.to_scan([np.nan, 0.0, 0.0])
