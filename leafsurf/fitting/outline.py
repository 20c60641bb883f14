"""Leaf outline: a concave outline of the projected points, and the initial points on it.

The outline is an alpha shape of the (x, y) points in the fitting frame: the union of the
Delaunay triangles whose longest edge is shorter than ``alpha``, and its outer boundary loop
(holes inside the blade are ignored: a damaged blade is bridged). ``alpha`` is chosen from the
point spacing: :func:`auto_alpha` takes a multiple of the median distance to the 4th nearest
neighbour, which on a scan made of lines is the spacing *across* the lines, so striping does
not break the outline into strips.

The outline's vertices are data points (indices into the cloud). The initial points of the
greedy reduction are a subset of them: the outline simplified to a tolerance (with the fewest
vertices that tolerance allows, or by Douglas-Peucker), simplified to a given count, or given
by the user.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from scipy.spatial import Delaunay, cKDTree

from .._errors import FittingError
from ..scans._knn import knn_query
from .._validate import check_array, check_choice

__all__ = ["Outline", "auto_alpha", "leaf_outline", "simplify_outline", "SIMPLIFY_METHODS"]

#: outline simplifications (:func:`simplify_outline`)
SIMPLIFY_METHODS = ("fewest", "douglas-peucker")


@dataclass(frozen=True, eq=False)
class Outline:
    """A closed outline through data points.

    Attributes
    ----------
    indices : (m,) int
        Indices of the outline's vertices into the point array, counter-clockwise, not closed.
    xy : (m, 2) float
        Their (x, y) coordinates in the fitting frame.
    alpha : float
        The alpha-shape edge length used, frame units.
    """

    indices: np.ndarray
    xy: np.ndarray
    alpha: float

    @cached_property
    def polygon(self) -> shapely.Polygon:
        return shapely.Polygon(self.xy)

    def __repr__(self) -> str:
        return f"<Outline of {len(self.indices)} points, alpha {self.alpha:.4g}>"

    @property
    def area(self) -> float:
        return float(self.polygon.area)

    @property
    def length(self) -> float:
        return float(self.polygon.exterior.length)

    def __len__(self) -> int:
        return len(self.indices)


def auto_alpha(xy, *, factor: float = 2.5) -> float:
    """Alpha-shape edge length from the point spacing: ``factor`` x the median distance to
    the 4th nearest neighbour (robust to scan-line striping, see the module docstring)."""
    xy = check_array(xy, "xy", (None, 2))
    k = min(5, len(xy))
    d, _ = knn_query(cKDTree(xy), xy, k)
    return factor * float(np.median(d[:, -1]))


def _boundary_loops(tri: np.ndarray, keep: np.ndarray, xy: np.ndarray) -> list[np.ndarray]:
    """Boundary loops (vertex index arrays, CCW for outer loops) of the kept triangles."""
    t = tri[keep]
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    pair = np.sort(edges, axis=1).astype(np.int64)
    key = pair[:, 0] * (int(pair[:, 1].max(initial=0)) + 1) + pair[:, 1]   # one int an edge
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    bnd = edges[cnt[inv.ravel()] == 1]              # directed, interior on the left
    if len(bnd) == 0:
        return []
    order = np.argsort(bnd[:, 0], kind="stable")
    bnd = bnd[order]
    starts = np.searchsorted(bnd[:, 0], np.arange(len(xy) + 1))
    used = np.zeros(len(bnd), bool)
    loops = []
    for e0 in range(len(bnd)):
        if used[e0]:
            continue
        loop = []
        e = e0
        while not used[e]:
            used[e] = True
            u, v = bnd[e]
            loop.append(u)
            cand = np.arange(starts[v], starts[v + 1])
            cand = cand[~used[cand]]
            if len(cand) == 0:
                break
            if len(cand) > 1:
                # pinch vertex: take the sharpest right turn, which splits touching lobes
                # into separate simple loops
                din = xy[v] - xy[u]
                dout = xy[bnd[cand, 1]] - xy[v]
                ang = np.arctan2(din[0] * dout[:, 1] - din[1] * dout[:, 0], dout @ din)
                cand = cand[[int(np.argmin(ang))]]
            e = int(cand[0])
        loops.append(np.asarray(loop))
    return loops


def _split_at_repeats(loop: np.ndarray) -> list[np.ndarray]:
    """Split a closed vertex loop that visits a vertex twice into simple loops."""
    out = []
    stack: list[int] = []
    where: dict[int, int] = {}
    for v in loop.tolist():
        if v in where:
            start = where[v]
            piece = stack[start:]
            out.append(np.asarray(piece))
            for u in piece[1:]:
                del where[u]
            del stack[start + 1:]
        else:
            where[v] = len(stack)
            stack.append(v)
    out.append(np.asarray(stack))
    return [p for p in out if len(p) >= 3]


def _signed_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def thin_xy(xy: np.ndarray, max_points: int) -> np.ndarray:
    """Indices of at most about ``max_points`` points, one per cell of a square grid (the
    first point in each cell): an even subsample that keeps the cloud's outline to within a
    cell size."""
    lo = xy.min(axis=0)
    span = np.ptp(xy, axis=0)
    cell = float(np.sqrt(max(span[0] * span[1], 1e-300) / max_points))
    ij = np.floor((xy - lo) / cell).astype(np.int64)
    key = ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]
    _, first = np.unique(key, return_index=True)
    return np.sort(first)


def leaf_outline(xy, *, alpha: float | None = None, max_points: int = 100_000) -> Outline:
    """Concave outline of scattered (x, y) points.

    Parameters
    ----------
    xy : (n, 2) float
        Projected points, frame units.
    alpha : float, optional
        Longest triangle edge kept in the alpha shape; :func:`auto_alpha` by default.
    max_points : int
        Larger clouds are thinned to about this many points on a grid first
        (:func:`thin_xy`): the outline of a million-point scan takes a second, not
        half a minute, and its vertices are still data points.

    Returns
    -------
    Outline
        The outer boundary loop of the largest connected piece, counter-clockwise.
    """
    xy = check_array(xy, "xy", (None, 2))
    if len(xy) > max_points:
        sub = thin_xy(xy, max_points)
        o = leaf_outline(xy[sub], alpha=alpha, max_points=max_points)
        return Outline(sub[o.indices], o.xy, o.alpha)
    if alpha is None:
        alpha = auto_alpha(xy)
    if not alpha > 0:
        raise ValueError(f"alpha: must be positive, got {alpha}")
    tri = Delaunay(xy).simplices
    p = xy[tri]
    longest = np.max(np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2), axis=1)
    keep = longest < alpha
    # orient every triangle counter-clockwise
    cross = ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
             - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0]))
    tri = np.where((cross < 0)[:, None], tri[:, [0, 2, 1]], tri)
    # Qhull's flat triangles on collinear scan lines have |cross| at rounding level: drop them
    # or their edges unbalance the boundary walk
    keep &= np.abs(cross) > 1e-9 * alpha * alpha
    loops = [piece for lp in _boundary_loops(tri, keep, xy) for piece in _split_at_repeats(lp)]
    if not loops:
        raise FittingError(f"no outline: no Delaunay triangle shorter than alpha={alpha:.4g}")
    areas = [_signed_area(xy[lp]) for lp in loops]
    best = loops[int(np.argmax(areas))]
    if max(areas) <= 0:
        raise FittingError("no outline: the alpha shape has no outer boundary")
    return Outline(best, xy[best], float(alpha))


def _crossing_edges(ring: np.ndarray) -> np.ndarray:
    """Edges ``k`` (from ``ring[k]`` to ``ring[k + 1]``, closed) of a polygon that meet an edge
    other than their two neighbours."""
    m = len(ring)
    lines = shapely.linestrings(np.stack([ring, np.roll(ring, -1, axis=0)], axis=1))
    a, b = shapely.STRtree(lines).query(lines, predicate="intersects")
    gap = (b - a) % m
    bad = (gap != 0) & (gap != 1) & (gap != m - 1)
    return np.unique(np.concatenate([a[bad], b[bad]]))


def _fewest_simple_ring(xy: np.ndarray, tolerance: float, starts: np.ndarray
                        ) -> np.ndarray | None:
    """Positions of the fewest-vertex simplification of the closed polygon ``xy`` within
    ``tolerance`` that does not cross itself (:mod:`leafsurf.fitting._simplify`; cycles through each
    of ``starts``, the best kept). Shortcuts of a crossing ring are forbidden and the cycle
    searched again, until none crosses; ``None`` if that does not settle."""
    from ._simplify import shortcuts, shortest_cycle

    pts = np.ascontiguousarray(xy, dtype=float)
    n = len(pts)
    start, spans, area = shortcuts(pts, float(tolerance))
    allowed = np.ones(len(spans), bool)
    for _ in range(10 * len(starts) + 10):
        pos = min((shortest_cycle(n, start, spans, area, allowed, int(s)) for s in starts),
                  key=lambda c: (len(c[0]), c[1]))[0]
        bad = _crossing_edges(pts[pos])
        if len(bad) == 0:
            return pos
        for k in bad:
            i, d = pos[k], (pos[(k + 1) % len(pos)] - pos[k]) % n
            hit = np.flatnonzero(spans[start[i]:start[i + 1]] == d)
            allowed[start[i] + hit] = False
    return None


def simplify_outline(outline: Outline, *, tolerance: float | None = None,
                     count: int | None = None, method: str = "fewest") -> np.ndarray:
    """Positions (into ``outline.indices``) of the outline vertices kept by a simplification.

    Give either ``tolerance`` (frame units) or ``count`` (the tolerance is searched so that
    about ``count`` vertices remain, never fewer than 3). Either method keeps outline
    vertices only, every dropped vertex within ``tolerance`` of the chord that replaces it
    (so the Hausdorff distance to the outline is at most ``tolerance``), and returns a simple
    polygon:

    ``'fewest'`` (default)
        As few vertices as that allows (Imai & Iri's shortest cycle of valid shortcuts,
        :mod:`leafsurf.fitting._simplify`), the least cut-off area among those; Douglas-Peucker's
        result where every fewest-vertex ring tried would cross itself.
    ``'douglas-peucker'``
        Douglas-Peucker (shapely, topology preserved).
    """
    check_choice(method, "method", SIMPLIFY_METHODS)
    if (tolerance is None) == (count is None):
        raise ValueError("give exactly one of tolerance= and count=")
    xy = outline.xy
    polygon = shapely.Polygon(shapely.LinearRing(xy))
    tree = cKDTree(xy)                 # (built once: the count search simplifies many times)

    def douglas_peucker(tl: float) -> np.ndarray:
        simple = shapely.simplify(polygon, tl, preserve_topology=True)
        coords = np.asarray(simple.exterior.coords)[:-1]
        # map back to positions along the outline (DP keeps original vertices)
        _, pos = tree.query(coords)
        return np.unique(pos)

    def keep_for(tl: float) -> np.ndarray:
        dp = douglas_peucker(tl)
        if method == "douglas-peucker" or len(dp) <= 3:
            return dp
        pos = _fewest_simple_ring(xy, tl, dp[:: max(1, len(dp) // 8)])
        if pos is not None and 3 <= len(pos) < len(dp) and shapely.Polygon(xy[pos]).is_valid:
            return pos
        return dp

    if tolerance is not None:
        if not tolerance >= 0:
            raise ValueError(f"tolerance: must be >= 0, got {tolerance}")
        return keep_for(tolerance)
    if count < 3:
        raise ValueError(f"count: at least 3 initial points are needed, got {count}")
    if count >= len(xy):
        return np.arange(len(xy))
    exact = keep_for(0.0)           # only exactly collinear vertices dropped
    if len(exact) <= count:
        return exact
    lo, hi = 0.0, float(np.ptp(xy, axis=0).max())
    best = keep_for(hi)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        k = keep_for(mid)
        if len(k) > count:
            lo = mid
        else:
            hi, best = mid, k
        if len(best) == count:
            break
    return best
