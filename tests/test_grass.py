"""Grass leaves and strongly arched leaves (issue 20): creased synthetic straps with known
truth, the frame chosen by comparison near the fold thresholds, U-shaped blades in the
midrib frame, a rolled blade's message, the arch kept apart from the scan's pose, and the
maize scans (a fixed subsample of ../shared, so the tests stay fast)."""

from __future__ import annotations

import numpy as np
import pytest

from common import SCAN_DIR, scan_height_field, HEIGHT_FIELD_SCANS
from leafsurf import FittingError
from leafsurf.fitting.fit import fit_leaf, near_fold
from leafsurf.fitting.frame import check_height_field, fit_plane_frame
from leafsurf.library.template import PRBONN_LICENSE, planar_bending, template_from_fit
from leafsurf.scans.synthetic import CREASES, arched_strap, creased_leaf, strap_outline

#: every k-th point of the maize scans in the tests (86k and 109k points in the files)
MAIZE_STEP = 16


def _maize(leaf: int):
    path = SCAN_DIR / f"maize_4dplantreg_0313_leaf{leaf}.xyz"
    if not path.exists():
        pytest.skip(f"no shared scans at {SCAN_DIR}")
    from leafsurf import read_scan
    from leafsurf.scans.cloud import PointCloud

    c = read_scan(path)
    return PointCloud(c.points[::MAIZE_STEP], "mm", str(path))


@pytest.mark.parametrize("kind", sorted(CREASES))
def test_creased_leaves_have_known_truth_and_noise(kind):
    clean = creased_leaf(kind, n=3000, seed=4)
    x, y, z = clean.points.T
    np.testing.assert_allclose(z, clean.truth(x, y), atol=1e-12)
    noisy = creased_leaf(kind, n=3000, noise_percent=1.0, seed=4)
    resid = noisy.points[:, 2] - noisy.truth(*noisy.points[:, :2].T)
    assert np.std(resid) == pytest.approx(0.01 * np.ptp(z), rel=0.1)
    assert noisy.noise == pytest.approx(0.01 * np.ptp(z))
    with pytest.raises(ValueError, match="kind"):
        creased_leaf("ridge")


def test_strap_outline_is_parallel_sided_with_a_full_base():
    import shapely

    o = strap_outline(100, 10)
    poly = shapely.Polygon(o)
    assert poly.is_valid and poly.exterior.is_ccw
    for x in (0.5, 20, 50, 79):
        cut = poly.intersection(shapely.LineString([(x, -20), (x, 20)]))
        assert cut.length == pytest.approx(10, rel=0.01)


def test_vfold_keeps_its_crease_with_the_seed_rule():
    """The seed's rule keeps a V-fold's crease at 1 % (the reference the default rule is
    measured against in benchmarks/bench_creases.py)."""
    leaf = creased_leaf("vfold", n=2500, seed=1)
    fit = fit_leaf(leaf.points, accuracy="1%", rule="max", frame="plane")
    xy = leaf.points[:, :2]
    truth = np.column_stack([xy, leaf.truth(*xy.T)])
    loc = fit.frame.to_local(truth)
    d = np.abs(fit(loc[:, 0], loc[:, 1]) - loc[:, 2])
    assert np.nanmax(d) <= 0.03 * np.ptp(truth[:, 2])


def test_default_rule_keeps_the_vfold_crease():
    """The default rule's fit of a clean V-folded strap at 1 % (6000 points, as
    benchmarks/bench_creases.py): its maximum deviation from the true surface is 0.84 % of the
    z-range with the denoiser's line features (the default) and 6.7 % without them
    (``creases=False``), measured; issue 20 asks for at most 3 %. The features lie along the
    fold."""
    leaf = creased_leaf("vfold", seed=1)
    p = leaf.points
    truth = leaf.truth(*p[:, :2].T)
    for creases, lo, hi in ((True, 0.0, 0.03), (False, 0.05, np.inf)):
        fit = fit_leaf(p, accuracy="1%", frame="plane", creases=creases)
        loc = fit.frame.to_local(np.column_stack([p[:, :2], truth]))
        d = np.abs(fit(loc[:, 0], loc[:, 1]) - loc[:, 2])
        assert lo < np.nanmax(d) / np.ptp(truth) <= hi, creases
        assert (fit.extra["n_crease_points"] > 100) == creases


