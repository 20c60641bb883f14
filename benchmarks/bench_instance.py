"""Instancing throughput: leaves per second from the cache vs uncached.

Run:  python benchmarks/bench_instance.py [N]

A canopy of N leaves (default 50,000) drawn from 4 shapes x 5 lengths x 3 bends of the
soybean_ando_1 CUB template: 60 distinct meshes, the rest cache hits. Prints the cached rate,
the uncached rate (meshes built per second, measured on the 60 misses of the same run) and
their ratio. Target: >= 50,000 cached leaves per second.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from leafsurf.data import sample_scan
from leafsurf.fitting.fit import fit_leaf
from leafsurf.library.instance import cache_info, clear_cache, instance
from leafsurf.library.template import template_from_fit

from _results import write_results


def main(n: int = 50_000) -> dict:
    t = template_from_fit(fit_leaf(sample_scan("soybean_ando_1"), method="cub",
                                   accuracy="5%"), species="soybean")
    rng = np.random.default_rng(0)
    lengths = [4.0, 6.0, 8.0, 10.0, 12.0]
    bends = [0.0, 30.0, 60.0]
    twists = [0.0, 10.0, 20.0, 30.0]
    params = [(lengths[i], bends[j], twists[k]) for i, j, k in
              zip(rng.integers(0, 5, n), rng.integers(0, 3, n), rng.integers(0, 4, n))]
    clear_cache()
    t0 = time.perf_counter()
    for L in lengths:                            # the misses: every distinct mesh once
        for b in bends:
            for tw in twists:
                instance(t, L, bend=b, twist=tw)
    t_miss = time.perf_counter() - t0
    misses = cache_info()["misses"]
    t0 = time.perf_counter()
    for L, b, tw in params:
        instance(t, L, bend=b, twist=tw)
    t_hit = time.perf_counter() - t0
    cached, uncached = n / t_hit, misses / t_miss
    out = {"leaves": n, "distinct": misses, "cached_per_s": cached,
           "uncached_per_s": uncached, "ratio": cached / uncached}
    print(f"{n} leaves from {misses} meshes: {cached:,.0f} leaves/s from cache, "
          f"{uncached:,.1f} meshes/s uncached, ratio {cached / uncached:,.0f}x")
    write_results("bench_instance", "Placed leaves: instancing from the cache",
                  ["leaves", "distinct meshes", "cached leaves/s", "uncached meshes/s",
                   "cached / uncached", "target"],
                  [[f"{n:,}", misses, f"{cached:,.0f}", f"{uncached:,.1f}",
                    f"{cached / uncached:,.0f}x", ">= 50,000 cached leaves/s"]],
                  notes="Leaves drawn from 4 twists x 5 lengths x 3 bends of the soybean_ando_1 "
                        "CUB template (5 %): every distinct mesh is built once, the rest are "
                        "cache hits (`LeafTemplate.instance` is cached).")
    return out


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 50_000)
