"""Small analytic fixtures and helpers shared by the fitting tests (after shapely's
``tests/common.py``): synthetic leaves with known surfaces, degenerate inputs, rigid motions,
scan-line striped sampling, the shared real scans, exact rational predicates, and the helper
that restricts a cloud to the inside of its initial ring (so that
:func:`leafsurf.fitting.naive.naive_reduce`, which needs every point inside, applies).

Everything random takes a seed; nothing here depends on test order.
"""

from __future__ import annotations

import functools
from fractions import Fraction
from pathlib import Path

import numpy as np
import shapely

from leafsurf import clean, read_scan
from leafsurf.fitting.fit import merge_duplicates
from leafsurf.fitting.frame import fit_plane_frame
from leafsurf.fitting.outline import leaf_outline, simplify_outline
from leafsurf.scans.synthetic import HEIGHTS, lobed_outline, ovate_outline, synthetic_leaf

# --------------------------------------------------------------------------- the shared scans
#: ../shared next to the checkout (as on CI): scans, L-Py reference runs, PlantGL formats
SHARED_DIR = Path(__file__).resolve().parents[1].parent / "shared"
SCAN_DIR = SHARED_DIR / "leaf-scans"
#: the six shared scans that are single-valued height fields over their plane (after cleaning)
HEIGHT_FIELD_SCANS = ("soybean_ando_1", "soybean_ando_2", "soybean_ando_3", "soybean_ando_4",
                      "sugarbeet_ando_1", "sugarbeet_ando_3")
#: the two that fold over their least-squares plane
FOLDED_SCANS = ("sugarbeet_ando_2", "sugarbeet_ando_4")


def scan_path(name: str) -> str:
    return str(SCAN_DIR / f"{name}.xyz")


@functools.lru_cache(maxsize=None)
def default_fit(name: str, method: str = "lin", accuracy: str = "1%"):
    """``fit_leaf`` of a shared scan with default options, computed once per test session
    (several modules check the same fits; do not modify the result)."""
    from leafsurf.fitting.fit import fit_leaf

    return fit_leaf(scan_path(name), method=method, accuracy=accuracy)


@functools.lru_cache(maxsize=None)
def _scan_height_field(name: str):
    cloud, _ = clean(read_scan(scan_path(name)))
    frame = fit_plane_frame(cloud.points)
    local = frame.to_local(cloud.points)
    xy, z, _ = merge_duplicates(local[:, :2], local[:, 2])
    return np.ascontiguousarray(xy), np.ascontiguousarray(z)


def scan_height_field(name: str) -> tuple[np.ndarray, np.ndarray]:
    """A shared scan as the pipeline sees it before the reduction: cleaned, in its plane
    frame, duplicates merged. Returns copies of (xy (n, 2), z (n,))."""
    xy, z = _scan_height_field(name)
    return xy.copy(), z.copy()


# --------------------------------------------------------------------------- analytic surfaces
def _const_grad(gx: float, gy: float):
    def grad(x, y):
        x = np.asarray(x, float)
        return np.stack([np.full_like(x, gx), np.full_like(x, gy)], axis=-1)
    return grad


def _saddle_grad(x, y):
    return np.stack([0.008 * (np.asarray(x, float) - 30.0), -0.012 * np.asarray(y, float)], -1)


#: name -> (height function, exact gradient) for the surfaces LIN reproduces (planes)
PLANES = {
    "flat": (HEIGHTS["flat"], _const_grad(0.0, 0.0)),
    "tilted": (HEIGHTS["tilted"], _const_grad(0.3, -0.2)),
}
#: ... and those CUB reproduces given exact gradients (quadratics)
QUADRATICS = {**PLANES, "saddle": (HEIGHTS["saddle"], _saddle_grad)}
#: curved surfaces that need refinement (with a sharp groove, for the hard case)
CURVED = ("saddle", "cupped", "grooved")
OUTLINE_NAMES = ("ovate", "lobed")


