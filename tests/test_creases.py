"""Creases (issue 20, item 3): the denoiser (``creases=True``, the default, also
``fit_leaf``'s; :func:`leafsurf.fitting.denoise.denoise`) keeps the line features the data
resolves (a V-fold's crease, a valley 2-3 spacings wide, clean and in noise, where the
residuals are averaged along lines) on synthetic creased straps with known truth
(:func:`leafsurf.scans.synthetic.creased_leaf`, 6000 points as in
benchmarks/bench_creases.py), and finds none on the shared scans, whose denoised surfaces (and
so benchmarks/bench_noisy.py's fits) stay exactly as they were, nor in a real maize leaf's
scan lines, nor in the second layer of stem points under a tomato cotyledon's base."""

from __future__ import annotations

import numpy as np
import pytest
from common import SCAN_DIR

from leafsurf.fitting.denoise import denoise
from leafsurf.scans.synthetic import creased_leaf


def deviation(surf, leaf) -> tuple[float, float]:
    """RMS and maximum |z_smooth - truth| at the samples, as fractions of the true z-range."""
    p = leaf.points
    truth = leaf.truth(p[:, 0], p[:, 1])
    d = np.abs(surf.z_smooth - truth)
    d = d[np.isfinite(d)]
    zr = float(np.ptp(truth))
    return float(np.sqrt(np.mean(d ** 2))) / zr, float(d.max()) / zr


@pytest.fixture(scope="module")
def vfold():
    leaf = creased_leaf("vfold", seed=1)
    return leaf, denoise(leaf.points), denoise(leaf.points, creases=False)


def test_clean_vfold_keeps_its_crease(vfold):
    """Clean V-fold: the plain local quadratics are 0.42 % RMS and 5.7 % at most off the true
    surface; keeping the crease, 0.001 % and 0.07 % (measured; the tip's fold too: the
    points beside the features take one-sided planes as well). The features lie along the
    fold (|t| < 1.5, the strap 10 wide)."""
    leaf, surf, plain = vfold
    (rms, mx), (rms0, mx0) = deviation(surf, leaf), deviation(plain, leaf)
    assert rms0 > 0.004 and mx0 > 0.05
    assert rms < 0.01 * rms0 and mx < 0.002
    f = surf.crease_points
    assert f.sum() > 100 and np.percentile(np.abs(leaf.points[f, 1]), 90) < 1.5
    assert not plain.crease_points.any()


def test_vfold_with_little_noise_keeps_its_crease():
    """0.1 % noise: plain 0.47 % RMS (4.7x the noise), 6.0 % max; now 0.040 %, 0.28 %."""
    leaf = creased_leaf("vfold", noise_percent=0.1, seed=1)
    rms, mx = deviation(denoise(leaf.points), leaf)
    assert rms < 0.0006 and mx < 0.005


@pytest.mark.parametrize("kind, rms_max, max_max", [("valley2", 0.001, 0.03),
                                                    ("valley3", 0.0005, 0.005)])
def test_clean_valleys_two_and_three_spacings_wide_survive(kind, rms_max, max_max):
    """A valley 2 or 3 spacings wide: the plain fits are 10.4 % and 9.7 % RMS off the truth
    (they treat the valley's bottom as outliers and smooth the rest over it); with the
    features kept 0.04 % and 0.003 %, max 2.7 % (by the tip's margin) and 0.17 % (measured;
    before the noise RMS was measured again without the features, its valleys' outer walls
    were 7.9 % and 6.8 % off). The features and the points beside them that take a
    one-sided plane's height lie by the valley (y = 2.5, 0.25 spacings = 0.1 wide)."""
    leaf = creased_leaf(kind, seed=1)
    surf = denoise(leaf.points)
    rms, mx = deviation(surf, leaf)
    assert rms < rms_max and mx < max_max
    valley = np.abs(leaf.points[:, 1] - 2.5) < 1.0
    assert surf.crease_points[valley].mean() > 0.3
    off = np.abs(leaf.points[surf.crease_points, 1] - 2.5)
    assert np.mean(off < 2.5) > 0.95 and off.max() < 3.5


