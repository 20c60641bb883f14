"""The crease detection's strip means (numba kernel, :mod:`leafsurf.fitting._crease_kernels`)
against their definition in numpy: the ``k`` nearest points within the strips' half length
(a k-d tree), and every strip of every direction summed over them."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

import leafsurf.fitting._creases as cr
from leafsurf.scans.synthetic import creased_leaf
from common import scan_height_field


def strip_scores_numpy(xy, rs, cand, spacing):
    """:func:`leafsurf.fitting._creases._strip_scores` by its definition: (b, k, D) arrays of
    every candidate's neighbours in every direction."""
    ang = np.linspace(0.0, np.pi, cr._STRIP_DIRS, endpoint=False)
    u = np.column_stack([np.cos(ang), np.sin(ang)])
    v = np.column_stack([-u[:, 1], u[:, 0]])
    half, w, off = cr._STRIP_L * spacing, cr._STRIP_W * spacing, cr._STRIP_F * spacing
    k = int(min(len(xy), np.ceil(1.5 * np.pi * cr._STRIP_L ** 2)))
    dist, nb = cKDTree(xy).query(xy[cand], k=k, distance_upper_bound=half)
    ok = np.isfinite(dist)
    nb = np.where(ok, nb, 0)
    rows = np.arange(len(cand))
    d = xy[nb] - xy[cand, None, :]
    val = np.where(ok, rs[nb], 0.0)
    sel = ok[:, :, None] & (np.abs(d @ v.T) <= w)
    n = sel.sum(axis=1)
    mean = np.einsum("bkd,bk->bd", sel, val) / np.maximum(n, 1)
    z = mean * np.sqrt(n)
    own = np.sign(rs[cand])[:, None]
    best = np.argmax(np.where(np.sign(z) == own, np.abs(z), -1.0), axis=1)
    centre = mean[rows, best]
    across = np.einsum("bkj,bj->bk", d, v[best])
    side = []
    for shift in (-off, off):
        f = ok & (np.abs(across - shift) <= w)
        nf = f.sum(axis=1)
        side.append((np.sum(f * val, axis=1) / np.maximum(nf, 1), nf))
    ortho = mean[rows, (best + cr._STRIP_DIRS // 2) % cr._STRIP_DIRS]
    perp = np.where(centre != 0, ortho / np.where(centre != 0, centre, 1.0), 1.0)
    flanks = np.sign(centre)[:, None] * np.column_stack([side[0][0], side[1][0]])
    count = np.column_stack([n[rows, best], np.minimum(side[0][1], side[1][1])])
    return z[rows, best], perp, flanks, count


def residuals_of_a_crease(pts, spacing, seed):
    """Noise-scaled, clipped residuals as the detection sees them: heavy-tailed noise (t with
    2 degrees of freedom) plus a shallow offset of one sign along the line x = 0 and the
    other beside it."""
    rng = np.random.default_rng(seed)
    r = rng.standard_t(2, len(pts)) + np.where(np.abs(pts[:, 0]) < spacing, 1.2, 0.0) \
        - np.where(np.abs(np.abs(pts[:, 0]) - 2 * spacing) < spacing, 0.6, 0.0)
    return np.clip(r, -cr._STRIP_CLIP, cr._STRIP_CLIP)


@pytest.mark.parametrize("case", ["vfold", "sugarbeet_ando_3"])
def test_kernel_strip_means_equal_their_definition(case):
    if case == "vfold":
        leaf = creased_leaf("vfold", n=6000, seed=1)
        xy = leaf.points[:, :2]
    else:                                    # a real scan's uneven density (scan lines)
        xy = scan_height_field(case)[0]
    spacing = float(np.median(cKDTree(xy).query(xy, k=2)[0][:, 1]))
    rs = residuals_of_a_crease(xy, spacing, seed=3)
    cand = np.flatnonzero(np.abs(rs) > cr._STRIP_CAND)
    got = cr._strip_scores(xy, rs, cand, spacing)
    want = strip_scores_numpy(xy, rs, cand, spacing)
    for g, e in zip(got, want):
        # sums in another order: the same to rounding (a strip edge exactly at a point's
        # distance is measure zero; none here)
        np.testing.assert_allclose(g, e, rtol=1e-12, atol=1e-12)
