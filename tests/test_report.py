"""Tests of leafsurf.fitting.report: the report figure is rendered, not blank, and carries
its axis labels with units, the shaded panel's colour bar, its text block and the kept fit's
own error; a flat leaf (z-range 0) draws without a warning."""

from __future__ import annotations

import warnings

import matplotlib.image as mpimg
import numpy as np
import pytest

from leafsurf.fitting.fit import fit_leaf
from leafsurf.fitting.report import plot_fit, report_figure
from leafsurf.scans.cloud import PointCloud
from leafsurf.scans.synthetic import synthetic_leaf
from common import SCAN_DIR, default_fit

needs_scans = pytest.mark.skipif(not (SCAN_DIR / "soybean_ando_1.xyz").is_file(),
                                 reason=f"the shared scans are not at {SCAN_DIR}")


def _rendered(fig, path):
    fig.savefig(path, format="png", dpi=60)
    img = mpimg.imread(path)
    assert img.shape[1] > 1000 and float(np.std(img[..., :3])) > 0.05     # drawn, not blank
    return img


def _panels(fig):
    """(3D axes, shaded-image axes, error axes, text axes) of a report figure."""
    three_d = [a for a in fig.axes if a.name == "3d"]
    shaded = [a for a in fig.axes if a.get_images()]
    errors = [a for a in fig.axes if a.get_xlabel() == "number of points"]
    text = [a for a in fig.axes if a.texts and not a.axison]
    assert len(three_d) == len(shaded) == len(errors) == len(text) == 1
    return three_d[0], shaded[0], errors[0], text[0]


@needs_scans
def test_report_has_labels_colour_bar_text_and_the_kept_fit(tmp_path):
    import dataclasses

    import matplotlib.pyplot as plt

    fit = dataclasses.replace(default_fit("soybean_ando_1", "cub"), units="mm")
    fig = report_figure(fit)
    try:
        _rendered(fig, tmp_path / "r.png")
        ax3, shaded, err, text = _panels(fig)
        assert (ax3.get_xlabel(), ax3.get_ylabel(), ax3.get_zlabel()) == \
            ("x (mm)", "y (mm)", "z (mm)")
        # a colour bar beside the shaded panel, labelled with the height and its unit
        bars = [a for a in fig.axes if "height in the fitting frame" in a.get_ylabel()]
        assert len(bars) == 1 and bars[0].get_ylabel().endswith("(mm)")
        words = text.texts[0].get_text()
        assert words.startswith("plane frame: ") and "frame: plane frame" not in words
        # the kept fit's own error, in its stop rule's measure, at the points it kept: below
        # the accuracy line, which the greedy interpolating curve is still above there
        star = [ln for ln in err.get_lines() if ln.get_marker() == "*"]
        assert len(star) == 1
        (x,), (y,) = star[0].get_data()
        assert x == fit.n_points
        zr = fit.stats["z_range"]
        assert y == pytest.approx(100 * fit.stats["max_error_denoised"] / zr)
        assert y <= 100 * fit.accuracy * (1 + 1e-9)
        greedy = [ln for ln in err.get_lines() if ln.get_label() == "greedy: max"][0]
        gx, gy = greedy.get_data()
        assert gy[np.searchsorted(gx, fit.n_points)] > 100 * fit.accuracy
        assert "kept fit (89 points): max vs denoised surface" in star[0].get_label()
    finally:
        plt.close(fig)


def test_flat_leaf_report_draws_without_warnings(tmp_path):
    pts = synthetic_leaf("ovate", "flat", n=600, seed=1).points
    assert np.ptp(pts[:, 2]) == 0
    fit = fit_leaf(PointCloud(pts, units="mm"), accuracy="1%")
    assert fit.stats["z_range"] == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")             # before: three RuntimeWarnings
        plot_fit(fit, tmp_path / "flat.png", dpi=50)
    img = mpimg.imread(tmp_path / "flat.png")
    assert float(np.std(img[..., :3])) > 0.05
    fig = report_figure(fit)
    _, _, err, _ = _panels(fig)
    assert err.get_ylabel() == "vertical error (mm) (flat leaf: z-range 0)"
    assert err.get_yscale() == "linear"
