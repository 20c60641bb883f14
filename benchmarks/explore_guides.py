"""Other digitising guides than the reduction of the species mean (issue 5's guide claim).

The seed derived its digitising guidelines from the reduced point sets of several leaves.
leafsurf's guide (:func:`leafsurf.library.guide.guide_from_template`) runs the greedy reduction on the
species mean surface. This script tries guides made from the individual leaves' reductions
instead, with the check of ``tests/test_guide.py`` (each scan of a species held back in turn,
templates of the other three made as the bundled library's: CUB at 1 %; a LIN fit through the
held-back scan's points nearest the guide's locations, RMS error over all its points, mean
over the four):

  mean      leafsurf's guide: the greedy on the species mean
  kmeans    each training leaf's own greedy (its first N points, error x distance, as the
            guide's), in relative coordinates (s, u = t / half-width), pooled; N - 4 k-means
            centres (10 restarts, the best kept) ordered by the mean rank of their members
            (``--seeds`` sets the restarts' seeds: they move the result)
  nested    the same pool, locations chosen one at a time on the mean's sample grid, each the
            one that most lowers the pool's sum of squared distances to the chosen (greedy
            k-means: a guide of N is the prefix of a longer one, as leafsurf's is)
  even      N evenly spaced points of the held-back scan itself (farthest-point sampling)

All keep the same four initial points (base, widest points, tip of the mean).

Run:  python benchmarks/explore_guides.py            (about 2 minutes on 2 cores)
      python benchmarks/explore_guides.py --seeds 100
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.cluster.vq import kmeans2

from leafsurf.fitting.fit import fit_leaf, merge_duplicates
from leafsurf.library.guide import (_nearest_distance, _ring_indices, farthest_point_order,
                            guide_from_template, lateral_from_u, lin_rms_through,
                            nearest_unique, points_in_template_frame, relative_width,
                            sample_mean_surface)
from leafsurf.library.store import species_mean
from leafsurf.fitting.reduce import Reducer
from leafsurf.library.template import template_from_fit

SCANS = Path(__file__).resolve().parents[2] / "shared" / "leaf-scans"
SPECIES = {"soybean": [f"soybean_ando_{i}" for i in range(1, 5)],
           "sugar beet": [f"sugarbeet_ando_{i}" for i in range(1, 5)]}


def own_reduction(template, n: int) -> np.ndarray:
    """(n - ring, 2) (s, u) of a template's own greedy points after its initial ring (LIN,
    vertical error times distance to the chosen points, as guide_from_template)."""
    st, h, n_edge = sample_mean_surface(template)
    ring = _ring_indices(st[:n_edge])
    red = Reducer(st, h, ring, method="lin", threshold=-1.0)
    dist = _nearest_distance(st, ring)
    tried = np.zeros(len(st), bool)
    order = []
    while red.n_vertices < n:
        p = int(np.argmax(np.where(tried, 0.0, np.abs(red.errors) * dist)))
        tried[p] = True
        if red.insert(p):
            dist = _nearest_distance(st, [p], dist)
            order.append(p)
    pts = st[order]
    return np.column_stack([pts[:, 0], relative_width(np.asarray(template.outline), pts)])


def guide_su(variant: str, train, n: int, seed0: int) -> np.ndarray:
    """(n, 2) (s, u): the four initial points of the mean's guide, then the variant's."""
    mean = species_mean(train).template
    rows = guide_from_template(mean, n)
    if variant == "mean":
        return np.array([(r.s, r.u) for r in rows])
    ring = np.array([(r.s, r.u) for r in rows if r.initial])
    k = n - len(ring)
    pooled, ranks = [], []
    for t in train:
        su = own_reduction(t, n)
        pooled.append(su)
        ranks.append(np.arange(len(su)))
    su, rank = np.vstack(pooled), np.concatenate(ranks)
    outline = np.asarray(mean.outline)
    if variant == "kmeans":
        w = float(np.mean(np.abs(outline[:, 1])))         # u in units of a typical half-width
        x = su * [1.0, w]
        best = None
        for seed in range(seed0, seed0 + 10):
            c, lab = kmeans2(x, k, seed=seed, minit="++")
            inertia = float(np.sum((x - c[lab]) ** 2))
            if best is None or inertia < best[0]:
                best = (inertia, c, lab)
        _, c, lab = best
        mean_rank = [rank[lab == j].mean() if np.any(lab == j) else np.inf for j in range(k)]
        return np.vstack([ring, (c / [1.0, w])[np.argsort(mean_rank)]])
    # nested: greedy k-means on the mean's (s, t) sample grid
    q = np.column_stack([su[:, 0], lateral_from_u(outline, su[:, 0], su[:, 1])])
    cand, _, _ = sample_mean_surface(mean)
    ring_st = np.array([(r.s, r.t) for r in rows if r.initial])
    d2 = ((q[:, None, :] - cand[None, :, :]) ** 2).sum(-1)
    near = ((q[:, None, :] - ring_st[None, :, :]) ** 2).sum(-1).min(1)
    chosen = []
    for _ in range(k):
        j = int(np.argmax(np.maximum(near[:, None] - d2, 0.0).sum(0)))
        chosen.append(j)
        near = np.minimum(near, d2[:, j])
    pts = np.vstack([ring_st, cand[chosen]])
    return np.column_stack([pts[:, 0], relative_width(outline, pts)])


def held_back_rms(su: np.ndarray, fit, template, n_ring: int = 4) -> tuple[float, float]:
    """(guide, even): RMS error of the LIN fit through the held-back scan's points nearest
    the (s, u) locations (u relative to the held-back leaf's own half-width), and through as
    many evenly spaced points of it."""
    pts = points_in_template_frame(fit, template)
    xy, z, _ = merge_duplicates(pts[:, :2], pts[:, 2])
    t = lateral_from_u(template.outline, su[:, 0], su[:, 1])
    ids = nearest_unique(xy, np.column_stack([su[:, 0], t]) * template.length)
    ring, rest = ids[:n_ring], ids[n_ring:]
    return (lin_rms_through(xy, z, ring, rest),
            lin_rms_through(xy, z, ring, farthest_point_order(xy, ring, len(rest))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, action="append", help="guide sizes (default 20 30 40 50)")
    ap.add_argument("--seeds", type=int, default=0, help="first k-means restart seed")
    args = ap.parse_args(argv)
    sizes = args.n or [20, 30, 40, 50]
    print("mean RMS error (mm) over the four held-back scans of each species")
    print(f"{'species':10s} {'N':>3s} {'mean':>6s} {'kmeans':>6s} {'nested':>6s} {'even':>6s}")
    for species, names in SPECIES.items():
        leaves = {}
        for name in names:
            fit = fit_leaf(SCANS / f"{name}.xyz", method="cub", accuracy="1%", blade_only=True)
            leaves[name] = (fit, template_from_fit(fit, species=species))
        for n in sizes:
            res = {v: [] for v in ("mean", "kmeans", "nested", "even")}
            for held in names:
                fit, t = leaves[held]
                train = [leaves[o][1] for o in names if o != held]
                for variant in ("mean", "kmeans", "nested"):
                    g, even = held_back_rms(guide_su(variant, train, n, args.seeds), fit, t)
                    res[variant].append(g)
                res["even"].append(even)
            print(f"{species:10s} {n:3d} " + " ".join(f"{np.mean(v):6.3f}" for v in res.values()),
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