def test_line_features_leave_noise_and_smooth_surfaces_alone():
    from leafsurf.fitting.denoise import denoise
    from leafsurf.scans.synthetic import synthetic_leaf

    leaf = synthetic_leaf("ovate", "cupped", n=3000, noise=0.2, seed=3)
    assert not denoise(leaf.points).crease_points.any()


def test_height_field_scans_are_not_near_the_fold_thresholds():
    """The six Ando height-field scans keep their single plane-frame fit (no second fit)."""
    for name in HEIGHT_FIELD_SCANS:
        xy, z = scan_height_field(name)
        assert not near_fold(check_height_field(np.column_stack([xy, z]))), name


def test_near_threshold_leaf_is_fitted_in_both_frames_and_the_better_kept():
    """A strap arched by 30 degrees: the plane frame sees it nearly edge-on (thickness /
    width about 0.6), so it is fitted in both frames and the one with the lower 3D RMS over
    the spacing (then fewer points) is kept; both are reported."""
    pts = arched_strap(30, n=1500, seed=2, noise=0.02)
    fold = check_height_field(fit_plane_frame(pts).to_local(pts))
    assert fold.is_height_field and near_fold(fold)
    fit = fit_leaf(pts, accuracy="5%")
    cmp_ = fit.extra["frame_comparison"]
    kinds = {cmp_["kept"]["kind"], cmp_["other"]["kind"]}
    assert kinds == {"plane", "midrib"}
    kept, other = cmp_["kept"], cmp_["other"]
    assert (kept["rms_3d_over_spacing"] <= 1.1 * other["rms_3d_over_spacing"])
    assert "fitted in both frames" in fit.extra["frame_reason"]


@pytest.mark.parametrize("arch", [180, 220])
def test_u_shaped_and_over_arched_blades_fit_in_the_midrib_frame(arch):
    pts = arched_strap(arch, n=1500, seed=3, noise=0.02)
    fit = fit_leaf(pts, accuracy="5%")
    assert type(fit.frame).__name__ == "MidribFrame"
    assert fit.frame.midrib.length == pytest.approx(100, rel=0.1)
    assert fit.stats["rms_3d_over_spacing"] < 1.0


def test_rolled_blade_message_says_where_and_what_to_do():
    """A strap rolled into a tube over its base half: no frame makes it a sheet; the error
    says where along the blade and what the user can do."""
    rng = np.random.default_rng(5)
    n = 3000
    s = rng.uniform(0, 60, n)
    u = rng.uniform(-0.5, 0.5, n)
    roll = np.where(s < 30, 2 * np.pi * 0.95, 0.3)        # base half rolled nearly shut
    width = 12.0
    r = width / roll
    a = u * roll
    pts = np.column_stack([s, r * np.sin(a), r * (1 - np.cos(a))])
    with pytest.raises(FittingError) as exc:
        fit_leaf(pts, accuracy="5%")
    msg = str(exc.value)
    assert "no single sheet" in msg and "of the blade length" in msg
    assert "library add" in msg and "crop" in msg


