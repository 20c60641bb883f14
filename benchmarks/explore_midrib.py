"""How stable the midrib is, and which end its centre line is best traced from.

``leafsurf.fitting.midrib.find_midrib`` finds the two geodesic ends of the cloud (farthest-point
sweeps from the extreme points of its main axes), bins the points by their graph distance
from one end and refines the centre line through the bins' centroids (a principal-curve
iteration that does not converge to one curve, so the end it starts from matters); where
that end turns out to be the base, it traces again from the tip. This script prints:

* per shared scan, the blade length and petiole length as the package finds them, with the
  points shuffled, traced from the base instead, and for three random 98 % subsets of the
  points (``+``/``-``: on which side of the cloud's main axis the base lies; ``A``: the base
  decision was flagged ambiguous; ``w``: the refinement wandered and the midrib was
  recomputed without it), and the centre line's largest lateral excursion from its
  base-tip chord (a fraction of the blade length: a straight blade's midrib should stay
  near 0);
* the synthetic check behind the tip rule: leaves of length 60 (three seeds, flat and
  cupped) bent by 90, 180, 200 and 270 degrees and twisted by 30, traced from the tip and
  from the base: RMS distance of the midrib from the true centre line, error of its length
  and of the twist at the tip;
* with ``--guard``, what the wander guard sees (``leafsurf.fitting.midrib._MAX_MOVE``): on 64
  synthetic bent leaves, how far the refinement moves the line from the unrefined one and
  how far each is from the true line;
* with ``--fits``, the default LIN and CUB point counts of the two folded scans (the only
  ones fitted in the midrib frame; the others use the midrib only to decide which end of
  their main axis is the base) traced from the tip and from the base;
* with ``--pick``, what the fit's choice of centre line does (a midrib-frame fit is made on
  the refined and on the unrefined line and keeps the one with fewer points): on the 24
  synthetic leaves, clean and with noise of 0.3 (0.5 % of the length), the LIN points and
  each line's distance from the true one and twist error.

An exploration, not a leafsurf feature: the README's *Known limit* paragraph (Bent leaves)
says what it found.

``--refine N`` sets the whole cloud's refinement passes (the package's default is 2).

Run:  python benchmarks/explore_midrib.py --fits     (99 s on this project's 2-core machine)
      python benchmarks/explore_midrib.py --guard
      python benchmarks/explore_midrib.py --fits --refine 0    (no refinement)
      python benchmarks/explore_midrib.py --pick
"""

from __future__ import annotations

import argparse
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

import leafsurf.fitting.midrib as midrib
from leafsurf import fit_leaf, read_scan
from leafsurf.scans.clean import clean
from leafsurf.scans.synthetic import synthetic_leaf

ROOT = Path(__file__).resolve().parents[1]
SCANS = ROOT.parent / "shared" / "leaf-scans"
NAMES = [f"{s}_ando_{i}" for s in ("soybean", "sugarbeet") for i in (1, 2, 3, 4)]
FOLDED = ("sugarbeet_ando_2", "sugarbeet_ando_4")
sys.path.insert(0, str(ROOT / "tests"))
from test_midrib import bend as bend_leaf  # noqa: E402  (the tests' bent synthetic leaf)


@contextmanager
def traced_from(end: str):
    """Trace the centre line from ``end`` ('tip', the package's rule, or 'base')."""
    keep = midrib._TRACE_FROM_TIP
    midrib._TRACE_FROM_TIP = end == "tip"
    try:
        yield
    finally:
        midrib._TRACE_FROM_TIP = keep


def lateral_excursion(rib) -> float:
    """Largest distance of the blade's centre line from its base-tip chord along its mean
    lateral axis, over the blade length."""
    c = rib.curve - rib.curve[0]
    chord = c[-1] / np.linalg.norm(c[-1])
    lat = rib.lateral.mean(axis=0)
    lat = lat - (lat @ chord) * chord
    off = c - np.outer(c @ chord, chord)
    return float(np.abs(off @ lat).max() / np.linalg.norm(lat) / rib.length)


def describe(rib, pts: np.ndarray) -> str:
    axis = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)[2][0]
    side = "+" if (rib.base - pts.mean(axis=0)) @ axis > 0 else "-"
    flags = ("A" if "AMBIGUOUS" in rib.base_reason else "") + \
            ("w" if "wandered" in rib.base_reason else "")
    return f"{side}{rib.length:.1f}/{rib.petiole_length:.1f}{flags}"


