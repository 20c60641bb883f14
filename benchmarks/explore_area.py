"""The blade area of placed leaves against the unbent leaf (docs/placing.md: kept within
0.5 %): every bundled template and species mean, ``bending='keep'`` and ``'remove'``, bends
of 0, 60, 150 and -90 degrees, twists of 0, 45 and 180 and curls of 0, 40 and -60 and
their combinations (those that would fold the blade are refused and skipped); the twelve
largest relative changes and how many exceed 0.5 %.

Run:  python benchmarks/explore_area.py   (about three minutes on one core)
"""

from __future__ import annotations

import itertools

import leafsurf
from leafsurf.library.instance import FoldError


def main() -> None:
    lib = leafsurf.Library.bundled()
    worst = []
    for species in ("soybean", "sugar beet", "maize"):
        for t in lib.templates(species) + [lib.mean(species)]:
            for bending in ("keep", "remove"):
                a0 = t.instance(100.0, bending=bending).area
                for bend, twist, curl in itertools.product((0, 60, 150, -90), (0, 45, 180),
                                                           (0, 40, -60)):
                    try:
                        a = t.instance(100.0, bending=bending, bend=bend, twist=twist,
                                       curl=curl).area
                    except FoldError:
                        continue
                    e = 100 * (a / a0 - 1)
                    worst.append((abs(e), e, t.source, bending, bend, twist, curl))
    worst.sort(reverse=True)
    for w in worst[:12]:
        print(f"{w[1]:+.2f} %  {w[2]} bending={w[3]} bend={w[4]} twist={w[5]} curl={w[6]}")
    print("cases", len(worst), "over 0.5 %:", sum(1 for w in worst if w[0] > 0.5))


if __name__ == "__main__":
    main()
