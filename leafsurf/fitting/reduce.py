"""Greedy point reduction (Loch, Belward & Hanan): start from the outline points and insert,
one at a time (or ``k`` at a time), the data point of largest vertical error, until the error
is within the accuracy.

:class:`Reducer` is the incremental implementation (its numba core is :mod:`leafsurf.fitting._tin`):
``run()`` is ``while not done(): step()``, and ``step()`` is public. :func:`leafsurf.fitting.naive.naive_reduce` is
the reference that re-fits from scratch after every insertion; it is kept as the test oracle.

Frames and units: ``xy`` and ``z`` are in the fitting frame (scan units). Vertex ids are data
point ids. The (x, y) coordinates are snapped to a grid of ``2**tol.snap_bits`` steps over the
leaf's extent (about 0.1 micrometre on a 100 mm leaf) so that every geometric test is exact;
:attr:`Reducer.xy` holds the snapped coordinates, which all results use.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _tin
from .._errors import FittingError, OptionError
from .._tol import tol
from .._validate import FrozenArrays, check_array, check_choice, freeze_arrays

__all__ = ["Reducer", "History", "snap_xy", "p99", "METHODS", "RULES"]

METHODS = {"lin": _tin.LIN, "cub": _tin.CUB}
RULES = {"max": _tin.RULE_MAX, "rms": _tin.RULE_RMS, "p99": _tin.RULE_P99}


def _morton(ixy: np.ndarray) -> np.ndarray:
    """Z-order key of non-negative integer grid coordinates below 2**21."""
    def spread(v):
        v = v.astype(np.uint64) & np.uint64(0x1FFFFF)
        for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF),
                            (8, 0x100F00F00F00F00F), (4, 0x10C30C30C30C30C3),
                            (2, 0x1249249249249249)):
            v = (v | (v << np.uint64(shift))) & np.uint64(mask)
        return v
    return spread(ixy[:, 0]) | (spread(ixy[:, 1]) << np.uint64(1))


def p99(errors: np.ndarray) -> float:
    """The 99th-percentile error as the stop rule counts it: the smallest value that at most
    1 % of the points (rounded down) exceed."""
    n = len(errors)
    k = n - int(np.floor(0.01 * n)) - 1
    return float(np.partition(errors, k)[k])


def snap_xy(xy) -> tuple[np.ndarray, np.ndarray]:
    """Snap (x, y) to the integer grid of :mod:`leafsurf.fitting._tin`.

    Returns
    -------
    ixy : (n, 2) int64
        Grid coordinates in [0, 2**snap_bits].
    fxy : (n, 2) float
        The snapped coordinates in the input's frame and units.
    """
    xy = check_array(xy, "xy", (None, 2))
    lo = xy.min(axis=0)
    extent = float(np.ptp(xy, axis=0).max())
    if extent == 0:
        raise FittingError("all points have the same (x, y)")
    unit = extent / float(1 << tol.snap_bits)
    ixy = np.rint((xy - lo) / unit).astype(np.int64)
    return ixy, lo + ixy * unit


@dataclass(frozen=True, eq=False)
class History(FrozenArrays):
    """Error after each greedy step. Frozen, its arrays read-only (copies of those given).

    Attributes
    ----------
    n_points : (s,) int
        Number of selected points (vertices) after the step.
    max_error, rms_error : (s,) float
        Largest vertical error over the points that can still be inserted (blocked points,
        see :attr:`Reducer.n_blocked`, excluded), and RMS error over all data points, in z
        units. The maximum is not monotone: an insertion can raise the error elsewhere
        (Loch et al. observed it).
    p99_n_points, p99_error : (c,) arrays
        The 99th-percentile error at checkpoints (it costs a pass over all points).
    """

    n_points: np.ndarray
    max_error: np.ndarray
    rms_error: np.ndarray
    p99_n_points: np.ndarray
    p99_error: np.ndarray

    #: the array fields, read-only copies (:meth:`__post_init__`)
    _ARRAYS = ("n_points", "max_error", "rms_error", "p99_n_points", "p99_error")

    def __post_init__(self) -> None:
        """Make the arrays read-only copies (:func:`leafsurf._validate.freeze_arrays`)."""
        freeze_arrays(self, self._ARRAYS)


    def to_dict(self) -> dict:
        """JSON-compatible dictionary of the five arrays as lists."""
        return {k: getattr(self, k).tolist() for k in
                ("n_points", "max_error", "rms_error", "p99_n_points", "p99_error")}


class Reducer:
    """Incremental greedy reduction of a height field z = f(x, y) inside an outline.

    Parameters
    ----------
    xy : (n, 2) float
        Data point locations, fitting frame. No two may snap to the same grid point (merge
        duplicates first, see :func:`leafsurf.fitting.fit.merge_duplicates`).
    z : (n,) float
        Heights to fit (the raw heights, or a denoised surface's).
    ring : (m,) int
        The initial points: a simple counter-clockwise polygon through data points.
    method : {'lin', 'cub'}
        Piecewise linear, or Clough-Tocher cubic with the 'mean' cross-boundary rule.
    gradients : (n, 2) float, optional
        Vertex gradients for 'cub' (estimated from the data for every point).
    threshold : float
        Stop when the error measure of ``rule`` is at most this (z units).
    rule : {'max', 'rms', 'p99'}
        The error measure that must reach ``threshold``: the maximum (the seed's rule), the
        RMS, or the 99th percentile of the vertical errors over all points.
    k : int
        Points inserted per step (the seed compared k = 1 and k > 1).
    max_points : int, optional
        Budget of selected points (vertices); default: all points.
    metric : (n, 3) float, optional
        Symmetric positive definite tensors ``(m11, m12, m22)`` per point
        (:func:`leafsurf.fitting.triangulation.lin_metric`): the flips after each insertion then
        make the triangulation Delaunay under the mean tensor of each pair of triangles
        (anisotropic triangles), not under the Euclidean metric. Since the tensors vary,
        such flips could cycle: at most :data:`leafsurf.fitting._tin.METRIC_FLIPS` per insertion,
        then the triangulation is left as it is (always valid, only less well shaped).
        Default: Euclidean (exact). A :class:`leafsurf.fitting.triangulation.LinMetric`
        (tensors computed on request) is asked for each point's just before it is inserted
        (the same tensors, hence the same result, as the array of all of them).
    grid : (n, 2) int, optional
        The points' coordinates on a snapping grid chosen already (:attr:`ixy` of a Reducer
        over a superset of these points, at the same rows as ``xy``, which must then be that
        Reducer's snapped :attr:`xy`): a Reducer over a few points of a larger one shares its
        grid, so its geometric tests and coordinates are the same. Default: the grid over
        these points' own extent (:func:`snap_xy`).
    """

    def __init__(self, xy, z, ring, *, method: str = "lin", gradients=None,
                 threshold: float = 0.0, rule: str = "max", k: int = 1,
                 max_points: int | None = None, metric=None, grid=None):
        xy = check_array(xy, "xy", (None, 2))
        n = len(xy)
        self.z = check_array(z, "z", (n,))
        ring = np.asarray(ring, dtype=np.int64)
        if ring.ndim != 1 or len(ring) < 3:
            raise FittingError(f"the initial outline needs at least 3 points, got {len(ring)}")
        if len(np.unique(ring)) != len(ring) or ring.min() < 0 or ring.max() >= n:
            raise FittingError("initial outline indices must be distinct point indices")
        self.method = check_choice(method, "method", METHODS)
        self.rule = check_choice(rule, "rule", RULES)
        if not (np.isfinite(threshold) and threshold >= 0) and threshold != -1:
            raise ValueError(f"threshold: must be a finite number >= 0, got {threshold}")
        if int(k) < 1:
            raise OptionError(f"k: must be at least 1, got {k}")
        self.k = int(k)
        self.max_points = n if max_points is None else int(max_points)
        if self.max_points < len(ring):
            raise OptionError(f"max_points: {self.max_points} is fewer than the "
                             f"{len(ring)} initial points")
        if gradients is None:
            if self.method == "cub":
                raise ValueError("gradients: required for method='cub'")
            gradients = np.zeros((n, 2))
        g = check_array(gradients, "gradients", (n, 2))
        # (a metric computed on request, :class:`leafsurf.fitting.triangulation.LinMetric`:
        # asked for each point just before it is inserted)
        self._lazy = metric is not None and getattr(metric, "lazy", False)
        if self._lazy and len(metric) != n:
            raise OptionError(f"metric: expected {n} rows, got {len(metric)}")
        self.metric = None if metric is None else metric if self._lazy else \
            _check_metric(metric, n)
        if grid is None:
            self.ixy, self.xy = snap_xy(xy)
        else:
            self.ixy = np.ascontiguousarray(check_array(grid, "grid", (n, 2), dtype=np.int64))
            self.xy = xy
        # internal order: a Morton (Z-order) curve over the grid, so that the points of one
        # triangle sit close together in memory (the linked lists are walked constantly);
        # the Morton key is one-to-one on the grid, so it also finds duplicate (x, y)
        key = _morton(self.ixy)
        self.perm = np.argsort(key)
        skey = key[self.perm]
        if np.any(skey[1:] == skey[:-1]):
            raise FittingError("two or more points share the same (x, y) after snapping: "
                               "merge duplicates first")
        self.ring = ring
        self.threshold = float(threshold)
        self.gradients = g
        self.inv = np.empty(n, np.int64)
        self.inv[self.perm] = np.arange(n)
        self._alloc(n, len(ring), g)
        self._setup()

    # ------------------------------------------------------------------ state
    #: per-triangle arrays (grown on demand, see :meth:`_reserve`) and their fill values
    _TRI_ARRAYS = {"tv": (3, -1), "tn": (3, -1), "tc": (3, False), "head": (0, -1),
                   "tsse": (0, 0.0), "tcnt": (0, 0), "terr": (0, 0.0), "tworst": (0, -1),
                   "tver": (0, 0), "tstamp": (0, 0), "touched": (0, 0), "stack": (0, 0)}
    _HEAP_ARRAYS = ("he", "hp", "ht", "hv")

    def _alloc(self, n: int, m: int, g: np.ndarray) -> None:
        i64 = np.int64
        self.S = np.zeros(8, i64)
        self.F = np.zeros(4)
        self.F[_tin.F_THR] = self.threshold
        q = self.perm
        self.ix = self.ixy[q, 0].copy()
        self.iy = self.ixy[q, 1].copy()
        self.fx = self.xy[q, 0].copy()
        self.fy = self.xy[q, 1].copy()
        self.fz = np.asarray(self.z, dtype=float)[q].copy()
        self.gx = g[q, 0].copy()
        self.gy = g[q, 1].copy()
        if self.metric is None:
            self.mt = np.ones((1, 3))                    # unused
        elif self._lazy:
            self.mt = np.ones((n, 3))                    # (vertices' rows filled on use)
            self.mt[self.inv[self.ring]] = self.metric[self.ring]
            self.S[_tin.S_METRIC] = 1
        else:
            self.mt = self.metric[q].copy()
            self.S[_tin.S_METRIC] = 1
        # per data point
        self.nxt = np.empty(n, i64)
        self.owner = np.full(n, -1, i64)
        self.side = np.full(n, -1, i64)
        self.oedge = np.full(n, -1, i64)
        self.blocked = np.zeros(n, np.bool_)
        self.is_vertex = np.zeros(n, np.bool_)
        self.perr = np.zeros(n)
        self.pool = np.empty(n, i64)
        self.bverts = np.empty(n, i64)
        self.bnext = np.full(n, -1, i64)
        self.bprev = np.full(n, -1, i64)
        self.btri = np.full(n, -1, i64)
        self.order = np.empty(n, i64)
        self.hist_n = np.zeros(n + 1, i64)
        self.hist_max = np.zeros(n + 1)
        self.hist_rms = np.zeros(n + 1)
        self.nhist = 0
        self._p99 = []
        # per triangle: an initial capacity, grown geometrically
        self.cap = 0
        self._reserve(m + 2 * min(n, 4096) + 8)

    def _reserve(self, need: int) -> None:
        """Make room for ``need`` triangles (and a heap twice that size, which the core
        compacts in place when it fills)."""
        if need <= self.cap:
            return
        cap = max(need, 2 * self.cap)
        for name, (width, fill) in self._TRI_ARRAYS.items():
            shape = (cap, width) if width else cap
            dtype = np.bool_ if isinstance(fill, bool) else (float if isinstance(fill, float)
                                                            else np.int64)
            new = np.full(shape, fill, dtype)
            if self.cap:
                new[: self.cap] = getattr(self, name)
            setattr(self, name, new)
        hcap = 2 * cap + 16
        for name, dtype in zip(self._HEAP_ARRAYS, (float, np.int64, np.int64, np.int64)):
            new = np.zeros(hcap, dtype)
            if self.cap:
                old = getattr(self, name)
                new[: len(old)] = old
            setattr(self, name, new)
        self.cap = cap

    def _setup(self) -> None:
        n = len(self.fx)
        ring = self.inv[self.ring]
        nt = _tin.ear_clip(ring, self.ix, self.iy, self.tv, self.tn, self.tc)
        if nt < 0:
            raise FittingError("the initial outline is not a simple counter-clockwise polygon")
        S = self.S
        S[_tin.S_NTRI] = nt
        self.is_vertex[ring] = True
        S[_tin.S_NVERT] = len(ring)
        m = len(ring)
        self.bverts[:m] = ring
        S[_tin.S_NBND] = m
        self.bnext[ring] = np.roll(ring, -1)
        self.bprev[ring] = np.roll(ring, 1)
        _tin._update_boundary_tris(np.arange(nt, dtype=np.int64), nt, self.tv, self.tn,
                                   self.btri, self.bnext, self.bprev)
        _tin.distribute(n, nt, self.ix, self.iy, self.tv, self.is_vertex, self.head, self.nxt,
                        self.owner, self.side)
        _tin.attach_outside(n, self.ix, self.iy, self.fx, self.fy, self.tv, self.is_vertex,
                            self.head, self.nxt, self.owner, self.side, self.oedge,
                            self.bverts, m, self.bnext, self.btri)
        _tin.scan_all(METHODS[self.method], nt, S, self.F, self.tv, self.fx, self.fy, self.fz,
                      self.gx, self.gy, self.head, self.nxt, self.side, self.blocked,
                      self.perr, self.tsse, self.tcnt, self.terr, self.tworst, self.tver,
                      self.he, self.hp, self.ht, self.hv, self.perm)
        self.hist_n[0] = m
        self.hist_max[0] = self.perr.max()
        self.hist_rms[0] = np.sqrt(np.mean(self.perr ** 2))
        self.nhist = 1
        self._record_p99()

    def _record_p99(self) -> None:
        self._p99.append((self.n_vertices, p99(self.perr)))

    def _core(self, nsteps: int) -> None:
        if self._lazy:
            self._core_lazy(nsteps)
            return
        chunk = 256
        while nsteps > 0:
            steps = min(nsteps, chunk)
            self._reserve(int(self.S[_tin.S_NTRI]) + 2 * self.k * steps + 8)
            before = self.nhist
            self._run_core(steps)
            nsteps -= steps
            if self.nhist - before < steps:      # done before the chunk was used up
                break

    def _core_lazy(self, nsteps: int) -> None:
        """:meth:`_core` with the metric asked for on the way: one step at a time, each
        after the metric of the point it inserts (the top of the heap, as the core's step
        finds it) is in place; where it is not known yet, also that of every point the heap
        holds (the candidates of the next steps, in one batch). With ``k > 1`` the points
        of a step are not known before it: the whole metric first."""
        if self.k > 1:
            if not self._known_all:
                self.mt[:] = self.metric[self.perm]
                self._known_all = True
            self._lazy = False
            self._core(nsteps)
            self._lazy = True
            return
        for _ in range(nsteps):
            if self.done():
                break
            # (done() left the heap's top current: the point the step will insert)
            self._metric_for(int(self.hp[0]), self.hp[: self.S[_tin.S_HEAP]])
            self._reserve(int(self.S[_tin.S_NTRI]) + 2 * self.k + 8)
            self._run_core(1)

    _known_all = False

    def _metric_for(self, p: int, batch: np.ndarray | None = None) -> None:
        """The metric of data point ``p`` in the core's array (computed with those of the
        points ``batch`` if it is not known yet)."""
        self.mt[self.inv[p]] = self.metric.row(p, () if batch is None else batch)

    def _run_core(self, nsteps: int) -> None:
        self.nhist = _tin.run(
            nsteps, self.k, METHODS[self.method], RULES[self.rule], self.max_points, self.S,
            self.F, self.ix, self.iy, self.fx, self.fy, self.fz, self.gx, self.gy, self.tv,
            self.tn, self.tc, self.head, self.nxt, self.owner, self.side, self.oedge,
            self.blocked, self.is_vertex, self.perr, self.tsse, self.tcnt, self.terr,
            self.tworst, self.tver, self.tstamp, self.touched, self.pool, self.stack,
            self.bverts, self.bnext, self.bprev, self.btri, self.he, self.hp, self.ht, self.hv,
            self.order, self.hist_n, self.hist_max, self.hist_rms, self.nhist, self.perm,
            self.inv, self.mt)

    # ------------------------------------------------------------------ API
    def done(self) -> bool:
        """True when the stop rule holds, the point budget is spent, or nothing is left."""
        return bool(_tin.done(self.S, self.F, self.he, self.hp, self.ht, self.hv, self.tver,
                              RULES[self.rule], len(self.fx), self.max_points))

    def step(self) -> None:
        """One greedy step: insert the ``k`` points of largest error (if not done)."""
        self._core(1)

    def run(self, *, progress=None) -> "Reducer":
        """``while not done(): step()``, in compiled code. Returns self.

        ``progress`` is an optional callable ``progress(n_points, max_error)`` called every
        few thousand insertions (for a progress bar).
        """
        # checkpoints for the 99th percentile: about 40, geometrically spaced in point count
        while not self.done():
            target = max(self.n_vertices + 1, int(self.n_vertices * 1.15) + 1)
            self._core(max(1, (target - self.n_vertices + self.k - 1) // self.k))
            self._record_p99()
            if progress is not None:
                progress(self.n_vertices, self.max_error)
        if self._p99[-1][0] != self.n_vertices:
            self._record_p99()
        return self

    def run_to(self, threshold: float, *, progress=None) -> "Reducer":
        """Lower the stop rule's threshold to ``threshold`` and :meth:`run` on from where the
        greedy stopped (the points inserted so far stay, in their order). Returns self."""
        threshold = float(threshold)
        if not (np.isfinite(threshold) and 0 <= threshold <= self.threshold):
            raise ValueError(f"threshold: must be finite and between 0 and the current "
                             f"{self.threshold}, got {threshold}")
        self.threshold = threshold
        self.F[_tin.F_THR] = threshold
        return self.run(progress=progress)

    def insert(self, p: int) -> bool:
        """Insert data point ``p`` as a vertex now, whatever its error (False if it cannot
        be: already a vertex, or blocked outside the outline)."""
        if self._lazy:
            self._metric_for(int(p))
        p = int(self.inv[int(p)])
        if self.is_vertex[p] or self.blocked[p]:
            return False
        self._reserve(int(self.S[_tin.S_NTRI]) + 8)
        ok = _tin._insert(
            p, METHODS[self.method], self.S, self.F, self.ix, self.iy, self.fx, self.fy,
            self.fz, self.gx, self.gy, self.tv, self.tn, self.tc, self.head, self.nxt,
            self.owner, self.side, self.oedge, self.blocked, self.is_vertex, self.perr,
            self.tsse, self.tcnt, self.terr, self.tworst, self.tver, self.tstamp, self.touched,
            self.pool, self.stack, self.bverts, self.bnext, self.bprev, self.btri, self.he,
            self.hp, self.ht, self.hv, self.perm, self.mt)
        if ok:
            self.order[self.S[_tin.S_STEPS]] = p
            self.S[_tin.S_STEPS] += 1
        return bool(ok)

    # ------------------------------------------------------------------ results
    @property
    def n_vertices(self) -> int:
        return int(self.S[_tin.S_NVERT])

    @property
    def inserted(self) -> np.ndarray:
        """(s,) int: the inserted points, in insertion order (after the initial ring)."""
        return self.perm[self.order[: self.S[_tin.S_STEPS]]]

    @property
    def vertices(self) -> np.ndarray:
        """(v,) int: all selected points: the initial ring, then the inserted ones in order."""
        return np.concatenate([self.ring, self.inserted])

    @property
    def triangles(self) -> np.ndarray:
        """(m, 3) int: the current triangles, counter-clockwise, as data point ids."""
        return self.perm[self.tv[: self.S[_tin.S_NTRI]]]

    @property
    def vertex_triangles(self) -> np.ndarray:
        """(m, 3) int: :attr:`triangles` as indices into :attr:`vertices` (a mesh of the
        selected points alone)."""
        verts = self.vertices
        remap = np.full(len(self.xy), -1, np.int64)
        remap[verts] = np.arange(len(verts))
        return remap[self.triangles]

    @property
    def neighbors(self) -> np.ndarray:
        """(m, 3) int: neighbour across the edge opposite each vertex, -1 on the outline."""
        return self.tn[: self.S[_tin.S_NTRI]].copy()

    @property
    def boundary(self) -> np.ndarray:
        """(b,) int: the current outline, counter-clockwise, starting at ``ring[0]``."""
        start = int(self.inv[self.ring[0]])
        out = [start]
        v = int(self.bnext[start])
        while v != start:
            out.append(v)
            v = int(self.bnext[v])
        return self.perm[np.asarray(out)]

    @property
    def errors(self) -> np.ndarray:
        """(n,) float: current vertical error of every data point (0 at vertices). Points
        outside the outline are measured at their projection onto it."""
        return self.perr[self.inv]

    @property
    def outside(self) -> np.ndarray:
        """(n,) bool: points outside the current outline (measured at their projection)."""
        return (self.side >= 0)[self.inv]

    @property
    def blocked_mask(self) -> np.ndarray:
        """(n,) bool: the blocked points (see :attr:`n_blocked`)."""
        return self.blocked[self.inv]

    @property
    def max_error(self) -> float:
        return float(self.perr.max())

    @property
    def rms_error(self) -> float:
        return float(np.sqrt(np.mean(self.perr ** 2)))

    @property
    def p99_error(self) -> float:
        return p99(self.perr)

    @property
    def n_blocked(self) -> int:
        """Points outside the outline that could not be inserted without the outline crossing
        itself (reported, never inserted)."""
        return int(self.blocked.sum())

    @property
    def history(self) -> History:
        p = np.asarray(self._p99, float).reshape(-1, 2)
        return History(self.hist_n[: self.nhist].copy(), self.hist_max[: self.nhist].copy(),
                       self.hist_rms[: self.nhist].copy(), p[:, 0].astype(int), p[:, 1])


def _check_metric(metric, n: int) -> np.ndarray:
    m = check_array(metric, "metric", (n, 3))
    if np.any(m[:, 0] <= 0) or np.any(m[:, 0] * m[:, 2] - m[:, 1] ** 2 <= 0):
        raise ValueError("metric: every tensor (m11, m12, m22) must be positive definite")
    return np.ascontiguousarray(m, dtype=float)
