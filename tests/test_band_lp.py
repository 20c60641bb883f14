"""The LIN band fit's least-absolute-error program: its dual (dual simplex) and standard
(interior point and crossover) forms give the values of the inequality form (simplex)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

import leafsurf.fitting.fit as fit_mod
from leafsurf.fitting.approximate import design_matrix, locate_points
from leafsurf.fitting.denoise import denoise
from leafsurf.fitting.reduce import Reducer
from leafsurf.scans.synthetic import synthetic_leaf


@pytest.mark.parametrize("seed", [7, 11])
def test_every_form_gives_the_inequality_forms_values(seed, monkeypatch):
    leaf = synthetic_leaf("ovate", "cupped", n=3000, noise=0.1, seed=seed)
    pts = leaf.points
    target = denoise(pts).z_smooth
    thr = 0.01 * np.ptp(target)
    red = Reducer(pts[:, :2], target, ConvexHull(pts[:, :2]).vertices, method="lin",
                  threshold=thr).run()
    ids, tris, _, _, err = fit_mod._prefix_fit(red, red.n_vertices, pts[:, :2], target, "lin",
                                               thr, refine=False)
    assert err <= thr
    ti, at, _ = locate_points(red.xy, red.xy[ids], tris, outside="project")
    A = design_matrix(red.xy[ids], tris, ti, at, method="lin").tocsr()
    used = np.asarray(abs(A).sum(axis=0)).ravel() > 0      # (vertices no point depends on
    band = thr * (1 - fit_mod._LP_MARGIN)                  # are free in both forms)
    got = {}
    for form in ("dual", "standard", "inequality"):
        monkeypatch.setattr(fit_mod, "LAE_FORM", form)
        got[form] = fit_mod._least_absolute_error(A, target, band)
    for v in got.values():
        assert v is not None
        assert np.abs(target - A @ v).max() <= band * (1 + 1e-7)
    l1 = {f: np.abs(target - A @ v).sum() for f, v in got.items()}
    for form in ("dual", "standard"):
        assert l1[form] == pytest.approx(l1["inequality"], rel=1e-9)
        np.testing.assert_allclose(got[form][used], got["inequality"][used], atol=1e-6 * thr)


def test_a_band_no_values_meet_has_no_solution_in_every_form(monkeypatch):
    # (the minimax error of a plane through four points off it is 0.5: no values are within
    # 0.1, and the forms say so instead of handing the program to the next one)
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.5, 0.5]])
    vxy, tris = xy[:4], np.array([[0, 1, 3], [0, 3, 2]])
    target = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
    ti, at, _ = locate_points(xy, vxy, tris, outside="project")
    A = design_matrix(vxy, tris, ti, at, method="lin").tocsr()
    for form in ("dual", "standard", "inequality"):
        status, values = fit_mod._LAE_FORMS[form](A, target, 0.1)
        assert status == 2 and values is None, form
        monkeypatch.setattr(fit_mod, "LAE_FORM", form)
        assert fit_mod._least_absolute_error(A, target, 0.1) is None
        assert fit_mod._least_absolute_error(A, target, 0.6) is not None