def test_planar_bending_keeps_the_arch_and_drops_swing_and_twist():
    s = np.linspace(0, 1, 61)
    th = 1.2 * s                                       # arch: the tangent turns by 1.2 rad
    arch = np.column_stack([np.sin(th) / 1.2, 0 * s, (1 - np.cos(th)) / 1.2])
    swing = arch + np.column_stack([0 * s, 0.08 * s ** 2, 0 * s])
    d = np.r_[0, np.cumsum(np.linalg.norm(np.diff(swing, axis=0), axis=1))]
    curve, twist, pose = planar_bending(d / d[-1], swing / d[-1], 0.4 * s)
    assert np.all(curve[:, 1] == 0) and np.all(twist == 0)
    np.testing.assert_allclose(curve, arch / (d[-1] / 1.0) * 1.0, atol=0.03)
    assert pose["twist_degrees"] == pytest.approx(np.degrees(0.4))
    seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    np.testing.assert_allclose(seg, np.diff(d / d[-1]), rtol=1e-9)       # same arc length


def test_template_keeps_the_arch_in_the_leafs_plane():
    """A bent and twisted synthetic leaf in the midrib frame: the template keeps the arch
    in its own (x, z) plane and records the twist as the scan's pose; a placed leaf with
    bending='keep' deviates sideways by at most 2 % of its length."""
    from leafsurf.library.instance import instance
    from leafsurf.scans.synthetic import synthetic_leaf
    from test_midrib import bend

    leaf = synthetic_leaf("ovate", "flat", n=2000, seed=2, noise=0.2).points
    pts, _ = bend(leaf, 90, 30, "flat", seed=90)
    fit = fit_leaf(pts, method="lin", accuracy="5%", frame="midrib")
    t = template_from_fit(fit, species="x")
    assert np.abs(t.midrib[:, 1]).max() == 0 and np.all(t.twist == 0)
    assert t.stats["scan_pose"]["twist_degrees"] > 10
    assert t.midrib[-1, 2] > 0.3                       # the arch is kept
    m = instance(t, 100.0)
    assert np.abs(m.vertices[:, 1]).max() <= max(0.02 * 100, 0.6 * t.aspect * 100)
    kept = template_from_fit(fit, species="x", pose="keep")
    np.testing.assert_allclose(kept.twist[-1], fit.frame.midrib.twist[-1], atol=0.2)


def test_maize_template_is_a_strap_with_no_petiole_and_its_license():
    fit = fit_leaf(_maize(1), method="lin", accuracy="5%", blade_only=True)
    t = template_from_fit(fit, species="maize")
    assert t.license == PRBONN_LICENSE and "PLoS ONE" in t.attribution
    assert t.petiole_length == 0
    wp = t.width_profile
    inner = wp[(wp[:, 0] > 0.05) & (wp[:, 0] < 0.7)]
    # a strap: near-parallel margins, the base (ligule end) wide
    assert inner[:, 1].min() > 0.6 * inner[:, 1].max()


