"""Issue 20 item 5: the measured arch as bending. For every bundled template and a synthetic
arched, V-folded strap (tests/test_pose.py's), the midrib points (s, 0, h0(s)) placed with
the blade: with ``bending='keep'`` (the leaf as scanned), ``'remove'`` (straightened),
``'remove'`` and a 45 degree twist, ``'remove'`` and a 60 degree bend, and ``'remove'``
with both (the bend follows the twisting blade, as the turtle's ``&`` after ``/``); each
midrib's largest distance from its least-squares line, its length change, the blade area's
change, its sideways |y| and the turn between its chords over s in [0.05, 0.09] and
[0.91, 0.95] (a uniform 60 degree bend: 51.6 degrees), all in units of the midrib's length.
Then, for each bundled maize template placed at 600 mm (``leafsurf place maize --length 600``),
the largest sideways |y| of the placed mesh's vertices within 0.01 L of the midrib, over L:
``--bend 60`` (the scanned bending kept) and ``--bending remove --twist 45``.

Run:  python benchmarks/explore_pose.py   (about a minute on 2 cores)
"""

from __future__ import annotations

import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))


def rows():
    import test_pose as T

    from leafsurf.fitting.fit import fit_leaf
    from leafsurf.library.instance import instance
    from leafsurf.library.store import Library
    from leafsurf.library.template import template_from_fit
    from leafsurf.scans.synthetic import strap_outline, synthetic_leaf

    leaf = synthetic_leaf(strap_outline(100.0, 14.0), T._arched_strap_height, n=3000,
                          noise=0.1, seed=5)
    strap = template_from_fit(fit_leaf(leaf.points, method="lin", accuracy="2%",
                                       frame="plane"), species="strap")
    lib = Library.bundled()
    items = [("synthetic strap", strap)]
    for sp in ("maize", "soybean", "sugar beet"):
        items += [(t.source.replace(".xyz", ""), t) for t in lib[sp]]
    for name, t in items:
        lo = 0.0
        s, keep = T._midrib(t)
        L = T._length(keep)
        _, flat = T._midrib(t, bending="remove")
        _, tw = T._midrib(t, bending="remove", twist=45)
        _, b60 = T._midrib(t, bending="remove", bend=60)
        _, both = T._midrib(t, bending="remove", bend=60, twist=45)
        res = 4 if t.method == "lin" else None
        area = (instance(t, 1.0, bending="remove", resolution=res).area
                / instance(t, 1.0, resolution=res).area - 1)
        yield (name, t.frame, T._line_deviation(s, keep, lo) / L, np.abs(keep[:, 1]).max() / L,
               T._line_deviation(s, flat, lo) / L, T._length(flat) / L - 1, area,
               T._line_deviation(s, tw, lo) / L, np.abs(b60[:, 1]).max() / L,
               T._turn(s, b60, (0.05, 0.09), (0.91, 0.95)), np.abs(both[:, 1]).max() / L)


def main() -> None:
    print("| template | frame | keep: from a line | keep: sideways | remove: from a line | "
          "remove: length | remove: area | remove + twist 45: from a line | "
          "remove + bend 60: sideways | remove + bend 60: turn (deg) | "
          "remove + bend 60 + twist 45: sideways |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows():
        print(f"| {r[0]} | {r[1]} | {r[2]:.2%} | {r[3]:.2%} | {r[4]:.2%} | {r[5]:+.1e} | "
              f"{r[6]:+.2%} | {r[7]:.2%} | {r[8]:.2%} | {r[9]:.1f} | {r[10]:.2%} |")


def maize_placed():
    """(template, sideways with --bend 60, sideways with --bending remove --twist 45)."""
    from leafsurf.library.instance import instance
    from leafsurf.library.store import Library

    for t in Library.bundled()["maize"]:
        pts, _ = t.flat_mesh()
        mid = np.abs(pts[:, 1]) <= 0.01                  # (t: in units of the length)
        kept = instance(t, 600.0, bend=60).vertices[mid, 1]
        twisted = instance(t, 600.0, bending="remove", twist=45).vertices[mid, 1]
        yield t.source, np.abs(kept).max() / 600, np.abs(twisted).max() / 600


def main_maize() -> None:
    print()
    print("| placed maize template (600 mm) | --bend 60: sideways | "
          "--bending remove --twist 45: sideways |")
    print("|---|---|---|")
    for name, kept, twisted in maize_placed():
        print(f"| {name} | {kept:.2%} | {twisted:.2%} |")


if __name__ == "__main__":
    main()
    main_maize()
