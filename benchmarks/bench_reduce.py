"""Greedy reduction at scan scale: incremental (leafsurf.fitting.reduce.Reducer) against the naive
re-fit (leafsurf.fitting.naive.naive_reduce), measured in the same run.

Run:  python benchmarks/bench_reduce.py            (about 2 minutes on 2 cores)
      python benchmarks/bench_reduce.py --quick    (skips the naive CUB run and 1M points)

Prints ratios, never asserts: the targets (issue 3) are
  10,000-point leaf to 1 %: LIN >= 100x and CUB >= 50x faster than the naive re-fit;
  1,000,000 points to 1 % LIN: < 15 s, peak memory < 1.5 GB, t(1M) / t(100k) <= 12.
Each large size runs in a fresh process so its peak RSS is its own; its reduction time is the
best of three runs.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np

from _results import write_results


def _height(x, y):
    """A lobed leaf's relief: the synthetic 'grooved' blade plus veins-like ripples, so that
    1 % of the z-range takes a few hundred points."""
    from leafsurf.scans.synthetic import HEIGHTS

    return HEIGHTS["grooved"](x, y) + 0.4 * np.sin(x / 2.5) * np.cos(y / 3.0)


def _leaf(n: int, seed: int = 1):
    """n points scattered in the synthetic lobed outline (simplified to its 120 vertices,
    which come first and are the initial ring, so every point is inside it)."""
    import shapely

    from leafsurf.scans.synthetic import lobed_outline, synthetic_leaf

    poly = lobed_outline(n=120)
    poly = poly[[i for i in range(len(poly)) if i == 0 or np.any(poly[i] != poly[i - 1])]]
    leaf = synthetic_leaf(poly, _height, n=n, seed=seed)
    ring_pts = np.column_stack([poly, _height(poly[:, 0], poly[:, 1])])
    pts = np.vstack([ring_pts, leaf.points])
    ring = np.arange(len(poly))
    if shapely.Polygon(poly).exterior.is_ccw is False:
        ring = ring[::-1].copy()
    return pts, ring


def compare_naive(n: int, method: str, accuracy: float) -> dict:
    from leafsurf.fitting.interpolate import local_quadratic_gradients
    from leafsurf.fitting.naive import naive_reduce
    from leafsurf.fitting.reduce import Reducer

    pts, ring = _leaf(n)
    xy, z = pts[:, :2], pts[:, 2]
    g = local_quadratic_gradients(xy, z, xy) if method == "cub" else None
    thr = accuracy * float(np.ptp(z))
    Reducer(xy, z, ring, method=method, gradients=g, threshold=thr).run()   # warm the JIT
    t0 = time.perf_counter()
    red = Reducer(xy, z, ring, method=method, gradients=g, threshold=thr).run()
    t_inc = time.perf_counter() - t0
    t0 = time.perf_counter()
    seq = naive_reduce(xy, z, ring, method=method, gradients=g, threshold=thr)
    t_naive = time.perf_counter() - t0
    return {"n": len(z), "method": method, "points": red.n_vertices, "t_incremental": t_inc,
            "t_naive": t_naive, "speedup": t_naive / t_inc,
            "same_sequence": bool(np.array_equal(seq, red.inserted))}


def one_size(n: int, accuracy: float) -> dict:
    """Child process: time the outline and the reduction of an n-point leaf; peak RSS."""
    from leafsurf.fitting.outline import leaf_outline
    from leafsurf.fitting.reduce import Reducer

    pts, ring = _leaf(n, seed=5)
    xy, z = pts[:, :2], pts[:, 2]
    # warm the JIT on a small leaf so compile time is not counted
    small, sring = _leaf(2000)
    Reducer(small[:, :2], small[:, 2], sring, threshold=0.01 * np.ptp(small[:, 2])).run()
    t0 = time.perf_counter()
    leaf_outline(xy)         # what a fit also pays for, timed for information
    t_outline = time.perf_counter() - t0
    t_reduce = np.inf
    for _ in range(3):                       # best of three, as timeit does
        t0 = time.perf_counter()
        red = Reducer(xy, z, ring, threshold=accuracy * float(np.ptp(z))).run()
        t_reduce = min(t_reduce, time.perf_counter() - t0)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {"n": n, "points": red.n_vertices, "t_outline": t_outline, "t_reduce": t_reduce,
            "max_error_ok": bool(red.max_error <= accuracy * np.ptp(z) or red.n_blocked),
            "peak_rss_mb": rss}


def run_size(n: int, accuracy: float) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", str(n), str(accuracy)],
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        print(json.dumps(one_size(int(a.child[0]), float(a.child[1]))))
        return
    table = []
    print("== 10,000-point synthetic lobed leaf to 1 %: incremental vs naive re-fit ==")
    print("   (120 initial outline points; both compute the same vertex gradients beforehand)")
    for method in ("lin",) if a.quick else ("lin", "cub"):
        r = compare_naive(10_000, method, 0.01)
        print(f"{method.upper()}: {r['n']} points -> {r['points']} selected; incremental "
              f"{r['t_incremental']:.3f} s, naive {r['t_naive']:.1f} s, speed-up "
              f"{r['speedup']:.0f}x (target {100 if method == 'lin' else 50}x); "
              f"same sequence: {r['same_sequence']}")
        table.append([f"10,000-point leaf to 1 %, {method.upper()}",
                      f">= {100 if method == 'lin' else 50}x faster than the naive re-fit",
                      f"{r['speedup']:.0f}x ({r['t_incremental']:.3f} s vs {r['t_naive']:.1f} s)"
                      + (", same sequence" if r["same_sequence"] else ", DIFFERENT sequence")])
    print("== scan scale, LIN to 1 % (fresh process per size; JIT warmed first) ==")
    sizes = (100_000,) if a.quick else (100_000, 1_000_000)
    res = {n: run_size(n, 0.01) for n in sizes}
    for n, r in res.items():
        print(f"n={n:>9,d}: reduction {r['t_reduce']:.2f} s -> {r['points']} points; "
              f"(outline of the cloud {r['t_outline']:.2f} s); peak RSS {r['peak_rss_mb']:.0f} MB")
        table.append([f"{n:,} points to 1 %, LIN", "< 15 s, < 1.5 GB" if n >= 1_000_000 else "",
                      f"{r['t_reduce']:.2f} s reduction (+{r['t_outline']:.2f} s for the "
                      f"cloud's outline), {r['peak_rss_mb']:.0f} MB peak RSS, {r['points']} points"])
    if len(res) == 2:
        t1, t2 = (res[n]["t_reduce"] for n in sizes)
        print(f"time(1M) / time(100k) = {t2 / t1:.1f} (target <= 12); 1M total {t2:.1f} s "
              f"(target < 15 s); peak {res[1_000_000]['peak_rss_mb']:.0f} MB (target < 1500)")
        table.append(["time(1M) / time(100k)", "<= 12", f"{t2 / t1:.1f}"])
    write_results("bench_reduce", "Greedy reduction at scan scale", ["case", "target", "measured"],
                  table, notes="The incremental greedy (`leafsurf.fitting.reduce`, numba) against "
                  "the naive re-fit (`leafsurf.fitting.naive`), measured in the same run on "
                  "synthetic lobed leaves; each large size in a fresh process, its reduction "
                  "time the best of three runs. The denoising of the default rule comes on top "
                  "(`--rule max` skips it).")


if __name__ == "__main__":
    main()