def scan_table() -> None:
    print("blade/petiole length (scan units); +/- side of the base along the main axis, "
          "A ambiguous, w wandered")
    print(f"{'scan':17s} {'as is':>13s} {'lateral':>7s} {'shuffled':>13s} {'from base':>13s}"
          f"   three 98 % subsets")
    for name in NAMES:
        pts = clean(read_scan(SCANS / f"{name}.xyz"))[0].points
        rng = np.random.default_rng(1)
        rib = midrib.find_midrib(pts)
        shuffled = midrib.find_midrib(pts[rng.permutation(len(pts))])
        with traced_from("base"):
            base = midrib.find_midrib(pts)
        subsets = [midrib.find_midrib(pts[rng.permutation(len(pts))[:int(0.98 * len(pts))]])
                   for _ in range(3)]
        print(f"{name:17s} {describe(rib, pts):>13s} {lateral_excursion(rib):7.3f} "
              f"{describe(shuffled, pts):>13s} {describe(base, pts):>13s}   "
              + " ".join(describe(r, pts) for r in subsets), flush=True)


def bend(pts: np.ndarray, angle_deg: float, twist_deg: float, height: str, seed: int):
    """tests/test_midrib.py's bend, with the true centre line (2001, 3) in scan coordinates."""
    p, _ = bend_leaf(pts, angle_deg, twist_deg, height, seed=seed)
    r = 60 / np.radians(angle_deg)
    x = np.linspace(0, 60, 2001)
    c = np.column_stack([r * np.sin(x / r), 0 * x, r * (1 - np.cos(x / r))])
    return p, Rotation.random(random_state=seed).apply(c) + [10.0, -5, 3]


def synthetic_table() -> None:
    print("\nsynthetic leaves, 60 long, twisted by 30 degrees (3 seeds x flat/cupped per "
          "angle)")
    print(f"{'angle':>5s} {'traced from':>11s} {'RMS off the true line':>21s} "
          f"{'length error':>12s} {'twist error (deg)':>17s}")
    cases = {}
    for height in ("flat", "cupped"):
        for lseed in (2, 5, 8):
            leaf = synthetic_leaf("ovate", height, n=3000, seed=lseed).points
            for angle in (90, 180, 200, 270):
                # one orientation each: the midrib does not depend on it
                p, true = bend(leaf, angle, 30, height, angle)
                for end in ("tip", "base"):
                    with traced_from(end):
                        rib = midrib.find_midrib(p)
                    d = cKDTree(true).query(rib.curve)[0]
                    cases.setdefault((angle, end), []).append(
                        (np.sqrt(np.mean(d ** 2)), abs(rib.length - 60) / 60,
                         abs(np.degrees(rib.twist[-1]) - 30)))
    for angle in (90, 180, 200, 270, "all"):
        for end in ("tip", "base"):
            rows = np.array([v for (a, e), vals in cases.items() for v in vals
                             if e == end and angle in (a, "all")])
            m = rows.mean(axis=0)
            print(f"{angle!s:>5s} {end:>11s} {m[0]:21.2f} {100 * m[1]:11.1f}% {m[2]:17.1f}")


def guard_table() -> None:
    """What the wander guard (``midrib._MAX_MOVE``) sees: on 64 synthetic bent leaves, how far
    the refinement moves the line from the unrefined one (fraction of the blade's width), and
    how far each is from the true line."""
    keep = midrib._MAX_MOVE
    rows = []
    try:
        midrib._MAX_MOVE = np.inf                      # the refinement without the guard
        for height in ("flat", "cupped"):
            for lseed in range(2, 10):
                leaf = synthetic_leaf("ovate", height, n=3000, seed=lseed).points
                for angle in (90, 180, 200, 270):
                    p, true = bend(leaf, angle, 30, height, angle)
                    refined = midrib.find_midrib(p)
                    if "wandered" in refined.base_reason:
                        continue                       # stretched: the length check drops it
                    plain = refined.unrefined          # what the guard compares it with
                    moved = cKDTree(plain.curve).query(refined.curve)[0].max() / max(
                        refined.max_width, refined.bin_width)
                    err = [np.sqrt(np.mean(cKDTree(true).query(r.curve)[0] ** 2))
                           for r in (refined, plain)]
                    rows.append((moved, *err))
    finally:
        midrib._MAX_MOVE = keep
    rows = np.array(rows)
    out = rows[:, 0] > keep
    print(f"\nwander guard on 64 synthetic leaves ({len(rows)} not already dropped as stretched):"
          f" refinements kept (move <= {keep}) moved the line {rows[~out, 0].min():.2f}-"
          f"{rows[~out, 0].max():.2f} of the width; dropped: {int(out.sum())}, moved "
          + ", ".join(f"{m:.2f} (refined {a:.2f} vs unrefined {b:.2f} off the true line)"
                      for m, a, b in rows[out]))


