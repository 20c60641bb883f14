"""leafsurf's not-a-knot cubic spline (:mod:`leafsurf.fitting._cubic`, the midrib's curves)
against ``scipy.interpolate.CubicSpline``, which it replaces to keep scipy.interpolate (and
scipy.optimize with it) out of a midrib-frame fit's start-up: the same coefficients, values
and derivatives to the bit, inside the curve and past its ends."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from leafsurf.fitting._cubic import cubic_spline


@pytest.mark.parametrize("n", [2, 3, 4, 5, 9, 150])
def test_the_spline_is_scipys_to_the_bit(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        x = np.cumsum(rng.uniform(0.01, 5.0, n))
        y = rng.standard_t(2, size=(n, 3)) * rng.uniform(0.1, 50)
        ref, got = CubicSpline(x, y, axis=0), cubic_spline(x, y)
        np.testing.assert_array_equal(got.x, ref.x)
        np.testing.assert_array_equal(got.c, ref.c)
        s = np.concatenate([rng.uniform(x[0] - 3, x[-1] + 3, 300), x])
        for nu in range(4):
            np.testing.assert_array_equal(got(s, nu), ref(s, nu))
        d_ref, d_got = ref, got
        for _ in range(3):
            d_ref, d_got = d_ref.derivative(), d_got.derivative()
            np.testing.assert_array_equal(d_got.c, d_ref.c)
            np.testing.assert_array_equal(d_got(s), d_ref(s))


def test_a_midrib_curve_and_bad_breaks():
    """The centre line of a real scan's midrib search (sugarbeet_ando_4) and breaks that are
    not strictly increasing."""
    from common import SCAN_DIR

    from leafsurf.fitting import midrib
    from leafsurf.scans import read_scan

    mr = midrib.find_midrib(read_scan(SCAN_DIR / "sugarbeet_ando_4.xyz").points)
    s, pts = mr.arclength, mr.curve
    np.testing.assert_array_equal(cubic_spline(s, pts).c, CubicSpline(s, pts, axis=0).c)
    for x in ([0.0], [0.0, 1.0, 1.0], [0.0, 2.0, 1.0]):
        with pytest.raises(ValueError, match="x must be strictly increasing"):
            cubic_spline(x, np.zeros((len(x), 3)))
