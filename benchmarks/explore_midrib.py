"""How much the midrib depends on which of its two ends the centre line is traced from.

``leafsurf.midrib.find_midrib`` finds the two geodesic ends of the cloud by farthest-point
sweeps that start at the cloud's first point, bins the points by their graph distance from
the first end found, and refines the centre line through the bins' centroids (a
principal-curve iteration). This script traces each shared scan's midrib as the package does
("as is"), from the other end ("swapped"), and with the points shuffled (seed 1), and prints
the blade length, the petiole length, the centre line's largest lateral excursion from its
base-tip chord (as a fraction of the blade length: a straight blade's midrib should stay
near 0) and, with ``--fits``, the default LIN and CUB fits' point counts of the two folded
scans (the only ones fitted in the midrib frame; the others use the midrib only to decide
which end of their main axis is the base), and the midrib lengths of a synthetic 60-long
leaf bent by 200 and 270 degrees (tests/test_midrib.py's). ``--refine N`` sets the whole
cloud's refinement passes (the package's default is 2).

An exploration, not a leafsurf feature: the README's *Known limit* paragraph (Bent leaves) says
what it found and why the package was left as it is.

Run:  python benchmarks/explore_midrib.py --fits     (34 s on this project's 2-core machine)
      python benchmarks/explore_midrib.py --fits --refine 0    (no refinement)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.sparse.csgraph import dijkstra

import leafsurf.midrib as midrib
from leafsurf import fit_leaf, read_scan
from leafsurf.clean import clean

SCANS = Path(__file__).resolve().parents[2] / "shared" / "leaf-scans"
NAMES = [f"{s}_ando_{i}" for s in ("soybean", "sugarbeet") for i in (1, 2, 3, 4)]
FOLDED = ("sugarbeet_ando_2", "sugarbeet_ando_4")
_ENDS = midrib._geodesic_ends


def _swapped_ends(pts: np.ndarray, k: int):
    """The package's two ends in the other order (and the distances from the new first)."""
    ia, ib, _ = _ENDS(pts, k)
    return ib, ia, dijkstra(midrib._knn_graph(pts, k), indices=ib)


def lateral_excursion(rib) -> float:
    """Largest distance of the blade's centre line from its base-tip chord along its mean
    lateral axis, over the blade length."""
    c = rib.curve - rib.curve[0]
    chord = c[-1] / np.linalg.norm(c[-1])
    lat = rib.lateral.mean(axis=0)
    lat = lat - (lat @ chord) * chord
    off = c - np.outer(c @ chord, chord)
    return float(np.abs(off @ lat).max() / np.linalg.norm(lat) / rib.length)


def traced(points: np.ndarray, swapped: bool):
    midrib._geodesic_ends = _swapped_ends if swapped else _ENDS
    try:
        return midrib.find_midrib(points)
    finally:
        midrib._geodesic_ends = _ENDS


def fitted(points: np.ndarray, swapped: bool) -> str:
    midrib._geodesic_ends = _swapped_ends if swapped else _ENDS
    try:
        return "/".join(str(fit_leaf(points, method=m).n_points) for m in ("lin", "cub"))
    finally:
        midrib._geodesic_ends = _ENDS


def synthetic_bends() -> str:
    """Midrib lengths of the synthetic 60-long leaf of tests/test_midrib.py bent by 200 and
    270 degrees (and twisted by 30)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from leafsurf.synthetic import synthetic_leaf
    from test_midrib import bend

    leaf = synthetic_leaf("ovate", "flat", n=3000, seed=2).points
    return ", ".join(f"{a} deg: {midrib.find_midrib(bend(leaf, a, 30, 'flat', seed=s)[0]).length:.1f}"
                     for a, s in ((200, 200), (270, 3)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fits", action="store_true",
                    help="also fit the two folded scans both ways (LIN/CUB point counts)")
    ap.add_argument("--refine", type=int, default=None,
                    help="refinement passes of the whole cloud's centre line (default: the "
                    "package's)")
    args = ap.parse_args(argv)
    if args.refine is not None:
        midrib.find_midrib.__kwdefaults__["refine"] = args.refine
    print(f"refinement passes: {midrib.find_midrib.__kwdefaults__['refine']}")
    print(f"{'scan':17s} {'as is: L':>9s} {'petiole':>7s} {'lateral':>7s}   "
          f"{'swapped: L':>10s} {'petiole':>7s} {'lateral':>7s}   {'shuffled: L':>11s} "
          f"{'petiole':>7s}")
    for name in NAMES:
        pts = clean(read_scan(SCANS / f"{name}.xyz"))[0].points
        a, b = traced(pts, False), traced(pts, True)
        perm = np.random.default_rng(1).permutation(len(pts))
        c = traced(pts[perm], False)
        print(f"{name:17s} {a.length:9.1f} {a.petiole_length:7.1f} {lateral_excursion(a):7.3f}   "
              f"{b.length:10.1f} {b.petiole_length:7.1f} {lateral_excursion(b):7.3f}   "
              f"{c.length:11.1f} {c.petiole_length:7.1f}", flush=True)
    if args.fits:
        print("\ndefault fits (LIN/CUB points) of the scans fitted in the midrib frame")
        for name in FOLDED:
            pts = read_scan(SCANS / f"{name}.xyz").points
            print(f"{name:17s} as is {fitted(pts, False):>7s}   swapped {fitted(pts, True):>7s}",
                  flush=True)
    print(f"\nsynthetic leaf, 60 long: midrib {synthetic_bends()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