def test_vfold_at_half_a_percent_noise_keeps_its_crease():
    """0.5 % noise: the fold's rounding (the residuals within 0.35 spacings of the crease
    3.1 noise RMS on average, 28 % of them beyond 4, none lined up beyond the 7 that
    single residuals need) is found by averaging the residuals along lines; the surface
    is then 0.40 x the noise RMS off the truth, the plain one 0.90 x (measured)."""
    leaf = creased_leaf("vfold", noise_percent=0.5, seed=1)
    noise = 0.005
    surf = denoise(leaf.points)
    rms, _ = deviation(surf, leaf)
    rms0, _ = deviation(denoise(leaf.points, creases=False), leaf)
    assert rms < 0.5 * noise and rms0 > 0.8 * noise
    f = surf.crease_points
    assert f.sum() > 500 and np.percentile(np.abs(leaf.points[f, 1]), 90) < 1.5


@pytest.mark.parametrize("kind, ratio", [("valley2", 0.55), ("valley3", 0.65)])
def test_valleys_at_three_percent_noise_survive(kind, ratio):
    """3 % noise: a valley 2 or 3 spacings wide (26-27 noise RMS deep at the samples nearest
    its bottom) is smoothed by the plain surface, 10.5 and 5.2 noise RMS short of its
    bottom (2.4 and 1.5 x the noise RMS off the truth over the leaf); kept, 0.45 x and
    0.60 x (measured)."""
    leaf = creased_leaf(kind, noise_percent=3.0, seed=1)
    surf = denoise(leaf.points)
    rms, _ = deviation(surf, leaf)
    rms0, _ = deviation(denoise(leaf.points, creases=False), leaf)
    assert rms < ratio * 0.03 and rms0 > 1.3 * 0.03
    assert np.mean(np.abs(leaf.points[surf.crease_points, 1] - 2.5) < 2.5) > 0.9


def test_default_fit_of_a_noisy_vfold_is_within_the_noise():
    """The default LIN 1 % fit of the V-fold with 0.5 % noise: 0.36 x the noise RMS off the
    true surface with 60 points (the seed rule's 1.08 x with 1,383; without the line
    features 0.91 x with 140; benchmarks/bench_creases.py); issue 20 asks for 0.7 x."""
    from leafsurf.fitting.fit import fit_leaf

    leaf = creased_leaf("vfold", noise_percent=0.5, seed=1)
    p = leaf.points
    fit = fit_leaf(p, accuracy="1%")
    loc = fit.frame.to_local(np.column_stack([p[:, :2], leaf.truth(*p[:, :2].T)]))
    d = fit(loc[:, 0], loc[:, 1]) - loc[:, 2]
    zr = np.ptp(leaf.truth(*p[:, :2].T))
    assert np.sqrt(np.nanmean(d ** 2)) / zr < 0.5 * 0.005
    assert fit.n_points < 100
    assert fit.extra["compact"]          # (noise half the accuracy: the compact fit)


def _fit_deviation(fit, leaf) -> tuple[float, float]:
    """RMS and maximum |fit - truth| at the samples (the fit's frame), fractions of the
    true z-range."""
    p = leaf.points
    loc = fit.frame.to_local(np.column_stack([p[:, :2], leaf.truth(*p[:, :2].T)]))
    d = np.abs(fit(loc[:, 0], loc[:, 1]) - loc[:, 2])
    d = d[np.isfinite(d)]
    zr = np.ptp(leaf.truth(*p[:, :2].T))
    return float(np.sqrt(np.mean(d ** 2)) / zr), float(d.max() / zr)


@pytest.mark.parametrize("kind, noise", [("vfold", 0.0), ("valley3", 0.0), ("vfold", 0.1)])
@pytest.mark.parametrize("method", ["lin", "cub"])
def test_default_fit_of_a_clean_crease_is_as_close_as_the_seed_rule(kind, noise, method):
    """On a scan clean for the accuracy (noise sigma under a quarter of it) the default
    rule keeps the greedy's points with least-squares heights (``extra['compact']`` False):
    issue 20 asks its RMS from the true surface to be within 10 % of the seed rule's on
    clean data (the compact fit's was 1.5-2.9x), its maximum within 3x the accuracy.
    Measured (benchmarks/bench_creases.py, LIN with its data-dependent flips), clean: RMS
    0.15-0.86x the seed's, maximum 0.29-0.76 %, at most one point more; at 0.1 % noise
    (sigma a tenth of the accuracy) the V-fold's RMS 0.16-0.81x the seed's."""
    from leafsurf.fitting.fit import fit_leaf

    leaf = creased_leaf(kind, noise_percent=noise, seed=1)
    fit = fit_leaf(leaf.points, accuracy="1%", method=method)
    seed = fit_leaf(leaf.points, accuracy="1%", method=method, rule="max", creases=False)
    (rms, mx), (rms_seed, _) = _fit_deviation(fit, leaf), _fit_deviation(seed, leaf)
    assert not fit.extra["compact"]
    assert rms <= 1.1 * rms_seed and mx <= 0.01
    assert fit.n_points <= 1.05 * seed.n_points


