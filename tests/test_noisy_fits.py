"""Compact fits of noisy scans (issue 4) on the real shared scans (Ando, Ozasa & Guo 2021; MIT,
Copyright (c) 2020 oceam) and on synthetic leaves with known truth: the targets are asserted
here; benchmarks/bench_noisy.py prints the whole table."""

from __future__ import annotations


import numpy as np
import pytest
from scipy.spatial import ConvexHull, cKDTree

from leafsurf import OptionError
from leafsurf.fitting.denoise import denoise
from leafsurf.fitting.fit import _lin_band_fit, _prefix_fit, fit_leaf, surface_errors
from leafsurf.fitting.reduce import Reducer
from leafsurf.scans.synthetic import synthetic_leaf

from common import SCAN_DIR as SCANS, default_fit

NAMES = [f"soybean_ando_{i}" for i in range(1, 5)] + [f"sugarbeet_ando_{i}" for i in range(1, 5)]


@pytest.mark.parametrize("name", NAMES)
def test_cub_compact_fit_meets_the_noisy_scan_targets(name):
    """CUB at 1 % against the denoised surface: at most 5 % of the scan's points, RMS from the
    raw points within 1.1x the noise RMS, and at least 20 % fewer points than the plain
    interpolating greedy on the same denoised surface at the same maximum error."""
    path = SCANS / f"{name}.xyz"
    ours = default_fit(name, "cub")
    plain = fit_leaf(path, method="cub", accuracy="1%", approximate=False)
    s = ours.stats
    assert s["max_error_denoised"] <= s["threshold"] * (1 + 1e-9)
    assert plain.stats["max_error_denoised"] <= s["threshold"] * (1 + 1e-9)
    assert s["n_points"] <= 0.05 * s["n_scan_points"]
    assert s["rms_over_noise"] <= 1.1
    assert s["n_points"] <= 0.8 * plain.stats["n_points"]
    # the fitted vertex slopes stay those of a leaf (no spikes from unconstrained gradients)
    assert np.hypot(*ours.gradients.T).max() < 7


@pytest.mark.parametrize("name", ["sugarbeet_ando_4", "soybean_ando_3"])
def test_coarse_cub_fit_has_no_gradient_spikes(name):
    """At 5 % the compact fit's Lawson weights once left gradients free to run to slopes of
    54 on sugarbeet_ando_4 (a spike that broke its instancing); the damping holds them."""
    fit = fit_leaf(SCANS / f"{name}.xyz", method="cub", accuracy="5%")
    assert np.hypot(*fit.gradients.T).max() < 7


@pytest.mark.parametrize("name", NAMES)
def test_lin_compact_fit_meets_the_noisy_scan_targets(name):
    """LIN at 1 % against the denoised surface: within the accuracy, RMS within 1.1x the
    noise, at least 20 % fewer points than the plain interpolating (Delaunay) greedy, and at
    most 5 % of the scan's (fitted blade) points (measured 1.3-4.9 %: soybean_ando_3 161 of
    3261; bench_noisy.py)."""
    path = SCANS / f"{name}.xyz"
    ours = default_fit(name, "lin")
    plain = fit_leaf(path, method="lin", accuracy="1%", approximate=False,
                     triangles="delaunay")
    s = ours.stats
    assert ours.extra["triangles"] == "data" and plain.extra["triangles"] == "delaunay"
    assert s["max_error_denoised"] <= s["threshold"] * (1 + 1e-9)
    assert plain.stats["max_error_denoised"] <= s["threshold"] * (1 + 1e-9)
    assert s["rms_over_noise"] <= 1.1
    assert s["n_points"] <= 0.8 * plain.stats["n_points"]
    assert s["n_points"] < s["n_greedy_points"]
    assert s["n_points"] <= 0.05 * s["n_scan_points"]


def test_triangles_option():
    path = SCANS / "soybean_ando_4.xyz"
    assert fit_leaf(path, method="cub", accuracy="5%").extra["triangles"] == "delaunay"
    seed = fit_leaf(path, method="lin", accuracy="5%", rule="max")
    assert seed.extra["triangles"] == "delaunay"
    metric = fit_leaf(path, method="lin", accuracy="5%", rule="max", triangles="metric")
    assert metric.extra["triangles"] == "metric"
    assert metric.stats["max_error"] <= metric.stats["threshold"] * (1 + 1e-9)
    with pytest.raises(ValueError, match="triangles: 'mesh' is not one of"):
        fit_leaf(path, triangles="mesh")
    for opts in ({"method": "cub"}, {"rule": "max"}, {"compact": False}):
        with pytest.raises(OptionError, match="triangles: 'data' only for LIN"):
            fit_leaf(path, triangles="data", **opts)


def test_data_dependent_flips_keep_the_points_and_the_band():
    """The default LIN fit's flips (``triangles='data'``) against 'metric' alone: the same
    points, every error against the denoised surface still within the accuracy, and the
    RMS from it no larger."""
    path = SCANS / "soybean_ando_4.xyz"
    data = default_fit("soybean_ando_4", "lin")
    metric = fit_leaf(path, method="lin", accuracy="1%", triangles="metric")
    assert data.extra["triangles"] == "data" and data.extra["n_flips"] > 0
    assert np.array_equal(data.vertex_source_index, metric.vertex_source_index)
    assert not np.array_equal(np.sort(data.triangles, axis=1), np.sort(metric.triangles, axis=1))
    assert data.stats["max_error_denoised"] <= data.stats["threshold"] * (1 + 1e-9)
    assert data.stats["rms_error_denoised"] <= metric.stats["rms_error_denoised"]


