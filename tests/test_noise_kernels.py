"""The noise estimate's numba kernel (``leafsurf.fitting._noise_kernels.local_rss``, the
Householder QR of each neighbourhood's local fit) against the numpy path it replaced
(batched ``np.linalg.qr`` of the (m, k, p) designs), on the shared scans and on degenerate
neighbourhoods."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from common import scan_path
from leafsurf import clean, read_scan
from leafsurf.fitting._noise_kernels import local_rss
from leafsurf.fitting.frame import fit_plane_frame

D = importlib.import_module("leafsurf.fitting.denoise")


def _numpy_rss(points: np.ndarray, idx: np.ndarray, p: int) -> np.ndarray:
    """The old path: gather, scale, design, batched QR, RSS = |z|^2 - |Q^T z|^2."""
    nb = points[idx]
    dxy = nb[..., :2] - nb[:, :1, :2]
    scale = np.sqrt(np.mean(np.sum(dxy ** 2, axis=-1), axis=1))
    scale[scale == 0] = 1.0
    uv = dxy / scale[:, None, None]
    u, v = uv[..., 0], uv[..., 1]
    cols = [np.ones_like(u), u, v] + ([u * u, u * v, v * v] if p == 6 else [])
    X = np.stack(cols, axis=-1)
    z = nb[..., 2] - nb[:, :1, 2]
    q, r = np.linalg.qr(X)
    diag = np.abs(np.diagonal(r, axis1=1, axis2=2))
    rank_ok = diag.min(axis=1) > D._RANK_RTOL * diag.max(axis=1)
    proj = np.einsum("mkp,mk->mp", q, z)
    rss = np.maximum(np.sum(z * z, axis=1) - np.sum(proj * proj, axis=1), 0.0)
    return np.where(rank_ok, rss, np.nan), np.sum(z * z, axis=1)


@pytest.mark.parametrize("name", ["soybean_ando_1", "sugarbeet_ando_4",
                                  "maize_4dplantreg_0313_leaf3", "tomato_4dplantreg_0306_cotyledonA"])
@pytest.mark.parametrize("model", ["plane", "quadric"])
def test_local_rss_equals_numpys_qr_on_real_scans(name, model):
    """Same rank decisions; the RSS within 1e-13 of the old path's own rounding scale
    (|z|^2: it subtracts |Q^T z|^2 from it, the kernel sums the trailing residuals); the
    noise estimate to 1e-12."""
    pts = clean(read_scan(scan_path(name)))[0].points
    q = fit_plane_frame(pts).to_local(pts)
    q = q[D._spatial_order(q[:, :2])]
    _, idx = D._knn(q, 12)
    p = D.NOISE_MODELS[model]
    old, zz = _numpy_rss(q, idx, p)
    new = local_rss(q, idx, p, D._RANK_RTOL)
    np.testing.assert_array_equal(np.isnan(new), np.isnan(old))
    ok = np.isfinite(old)
    assert np.all(np.abs(new[ok] - old[ok]) <= 1e-13 * (old[ok] + zz[ok]))
    nu = 12 - p
    s_old = np.median(old[ok] / nu)
    s_new = np.median(new[ok] / nu)
    assert abs(s_new - s_old) <= 1e-12 * s_old


def test_local_rss_degenerate_neighbourhoods():
    """Collinear (x, y): rank deficient (NaN) in both; all points at one (x, y): the scale
    falls back to 1 and the fit is rank deficient; an exact quadric: RSS 0 to rounding."""
    rng = np.random.default_rng(0)
    t = rng.uniform(-1, 1, 12)
    line = np.column_stack([t, 2 * t, rng.normal(size=12)])
    same = np.column_stack([np.zeros(12), np.zeros(12), rng.normal(size=12)])
    uv = rng.uniform(-1, 1, (12, 2))
    quad = np.column_stack([uv, 1 + uv[:, 0] - 2 * uv[:, 1] + uv[:, 0] * uv[:, 1] + 0.5 * uv[:, 1] ** 2])
    pts = np.vstack([line, same, quad])
    idx = np.arange(36).reshape(3, 12)
    for p in (3, 6):
        old, zz = _numpy_rss(pts, idx, p)
        new = local_rss(pts, idx, p, D._RANK_RTOL)
        np.testing.assert_array_equal(np.isnan(new), np.isnan(old))
        assert np.isnan(new[0]) and np.isnan(new[1])
    assert local_rss(pts, idx, 6, D._RANK_RTOL)[2] <= 1e-24 * np.sum(quad[:, 2] ** 2)