@pytest.mark.parametrize("kind, noise, method", [("vfold", 0.1, "lin"),
                                                  ("valley2", 0.1, "lin"),
                                                  ("valley3", 0.1, "lin"),
                                                  ("valley3", 0.5, "cub")])
def test_default_fit_of_a_noisy_crease_is_within_the_noise(kind, noise, method):
    """Issue 20 asks the default 1 % fit of a noisy creased leaf to be at most 0.7x the noise
    RMS off the true surface. Valley 3 wide missed it: LIN at 0.1 % noise 0.71x (valley 2
    0.64x), the Delaunay triangles across the valley averaging it, and CUB at 0.5 % 0.72x,
    the compact fit that only meets the maximum spreading its error over the band. With the
    default LIN fit's data-dependent flips (``triangles='data'``) 0.65x (0.58x), with the
    compact CUB fit's RMS limit on a creased scan (``COMPACT_RMS``) 0.54x (measured,
    benchmarks/bench_creases.py). At 0.1 % noise the V-fold was 1.27x with the flips alone
    and valley 2 and 3 0.58x and 0.65x; the greedy going on past the accuracy until the
    least squares is within half the noise sigma of the denoised surface (``CREASE_RMS``)
    takes them to 0.29x, 0.36x and 0.35x."""
    from leafsurf.fitting.fit import fit_leaf

    leaf = creased_leaf(kind, noise_percent=noise, seed=1)
    fit = fit_leaf(leaf.points, accuracy="1%", method=method)
    rms, _ = _fit_deviation(fit, leaf)
    assert rms <= 0.7 * 0.01 * noise
    assert fit.stats["max_error_denoised"] <= fit.stats["threshold"] * (1 + 1e-9)
    assert (fit.extra["triangles"], fit.extra.get("n_flips", 0) > 0) == (
        ("data", True) if method == "lin" else ("delaunay", False))
    # (0.1 % noise is about a tenth of the threshold: the scan is clean for the accuracy)
    assert (fit.extra["crease_rounds"] > 0) == (noise == 0.1)


def test_scan_line_offsets_of_a_real_maize_leaf_are_not_creases():
    """maize leaf1 (86k points scanned in lines about 1.5 spacings apart, each line a little
    offset from its neighbours): no line feature in its plane frame. (In the frame its
    fit uses, strips 24 spacings long scoring 7 standard errors found 27 feature points
    along single scan lines; 32 long at 9, none, measured.)"""
    from leafsurf.fitting.frame import fit_plane_frame

    pts = np.loadtxt(SCAN_DIR / "maize_4dplantreg_0313_leaf1.xyz")[:, :3]
    surf = denoise(fit_plane_frame(pts).to_local(pts))
    assert not surf.crease_points.any()


def _fit_and_its_denoised(path, **options):
    """``fit_leaf(path, **options)``, the height-field data it denoised and the denoised
    surface it got (the fit's own, caught on the way: not a mock)."""
    import leafsurf.fitting.denoise as dn
    from leafsurf.fitting.fit import fit_leaf

    seen = []
    real = dn.denoise

    def spy(data, **kw):
        surf = real(data, **kw)
        seen.append((data, surf))
        return surf

    dn.denoise = spy
    try:
        fit = fit_leaf(path, **options)
    finally:
        dn.denoise = real
    return fit, *seen[0]


@pytest.mark.parametrize("name", ["sugarbeet_ando_3", "soybean_ando_2"])
def test_shared_scans_have_no_line_features(name):
    """The heavy-tailed noise of the shared scans (sugarbeet_ando_3: noise RMS 2.2x its robust
    sigma) makes no line feature: their denoised surfaces are exactly those with
    ``creases=False`` (so benchmarks/bench_noisy.py's fits do not change; all eight scans
    checked so on the branch crease4)."""
    _, data, surf = _fit_and_its_denoised(SCAN_DIR / f"{name}.xyz", accuracy="5%",
                                          approximate=False, triangles="delaunay")
    assert not surf.crease_points.any()
    np.testing.assert_array_equal(surf.z_smooth, denoise(data, creases=False).z_smooth)


@pytest.mark.parametrize("name", ["tomato_4dplantreg_0305_cotyledonA",
                                  "tomato_4dplantreg_0306_cotyledonA"])
