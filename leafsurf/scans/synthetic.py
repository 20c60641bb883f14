"""Synthetic leaves with known surfaces, for exact checks, tests and benchmarks.

A synthetic leaf is an outline polygon in the (x, y) plane, a known height function
``z = truth(x, y)`` and points sampled inside the outline (scattered or on a grid, optionally
with Gaussian noise on z). Units are arbitrary ("mm" by convention); the blade runs along +x.

Examples
--------
>>> leaf = synthetic_leaf("ovate", "cupped", n=500, seed=1)
>>> leaf.points.shape
(500, 3)
>>> bool(abs(leaf.points[0, 2] - leaf.truth(*leaf.points[0, :2])) < 1e-12)
True
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import shapely

__all__ = [
    "SyntheticLeaf",
    "ovate_outline",
    "lobed_outline",
    "HEIGHTS",
    "OUTLINES",
    "synthetic_leaf",
]

HeightFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def ovate_outline(length: float = 60.0, width: float = 36.0, n: int = 256) -> np.ndarray:
    """An ovate blade outline, base at x = 0, tip at x = ``length``, widest at 40 % of the length.

    Returns
    -------
    (n, 2) float
        Counter-clockwise polygon vertices (not closed).
    """
    u = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    s = 0.5 * (1.0 - np.cos(u))                      # 0 at base, 1 at tip, and back
    x = length * s
    half = 0.5 * width * np.sin(np.pi * s ** 0.75) / np.sin(np.pi * 0.4 ** 0.75) * 0.999
    half = np.minimum(half, 0.5 * width)
    y = np.where(u < np.pi, -half, half)
    return np.column_stack([x, y])


def lobed_outline(radius: float = 40.0, lobes: int = 5, depth: float = 0.6, n: int = 720) -> np.ndarray:
    """A palmately lobed outline (like the flame tree leaf): ``lobes`` lobes with deep
    re-entrant sinuses reaching ``depth`` of the way to the centre. Base at the origin side,
    lobes fanned over +x.

    Returns
    -------
    (n, 2) float
        Counter-clockwise polygon vertices.
    """
    th = np.linspace(-0.85 * np.pi, 0.85 * np.pi, n)
    phase = (th + 0.85 * np.pi) / (1.7 * np.pi) * lobes
    r = radius * (1.0 - depth + depth * np.abs(np.sin(np.pi * phase)) ** 0.7)
    r = np.maximum(r, 0.05 * radius)
    pts = np.column_stack([r * np.cos(th), r * np.sin(th)])
    # close through a short petiole notch at the base (the origin side)
    base = np.array([[-0.08 * radius, 0.0]])
    return np.vstack([pts, base]) + np.array([0.08 * radius, 0.0])


def _flat(x, y):
    return np.zeros_like(np.asarray(x, float))


def _tilted(x, y):
    return 0.3 * np.asarray(x) - 0.2 * np.asarray(y) + 1.0


def _saddle(x, y):
    return 0.004 * (np.asarray(x) - 30.0) ** 2 - 0.006 * np.asarray(y) ** 2


def _cupped(x, y):
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    return 0.01 * y ** 2 + 4.0 * np.sin(np.pi * np.clip(x / 60.0, 0, 1))


def _grooved(x, y):
    """Cupped blade with a sharp midrib groove 1 unit deep and 2 units wide along y = 0."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    return _cupped(x, y) - 1.0 * np.exp(-(y / 1.0) ** 2)


HEIGHTS: dict[str, HeightFn] = {
    "flat": _flat,
    "tilted": _tilted,
    "saddle": _saddle,
    "cupped": _cupped,
    "grooved": _grooved,
}

OUTLINES: dict[str, Callable[[], np.ndarray]] = {
    "ovate": ovate_outline,
    "lobed": lobed_outline,
}


@dataclass(frozen=True)
class SyntheticLeaf:
    """A sampled synthetic leaf.

    Attributes
    ----------
    points : (n, 3) float
        Samples (x, y, z) with z = truth(x, y) + noise.
    truth : callable
        The exact height function ``truth(x, y)``.
    outline : (m, 2) float
        The outline polygon the samples were drawn in.
    noise : float
        Standard deviation of the Gaussian noise added to z.
    """

    points: np.ndarray
    truth: HeightFn
    outline: np.ndarray
    noise: float = 0.0


def synthetic_leaf(outline: str | np.ndarray = "ovate", height: str | HeightFn = "cupped", *,
                   n: int = 2000, grid: bool = False, noise: float = 0.0,
                   seed: int | None = 0) -> SyntheticLeaf:
    """Sample a synthetic leaf.

    Parameters
    ----------
    outline : {'ovate', 'lobed'} or (m, 2) array
        Outline polygon.
    height : {'flat', 'tilted', 'saddle', 'cupped', 'grooved'} or callable
        True surface ``z = height(x, y)``.
    n : int
        Approximate number of points (exact for scattered sampling).
    grid : bool
        Sample on a regular square grid (many collinear and co-circular points) instead of
        uniformly at random.
    noise : float
        Standard deviation of Gaussian noise added to z, in the leaf's units.
    seed : int or None
        Seed of the random generator.
    """
    rng = np.random.default_rng(seed)
    poly_xy = OUTLINES[outline]() if isinstance(outline, str) else np.asarray(outline, float)
    fn = HEIGHTS[height] if isinstance(height, str) else height
    poly = shapely.Polygon(poly_xy)
    minx, miny, maxx, maxy = poly.bounds
    if grid:
        step = np.sqrt(poly.area / n)
        gx, gy = np.meshgrid(np.arange(minx + step / 2, maxx, step), np.arange(miny + step / 2, maxy, step))
        xy = np.column_stack([gx.ravel(), gy.ravel()])
        xy = xy[shapely.contains_xy(poly, xy[:, 0], xy[:, 1])]
    else:
        chunks = []
        have = 0
        while have < n:
            cand = rng.uniform([minx, miny], [maxx, maxy], size=(2 * n, 2))
            cand = cand[shapely.contains_xy(poly, cand[:, 0], cand[:, 1])]
            chunks.append(cand)
            have += len(cand)
        xy = np.vstack(chunks)[:n]
    z = fn(xy[:, 0], xy[:, 1])
    if noise > 0:
        z = z + rng.normal(0.0, noise, size=len(z))
    return SyntheticLeaf(np.column_stack([xy, z]), fn, poly_xy, float(noise))
