"""What leaving out a scan's minority sheet does to the fit (issue 5's 3D RMS on soybean_ando_3).

soybean_ando_3 has, over parts of the blade, a second sheet 2-4 mm off it and patches of
scatter: a single smooth surface passes between them, and its 3D RMS distance is 1.85x the
median point spacing (target 1.5x). This script drops, before fitting, the points that lie
on a less populous sheet: a point is on one when, among the points within RADIUS of it in
(x, y), the heights split at a gap of more than GAP and its own group is not the largest.
It then fits with the defaults (1 %, LIN and CUB) and prints the points left out, the fit's
points (and as % of the fitted points: issue 4 asks for at most 5 %), the 3D RMS over the
spacing and the noise estimate. An exploration, not a leafsurf feature: the README's *Bent
leaves* paragraph gives its numbers and why the package does not do this.

Run:  python benchmarks/explore_sheets.py                 (about 2 minutes on 2 cores)
      python benchmarks/explore_sheets.py --scan soybean_ando_1 --radius 1.5 --gap 1.0
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

import leafsurf.fitting.fit as fit_module

SCANS = Path(__file__).resolve().parents[2] / "shared" / "leaf-scans"


def minority_sheet(xy: np.ndarray, z: np.ndarray, radius: float, gap: float) -> np.ndarray:
    """(n,) bool: points on a less populous sheet than another within ``radius`` in (x, y)
    (sheets: groups of heights separated by more than ``gap``), scan units."""
    out = np.zeros(len(z), bool)
    for i, nb in enumerate(cKDTree(xy).query_ball_point(xy, radius, workers=-1)):
        zz = np.sort(z[nb])
        cuts = np.flatnonzero(np.diff(zz) > gap)
        if len(cuts) == 0:
            continue
        edges = np.concatenate([[-np.inf], (zz[cuts] + zz[cuts + 1]) / 2, [np.inf]])
        counts = np.histogram(zz, edges)[0]
        out[i] = counts[np.searchsorted(edges, z[i]) - 1] < counts.max()
    return out


def fit_without_minority(path: str, method: str, radius: float | None, gap: float):
    """``fit_leaf`` with the defaults, the minority-sheet points dropped after the scan is
    cleaned, put in its frame and its duplicates merged (``radius=None``: nothing dropped).
    Returns (fit, number dropped)."""
    merge = fit_module.merge_duplicates
    dropped = [0]

    def merge_and_drop(xy, z):
        xy, z, first = merge(xy, z)
        if radius is None:
            return xy, z, first
        keep = ~minority_sheet(xy, z, radius, gap)
        dropped[0] = int(np.count_nonzero(~keep))
        return xy[keep], z[keep], first[keep]

    fit_module.merge_duplicates = merge_and_drop       # the one stage this script changes
    try:
        return fit_module.fit_leaf(path, method=method, accuracy="1%"), dropped[0]
    finally:
        fit_module.merge_duplicates = merge


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scan", default="soybean_ando_3")
    ap.add_argument("--radius", type=float, action="append",
                    help="(x, y) radius, mm (repeatable; default 1.5 and 1.5)")
    ap.add_argument("--gap", type=float, action="append",
                    help="height gap between sheets, mm (repeatable; default 1.5 and 1.0)")
    args = ap.parse_args(argv)
    radii = args.radius or [1.5, 1.5]
    gaps = args.gap or [1.5, 1.0]
    if len(radii) != len(gaps):
        ap.error("give as many --radius as --gap")
    path = str(SCANS / f"{args.scan}.xyz")
    print(f"{args.scan}: 1 %, default options; minority sheet = smaller height group within "
          "the radius, split at the gap")
    print(f"{'radius':>6s} {'gap':>5s} {'method':>6s} {'dropped':>7s} {'points':>6s} "
          f"{'%fitted':>7s} {'rms3d/sp':>8s} {'sigma':>6s} {'s':>5s}")
    for radius, gap in [(None, 0.0), *zip(radii, gaps)]:
        for method in ("lin", "cub"):
            t0 = time.time()
            fit, dropped = fit_without_minority(path, method, radius, gap)
            st = fit.stats
            print(f"{'-' if radius is None else radius:>6} {gap if radius else '-':>5} "
                  f"{method:>6s} {dropped:7d} {st['n_points']:6d} "
                  f"{100 * st['n_points'] / st['n_scan_points']:6.2f}% "
                  f"{st['rms_3d_over_spacing']:8.2f} {fit.extra['noise']['sigma']:6.3f} "
                  f"{time.time() - t0:5.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