def test_a_second_layer_of_stem_points_is_not_kept_as_a_crease(name):
    """The tomato cotyledons' labels hold stem points under their bases: a second layer
    up to 14 spacings below the blade, whose residuals line up. It is a layer
    (:func:`leafsurf.fitting._creases._layers`), not a line feature of the blade: the
    denoised surface is the one with ``creases=False``, and the default CUB fit at 1 % of
    0305 A has 76 points (461 when the layer was kept as a crease: a cliff the greedy
    traced)."""
    fit, data, surf = _fit_and_its_denoised(SCAN_DIR / f"{name}.xyz", method="cub",
                                            accuracy="1%")
    assert fit.extra["n_crease_points"] == 0 and not surf.crease_points.any()
    np.testing.assert_array_equal(surf.z_smooth, denoise(data, creases=False).z_smooth)
    if name.endswith("0305_cotyledonA"):
        assert len(fit.vertices) <= 100


def test_cli_fit_keeps_creases_unless_told_not_to(tmp_path, capsys):
    """``leafsurf fit`` keeps a V-fold's crease by default (the JSON summary counts its
    points, the text says so) and ``--no-creases`` smooths it."""
    import json

    from leafsurf.cli import main

    leaf = creased_leaf("vfold", n=2500, seed=1)
    scan = tmp_path / "vfold.xyz"
    np.savetxt(scan, leaf.points)
    assert main(["fit", str(scan), "--accuracy", "5%", "--frame", "plane", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["crease_points"] > 50
    assert main(["fit", str(scan), "--accuracy", "5%", "--frame", "plane"]) == 0
    assert "creases kept" in capsys.readouterr().out
    assert main(["fit", str(scan), "--accuracy", "5%", "--frame", "plane", "--json",
                 "--no-creases"]) == 0
    assert json.loads(capsys.readouterr().out)["crease_points"] == 0


def test_cli_fit_says_when_the_greedy_went_on_for_a_crease(tmp_path, capsys):
    """A V-fold with 0.5 % noise fitted at 5 % is clean for that accuracy: the greedy goes on
    past it (``crease_rounds`` in the JSON summary, a line in the text) until the least
    squares is within half the noise sigma of the denoised surface; the fit still meets
    the accuracy."""
    import json

    from leafsurf.cli import main

    leaf = creased_leaf("vfold", n=2500, noise_percent=0.5, seed=1)
    scan = tmp_path / "vfold.xyz"
    np.savetxt(scan, leaf.points)
    assert main(["fit", str(scan), "--accuracy", "5%", "--frame", "plane", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["crease_rounds"] > 0
    assert out["max_error_denoised"] <= out["threshold"] * (1 + 1e-9)
    assert out["rms_error_denoised"] <= 0.5 * out["noise"]["sigma"]
    assert main(["fit", str(scan), "--accuracy", "5%", "--frame", "plane"]) == 0
    assert "creases: the greedy went on" in capsys.readouterr().out


def test_crease_rounds_stop_at_their_growth_bound_and_not_where_the_compact_fit_is_used():
    """The rounds of :func:`leafsurf.fitting.fit._greedy_for_creases` end at about
    ``CREASE_GROWTH`` times the greedy's points however small the RMS asked (a round is
    finished: every error within its threshold), and do not start where the least squares
    of the greedy's points misses the threshold (the compact fit is used there)."""
    from common import auto_ring

    from leafsurf.fitting import fit as F
    from leafsurf.fitting.reduce import Reducer

    leaf = creased_leaf("vfold", n=2500, noise_percent=0.5, seed=1)
    xy, z = leaf.points[:, :2], leaf.points[:, 2]
    ring, _ = auto_ring(xy)
    thr = 0.05 * np.ptp(z)
    red = Reducer(xy, z, ring, threshold=thr).run()
    n0 = red.n_vertices
    rounds = F._greedy_for_creases(red, xy, z, thr, limit=1e-9 * thr)
    assert rounds > 0 and F.CREASE_GROWTH * n0 <= red.n_vertices <= 2 * F.CREASE_GROWTH * n0
    assert red.max_error <= red.threshold < thr
    # the raw noisy heights with a threshold of one noise sigma: least squares misses it
    red = Reducer(xy, z, ring, threshold=leaf.noise).run()
    n0 = red.n_vertices
    assert F._greedy_for_creases(red, xy, z, leaf.noise, limit=1e-9) == 0
    assert red.n_vertices == n0
