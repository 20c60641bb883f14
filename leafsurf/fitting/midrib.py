"""The midrib of a leaf and the curvilinear fitting frame along it.

Many leaves are not height fields over their least-squares plane: a sugar beet blade arches
along its midrib and folds back over that plane, and a scan often carries the petiole. This
module finds the midrib as a smooth 3D curve from the blade's base to its tip
(:func:`find_midrib`), separates a scanned petiole, and maps the points to curvilinear
coordinates (s, t, h) along it (:class:`MidribFrame`), in which a bent blade is a height field
again. :func:`choose_frame` picks the plane frame or the midrib frame for a cloud.

Method
------
1. *Ends.* On the symmetric k-nearest-neighbour graph of the cloud, repeated farthest-point
   sweeps (the point farthest, in graph distance, from the point farthest from a start) are
   run from the extreme points of the cloud's two main axes; the farthest-apart pair they
   find are the ends. Geodesic (graph) distance follows the blade however it bends, where a
   straight principal axis does not. Nothing depends on the order of the points (beyond
   rounding).
2. *Centre line.* The points are binned by their geodesic distance from one end, first the
   one farther from the cloud's centroid; the bins' centroids, smoothed by a local-quadratic
   kernel, give a first curve. It is refined twice: every point is projected onto the curve
   (its arc length s), the points are re-binned by s (cross-sections perpendicular to the
   curve) and the curve is re-fitted through the cross-sections' centroids. The curve
   therefore runs through the *centroid* of each cross-section: on a cupped blade it lies
   slightly inside the cup, not on the surface. Where that end turns out to be the base
   (step 3), the line is traced again from the other end, the tip: traced from the tip, it
   followed bent synthetic leaves more closely and gave the folded scans smoother
   straightened blades (``benchmarks/explore_midrib.py``; the refinement does not converge
   to one curve, so the end it starts from matters). A refinement that stretches the blade
   or moves the line far from the first one has wandered, and the first line is kept
   (``refine`` in :func:`find_midrib`).
3. *Width and petiole.* Each cross-section's width is the 2-98 % range of its points along the
   section's own major axis. A petiole is a run of narrow sections (width below
   ``petiole_width`` x the blade's width) at one end that is long compared with a tapering tip;
   its end is the base. Not on a strap blade (the rest of the leaf at least
   ``STRAP_LENGTH_WIDTHS`` times as long as the blade is wide, as grass leaves): there a narrow
   run is the blade's own narrowing base (grasses have no petiole: the blade joins its
   sheath at the ligule), kept as blade, and its end is the base. Without a petiole, the base
   is the end of the wider half of the blade (leaves are widest below the middle), or the end
   nearest the ``base=`` point.
4. *Frame.* On the blade alone, the curve is re-fitted from the base (s = 0) to the tip
   (s = L). A parallel-transport (rotation-minimising) frame is carried along it by double
   reflection, and at each s the blade's own lateral axis is the major axis of the
   cross-section around s (kernel-smoothed covariance), perpendicular to T(s). The twist is the
   angle of that axis from the transported one, 0 at the base.

Frames and units
----------------
All lengths are in scan units. The local frame at s is right-handed: T(s) (unit tangent, from
base to tip) is the frame's +x, ``lateral(s)`` its +y and ``normal(s) = T(s) x lateral(s)`` its
+z. The sign of the normal is chosen so that, averaged along the blade, it points to the
scanner's +z side (as :class:`~leafsurf.fitting.frame.PlaneFrame` does); the lateral axis follows from
right-handedness.

Examples
--------
>>> from leafsurf.scans.synthetic import synthetic_leaf
>>> pts = synthetic_leaf("ovate", "flat", n=2000, seed=1).points
>>> rib = find_midrib(pts)
>>> bool(abs(rib.length - 60.0) < 1.5), rib.petiole_length
(True, 0.0)
>>> frame = MidribFrame(rib)
>>> stl = frame.to_local(pts)
>>> bool(np.allclose(frame.to_scan(stl), pts, atol=1e-9))
True
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from .._errors import FittingError, option_hint
from ._cubic import cubic_spline

#: a leaf whose blade (beyond a narrow run at one end) is at least this many times as long as
#: its width (the 90th percentile of the section widths) is a strap, and its narrow run is
#: blade, not petiole. The narrowest petiolate blade of the shared scans, sugarbeet_ando_2,
#: has 5.0-5.3 (over the centre lines the fit tries); a grass blade 10 or more (a
#: sorghum-like strap narrowing to its base: tests/test_grass.py)
STRAP_LENGTH_WIDTHS = 8.0

#: how a message names the base point (the command line words it ``--base X,Y,Z``)
_BASE_HINT = option_hint("base", "(x, y, z)", cli_value="X,Y,Z")
from .._validate import FrozenArrays, check_array, check_choice, freeze_arrays
from .frame import FoldCheck, PlaneFrame, _points, check_height_field, fit_plane_frame

__all__ = ["Midrib", "MidribFrame", "find_midrib", "choose_frame", "FRAMES"]

#: choices of :func:`choose_frame`
FRAMES = ("auto", "plane", "midrib")
#: neighbours per point of the geodesic graph
_GRAPH_K = 10
#: samples per bin width of the stored curve
_SAMPLES_PER_BIN = 2
#: kernel width of the curve smoothing, in bin widths
_SMOOTH_BINS = 1.5
#: kernel widths of the curve smoothing, as fractions of the blade's local width: wide for
#: the first fits (stable while the cross-sections are still tilted), narrower for the last
#: refinement passes (less flattening of a tight bend)
_SMOOTH_WIDTH = (0.4, 0.4, 0.3, 0.3)
#: kernel width of the twist (cross-section axis) smoothing, in bin widths
_TWIST_BINS = 2.0
#: double sweeps of the farthest-point search for the ends (a first sweep from an arbitrary
#: point often ends at a corner of a wide blade's base, the next one at the base's middle)
_SWEEPS = 6
#: trace the centre line from the tip (module docstring, step 2); False: from the base
_TRACE_FROM_TIP = True
#: refinement passes of the centre line (project, re-bin, re-fit)
_REFINE = 2
#: a refined blade longer than this times the geodesic end-to-end distance has wandered
_MAX_STRETCH = 1.25
#: ... and so has one farther than this fraction of the blade's width from the unrefined
#: line anywhere (on 64 synthetic bent leaves the other refinements moved it 0.01-0.23 of the
#: width, the four that went 3-5 from the true line 0.34-0.49)
_MAX_MOVE = 0.3
#: degree of the local-polynomial smoothing of the centre line
_DEGREE = 2
#: the closest-point solve bisects its bracket down to this fraction of the dense samples'
#: spacing, then polishes the root by Newton steps (see ``_midrib_kernels.project_points``)
_BISECT_WIDTH = 1.0 / 128
_NEWTON = 3


# --------------------------------------------------------------------------------------------
# the curve: a cubic spline in arc length, extended linearly past its ends, with a frame
# --------------------------------------------------------------------------------------------

class _Spine:
    """A cubic-spline curve parametrised by arc length on [0, L], extended along its end
    tangents beyond, with an optional lateral-axis field (made orthonormal to T at each s).

    Parameters
    ----------
    s : (k,) float
        Increasing arc lengths of the samples, s[0] = 0 and s[-1] = L, scan units.
    points : (k, 3) float
        Curve samples, scan coordinates.
    lateral : (k, 3) float or None
        Lateral axis at the samples (need not be exactly unit or perpendicular to T).
    """

    def __init__(self, s: np.ndarray, points: np.ndarray, lateral: np.ndarray | None = None):
        self.s = np.asarray(s, float)
        self.length = float(self.s[-1] - self.s[0])
        self._c = cubic_spline(self.s, points)
        self._dc = self._c.derivative()
        self._ddc = self._dc.derivative()
        self._lat = None if lateral is None else cubic_spline(self.s, lateral)
        lo, hi = self.s[0], self.s[-1]
        self._end_c = self._c(np.array([lo, hi]))
        d = self._dc(np.array([lo, hi]))
        self._end_t = d / np.linalg.norm(d, axis=1, keepdims=True)
        # dense samples over the curve and an extension of L (or at least 10 bins) each way,
        # to start the closest-point solve from
        ext = max(self.length, 1e-12)
        step = self.length / max(len(self.s) - 1, 1) / 2.0
        self._grid = np.arange(lo - ext, hi + ext + step, step)
        self._grid_pts = self.point(self._grid)
        self._tree = cKDTree(self._grid_pts)
        self._step = step

    # -- evaluation, with the linear extension ------------------------------------------------
    def _split(self, s: np.ndarray):
        lo, hi = self.s[0], self.s[-1]
        return s < lo, s > hi, np.clip(s, lo, hi)

    def point(self, s) -> np.ndarray:
        """(m,) -> (m, 3): curve points, linearly extended past the ends."""
        s = np.asarray(s, float)
        below, above, sc = self._split(s)
        c = self._c(sc)
        c[below] = self._end_c[0] + (s[below] - self.s[0])[:, None] * self._end_t[0]
        c[above] = self._end_c[1] + (s[above] - self.s[-1])[:, None] * self._end_t[1]
        return c

    def tangent(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit tangent T, its derivative dT/ds and the speed |c'| at ``s`` (m,)."""
        s = np.asarray(s, float)
        below, above, sc = self._split(s)
        d1 = self._dc(sc)
        d2 = self._ddc(sc)
        speed = np.linalg.norm(d1, axis=1)
        t = d1 / speed[:, None]
        dt = (d2 - np.einsum("ij,ij->i", d2, t)[:, None] * t) / speed[:, None]
        out = below | above
        t[below] = self._end_t[0]
        t[above] = self._end_t[1]
        dt[out] = 0.0
        speed[out] = 1.0
        return t, dt, speed

    def frame(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(T, lateral, N), each (m, 3), at ``s``; constant past the ends."""
        t = self.tangent(s)[0]
        if self._lat is None:
            raise FittingError("this curve has no lateral axis")
        lat = self._lat(np.clip(np.asarray(s, float), self.s[0], self.s[-1]))
        lat = lat - np.einsum("ij,ij->i", lat, t)[:, None] * t
        lat /= np.linalg.norm(lat, axis=1, keepdims=True)
        return t, lat, np.cross(t, lat)

    # -- closest point --------------------------------------------------------------------
    def project(self, points) -> np.ndarray:
        """Arc length s of each point's foot on the (extended) curve, (m,).

        The foot is the root of ``(p - c(s)) . T(s) = 0`` next to the nearest dense curve
        sample: bracketed a sample step either side (widened if needed), bisected, then
        polished by Newton steps (:func:`leafsurf.fitting._midrib_kernels.project_points`).
        Near a strongly curved stretch, a point farther from the curve than its radius of
        curvature has several such roots; the one next to the nearest sample is taken.
        """
        from ._midrib_kernels import project_points

        p = np.ascontiguousarray(points, dtype=float).reshape(-1, 3)
        if not p.flags.writeable:       # (a frozen Midrib's: numba would load a second kernel)
            p = p.copy()
        _, i = self._tree.query(p)
        return project_points(p, self._grid[i], float(self._step), self._c.x, self._c.c,
                              self._dc.c, self._ddc.c, self._end_c, self._end_t,
                              _BISECT_WIDTH * self._step, _NEWTON)


def _arclength_resample(poly: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Resample an ordered polyline's interpolating cubic spline at arc-length ``step``.

    Returns (s, points): s from 0 to the curve's length (uniform), points on the spline.
    """
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-12 * max(seg.max(), 1e-300)])
    poly = poly[keep]
    u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])
    if len(poly) < 3:
        n = max(int(np.ceil(u[-1] / step)), 1) + 1
        s = np.linspace(0.0, u[-1], n)
        return s, poly[0] + (s / u[-1])[:, None] * (poly[-1] - poly[0])
    for _ in range(2):                             # chord length -> arc length, twice
        spl = cubic_spline(u, poly)
        fine = np.linspace(0.0, u[-1], 20 * len(u) + 1)
        sp = np.linalg.norm(spl(fine, 1), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(0.5 * (sp[1:] + sp[:-1]) * np.diff(fine))])
        n = max(int(np.ceil(arc[-1] / step)), 2) + 1
        s = np.linspace(0.0, arc[-1], n)
        poly = spl(np.interp(s, arc, fine))
        u = s
    return s, poly