def leaf_points(outline="ovate", height="cupped", n: int = 2000, *, grid: bool = False,
                noise: float = 0.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(xy (n, 2), z (n,)) of :func:`leafsurf.scans.synthetic.synthetic_leaf`."""
    leaf = synthetic_leaf(outline, height, n=n, grid=grid, noise=noise, seed=seed)
    return leaf.points[:, :2].copy(), leaf.points[:, 2].copy()


def true_polygon(name: str) -> shapely.Polygon:
    return shapely.Polygon({"ovate": ovate_outline, "lobed": lobed_outline}[name]())


def lobed_sinus_directions(lobes: int = 5, radius: float = 40.0, depth: float = 0.6):
    """Centre, unit directions and tip radius of the re-entrant sinuses of
    :func:`leafsurf.scans.synthetic.lobed_outline` (its radius is smallest at integer phase)."""
    centre = np.array([0.08 * radius, 0.0])
    th = -0.85 * np.pi + np.arange(lobes + 1) / lobes * 1.7 * np.pi
    return centre, np.column_stack([np.cos(th), np.sin(th)]), radius * (1.0 - depth)


def striped_points(poly: shapely.Polygon, along: float, *, ratio: float = 2.0,
                   angle: float = 0.0, seed: int | None = None) -> np.ndarray:
    """Scan-line sampling of a polygon: lines ``ratio * along`` apart, points ``along`` apart
    on each line, the line direction at ``angle`` to x. A seed adds a random offset per line
    (real scan lines do not start in step)."""
    minx, miny, maxx, maxy = poly.bounds
    pad = max(maxx - minx, maxy - miny)
    rng = np.random.default_rng(seed)
    ys = np.arange(-pad, pad, ratio * along)
    xs = np.arange(-pad, pad, along)
    gx, gy = np.meshgrid(xs, ys)
    if seed is not None:
        gx = gx + rng.uniform(0, along, size=(len(ys), 1))
    uv = np.column_stack([gx.ravel(), gy.ravel()])
    c, s = np.cos(angle), np.sin(angle)
    centre = np.array([(minx + maxx) / 2, (miny + maxy) / 2])
    xy = uv @ np.array([[c, s], [-s, c]]) + centre
    return xy[shapely.contains_xy(poly, xy[:, 0], xy[:, 1])]


# --------------------------------------------------------------------------- rigid motions
def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random proper rotation (3, 3) (QR of a Gaussian matrix)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def leaf_in_3d(outline="ovate", height="cupped", n: int = 2000, *, seed: int = 0,
               rotation: np.ndarray | None = None, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A synthetic leaf placed in a scanner's frame by a rigid motion: (n, 3) points."""
    xy, z = leaf_points(outline, height, n, seed=seed)
    pts = np.column_stack([xy, z])
    if rotation is not None:
        pts = pts @ np.asarray(rotation).T
    return pts + np.asarray(offset, float)


# --------------------------------------------------------------------------- degenerate inputs
def _degenerate(seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = rng.uniform(-5, 5, size=(40, 1))
    return {
        "coincident": np.tile([[1.5, -2.0, 3.0]], (30, 1)),
        "collinear": np.array([1.0, 2.0, 3.0]) + t * np.array([0.3, -0.5, 0.8]),
        "two_points": np.array([[0.0, 0, 0], [1, 1, 1]]),
    }


DEGENERATE = _degenerate()


# --------------------------------------------------------------------------- rings and restriction
def auto_ring(xy: np.ndarray, *, tolerance: float | None = None) -> tuple[np.ndarray, "object"]:
    """The pipeline's initial ring: the alpha-shape outline simplified to ``tolerance``
    (default: one point spacing, as :func:`leafsurf.fitting.fit.fit_leaf`). Returns (ring, outline)."""
    outline = leaf_outline(xy)
    tl = outline.alpha / 2.5 if tolerance is None else tolerance
    return outline.indices[simplify_outline(outline, tolerance=tl)], outline


def restrict_to_ring(xy: np.ndarray, z: np.ndarray, ring: np.ndarray, *,
                     margin: float = 1e-5) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Keep the ring's points and the points strictly inside its polygon, and remap the ring.

    Points within ``margin`` x the extent of the polygon's edges are dropped too, so that
    snapping to the 2**20 grid cannot move a kept point outside. Returns
    ``(xy, z, ring, keep)`` with ``keep`` the boolean mask into the input.
    """
    ring = np.asarray(ring, np.int64)
    poly = shapely.Polygon(xy[ring])
    extent = float(np.ptp(xy[ring], axis=0).max())
    inner = poly.buffer(-margin * extent)
    keep = shapely.contains_xy(inner, xy[:, 0], xy[:, 1])
    keep[ring] = True
    new_id = np.cumsum(keep) - 1
    return xy[keep].copy(), z[keep].copy(), new_id[ring], keep


def inside_outline(xy: np.ndarray, z: np.ndarray, *, tolerance: float | None = None):
    """The cloud restricted to the inside of its pipeline ring (:func:`auto_ring`):
    ``(xy, z, ring)`` with every point inside the ring or on it, as naive_reduce requires."""
    ring, _ = auto_ring(xy, tolerance=tolerance)
    xy2, z2, ring2, _ = restrict_to_ring(xy, z, ring)
    return xy2, z2, ring2


# --------------------------------------------------------------------------- triangulations
def canonical_triangles(tris) -> set[tuple[int, int, int]]:
    """Triangles as a set of vertex triples rotated to start at their smallest id (keeps the
    orientation, forgets the order of the rows and the starting vertex)."""
    out = set()
    for t in np.asarray(tris).tolist():
        i = t.index(min(t))
        out.add(tuple(t[i:] + t[:i]))
    return out


def doubled_area_int(ixy: np.ndarray, tris: np.ndarray) -> int:
    """Exact sum of the doubled signed areas of triangles on integer coordinates."""
    p = ixy[np.asarray(tris)].astype(object)
    d1 = p[:, 1] - p[:, 0]
    d2 = p[:, 2] - p[:, 0]
    return int(np.sum(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]))


def doubled_polygon_area_int(ixy: np.ndarray, ring) -> int:
    """Exact doubled signed area (shoelace) of a ring of integer points."""
    p = ixy[np.asarray(ring)].astype(object)
    x, y = p[:, 0], p[:, 1]
    return int(np.sum(x * np.roll(y, -1) - y * np.roll(x, -1)))


# --------------------------------------------------------------------------- exact predicates
def orient_exact(a, b, c) -> int:
    d = (Fraction(b[0]) - a[0]) * (Fraction(c[1]) - a[1]) - (Fraction(b[1]) - a[1]) * (Fraction(c[0]) - a[0])
    return (d > 0) - (d < 0)


def incircle_exact(a, b, c, d) -> int:
    """+1 if d is strictly inside the circle through counter-clockwise a, b, c (Fractions)."""
    rows = [(Fraction(p[0]) - d[0], Fraction(p[1]) - d[1]) for p in (a, b, c)]
    m = [(x, y, x * x + y * y) for x, y in rows]
    det = (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
           - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
           + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))
    return (det > 0) - (det < 0)


def integer_circle_points(radius: int) -> list[tuple[int, int]]:
    """All integer points on the circle x^2 + y^2 = radius^2, counter-clockwise by angle."""
    x = np.arange(0, radius + 1, dtype=np.int64)
    y2 = radius * radius - x * x
    y = np.rint(np.sqrt(y2.astype(float))).astype(np.int64)
    ok = y * y == y2
    pts = set()
    for a, b in zip(x[ok].tolist(), y[ok].tolist()):
        for sa in (1, -1):
            for sb in (1, -1):
                pts.add((sa * a, sb * b))
                pts.add((sb * b, sa * a))
    return sorted(pts, key=lambda p: np.arctan2(p[1], p[0]))


def refused_in_one_line(capsys, argv, *words) -> None:
    """``leafsurf argv`` run in process (an uncaught exception fails the test) exits 1 with a
    one-line ``leafsurf: error:`` message naming every one of ``words``."""
    from leafsurf.cli import main

    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert err.startswith("leafsurf: error: ") and len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err, (w, err)