def fits_table() -> None:
    print("\ndefault fits (LIN/CUB points) of the scans fitted in the midrib frame")
    for name in FOLDED:
        pts = read_scan(SCANS / f"{name}.xyz").points
        out = []
        for end in ("tip", "base"):
            with traced_from(end):
                out.append("/".join(str(fit_leaf(pts, method=m).n_points)
                                    for m in ("lin", "cub")))
        print(f"{name:17s} from the tip {out[0]:>7s}   from the base {out[1]:>7s}", flush=True)


def pick_table() -> None:
    """What the fit's choice of centre line does (``leafsurf.fitting.fit``: a midrib-frame fit is made
    on the refined and the unrefined line and keeps the one with fewer points): on the 24
    synthetic leaves, clean and with noise, LIN point counts and each line's distance from
    the true one and twist error, for the refined line, the unrefined one and the fit's."""
    import re

    print("\nthe fit's centre line (LIN, 1 %, midrib frame) on the 24 synthetic leaves; "
          "refinements that wandered left out")
    print(f"{'noise':>5s} {'leaves':>6s} {'line':>10s} {'LIN points':>10s} {'RMS off':>8s} "
          f"{'twist error':>11s}")
    for noise in (0.0, 0.3):
        rows = []
        for height in ("flat", "cupped"):
            for lseed in (2, 5, 8):
                leaf = synthetic_leaf("ovate", height, n=3000, seed=lseed, noise=noise).points
                for angle in (90, 180, 200, 270):
                    p, true = bend(leaf, angle, 30, height, angle)
                    fit = fit_leaf(p, method="lin", frame="midrib")
                    m = re.search(r"(\d+) points, (\d+) along the (un)?refined one",
                                  fit.extra["frame_reason"])
                    if m is None:
                        continue                        # one line: the refinement wandered
                    kept, other = int(m[1]), int(m[2])
                    counts = (kept, other) if m[3] else (other, kept)   # (refined, unrefined)
                    refined = midrib.find_midrib(p)
                    plain = (refined.unrefined if refined.unrefined is not None
                             else midrib.find_midrib(p, refine=0))
                    lines = (refined, plain, fit.frame.midrib)
                    rows.append([(n, np.sqrt(np.mean(cKDTree(true).query(r.curve)[0] ** 2)),
                                  abs(np.degrees(r.twist[-1]) - 30))
                                 for n, r in zip((*counts, fit.n_points), lines)])
        a = np.array(rows)
        for j, name in enumerate(("refined", "unrefined", "the fit's")):
            print(f"{noise:5.1f} {len(a):6d} {name:>10s} {a[:, j, 0].sum():10.0f} "
                  f"{a[:, j, 1].mean():8.2f} {a[:, j, 2].mean():11.1f}", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fits", action="store_true",
                    help="also fit the two folded scans traced from either end")
    ap.add_argument("--guard", action="store_true",
                    help="also show what the wander guard sees on 64 synthetic leaves")
    ap.add_argument("--pick", action="store_true",
                    help="also show what the fit's choice between the refined and the "
                    "unrefined centre line does on 24 synthetic leaves, clean and noisy")
    ap.add_argument("--refine", type=int, default=None,
                    help="refinement passes of the whole cloud's centre line (default: the "
                    "package's)")
    args = ap.parse_args(argv)
    if args.refine is not None:
        midrib.find_midrib.__kwdefaults__["refine"] = args.refine
    print(f"refinement passes: {midrib.find_midrib.__kwdefaults__['refine']}")
    scan_table()
    synthetic_table()
    if args.guard:
        guard_table()
    if args.fits:
        fits_table()
    if args.pick:
        pick_table()
    return 0


if __name__ == "__main__":
    sys.exit(main())