# --------------------------------------------------------------------------------------------
# small pure helpers
# --------------------------------------------------------------------------------------------

def _knn_graph(pts: np.ndarray, k: int) -> coo_matrix:
    """Symmetric k-nearest-neighbour graph, edge weights = distances."""
    k = min(k, len(pts) - 1)
    d, j = cKDTree(pts).query(pts, k=k + 1, workers=-1)
    rows = np.repeat(np.arange(len(pts)), k)
    cols = j[:, 1:].ravel()
    w = np.maximum(d[:, 1:].ravel(), 1e-300)
    g = coo_matrix((w, (rows, cols)), shape=(len(pts),) * 2).tocsr()
    return g.maximum(g.T)


def _sweep(g, start: int) -> tuple[int, int]:
    """Repeated farthest-point sweeps from ``start`` (the farthest point from the farthest
    point, until it repeats): two far ends of the graph ``g``."""
    a, b = -1, start
    for _ in range(_SWEEPS):
        db = dijkstra(g, indices=b)
        c = int(np.argmax(np.where(np.isfinite(db), db, -1)))
        if c == a:
            break
        a, b = b, c
    return a, b


def _geodesic_ends(pts: np.ndarray, k: int) -> tuple[int, int, np.ndarray]:
    """The two ends of the cloud and the graph distances from them, (2, n) (inf off the
    largest connected piece of the graph).

    The ends are the farthest-apart pair (in graph distance) of the farthest-point sweeps
    started at the extreme points of the cloud's two main axes; the first is the one farther
    from the centroid. Neither depends on the order of the points."""
    g = _knn_graph(pts, k)
    _, lab = connected_components(g, directed=False)
    main = np.flatnonzero(lab == np.argmax(np.bincount(lab)))
    centre = pts[main].mean(axis=0)
    c = pts[main] - centre
    axes = np.linalg.svd(c, full_matrices=False)[2][:2]
    starts = sorted({int(main[f(c @ ax)]) for ax in axes for f in (np.argmin, np.argmax)})
    best = None
    for start in starts:
        a, b = _sweep(g, start)
        d = dijkstra(g, indices=[a, b])
        if best is None or d[0, b] > best[0]:
            best = (float(d[0, b]), a, b, d)
    _, a, b, d = best
    far = np.linalg.norm(pts[[a, b]] - centre, axis=1)
    return (a, b, d) if far[0] >= far[1] else (b, a, d[::-1])


