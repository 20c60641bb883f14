"""Bent leaves (issue 5): every shared scan fits at 1 % with LIN and CUB, folded ones in the
midrib frame, with a 3D RMS distance of at most 1.5x the median point spacing; templates are
normalized, versioned and keep their blade area."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from leafsurf import FormatError
from leafsurf.fitting.fit import fit_leaf
from leafsurf.fitting.report import plot_fit
from leafsurf.library.template import LeafTemplate, load_template, template_from_fit

from common import SCAN_DIR as SCANS, default_fit

NAMES = [f"soybean_ando_{i}" for i in range(1, 5)] + [f"sugarbeet_ando_{i}" for i in range(1, 5)]
FOLDED = {"sugarbeet_ando_2", "sugarbeet_ando_4"}


LAYERED = pytest.mark.xfail(strict=True, reason=(
    "soybean_ando_3 is not one clean sheet: a 12-neighbour plane in 3D sees 0.36 mm RMS of "
    "noise, but the 3D RMS about the smooth fitted surface is 0.96 mm, and cross-sections "
    "show a second sheet 2-4 mm off the blade over parts of it (5.9 % of the points over "
    "another sheet) and patches of 2-4 mm scatter; a single smooth surface passes between "
    "them at 1.85-1.87x the spacing (1.74x before the denoiser's local noise smoothed the "
    "scatter patches; leaving the minority sheet out gives 1.39-1.40x but LIN then needs "
    "6.4 % of the points, over issue 4's 5 %: benchmarks/explore_sheets.py, README)"))


@pytest.mark.parametrize("method", ["lin", "cub"])
@pytest.mark.parametrize("name", [pytest.param(n, marks=LAYERED) if n == "soybean_ando_3"
                                  else n for n in NAMES])
def test_every_scan_fits_at_one_percent_in_3d(name, method):
    fit = default_fit(name, method)
    s = fit.stats
    assert s["greedy_converged"]
    assert s["rms_3d"] <= 1.5 * s["median_spacing_3d"], s
    kind = type(fit.frame).__name__
    assert kind == ("MidribFrame" if name in FOLDED else "PlaneFrame")


def test_3d_distances_follow_the_curved_surface_of_a_lin_midrib_fit():
    """A LIN fit in the midrib frame is linear in (s, t, h), so curved in scan coordinates:
    points on it (its triangles' centroids, mapped back) are on the surface the 3D distances
    are measured to. Regression: they were measured to the flat triangles between the mapped
    vertices, which cut across the arch: such points were up to 1.67 spacings (median 0.13)
    off it on sugarbeet_ando_2, and its LIN fit's 3D RMS read 0.94x the spacing (then 0.74x,
    now 0.73x as its CUB fit's). What is left is the chord of the 4-times refined mesh: a
    median of 0.021 spacings (max 0.24) with the data-dependent flips' longer triangles,
    0.02 before them (measured)."""
    from leafsurf.fitting.fit import distances_3d

    fit = default_fit("sugarbeet_ando_2", "lin")
    assert type(fit.frame).__name__ == "MidribFrame" and fit.curved_between_vertices
    assert not default_fit("soybean_ando_1", "lin").curved_between_vertices
    on = fit.to_scan(fit.vertices[fit.triangles].mean(axis=1))
    d = distances_3d(fit, on) / fit.stats["median_spacing_3d"]
    assert d.max() < 0.25 and np.median(d) < 0.03
    assert fit.stats["rms_3d_over_spacing"] < 0.8
    with pytest.raises(ValueError, match="resolution: expected an integer >= 1"):
        fit.mesh(resolution=0)


def test_accuracy_is_the_same_length_in_either_frame():
    """1 % is of the z-range over the leaf's plane, whatever the frame fitted in."""
    from leafsurf.fitting.fit import accuracy_range

    fit = default_fit("sugarbeet_ando_2", "lin")          # folded: midrib frame
    s = fit.stats
    pts = fit.to_scan(fit.data)
    c = pts - pts.mean(axis=0)
    normal = np.linalg.svd(c, full_matrices=False)[2][2]
    assert s["z_range"] == pytest.approx(np.ptp(c @ normal), rel=1e-5)
    assert s["height_range"] == pytest.approx(np.ptp(fit.data[:, 2]))
    assert s["height_range"] < 0.3 * s["z_range"]        # 3.3 of 13.3 mm: the arch is gone
    assert s["threshold"] == pytest.approx(0.01 * s["z_range"])
    assert accuracy_range(fit.frame, fit.data[:, :2], fit.data[:, 2]) == pytest.approx(
        s["z_range"], rel=1e-5)                        # (the fitted xy are snapped)
    # a leaf that is a height field: the two frames ask for the same length (to 0.1 %)
    plane, midrib = (fit_leaf(SCANS / "soybean_ando_1.xyz", accuracy="5%", frame=f,
                              blade_only=True) for f in ("plane", "midrib"))
    assert midrib.stats["threshold"] == pytest.approx(plane.stats["threshold"], rel=1e-3)
    assert midrib.stats["threshold"] == pytest.approx(0.05 * midrib.stats["z_range"])
    assert midrib.stats["height_range"] < 0.9 * midrib.stats["z_range"]


_TWO_LINES = re.compile(r"fitted along the (unrefined centre line instead \(blade ([\d.]+) "
                        r"long, petiole [\d.]+\)|refined centre line): (\d+) points, (\d+) "
                        r"along the (un)?refined one")


@pytest.mark.parametrize("method", ["lin", "cub"])
def test_midrib_fit_keeps_the_more_compact_centre_line(method):
    """The refined centre line suits clean bends, the unrefined one noisy scans (README,
    *Bent leaves*): a midrib-frame fit is made on both and keeps the one that needs fewer
    points. On sugarbeet_ando_2 the unrefined one: 35 LIN points instead of 53, 24 CUB
    instead of 43, with the same 3D RMS (0.73x the spacing)."""
    fit = default_fit("sugarbeet_ando_2", method)
    m = _TWO_LINES.search(fit.extra["frame_reason"])
    assert m and m[1].startswith("unrefined"), fit.extra["frame_reason"]
    assert int(m[3]) == fit.n_points < 0.8 * int(m[4])
    assert fit.frame.midrib.length == pytest.approx(float(m[2]), rel=1e-3)
    assert fit.stats["rms_3d_over_spacing"] < 0.8
    # sugarbeet_ando_4's refinement wandered and was dropped: one centre line, one fit
    f4 = default_fit("sugarbeet_ando_4", method)
    assert "wandered" in f4.frame.midrib.base_reason
    assert not _TWO_LINES.search(f4.extra["frame_reason"])


def test_refined_centre_line_is_kept_where_it_fits_with_fewer_points():
    """A synthetic leaf bent by 90 degrees and twisted by 30, in the midrib frame (it is
    still a height field over its plane): the refined line's fit is the more compact (14
    LIN points against 17 when this was written)."""
    from leafsurf.scans.synthetic import synthetic_leaf
    from test_midrib import bend

    leaf = synthetic_leaf("ovate", "flat", n=3000, seed=2, noise=0.3).points
    pts, _ = bend(leaf, 90, 30, "flat", seed=90)
    fit = fit_leaf(pts, method="lin", frame="midrib")
    m = _TWO_LINES.search(fit.extra["frame_reason"])
    assert m and m[1] == "refined centre line", fit.extra["frame_reason"]
    assert int(m[3]) == fit.n_points < int(m[4])


def test_midrib_fit_round_trips_and_reports(tmp_path):
    import matplotlib.image as mpimg

    from leafsurf.fitting.fit import load_fit

    fit = default_fit("sugarbeet_ando_4", "cub")
    assert fit.extra["petiole"]["length"] > 10          # the long scanned petiole
    fit.save(tmp_path / "f.json")
    back = load_fit(tmp_path / "f.json")
    assert type(back.frame).__name__ == "MidribFrame"
    p = fit.data[:50]
    np.testing.assert_allclose(back.to_scan(p), fit.to_scan(p), atol=1e-9)
    plot_fit(fit, tmp_path / "r.png")
    img = mpimg.imread(tmp_path / "r.png")
    assert img.shape[1] > 1500 and float(np.std(img[..., :3])) > 0.05


@pytest.mark.parametrize("name,method", [("soybean_ando_1", "cub"), ("sugarbeet_ando_4", "cub"),
                                         ("sugarbeet_ando_1", "lin")])
def test_template_normalized_and_area(name, method, tmp_path):
    fit = default_fit(name, method)
    t = template_from_fit(fit, species="x")
    o = t.outline
    assert o[:, 0].min() > -0.05 and o[:, 0].max() < 1.1      # base near 0, tip near 1
    assert np.linalg.norm(t.midrib[0]) < 1e-12                # bending starts at the origin
    np.testing.assert_allclose(t.midrib[1] - t.midrib[0], [t.bend_s[1], 0, 0], atol=1e-2)
    m = t.mesh(resolution=4 if method == "cub" else None)
    assert m.area == pytest.approx(t.area, rel=1e-9)
    # finer meshes of the same cubic have (nearly) the same area
    if method == "cub":
        assert t.mesh(resolution=8).area == pytest.approx(t.area, rel=0.02)
    # the straightened relief: bending removed keeps the relief points
    flat = t.mesh(resolution=2, bending="remove")
    assert np.abs(flat.vertices[:, 2]).max() < 1.0
    t.save(tmp_path / "t.json")
    back = load_template(tmp_path / "t.json")
    np.testing.assert_array_equal(back.vertices, t.vertices)
    np.testing.assert_array_equal(back.triangles, t.triangles)
    assert back.area == t.area and back.species == "x"
    s, tt = 0.5, 0.0
    assert back(s, tt) == pytest.approx(t(s, tt), nan_ok=True)


def test_blade_only_template_is_based_where_its_petiole_was():
    """Regression: a plane-frame fit that left its petiole out gave the template's midrib only
    the blade, whose base was then the end of its wider half: wrong for a blade widest above
    the middle (here an obovate blade on a stalk), a coin toss for an even one
    (sugarbeet_ando_3's width centroid: 49 %). The petiole's attachment now names the base."""
    from leafsurf.scans.synthetic import ovate_outline, synthetic_leaf

    obovate = ovate_outline()[::-1] * [-1.0, 1.0] + [60.0, 0.0]    # widest at 60 %, CCW
    blade = synthetic_leaf(obovate, "cupped", n=3000, seed=1).points
    rng = np.random.default_rng(0)
    x = rng.uniform(-30, 0, 150)
    stalk = np.column_stack([x, rng.uniform(-1, 1, 150), -0.01 * x ** 2])
    fit = fit_leaf(np.vstack([blade, stalk]), method="lin", accuracy="5%", blade_only=True)
    pet = fit.extra["petiole"]
    assert pet["length"] > 20 and np.linalg.norm(np.subtract(pet["attachment"], 0)) < 8
    t = template_from_fit(fit, species="x")
    s, w = t.width_profile.T
    assert w[(s > 0.55) & (s < 0.75)].mean() > 1.1 * w[(s > 0.25) & (s < 0.45)].mean()
    assert t.petiole_length * t.length > 20


def test_template_file_errors(tmp_path):
    t = template_from_fit(default_fit("soybean_ando_1", "cub"), species="soybean")
    d = t.to_dict()
    bad = dict(d, version=99)
    (tmp_path / "v.json").write_text(json.dumps(bad))
    with pytest.raises(FormatError, match="unknown template version 99"):
        load_template(tmp_path / "v.json")
    miss = dict(d)
    del miss["outline"]
    (tmp_path / "m.json").write_text(json.dumps(miss))
    with pytest.raises(FormatError, match="outline"):
        load_template(tmp_path / "m.json")
    (tmp_path / "n.json").write_text("{not json")
    with pytest.raises(FormatError, match="not JSON"):
        load_template(tmp_path / "n.json")
    with pytest.raises(FormatError, match="no such file"):
        load_template(tmp_path / "none.json")
    # readable without leafsurf: plain JSON with the documented fields
    raw = json.loads(json.dumps(d))
    assert raw["format"] == "leafsurf-template" and raw["version"] == 1
    assert set(raw["relief"]) == {"vertices", "triangles", "gradients"}
    assert set(raw["bending"]) == {"s", "midrib", "twist"}
    assert LeafTemplate.from_dict(raw).species == "soybean"
