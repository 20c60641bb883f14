"""The midrib's closest-point kernel (:func:`leafsurf.fitting._midrib_kernels.project_points`,
behind :meth:`leafsurf.fitting.midrib._Spine.project`) against a numpy reference: the same
bracket, bisected 60 times (to the last bit), vectorized over the points with scipy's spline
evaluation. The kernel bisects less and finishes by Newton steps; a wrong derivative or step
would show as a foot off the reference's root."""

from __future__ import annotations

import numpy as np
import pytest
from common import SCAN_DIR

from leafsurf.fitting import midrib
from leafsurf.scans import read_scan


def _offset(spine, p, s):
    """(p - c(s)) . T(s), the curve extended linearly past its ends (numpy)."""
    below, above, sc = spine._split(s)
    c = spine._c(sc)
    d1 = spine._dc(sc)
    t = d1 / np.linalg.norm(d1, axis=1)[:, None]
    c[below] = spine._end_c[0] + (s[below] - spine.s[0])[:, None] * spine._end_t[0]
    t[below] = spine._end_t[0]
    c[above] = spine._end_c[1] + (s[above] - spine.s[-1])[:, None] * spine._end_t[1]
    t[above] = spine._end_t[1]
    return np.einsum("ij,ij->i", p - c, t)


def project_numpy(spine, p):
    """The root of (p - c(s)) . T(s) next to the nearest dense sample, by bisection alone."""
    _, i = spine._tree.query(p)
    lo = spine._grid[i] - 1.5 * spine._step
    hi = spine._grid[i] + 1.5 * spine._step
    flo, fhi = _offset(spine, p, lo), _offset(spine, p, hi)
    for _ in range(30):
        bad = ~((flo >= 0) & (fhi <= 0))
        if not bad.any():
            break
        w = hi - lo
        move_lo, move_hi = bad & (flo < 0), bad & (fhi > 0)
        lo[move_lo] -= w[move_lo]
        hi[move_hi] += w[move_hi]
        flo[move_lo] = _offset(spine, p[move_lo], lo[move_lo])
        fhi[move_hi] = _offset(spine, p[move_hi], hi[move_hi])
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        pos = _offset(spine, p, mid) >= 0
        lo, hi = np.where(pos, mid, lo), np.where(pos, hi, mid)
    return 0.5 * (lo + hi)


def test_projection_of_a_bent_curve_matches_the_numpy_form():
    """A curve bent through 200 degrees (a U-shaped blade's midrib) and points around it out
    to twice its radius of curvature and past both ends: the same feet to 1e-13 of the
    length (measured: 4.1e-16)."""
    a = np.linspace(0.0, np.radians(200), 40)
    pts = np.column_stack([10 * np.cos(a), 10 * np.sin(a), 0.5 * a])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    spine = midrib._Spine(s, pts)
    rng = np.random.default_rng(3)
    p = rng.uniform([-25, -25, -5], [25, 25, 8], size=(4000, 3))
    ref, got = project_numpy(spine, p), spine.project(p)
    assert np.all(np.isfinite(got))
    assert np.abs(got - ref).max() < 1e-13 * spine.length


@pytest.mark.parametrize("name", ["sugarbeet_ando_4", "soybean_ando_1"])
def test_projection_in_the_midrib_search_of_real_scans(name, monkeypatch):
    """Every projection the midrib search of a real scan makes (21 and 14 of them) gives the
    same feet as the reference to 1e-13 of the curve's length (measured: at most 5.4e-15)."""
    worst = []
    kernel = midrib._Spine.project

    def both(spine, p):
        got = kernel(spine, p)
        ref = project_numpy(spine, np.asarray(p, float).reshape(-1, 3))
        worst.append(np.abs(got - ref).max() / spine.length)
        return got

    monkeypatch.setattr(midrib._Spine, "project", both)
    midrib.find_midrib(read_scan(SCAN_DIR / f"{name}.xyz").points)
    assert len(worst) > 10 and max(worst) < 1e-13