def _bin_centroids(pts: np.ndarray, key: np.ndarray, width: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Centroids of the points binned by ``key`` in bins of ``width``.

    Returns the mean key (m,), the centroids (m, 3), the counts (m,) and the RMS extent along
    each bin's major axis (m,) of the non-empty bins, in increasing key order.
    """
    ok = np.isfinite(key)
    key, pts = key[ok], pts[ok]
    b = np.floor((key - key.min()) / width).astype(np.int64)
    nb = int(b.max()) + 1
    cnt = np.bincount(b, minlength=nb).astype(float)
    ks = np.bincount(b, key, minlength=nb)
    cs = np.column_stack([np.bincount(b, pts[:, i], minlength=nb) for i in range(3)])
    m = cnt > 0
    cen = np.zeros((nb, 3))
    cen[m] = cs[m] / cnt[m][:, None]
    d = pts - cen[b]
    cov = np.zeros((nb, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            cov[:, i, j] = cov[:, j, i] = np.bincount(b, d[:, i] * d[:, j], minlength=nb)
    cov[m] /= cnt[m][:, None, None]
    rms = np.sqrt(np.maximum(np.linalg.eigvalsh(cov[m])[:, -1], 0.0))
    return ks[m] / cnt[m], cen[m], cnt[m], rms


def _local_poly(x: np.ndarray, y: np.ndarray, w: np.ndarray, at: np.ndarray,
                sigma: np.ndarray, deg: int = _DEGREE) -> np.ndarray:
    """Gaussian-kernel local-polynomial smoothing of ``y`` (m, d) at ``at`` (q,), with a kernel
    width per target ``sigma`` (q,). Degree 2 follows a bend without shrinking it and has no
    bias at the ends; where the local fit is singular the degree drops."""
    dx = (x[None, :] - at[:, None]) / sigma[:, None]
    k = w[None, :] * np.exp(-0.5 * dx ** 2)
    out = np.empty((len(at), y.shape[1]))
    done = np.zeros(len(at), bool)
    for d in range(deg, -1, -1):
        pw = dx[..., None] ** np.arange(d + 1)                  # (q, m, d+1)
        a = np.einsum("qm,qmi,qmj->qij", k, pw, pw)
        rhs = np.einsum("qm,qmi,mc->qic", k, pw, y)
        cond = np.linalg.cond(a) if d else np.ones(len(at))
        ok = ~done & (cond < 1e8) & (k.sum(1) > 0)
        if ok.any():
            out[ok] = np.linalg.solve(a[ok], rhs[ok])[:, 0, :]
            done |= ok
    return out


def _fit_spine(pts: np.ndarray, key: np.ndarray, width: float,
               smooth: float = _SMOOTH_WIDTH[0]) -> _Spine:
    """Curve through the smoothed centroids of the points binned by ``key``.

    The kernel width follows the blade's local width (``smooth`` x the widest section
    within half the blade's width along the curve, at least ``_SMOOTH_BINS`` bins): an error in the curve's direction moves a point
    at lateral offset t by t times that angle, so a wide blade needs a smooth curve.
    """
    ks, cen, cnt, rms = _bin_centroids(pts, key, width)
    if len(ks) < 2:
        raise FittingError("the cloud is too short for a midrib: fewer than 2 cross-sections")
    across = np.sqrt(12.0) * rms                   # full width of a uniform section
    across = np.convolve(np.pad(across, 2, mode="edge"), np.ones(5) / 5, mode="valid")
    # the widest section within half the blade's width: a narrow base next to a wide blade
    # still carries the wide blade's points
    reach = 0.5 * np.quantile(across, 0.9)
    near = np.abs(ks[:, None] - ks[None, :]) <= reach
    across = np.where(near, across[None, :], 0.0).max(axis=1)
    sigma = np.maximum(_SMOOTH_BINS * width, smooth * across)
    # inverse-variance weights: a centroid's error is about its section's RMS extent over
    # sqrt(count), so the narrow sections at the base and tip pin the ends of the curve
    wts = cnt / np.maximum(rms, 0.1 * width) ** 2
    sm = _local_poly(ks, cen, wts, ks, sigma)
    s, poly = _arclength_resample(sm, width / _SAMPLES_PER_BIN)
    return _Spine(s, poly)


def _extend_to(spine: _Spine, lo: float, hi: float, step: float) -> _Spine:
    """Re-sample the (extended) curve on [lo, hi] and re-base its arc length at ``lo``."""
    n = max(int(np.ceil((hi - lo) / step)), 2) + 1
    s = np.linspace(lo, hi, n)
    return _Spine(s - lo, spine.point(s))


def _refine(pts: np.ndarray, spine: _Spine, width: float, passes: int) -> tuple[_Spine, np.ndarray]:
    """Project, re-bin by arc length, re-fit; then stretch to the points' extreme s."""
    for i in range(passes):
        s = spine.project(pts)
        inside = (s >= 0) & (s <= spine.length)    # beyond the ends a centroid can run off
        spine = _fit_spine(pts[inside], s[inside], width, _SMOOTH_WIDTH[min(i + 1, 3)])
    s = spine.project(pts)
    spine = _extend_to(spine, float(s.min()), float(s.max()), width / _SAMPLES_PER_BIN)
    return spine, s - s.min()


def _transport(tangents: np.ndarray, points: np.ndarray, u0: np.ndarray) -> np.ndarray:
    """Rotation-minimising frame by double reflection (Wang et al. 2008): the vector ``u0``
    (perpendicular to the first tangent) carried along the sampled curve, (k, 3)."""
    u = np.empty_like(tangents)
    u[0] = u0
    for i in range(len(points) - 1):
        v1 = points[i + 1] - points[i]
        c1 = v1 @ v1
        if c1 == 0:
            u[i + 1] = u[i]
            continue
        rl = u[i] - (2 / c1) * (v1 @ u[i]) * v1
        tl = tangents[i] - (2 / c1) * (v1 @ tangents[i]) * v1
        v2 = tangents[i + 1] - tl
        c2 = v2 @ v2
        r = rl - (2 / c2) * (v2 @ rl) * v2 if c2 > 0 else rl
        r -= (r @ tangents[i + 1]) * tangents[i + 1]
        u[i + 1] = r / np.linalg.norm(r)
    return u


def _section_moments(s: np.ndarray, a: np.ndarray, b: np.ndarray, width: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per arc-length bin: centre s (m,), count (m,), centred second moments (m, 3) =
    (sum aa, sum ab, sum bb) of the cross-section coordinates."""
    bi = np.floor(s / width).astype(np.int64)
    bi -= bi.min()
    nb = int(bi.max()) + 1
    cnt = np.bincount(bi, minlength=nb).astype(float)
    sc = np.bincount(bi, s, minlength=nb)
    ma = np.bincount(bi, a, minlength=nb)
    mb = np.bincount(bi, b, minlength=nb)
    m = cnt > 0
    ma[m] /= cnt[m]
    mb[m] /= cnt[m]
    da, db = a - ma[bi], b - mb[bi]
    mom = np.column_stack([np.bincount(bi, da * da, minlength=nb),
                           np.bincount(bi, da * db, minlength=nb),
                           np.bincount(bi, db * db, minlength=nb)])
    return sc[m] / cnt[m], cnt[m], mom[m]


def _major_angle(mom: np.ndarray) -> np.ndarray:
    """Angle of the major axis of 2x2 moments (aa, ab, bb) from the a axis, in (-pi/2, pi/2]."""
    return 0.5 * np.arctan2(2 * mom[:, 1], mom[:, 0] - mom[:, 2])


def _widths(s: np.ndarray, a: np.ndarray, b: np.ndarray, width: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """Width of each cross-section: 2-98 % range along its own major axis. Returns the bins'
    centre s (m,) and widths (m,) (0 for bins of fewer than 4 points)."""
    sc, cnt, mom = _section_moments(s, a, b, width)
    ang = _major_angle(mom)
    bi = np.floor(s / width).astype(np.int64)
    bi -= bi.min()
    occupied = np.flatnonzero(np.bincount(bi))
    slot = np.full(bi.max() + 1, -1)
    slot[occupied] = np.arange(len(occupied))
    j = slot[bi]
    proj = a * np.cos(ang[j]) + b * np.sin(ang[j])
    order = np.lexsort((proj, j))
    v = proj[order]
    starts = np.searchsorted(j[order], np.arange(len(sc)))
    counts = np.diff(np.append(starts, len(order)))
    w = _sorted_quantile(v, starts, counts, 0.98) - _sorted_quantile(v, starts, counts, 0.02)
    return sc, np.where(counts >= 4, w, 0.0)


def _sorted_quantile(v: np.ndarray, starts: np.ndarray, counts: np.ndarray, q: float
                     ) -> np.ndarray:
    """``np.quantile(v[a:a + n], q)`` of each run of ``v`` sorted within runs that start at
    ``starts`` and are ``counts`` (>= 1) long, all runs at once: numpy's default ('linear')
    rule with its own arithmetic (index (n - 1) q, interpolated from the nearer end), so the
    values are numpy's to the bit."""
    h = (counts - 1) * q
    below = np.floor(h)
    gamma = h - below
    last = h >= counts - 1
    lo = starts + np.where(last, counts - 1, below.astype(np.int64))
    hi = np.where(last, lo, lo + 1)
    a, b = v[lo], v[hi]
    diff = b - a
    return np.where(gamma >= 0.5, b - diff * (1 - gamma), a + diff * gamma)


def _transported(spine: "_Spine") -> "_Spine":
    """The spine with a lateral field: the rotation-minimising frame (:func:`_transport`)
    carried from a start perpendicular to the first tangent (its cross product with +z, or
    with +x where the tangent is vertical)."""
    s_k = spine.s
    t_k = spine.tangent(s_k)[0]
    c_k = spine.point(s_k)
    u0 = np.cross(t_k[0], [0.0, 0.0, 1.0])
    if np.linalg.norm(u0) < 1e-6:
        u0 = np.cross(t_k[0], [1.0, 0.0, 0.0])
    return _Spine(s_k, c_k, _transport(t_k, c_k, u0 / np.linalg.norm(u0)))


def _cross_coords(d: np.ndarray, spine: "_Spine", s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates of the offsets ``d`` (n, 3) of points at arc length ``s`` (n,) in a basis
    of the plane perpendicular to the spine there: the rotation-minimising frame carried
    along the spine (:func:`_transported`), so the points of one cross-section share one
    smooth basis. (A basis built per point from the world axis least aligned with its own
    tangent switched axes inside a section for some orientations of the cloud:
    sugarbeet_ando_4 rotated by (30, -50, 110) degrees got a petiole 43.5 long instead of
    42.2.)"""
    _, e1, e2 = _transported(spine).frame(s)
    return np.einsum("ij,ij->i", d, e1), np.einsum("ij,ij->i", d, e2)


def _narrow_run(s: np.ndarray, w: np.ndarray, thr: float, from_start: bool) -> float:
    """Arc length from one end of the profile to the first section wider than ``thr``."""
    wide = np.flatnonzero(w >= thr)
    if not len(wide):
        return float(s[-1] - s[0])
    return float(s[wide[0]] - s[0]) if from_start else float(s[-1] - s[wide[-1]])


# --------------------------------------------------------------------------------------------
# the midrib
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Midrib(FrozenArrays):
    """The midrib of a leaf blade: a smooth curve from base to tip with a frame along it.

    Frozen, its arrays read-only (copies of those given): a :class:`MidribFrame` caches its
    spline from them, so an edit in place would leave the frame (and a fit in it) stale.

    Attributes
    ----------
    curve : (k, 3) float
        Samples of the midrib from the blade's base to its tip, scan coordinates, uniform in
        arc length (about two per cross-section bin). It runs through the centroids of the
        blade's cross-sections.
    arclength : (k,) float
        Arc length of the samples, 0 at the base to ``length`` at the tip, scan units.
    tangent, lateral, normal : (k, 3) float
        The local right-handed orthonormal frame at the samples: unit tangent T (base to tip,
        the frame's +x), lateral axis (+y, the blade's width direction) and normal
        N = T x lateral (+z), scan coordinates.
    twist : (k,) float
        Angle of the lateral axis from a parallel-transported (rotation-minimising) frame
        started on it at the base, radians, positive about T; twist[0] = 0.
    length : float
        Blade length L along the midrib, scan units.
    width_profile : (m, 2) float
        Columns (s, width): the blade's width (2-98 % range across the cross-section) at arc
        length s, scan units. On the blade's arc length (negative for petiole sections).
    petiole_length : float
        Arc length of the detected petiole, scan units; 0 if none was found.
    petiole_direction : (3,) float
        Unit vector at the attachment (curve[0]) pointing away from the blade along the petiole
        (along -T(0) when there is no petiole).
    petiole_curve : (p, 3) float
        The petiole's centre line from the attachment to its end, scan coordinates (one point,
        the attachment, if no petiole).
    blade_mask : (n,) bool or None
        True for the input points on the blade, False for the petiole's. None when the midrib
        was read back from a frame's dictionary (which does not store it).
    base_reason : str
        Which end was taken as the base, and why.
    spacing : float
        Median point spacing used, scan units.
    bin_width : float
        Cross-section bin width along the midrib, scan units.
    unrefined : Midrib or None
        The midrib traced without refinement, which :func:`find_midrib` computes to check the
        refined one, when the refined one was kept; None otherwise (no refinement asked
        for, it wandered and this is the unrefined midrib, or read back from a dictionary,
        which does not store it).
    """

    curve: np.ndarray
    arclength: np.ndarray
    tangent: np.ndarray
    lateral: np.ndarray
    normal: np.ndarray
    twist: np.ndarray
    length: float
    width_profile: np.ndarray
    petiole_length: float
    petiole_direction: np.ndarray
    petiole_curve: np.ndarray
    blade_mask: np.ndarray | None = field(repr=False)
    base_reason: str
    spacing: float
    bin_width: float
    unrefined: "Midrib | None" = field(default=None, repr=False, compare=False)

    #: the array fields, read-only copies (:meth:`__post_init__`)
    _ARRAYS = ("curve", "arclength", "tangent", "lateral", "normal", "twist", "width_profile",
               "petiole_direction", "petiole_curve", "blade_mask")

    def __post_init__(self) -> None:
        """Make the arrays read-only copies (float; ``blade_mask`` bool), as the midrib is
        frozen (:func:`leafsurf._validate.freeze_arrays`)."""
        freeze_arrays(self, self._ARRAYS, {name: bool if name == "blade_mask" else float
                                           for name in self._ARRAYS})


    @property
    def base(self) -> np.ndarray:
        """(3,) the blade's base (petiole attachment), scan coordinates."""
        return self.curve[0]

    @property
    def tip(self) -> np.ndarray:
        """(3,) the blade's tip end of the midrib, scan coordinates."""
        return self.curve[-1]

    @property
    def max_width(self) -> float:
        """Largest width of the blade, scan units."""
        wp = self.width_profile
        return float(wp[wp[:, 0] >= 0, 1].max()) if len(wp) else 0.0

    def to_dict(self, *, mask: bool = True) -> dict:
        """JSON-compatible dictionary; ``mask=False`` leaves out the per-point blade mask."""
        arr = ("curve", "arclength", "tangent", "lateral", "normal", "twist", "width_profile",
               "petiole_direction", "petiole_curve")
        d = {k: np.asarray(getattr(self, k)).tolist() for k in arr}
        d.update(length=self.length, petiole_length=self.petiole_length,
                 base_reason=self.base_reason, spacing=self.spacing, bin_width=self.bin_width,
                 blade_mask=(self.blade_mask.tolist() if mask and self.blade_mask is not None
                             else None))
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Midrib":
        """The midrib of a fit file's frame; :class:`leafsurf._atomic.FieldError` (a
        ValueError) for a field of the wrong type, shape, or a sample count that differs
        between the curve and its frames."""
        from .._atomic import FieldError, field_number, field_object, field_rows, field_text

        d = field_object(d, "frame.midrib")
        arr = {k: field_rows(d[k], f"frame.midrib.{k}", None if k in ("arclength", "twist")
                             else 3) for k in ("curve", "arclength", "tangent", "lateral",
                                               "normal", "twist", "petiole_curve")}
        k = len(arr["curve"])
        for name, a in arr.items():
            if name != "petiole_curve" and len(a) != k:
                raise FieldError(f"frame.midrib.{name}: {len(a)} samples, the curve has {k}")
            if not np.isfinite(a).all():
                raise FieldError(f"frame.midrib.{name}: non-finite values (null, NaN or inf)")
        if k < 2:
            raise FieldError(f"frame.midrib.curve: {k} samples (need at least 2)")
        direction = field_rows(d["petiole_direction"], "frame.midrib.petiole_direction", None)
        if direction.shape != (3,):
            raise FieldError(f"frame.midrib.petiole_direction: expected 3 numbers, got "
                             f"{direction.shape[0]}")
        m = d.get("blade_mask")
        return cls(**arr, petiole_direction=direction,
                   length=field_number(d["length"], "frame.midrib.length"),
                   width_profile=field_rows(d["width_profile"], "frame.midrib.width_profile", 2),
                   petiole_length=field_number(d["petiole_length"],
                                               "frame.midrib.petiole_length"),
                   blade_mask=None if m is None
                   else field_rows(m, "frame.midrib.blade_mask", None).astype(bool),
                   base_reason=field_text(d["base_reason"], "frame.midrib.base_reason",
                                          empty=True),
                   spacing=field_number(d["spacing"], "frame.midrib.spacing"),
                   bin_width=field_number(d["bin_width"], "frame.midrib.bin_width"))


def _blade_frame(pts: np.ndarray, spine: _Spine, width: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lateral axis (k, 3) and twist (k,) at the spine's samples from the blade's sections,
    and the points' arc lengths (n,)."""
    s_k = spine.s
    t_k = spine.tangent(s_k)[0]
    ref = _transported(spine)
    s = ref.project(pts)
    _, lat, nor = ref.frame(s)
    d = pts - ref.point(s)
    a, b = np.einsum("ij,ij->i", d, lat), np.einsum("ij,ij->i", d, nor)
    sc, cnt, mom = _section_moments(s, a, b, width)
    # kernel-smoothed second moments at the samples: the major axis of their sum
    k = np.exp(-0.5 * ((sc[None, :] - s_k[:, None]) / (_TWIST_BINS * width)) ** 2)
    phi = _major_angle(k @ mom)
    phi = np.unwrap(2 * phi) / 2                   # axis angles are defined modulo pi
    u_t, v_t = ref.frame(s_k)[1:]
    lat_k = np.cos(phi)[:, None] * u_t + np.sin(phi)[:, None] * v_t
    nor_k = np.cross(t_k, lat_k)
    if nor_k[:, 2].sum() < 0:                      # normal to the scanner's +z side
        lat_k = -lat_k
    return lat_k, phi - phi[0], s


def _centre_line(pts: np.ndarray, dist: np.ndarray, start: np.ndarray, width: float,
                 refine: int) -> tuple[_Spine, np.ndarray]:
    """Steps 1-2: the centre line of the whole cloud traced from the end at ``start`` (3,)
    (``dist``: the points' graph distances from it, (n,)), oriented from that end, and the
    points' arc lengths along it (n,)."""
    spine, s = _refine(pts, _fit_spine(pts, dist, width), width, refine)
    ends = spine.point(np.array([0.0, spine.length]))
    if np.linalg.norm(ends[0] - start) > np.linalg.norm(ends[1] - start):
        spine = _Spine(spine.length - spine.s[::-1], spine.point(spine.s)[::-1])
        s = spine.project(pts)
    return spine, s


class _Base(NamedTuple):
    """Step 3's decision on a centre line: which end (0 = its start) is the base, whether a
    petiole was found there and its length, why, and the cross-sections' (s, width)."""

    end: int
    petiole: bool
    petiole_length: float
    reason: str
    ws: np.ndarray
    ww: np.ndarray


def _choose_base(pts: np.ndarray, spine: _Spine, s: np.ndarray, width: float,
                 want: np.ndarray | None, petiole_width: float, min_petiole: float) -> _Base:
    """Step 3: petiole and base on the centre line ``spine`` (points at arc lengths ``s``)."""
    d = pts - spine.point(s)
    a_, b_ = _cross_coords(d, spine, s)
    ws, ww = _widths(s, a_, b_, width)
    L_all = spine.length
    w_ref = float(np.quantile(ww, 0.9))
    thr = petiole_width * w_ref
    run = (_narrow_run(ws, ww, thr, True), _narrow_run(ws, ww, thr, False))
    end = int(np.argmax(run))
    petiole = run[end] >= max(3 * width, min_petiole * (L_all - run[end]))
    strap = petiole and (L_all - run[end]) >= STRAP_LENGTH_WIDTHS * w_ref
    petiole = petiole and not strap
    centroid = float(np.sum(ww * ws) / np.sum(ww)) / L_all
    if want is not None:
        end_pts = spine.point(np.array([0.0, L_all]))
        base_end = int(np.argmin(np.linalg.norm(end_pts - want, axis=1)))
        reason = (f"base= point given: the {'first' if base_end == 0 else 'second'} end of the "
                  f"geodesic is nearer it "
                  f"({np.linalg.norm(end_pts[base_end] - want):.3g} vs "
                  f"{np.linalg.norm(end_pts[1 - base_end] - want):.3g} scan units)")
        petiole = petiole and end == base_end
    elif petiole:
        base_end = end
        reason = (f"petiole: sections narrower than {thr:.3g} ({petiole_width:g} x blade width "
                  f"{w_ref:.3g}) over {run[end]:.3g} scan units at this end, "
                  f"{run[1 - end]:.3g} at the other")
    elif strap:
        base_end = end
        reason = (f"no petiole: the sections narrower than {thr:.3g} ({petiole_width:g} x "
                  f"blade width {w_ref:.3g}) over {run[end]:.3g} scan units at this end are "
                  f"the narrowing base of a strap blade ({L_all - run[end]:.3g} long, at least "
                  f"{STRAP_LENGTH_WIDTHS:g} x its width: a grass leaf has no petiole)")
    else:
        base_end = 0 if centroid < 0.5 else 1
        frac = centroid if base_end == 0 else 1 - centroid
        reason = (f"no petiole; the blade's width centroid lies at {100 * frac:.0f} % of its "
                  "length from this end (leaves are widest below the middle)")
        if abs(centroid - 0.5) < 0.03:
            reason += "; AMBIGUOUS, nearly symmetric: name the base with " + _BASE_HINT
    return _Base(base_end, bool(petiole), float(run[base_end]) if petiole else 0.0, reason,
                 ws, ww)


def _parse_base(base) -> np.ndarray | None:
    if base is None or (isinstance(base, str) and check_choice(base, "base", ("auto",))):
        return None
    return check_array(base, "base", (3,))


def _with_points_of(rib: "Midrib", inverse: np.ndarray) -> "Midrib":
    """``rib``, found on distinct points, with its blade masks on the points ``inverse``
    maps to them (``np.unique``'s ``return_inverse``)."""
    unrefined = None if rib.unrefined is None else _with_points_of(rib.unrefined, inverse)
    mask = None if rib.blade_mask is None else rib.blade_mask[inverse]
    return dataclasses.replace(rib, blade_mask=mask, unrefined=unrefined)


def find_midrib(points, *, base=None, spacing: float | None = None,
                bin_width: float | None = None, petiole_width: float = 0.2,
                min_petiole: float = 0.12, k: int = _GRAPH_K, refine: int = _REFINE) -> Midrib:
    """Find the midrib of a leaf cloud, from the blade's base to its tip, and its petiole.

    Parameters
    ----------
    points : (n, 3) float
        A cleaned leaf cloud (one leaf, no detached fragments), scan coordinates and units.
    base : (3,) float, 'auto' or None
        Which end is the base: the end of the cloud nearest this point (scan coordinates), or
        decided automatically ('auto' or None): the end with a petiole, else the end of the
        wider half of the blade.
    spacing : float, optional
        Median point spacing, scan units; measured if not given.
    bin_width : float, optional
        Cross-section bin width along the midrib, scan units. Default: the larger of 2.5 x
        spacing and 1/120 of the cloud's geodesic length.
    petiole_width : float
        Sections narrower than this fraction of the blade's width (the 90th percentile of the
        section widths) count as stalk.
    min_petiole : float
        A narrow run at an end is a petiole only if longer than this fraction of the rest of
        the leaf (and than 3 bins): a tapering tip is narrow over a shorter stretch.
    k : int
        Neighbours per point of the geodesic graph.
    refine : int
        Refinement passes of the centre line (project, re-bin by arc length, re-fit). On a
        roundish blade this principal-curve iteration can wander (the curve grows loops); if
        the blade comes out more than 1.25 x longer than the geodesic distance between the
        ends, or anywhere more than 0.3 x its width away from the unrefined line, the
        unrefined midrib is returned and ``base_reason`` says so.

    Returns
    -------
    Midrib

    Raises
    ------
    FittingError
        Too few points, or a cloud too short for cross-sections.
    """
    pts = check_array(points, "points", (None, 3))
    if len(pts) < 10:
        raise FittingError(f"need at least 10 distinct points for a midrib, got {len(pts)}")
    want = _parse_base(base)
    if spacing is None:
        d, _ = cKDTree(pts).query(pts, k=2, workers=-1)
        if np.any(d[:, 1] == 0):
            # exact duplicates (a scan saved twice, fitted uncleaned) carry no shape but
            # crowd the neighbour graphs: the midrib of the distinct points, its blade mask
            # taken back to every point
            distinct, inverse = np.unique(pts, axis=0, return_inverse=True)
            rib = find_midrib(distinct, base=base, bin_width=bin_width,
                              petiole_width=petiole_width, min_petiole=min_petiole, k=k,
                              refine=refine)
            return _with_points_of(rib, inverse.ravel())
        pos = d[:, 1][d[:, 1] > 0]
        spacing = float(np.median(pos)) if len(pos) else 0.0
    if not spacing > 0:
        raise FittingError("all points coincide: no midrib")
    ends = _geodesic_ends(pts, k)
    total = float(ends[2][0, ends[1]])
    width = float(bin_width) if bin_width else max(2.5 * spacing, total / 120.0)

    # 1-3. the centre line traced from the first end, and the base; traced again from the
    # other end if the first was the base (so it is traced from the tip: module docstring)
    for first in (0, 1):
        spine, s = _centre_line(pts, ends[2][first], pts[ends[first]], width, refine)
        dec = _choose_base(pts, spine, s, width, want, petiole_width, min_petiole)
        if dec.end == (1 if _TRACE_FROM_TIP else 0):
            break
    petiole, r, reason, ws, ww = dec.petiole, dec.petiole_length, dec.reason, dec.ws, dec.ww
    L_all = spine.length
    if dec.end == 1:                               # orient the curve from the base
        spine = _Spine(spine.length - spine.s[::-1], spine.point(spine.s)[::-1])
        s = L_all - s
        ws, ww = (L_all - ws)[::-1], ww[::-1]

    blade = np.ones(len(pts), bool)
    pet_curve = spine.point(np.array([r]))
    if petiole:
        near = ws < r
        half = 0.5 * float(ww[near].max()) if near.any() else 0.0
        radial = np.linalg.norm(pts - spine.point(s), axis=1)
        blade = ~((s < r) & (radial <= half + 2 * spacing))
        pet_curve = spine.point(np.linspace(r, 0.0, max(int(np.ceil(r / width)), 1) * 2 + 1))
        back = pet_curve[min(len(pet_curve) - 1, 4)] - pet_curve[0]
        pdir = back / np.linalg.norm(back)
    # 4. the blade alone, from the attachment to the tip
    bpts = pts[blade]
    bspine = _extend_to(spine, r, spine.length, width / _SAMPLES_PER_BIN)
    for i in range(max(refine, 1)):
        sb = bspine.project(bpts)
        sel = (sb >= 0) & (sb <= bspine.length)     # centroids beyond the ends run off
        fit = _fit_spine(bpts[sel], sb[sel], width, _SMOOTH_WIDTH[min(i + 2, 3)])
        sb = fit.project(bpts)
        lo = float(fit.project(spine.point(np.array([r])))[0]) if petiole else float(sb.min())
        bspine = _extend_to(fit, lo, float(sb.max()), width / _SAMPLES_PER_BIN)
    lat_k, twist, sb = _blade_frame(bpts, bspine, width)
    L = bspine.length
    final = _Spine(bspine.s, bspine.point(bspine.s), lat_k)
    t_k, lat_k, n_k = final.frame(final.s)
    if not petiole:
        pdir = -t_k[0]
    # the width profile on the blade's arc length, sections from the final frame
    sp = final.project(pts)
    _, lat_p, n_p = final.frame(sp)
    dp = pts - final.point(sp)
    ws2, ww2 = _widths(sp, np.einsum("ij,ij->i", dp, lat_p), np.einsum("ij,ij->i", dp, n_p),
                       width)
    if petiole:
        reason += f"; petiole {r:.3g} scan units long"
    rib = Midrib(curve=final.point(final.s), arclength=final.s.copy(), tangent=t_k,
                 lateral=lat_k, normal=n_k, twist=twist, length=float(L),
                 width_profile=np.column_stack([ws2, ww2]), petiole_length=float(r),
                 petiole_direction=pdir, petiole_curve=pet_curve, blade_mask=blade,
                 base_reason=reason, spacing=float(spacing), bin_width=float(width))
    if refine == 0:
        return rib
    # the refinement corrects the first curve; if it stretched the blade or moved it far
    # from the unrefined curve, it has wandered (grown a loop): keep the unrefined one
    plain = find_midrib(pts, base=base, spacing=spacing, bin_width=bin_width,
                        petiole_width=petiole_width, min_petiole=min_petiole, k=k, refine=0)
    moved = float(cKDTree(plain.curve).query(rib.curve)[0].max()) / max(rib.max_width, width)
    if L > _MAX_STRETCH * max(total - r, width):
        note = f"length {L:.3g} vs geodesic {total - r:.3g}"
    elif moved > _MAX_MOVE:
        note = f"{moved:.2f} x the blade's width away from the unrefined line"
    else:
        return dataclasses.replace(rib, unrefined=plain)
    return dataclasses.replace(plain, base_reason=plain.base_reason + (
        f"; refined centre line wandered ({note}): recomputed without refinement"))


# --------------------------------------------------------------------------------------------
# the curvilinear frame
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class MidribFrame:
    """Curvilinear fitting frame (s, t, h) along a midrib, with the interface of
    :class:`~leafsurf.fitting.frame.PlaneFrame`.

    ``s`` is the arc length of the point's foot on the midrib (0 at the base, L at the tip,
    negative / beyond L past the ends, where the curve is extended along its end tangents and
    the frame is held constant), ``t`` the offset along the lateral axis at s and ``h`` the
    offset along the normal N(s): ``scan = curve(s) + t * lateral(s) + h * normal(s)``.

    The foot is found in the plane perpendicular to T(s), by solving
    ``(p - curve(s)) . T(s) = 0`` next to the nearest dense sample of the curve (bracketed,
    bisected, Newton-polished). It is unique for points nearer the midrib than its radius of
    curvature in the direction of the offset; beyond that (a point far out on the inside of a
    tight bend), the root next to the nearest curve sample is taken. The curve is the
    not-a-knot cubic spline through ``midrib.curve`` over ``midrib.arclength``; the lateral
    axis is the cubic spline of ``midrib.lateral`` made unit and perpendicular to T(s).

    Parameters
    ----------
    midrib : Midrib
        The midrib, scan coordinates and units; frozen with read-only arrays, so that the
        spline this frame caches from it stays its own.
    """

    midrib: Midrib

    @cached_property
    def _spine(self) -> _Spine:
        m = self.midrib
        return _Spine(m.arclength, m.curve, m.lateral)

    @property
    def length(self) -> float:
        """Blade length L along the midrib, scan units."""
        return self.midrib.length

    def to_local(self, points) -> np.ndarray:
        """Scan coordinates -> (s, t, h), scan units.

        Parameters
        ----------
        points : (3,) or (n, 3) float
            Points in scan coordinates (any ``(..., 3)`` array), finite.

        Returns
        -------
        ndarray
            The same shape as ``points``: ``s`` the arc length of each point's foot on the
            midrib, ``t`` and ``h`` its offsets along the lateral axis and the normal there.
        """
        given = _points(points, "points")
        p = check_array(given.reshape(-1, 3), "points", (None, 3))
        sp = self._spine
        s = sp.project(p)
        _, lat, nor = sp.frame(s)
        d = p - sp.point(s)
        return np.column_stack([s, np.einsum("ij,ij->i", d, lat),
                                np.einsum("ij,ij->i", d, nor)]).reshape(given.shape)

    def to_scan(self, local) -> np.ndarray:
        """(s, t, h) -> scan coordinates, scan units: ``curve(s) + t * lateral(s) + h *
        normal(s)``.

        Parameters
        ----------
        local : (3,) or (n, 3) float
            Points (s, t, h) in this frame (any ``(..., 3)`` array), finite.

        Returns
        -------
        ndarray
            The same shape as ``local``, scan coordinates.
        """
        given = _points(local, "local")
        q = check_array(given.reshape(-1, 3), "local", (None, 3))
        sp = self._spine
        _, lat, nor = sp.frame(q[:, 0])
        return (sp.point(q[:, 0]) + q[:, 1:2] * lat + q[:, 2:3] * nor).reshape(given.shape)

    def frame_at(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(T, lateral, N) at arc lengths ``s`` (m,), each (m, 3), scan coordinates."""
        return self._spine.frame(np.atleast_1d(np.asarray(s, float)))

    def to_dict(self) -> dict:
        """JSON-compatible dictionary (the midrib without its per-point blade mask)."""
        return {"kind": "midrib", "midrib": self.midrib.to_dict(mask=False)}

    @classmethod
    def from_dict(cls, d: dict) -> "MidribFrame":
        """The frame of :meth:`to_dict`'s dictionary (:meth:`Midrib.from_dict`)."""
        return cls(Midrib.from_dict(d["midrib"]))


# --------------------------------------------------------------------------------------------
# choosing the frame
# --------------------------------------------------------------------------------------------

def where_folded(local: np.ndarray, fold, length: float) -> str:
    """Where along the midrib a blade lies over itself, and what the user can do: a sentence
    for the error of a blade no frame makes a sheet (a rolled or crumpled one).

    Parameters
    ----------
    local : (n, 3) float
        The blade's points in the midrib frame (s, t, h), scan units.
    fold : FoldCheck
        Their :func:`~leafsurf.fitting.frame.check_height_field` (with ``over_sheet``).
    length : float
        The blade length, scan units.
    """
    bad = None if fold.over_sheet is None else np.asarray(fold.over_sheet, bool)
    what = ("The blade is rolled or folded onto itself (a young grass leaf still in its "
            "whorl, a crumpled blade): crop the scan to the part that is one open sheet, or "
            "scan the leaf flattened out; `leafsurf library add` skips such a scan and "
            "fits the others.")
    if bad is None or not bad.any() or length <= 0:
        return what
    s = local[bad, 0]
    lo, hi = (float(v) for v in np.percentile(s, [5, 95]))
    return (f"The points over another sheet lie from {100 * lo / length:.0f} % to "
            f"{100 * hi / length:.0f} % of the blade length from its base (s = {lo:.3g} to "
            f"{hi:.3g}). " + what)


#: a blade is rolled (a young grass leaf in its whorl) where its cross-sections over the plane
#: frame's main axis turn through at least ROLL_DEGREES (a trough closing on itself), over at
#: least ROLL_SHARE of its length, and at least ROLL_OVER_SHEET of its points lie over another
#: sheet (the roll's overlapping margins); ROLL_STEADY: see :func:`where_rolled`. Measured (plane frame, 30 sections): the rolled
#: maize leaf3 turns through 135-165 degrees over 40-60 % of its length with 2-5 % of its
#: points over another sheet; the V-folded maize leaf2 through 135-154 degrees over its basal
#: 17 % with 0.1 %; the cupped soybean_ando_3 about 105 degrees with 5.9 %
ROLL_DEGREES = 135.0
ROLL_STEADY = 25.0
_PLANE_HINT = option_hint("frame", "'plane'")
ROLL_SHARE = 0.25
ROLL_OVER_SHEET = 0.02
_ROLL_SECTIONS = 30


def section_turn(local: np.ndarray, sections: int = _ROLL_SECTIONS) -> tuple[np.ndarray,
                                                                              np.ndarray]:
    """How far each cross-section of a blade turns about its own axis.

    The points are cut into ``sections`` slices along the frame's x axis (between its 1st
    and 99th percentiles); in each slice a circle is fitted to the (y, z) points (algebraic
    least squares) and the section's turn is the 2-98 % range of the points' angles about its
    centre: about 0 for a flat section, 180 degrees for a half tube.

    Parameters
    ----------
    local : (n, 3) float
        The blade in a plane frame (x along its main axis), scan units.

    Returns
    -------
    x : (sections,) float
        Slice centres, scan units.
    degrees : (sections,) float
        The turns, NaN for slices of fewer than 20 points.
    """
    x, y, z = np.asarray(local, float).T
    lo, hi = np.percentile(x, [1, 99])
    edges = np.linspace(lo, hi, sections + 1)
    out = np.full(sections, np.nan)
    for i in range(sections):
        m = (x >= edges[i]) & (x < edges[i + 1])
        if m.sum() < 20:
            continue
        yy, zz = y[m] - y[m].mean(), z[m] - z[m].mean()
        a = np.column_stack([yy, zz, np.ones_like(yy)])
        d, e, _ = np.linalg.lstsq(a, -(yy * yy + zz * zz), rcond=None)[0]
        ang = np.arctan2(zz + e / 2, yy + d / 2)
        mean = np.arctan2(np.sin(ang).mean(), np.cos(ang).mean())
        rel = np.angle(np.exp(1j * (ang - mean)))
        out[i] = float(np.degrees(np.ptp(np.percentile(rel, [2, 98]))))
    return 0.5 * (edges[1:] + edges[:-1]), out


def where_rolled(local: np.ndarray, fold, frame=None) -> str | None:
    """The message for a blade rolled on itself (module constants ``ROLL_*``), or None.

    Parameters
    ----------
    local : (n, 3) float
        The blade in its plane frame, scan units.
    fold : FoldCheck
        Its :func:`~leafsurf.fitting.frame.check_height_field`.
    frame : PlaneFrame, optional
        That frame: the message then names the rolled part's ends in scan coordinates.
    """
    if fold.fold_fraction < ROLL_OVER_SHEET:
        return None
    x, turn = section_turn(local)
    # a roll is a trough closing steadily along the blade: a section counts where it turns
    # through ROLL_DEGREES or more and both its neighbours within ROLL_STEADY of it (the
    # scatter of a second sheet makes the circle fits of a noisy blade jump from slice to
    # slice: soybean_ando_3 from 131 to 353 degrees)
    t = np.nan_to_num(turn, nan=-1e9)
    steady = np.zeros(len(t), bool)
    steady[1:-1] = (np.abs(t[1:-1] - t[:-2]) <= ROLL_STEADY) & (np.abs(t[1:-1] - t[2:]) <= ROLL_STEADY)
    rolled = (t >= ROLL_DEGREES) & steady
    if rolled.mean() < ROLL_SHARE:
        return None
    span = float(x[-1] - x[0]) or 1.0
    x0, x1 = float(x[rolled].min()), float(x[rolled].max())
    lo, hi = 100 * (x0 - x[0]) / span, 100 * (x1 - x[0]) / span
    where = ""
    if frame is not None:
        ends = []
        for xi in (x0, x1):
            near = np.abs(local[:, 0] - xi) <= 0.5 * span / _ROLL_SECTIONS
            ends.append(frame.to_scan(local[near].mean(axis=0)[None])[0])
        where = (", scan coordinates ({}) to ({})".format(
            *(", ".join(f"{v:.4g}" for v in e) for e in ends)))
    return (f"the blade is rolled on itself: its cross-sections turn through up to "
            f"{np.max(turn[rolled]):.0f} degrees (at least {ROLL_DEGREES:g} over "
            f"{100 * rolled.mean():.0f} % of its length, from {lo:.0f} % to {hi:.0f} % of it "
            f"along its main axis{where}) and {100 * fold.fold_fraction:.1f} % "
            f"of its points lie over another sheet (the roll's overlapping margins), so no "
            f"single surface leafsurf fits represents it (a young grass leaf still in its "
            f"whorl). Crop the scan to the part that is one open sheet, or scan the leaf "
            f"unrolled; to fit it as the trough it is over its plane, ask for the plane frame "
            f"({_PLANE_HINT}); "
            f"`leafsurf library add` skips such a scan and fits the others.")


def choose_frame(points, *, frame: str = "auto", spacing: float | None = None,
                 plane_check: tuple[PlaneFrame, FoldCheck] | None = None,
                 **midrib_options) -> tuple[PlaneFrame | MidribFrame, str]:
    """The fitting frame for a leaf cloud, and why it was chosen.

    Parameters
    ----------
    points : (n, 3) float
        The cleaned leaf cloud, scan coordinates.
    frame : {'auto', 'plane', 'midrib'}
        'auto' takes the least-squares plane where the cloud is a height field over it
        (:func:`~leafsurf.fitting.frame.check_height_field`), the midrib frame otherwise.
    spacing : float, optional
        Median point spacing, scan units.
    plane_check : (PlaneFrame, FoldCheck), optional
        ``fit_plane_frame(points)`` and its ``check_height_field`` (with this ``spacing``),
        when the caller has them already: they are not computed again.
    **midrib_options
        Passed to :func:`find_midrib` (``base``, ``bin_width``, ...).

    Returns
    -------
    frame : PlaneFrame or MidribFrame
    reason : str
        One or two sentences for the report. With the midrib frame, the petiole (if any) is in
        ``frame.midrib.blade_mask``.

    Raises
    ------
    FittingError
        With the midrib frame, when the blade is no height field in (s, t, h) either (a thick
        blob, a leaf rolled up on itself): no frame makes it a sheet.
    """
    check_choice(frame, "frame", FRAMES)
    pts = check_array(points, "points", (None, 3))
    if frame in ("auto", "plane"):
        if plane_check is None:
            plane = fit_plane_frame(pts)
            fc = check_height_field(plane.to_local(pts), spacing=spacing)
        else:
            plane, fc = plane_check
        if frame == "plane":
            return plane, f"plane frame (asked for); {fc}"
        if fc.is_height_field:
            rolled = where_rolled(plane.to_local(pts), fc, plane)
            if rolled:
                raise FittingError(rolled)
            return plane, f"plane frame: {fc}"
    mf = MidribFrame(find_midrib(pts, spacing=spacing, **midrib_options))
    m = mf.midrib
    fm = check_height_field(mf.to_local(pts[m.blade_mask]), spacing=spacing)
    if not fm.is_height_field:             # a thick blob, a rolled-up leaf: no sheet to fit
        if frame == "midrib":
            fc = check_height_field(fit_plane_frame(pts).to_local(pts), spacing=spacing)
        raise FittingError(
            "the cloud is no single sheet in either frame, so no leaf surface leafsurf can "
            f"fit: over its least-squares plane {fc.summary()}; straightened along its midrib "
            f"{fm.summary()}. {where_folded(mf.to_local(pts[m.blade_mask]), fm, m.length)}")
    why = "asked for" if frame == "midrib" else f"over the plane, {fc}"
    pet = (f", petiole {m.petiole_length:.3g} long left out of the blade"
           if m.petiole_length > 0 else "")
    return mf, (f"midrib frame ({why}); blade {m.length:.3g} long{pet}; in (s, t, h) the blade "
                f"is a {fm}")
