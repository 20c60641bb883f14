"""Compile leafsurf's numba kernels into numba's on-disk cache before a parallel test run.

Every xdist worker (and every ``leafsurf`` subprocess a test starts) would otherwise compile the
same kernels for itself on a fresh checkout: about 80 s of CPU each. ``conftest.py`` runs this
script in processes that compile disjoint parts of the work two at a time, and then one that
only loads what they cached; the tests then start with a warm cache.

    python tests/_numba_warmup.py reduce|prep|light|fit
"""

from __future__ import annotations

import sys

import numpy as np


def _leaf(n: int, noise: float = 0.0, seed: int = 0):
    from leafsurf.scans.synthetic import synthetic_leaf

    return synthetic_leaf("ovate", "cupped", n=n, noise=noise, seed=seed).points


def reduce_part() -> None:
    """The greedy reduction's kernels (LIN Euclidean and anisotropic, CUB; each stop rule)."""
    from scipy.spatial import ConvexHull

    from leafsurf.fitting.interpolate import local_quadratic_gradients
    from leafsurf.fitting.reduce import Reducer
    from leafsurf.fitting.triangulation import lin_metric, triangulate

    pts = _leaf(600)
    xy, z = pts[:, :2].copy(), pts[:, 2].copy()
    ring = ConvexHull(xy).vertices.astype(np.int64)
    threshold = 0.01 * np.ptp(z)
    metric = lin_metric(xy, z)
    gradients = local_quadratic_gradients(xy, z, xy)
    triangulate(xy, ring, metric=metric)
    for rule in ("max", "rms", "p99"):
        Reducer(xy, z, ring, method="lin", threshold=threshold, rule=rule).run()
        Reducer(xy, z, ring, method="lin", threshold=threshold, rule=rule, metric=metric).run()
        Reducer(xy, z, ring, method="cub", gradients=gradients, threshold=threshold,
                rule=rule).run()


def prep_part() -> None:
    """What a fit does before its reduction: the noise estimate, denoising, the outline."""
    from leafsurf.fitting.denoise import denoise, noise_estimate
    from leafsurf.fitting.outline import leaf_outline, simplify_outline

    pts = _leaf(1500, noise=0.3, seed=1)
    noise_estimate(pts)
    denoise(pts)
    outline = leaf_outline(pts[:, :2])
    simplify_outline(outline, tolerance=outline.alpha / 2.5)


def fit_part() -> None:
    """Whole fits, LIN and CUB: compiles whatever the two halves above left out."""
    from leafsurf.fitting.fit import fit_leaf

    for method in ("cub", "lin"):
        fit_leaf(_leaf(1500, noise=0.3, seed=1), method=method, accuracy="1%")


def light_part() -> None:
    """The light engines (z-buffer, instanced, the scattered rays' BVH), the fitted surfaces'
    evaluation and the triangulation's flips: kernels the fits above do not call."""
    from leafsurf.canopy.light import intercept
    from leafsurf.fitting.approximate import data_dependent_flips
    from leafsurf.fitting.fit import fit_leaf
    from test_light import small_canopy        # (this script's folder is on sys.path)

    canopy = small_canopy()
    for engine in ("zbuffer", "instanced"):
        intercept(canopy, sun=(60, 180), rays=2_000, engine=engine)
    intercept(canopy, sun=(60, 180), rays=500, engine="instanced", scatter=True)
    leaf = _leaf(800, noise=0.3, seed=3)
    for method in ("cub", "lin"):
        fit = fit_leaf(leaf, method=method, accuracy="2%", rule="max")
        xy = fit.vertices[:, :2]
        fit.surface(xy[:, 0], xy[:, 1])
        fit.surface.gradient(xy[:, 0], xy[:, 1])
    # (the last fit is the LIN one, in its fitting frame)
    local = fit.frame.to_local(leaf)
    data_dependent_flips(local[:, :2], local[:, 2], xy, fit.vertices[:, 2], fit.triangles)


PARTS = {"reduce": reduce_part, "prep": prep_part, "fit": fit_part, "light": light_part}

if __name__ == "__main__":
    PARTS[sys.argv[1]]()