def test_noise_is_reported_as_rms_and_sigma():
    fit = fit_leaf(SCANS / "soybean_ando_1.xyz", method="lin", accuracy="5%")
    noise = fit.extra["noise"]
    assert noise["rms"] > noise["sigma"] > 0             # heavy-tailed scanner noise
    assert noise["rms_percent"] == pytest.approx(100 * noise["rms"] / fit.stats["z_range"],
                                                 rel=0.01)
    assert fit.stats["rms_over_noise"] == pytest.approx(fit.stats["rms_error"] / noise["rms"])


def test_locally_noisier_share_is_reported():
    """The share of points where the denoiser found the scan noisier than its typical:
    a fifth of soybean_ando_3 (its scatter patches; measured 21.5 %), next to nothing on a
    synthetic leaf of even noise; None with the seed's rule (no denoised surface)."""
    assert 0.1 < default_fit("soybean_ando_3").extra["noise"]["noisier_share"] < 0.4
    leaf = synthetic_leaf("ovate", "grooved", n=5000, noise=0.2, seed=5)
    assert fit_leaf(leaf.points, accuracy="1%").extra["noise"]["noisier_share"] < 0.02
    seed = fit_leaf(leaf.points, accuracy="5%", rule="max")
    assert seed.extra["noise"]["noisier_share"] is None


@pytest.mark.parametrize("method", ["lin", "cub"])
def test_synthetic_fit_is_closer_to_the_truth_than_to_the_samples(method):
    leaf = synthetic_leaf("ovate", "grooved", n=5000, noise=0.2, seed=5)
    fit = fit_leaf(leaf.points, method=method, accuracy="1%")
    scan = fit.to_scan(fit.data)
    truth = fit.frame.to_local(np.column_stack([scan[:, :2], leaf.truth(*scan[:, :2].T)]))
    to_truth = np.sqrt(np.mean(surface_errors(fit, fit.data[:, :2], truth[:, 2]) ** 2))
    assert to_truth < 0.5 * fit.stats["rms_error"]
    assert fit.stats["rms_error"] == pytest.approx(0.2, rel=0.1)
    assert fit.stats["n_points"] <= 0.05 * len(leaf.points)


# ------------------------------------------------------------------------- the LIN band fit
@pytest.fixture(scope="module")
def greedy_on_denoised():
    leaf = synthetic_leaf("ovate", "cupped", n=3000, noise=0.1, seed=7)
    pts = leaf.points
    target = denoise(pts).z_smooth
    hull = ConvexHull(pts[:, :2]).vertices          # counter-clockwise: every point inside
    thr = 0.01 * np.ptp(target)
    red = Reducer(pts[:, :2], target, hull, method="lin", threshold=thr).run()
    return red, pts[:, :2], target, thr


def test_band_fit_is_the_minimax_fit(greedy_on_denoised):
    """With the threshold met, every error is within it and the minimax error is no larger
    than the Lawson-reweighted least squares'; a tight threshold reports the minimax error."""
    red, xy, target, thr = greedy_on_denoised
    n = red.n_vertices
    lawson = _prefix_fit(red, n, xy, target, "lin")
    band = _prefix_fit(red, n, xy, target, "lin", thr)
    assert band[4] <= thr
    ids, tris = band[0], band[1]
    tight = _lin_band_fit(xy, target, red.xy[ids], ids, tris, 0.2 * lawson[4])
    assert tight[4] > 0.2 * lawson[4]
    assert tight[4] <= lawson[4] * (1 + 1e-6)
    # a shorter prefix, whose minimax error exceeds the threshold, is reported as such
    short = _prefix_fit(red, len(red.ring) + 3, xy, target, "lin", thr)
    assert short[4] > thr


def test_band_fit_stays_close_to_the_target(greedy_on_denoised):
    """Least absolute error inside the band: the RMS error is well below the band's half
    width, not anywhere inside it."""
    red, xy, target, thr = greedy_on_denoised
    ids, tris, values, _, err = _prefix_fit(red, red.n_vertices, xy, target, "lin", thr)
    from leafsurf.fitting.approximate import surface_residuals

    r = surface_residuals(xy, target, red.xy[ids], values, tris, method="lin",
                          outside="project")
    assert np.abs(r).max() == pytest.approx(err)
    assert np.sqrt(np.mean(r ** 2)) < 0.5 * thr


# ------------------------------------------------------------------------ the smooth denoiser
def test_bandwidth_field_is_smooth_and_small_at_the_groove():
    leaf = synthetic_leaf("ovate", "grooved", n=20000, noise=0.2, seed=2)
    s = denoise(leaf.points)
    h = s.bandwidth
    assert np.all(np.isfinite(h))
    assert np.all(h >= s.bandwidths.min() * (1 - 1e-9))
    assert np.all(h <= s.bandwidths.max() * (1 + 1e-9))
    # neighbouring points have nearly the same bandwidth (the picks jump by 1.4x)
    _, idx = cKDTree(leaf.points[:, :2]).query(leaf.points[:, :2], k=2)
    ratio = h[idx[:, 1]] / h
    assert np.percentile(np.abs(np.log(ratio)), 99) < 0.05
    # the groove (|y| < 0.5) keeps smaller bandwidths than the blade at |y| > 4
    y = np.abs(leaf.points[:, 1])
    inner = (leaf.points[:, 0] > 15) & (leaf.points[:, 0] < 45)
    assert np.median(h[inner & (y < 0.5)]) < 0.8 * np.median(h[inner & (y > 4) & (y < 8)])