# ---------------------------------------------------------------------------- grass templates
def _strap_widths(outline: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Width across y of a polygon at stations x = s (the polygon's units)."""
    import shapely

    poly = shapely.Polygon(outline)
    lo, hi = outline[:, 1].min() - 1, outline[:, 1].max() + 1
    return np.array([poly.intersection(shapely.LineString([(x, lo), (x, hi)])).length
                     for x in s])


@pytest.fixture(scope="module")
def gapped_fits():
    """LIN 5 % plane-frame fits of two V-folded straps with three margin bites each and an
    oblique base cut (scans.synthetic.gapped_strap), and the straps, with the default options
    (the V-fold's crease kept: 39 and 36 points)."""
    from leafsurf.scans.synthetic import gapped_strap

    leaves = [gapped_strap(n=1500, seed=s) for s in (1, 2)]
    return [(lf, fit_leaf(lf.points, method="lin", accuracy="5%", frame="plane"))
            for lf in leaves]


def test_strap_template_fills_the_scan_gaps_and_keeps_its_keel(gapped_fits):
    """Item 4: the template's outline follows the strap, not the bites and the oblique base
    cut of its scan (width within 10 % of the true strap's over 5-75 % of the length, where
    the outline as scanned is up to 38 % narrower; beyond, where the strap tapers to its tip,
    a bite is closed by its chord, inside the convex margin), the placed leaf has no notches (its area
    within 5 % of the strap's), the base keeps its width, and the V-fold's keel stays in the
    relief."""
    import shapely

    leaf, fit = gapped_fits[0]
    s = np.linspace(0.05, 0.75, 15)
    raw = template_from_fit(fit, species="x", fill=False)
    t = template_from_fit(fit, species="x")
    true_w = _strap_widths(leaf.outline, s * t.length)     # the template's base is at x = 0
    assert t.stats["filled"]["notches"] >= 3 and t.stats["filled"]["base_squared"]
    assert "filled" not in raw.stats
    for tm, worst in ((raw, 0.25), (t, None)):
        w = np.interp(s, tm.width_profile[:, 0], tm.width_profile[:, 1]) * tm.length
        err = np.max(np.abs(w - true_w) / true_w)
        if worst is None:
            assert err <= 0.10, err
        else:
            assert err > worst                        # the gaps as scanned
    area = t.mesh(bending="remove").area * t.length ** 2
    assert area == pytest.approx(shapely.Polygon(leaf.outline).area, rel=0.05)
    wp = t.width_profile
    assert np.interp(0.01, wp[:, 0], wp[:, 1]) >= 0.8 * wp[:, 1].max()     # a wide base
    # the keel: the fold line t = 0 lies below the blade on either side (height 0.3 |t|)
    for si in (0.3, 0.6):
        off = 0.3 * t.width / t.length
        h = t(np.array([si, si, si]), np.array([-off, 0.0, off]))
        assert h[0] - h[1] > 0.5 * 0.3 * off and h[2] - h[1] > 0.5 * 0.3 * off


def test_species_mean_of_straps_is_a_strap(gapped_fits):
    """Item 4: the mean of strap templates is a strap: its width profile within 10 % of the
    leaves' mean width profile over 5-95 % of the length, and wide at the base."""
    from leafsurf.library.store import species_mean

    ts = [template_from_fit(f, species="x") for _, f in gapped_fits]
    mean = species_mean(ts).template
    s = np.linspace(0.05, 0.95, 19)
    want = np.mean([np.interp(s, t.width_profile[:, 0], t.width_profile[:, 1]) for t in ts],
                   axis=0)
    got = np.interp(s, mean.width_profile[:, 0], mean.width_profile[:, 1])
    assert np.max(np.abs(got - want) / want) <= 0.10
    assert got[0] >= 0.8 * got.max()


def _narrow_based_strap(n: int = 6000, seed: int = 1) -> np.ndarray:
    """A sorghum-like strap 240 x 20 whose blade narrows smoothly to 8 % of its width over
    its basal 150 (V-folded, noise 0.2): a narrow run of about 33 at the base that the
    petiole rule alone takes for a petiole."""
    from leafsurf.scans.synthetic import synthetic_leaf

    L, W, reach = 240.0, 20.0, 150.0
    x = np.linspace(0, L, 300)
    sm = np.clip(x / reach, 0, 1)
    sm = sm * sm * (3 - 2 * sm)
    tip = np.clip((L - x) / (2 * W), 0, 1) ** 0.5
    half = 0.5 * W * (0.08 + 0.92 * sm) * np.maximum(tip, 0.08)
    o = np.vstack([np.column_stack([x, -half]), np.column_stack([x[::-1], half[::-1]])])
    return synthetic_leaf(o, lambda x, y: 0.3 * np.abs(y), n=n, seed=seed, noise=0.2).points


def test_a_narrowing_grass_base_is_blade_not_petiole():
    """Item 4: no petiole where there is none. A strap narrowing to its base keeps the
    narrow part as blade (the base at its narrow end); the narrowest petiolate blade of the
    shared scans keeps its petiole."""
    from leafsurf.fitting.midrib import find_midrib

    pts = _narrow_based_strap()
    mid = find_midrib(pts)
    assert mid.petiole_length == 0 and "strap blade" in mid.base_reason
    assert mid.base[0] < 20 and mid.length == pytest.approx(240, rel=0.05)
    path = SCAN_DIR / "sugarbeet_ando_2.xyz"
    if path.exists():
        from leafsurf import read_scan

        assert find_midrib(read_scan(path).points).petiole_length > 30


def test_rolled_maize_leaf_is_refused_and_skipped(tmp_path):
    """Item 2: the rolled maize leaf3 (every 4th point) is refused with where it is rolled
    and what to do; `library add` (add_scans, errors='skip') skips it and adds the others;
    the two expanded blades are not taken for rolled ones."""
    import warnings

    from leafsurf import SkippedScanWarning, read_scan
    from leafsurf.fitting.frame import fit_plane_frame
    from leafsurf.fitting.midrib import where_rolled
    from leafsurf.library.store import add_scans
    from leafsurf.scans.synthetic import gapped_strap

    path = SCAN_DIR / "maize_4dplantreg_0313_leaf3.xyz"
    if not path.exists():
        pytest.skip(f"no shared scans at {SCAN_DIR}")
    for leaf in (1, 2):
        p = read_scan(SCAN_DIR / f"maize_4dplantreg_0313_leaf{leaf}.xyz").points[::4]
        fr = fit_plane_frame(p)
        assert where_rolled(fr.to_local(p), check_height_field(fr.to_local(p))) is None
    rolled = tmp_path / "leaf3.xyz"
    np.savetxt(rolled, read_scan(path).points[::4])
    strap = tmp_path / "strap.xyz"
    np.savetxt(strap, gapped_strap(n=1500, seed=3).points)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SkippedScanWarning)
        lib, names = add_scans(tmp_path / "lib", [rolled, strap], "grass", errors="skip",
                               method="lin", accuracy="5%")
    assert names[0] is None and names[1] is not None and lib.names("grass") == [names[1]]
    msg = str(next(w.message for w in caught if isinstance(w.message, SkippedScanWarning)))
    assert "rolled on itself" in msg and "scan coordinates" in msg and "% of its length" in msg
    assert "crop" in msg.lower() and "library add" in msg and "frame='plane'" in msg


def test_placed_bundled_maize_is_a_keeled_strap_in_its_own_plane():
    """Items 5 and 6: `place maize --length 600 --bend 60` from each bundled maize template
    (the scan's pose kept out): the midrib stays in the leaf's own plane (sideways at most
    2 % of the length; 1.0 % measured) with the scanned bending kept, and a curl leaves it
    there; the V-fold's keel is in the relief (the midrib below both halves of the blade); the
    species mean is a strap wide at its base. (Straightened, a twist keeps the midrib on its
    line: tests/test_pose.py.)"""
    from leafsurf.library.instance import instance
    from leafsurf.library.store import Library

    lib = Library.bundled()
    ts = lib["maize"]
    assert len(ts) >= 2
    for t in ts:
        assert t.petiole_length == 0 and np.all(t.twist == 0) and np.all(t.midrib[:, 1] == 0)
        pts, _ = t.flat_mesh()
        mid = np.abs(pts[:, 1]) <= 0.01
        plain = instance(t, 600.0, bend=60)
        assert np.abs(plain.vertices[mid, 1]).max() <= 0.02 * 600
        curled = instance(t, 600.0, bend=60, curl=20)
        np.testing.assert_allclose(curled.vertices[mid], plain.vertices[mid], atol=0.02 * 600)
        assert np.abs(curled.vertices[~mid] - plain.vertices[~mid]).max() > 0.02 * 600
        quarter = 0.25 * t.width / t.length
        for s in (0.3, 0.5, 0.7):
            h = t(np.full(3, s), np.array([-quarter, 0.0, quarter]))
            assert h[1] < h[0] and h[1] < h[2], (t.source, s, h)
    wp = lib.mean("maize").width_profile
    s = np.linspace(0.05, 0.95, 19)
    w = np.interp(s, wp[:, 0], wp[:, 1])
    want = np.mean([np.interp(s, t.width_profile[:, 0], t.width_profile[:, 1]) for t in ts],
                   axis=0)
    assert np.max(np.abs(w - want) / want) <= 0.10
    assert w[0] >= 0.6 * w.max()


def _fill_samples(t, per_triangle: int = 30, seed: int = 0) -> np.ndarray:
    """Random points (n, 2) in (s, t) over the triangles a template's fill added."""
    ft = t.triangles[t.stats["filled"]["first_triangle"]:]
    w = np.random.default_rng(seed).dirichlet([1.0, 1.0, 1.0], size=(len(ft), per_triangle))
    return np.einsum("mkj,mjd->mkd", w, t.vertices[ft][:, :, :2]).reshape(-1, 2)


def _check_fill_within_data(t) -> None:
    """The relief over the filled gaps lies within the range of the fitted relief's heights
    (no cubic overshoot), and the midrib does not rise over the squared base: over the first
    3 % of the blade it stays below its highest point over the next 12 % plus 1 % of the
    length."""
    from leafsurf.library.fill import BASE_REACH

    fs = t.stats["filled"]
    data = t.vertices[:fs["first_vertex"], 2]
    p = _fill_samples(t)
    h = t(p[:, 0], p[:, 1])
    assert np.all(np.isfinite(h))
    assert data.min() - 1e-12 <= h.min() and h.max() <= data.max() + 1e-12, t.source
    s0 = float(t.vertices[:, 0].min())
    base = np.linspace(s0, s0 + 0.03, 61)
    above = np.linspace(s0 + 0.03, s0 + 0.15, 121)
    h0 = lambda s: t(s, np.zeros_like(s))                          # noqa: E731
    assert np.nanmax(h0(base)) <= np.nanmax(h0(above)) + 0.01, t.source
    assert BASE_REACH > 0.03


def test_filled_base_and_notches_have_no_overshoot_on_the_real_maize():
    """Issue 20 item 5 follow-up: leaf2's squared base rose 0.19 L over the midrib at s =
    0.014-0.021 (a cubic overshoot of the base fill's triangles, between a base vertex whose
    fitted gradient is -15.6 along s and the far margin); the fill is now linear, its base
    line carries the ragged margin's vertices (so it follows the blade's cross-section
    instead of bridging it) and its corners are clamped to the margin's heights."""
    from leafsurf.library.store import Library

    for t in Library.bundled()["maize"]:
        assert t.stats["filled"]["base_squared"]
        _check_fill_within_data(t)


def test_filled_base_of_a_synthetic_cub_strap_has_no_overshoot():
    """A V-folded strap (fold 0.5 |y|, noise 0.05) with three margin bites and an oblique base
    cut across its whole width, fitted CUB at 2 %: the fill stays within the data's relief,
    and the base line's added vertices (a corner and the ragged margin's vertices projected
    onto it) carry heights of that margin, not extrapolations."""
    from leafsurf.scans.synthetic import gapped_strap

    leaf = gapped_strap(n=2500, width=12.0, fold=0.5, noise=0.05, oblique_base=1.0, seed=1)
    t = template_from_fit(fit_leaf(leaf.points, method="cub", accuracy="2%", frame="plane"),
                          species="x")
    fs = t.stats["filled"]
    assert fs["base_squared"] and fs["notches"] >= 3
    _check_fill_within_data(t)
    # the base line's added vertices: at the base station, each with the height of the margin
    # vertex it projects (a section of the V-fold, not one height held across it)
    added = t.vertices[fs["first_vertex"]:]
    s0 = float(t.vertices[:, 0].min())
    on_base = added[np.abs(added[:, 0] - s0) < 1e-12]
    assert len(on_base) >= 2                    # a corner and a projected margin vertex
    data = t.vertices[:fs["first_vertex"], 2]
    for h in on_base[:, 2]:                     # copied (or clamped) from the margin
        assert np.min(np.abs(data - h)) <= 1e-12
