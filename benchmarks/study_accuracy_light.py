"""The seed's open question: does canopy light interception change when the leaves are fitted
at 5 % instead of 1 % of the z-range, or with all their points? (España et al. found no
effect of triangle count for maize.)

Three species libraries are fitted from the same eight scans, LIN with the seed's rule
(interpolating the scan points): at 5 %, at 1 %, and with every scan point kept (accuracy 0,
the scan's own triangulation). The same canopy (soybean_rows.py, plants, leaf choice and
bends identical: same seed) is built with each, and light is traced through all three with
the same rays: one sun (elevation 60, azimuth 180) and a standard overcast sky.

Run:  python benchmarks/study_accuracy_light.py   (about 3 minutes on 2 cores)
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "..")


def library_at(root: str, accuracy: str) -> "object":
    from leafsurf.data import sample_scans
    from leafsurf.library.store import Library, add_scans

    lib = Library(os.path.join(root, accuracy.replace("%", "pct")))
    scans = sample_scans()
    for species, prefix in (("soybean", "soybean"), ("sugar beet", "sugarbeet")):
        paths = [p for n, p in scans.items() if n.startswith(prefix)]
        opts = dict(method="lin", rule="max", units="mm")
        if accuracy == "all":            # every point: under fit_leaf's accuracy floor
            os.environ["LEAFSURF_LIMIT_MIN_ACCURACY"] = "1e-12"
            add_scans(lib, paths, species, accuracy=1e-12, **opts)
        else:
            add_scans(lib, paths, species, accuracy=accuracy, **opts)
    return lib


def main() -> None:
    from leafsurf.canopy.light import intercept
    from leafsurf.canopy.plants import build_canopy

    t0 = time.perf_counter()
    model = os.path.join(ROOT, "lsystem_examples", "soybean_rows.py")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for acc in ("5%", "1%", "all"):
            lib = library_at(tmp, acc)
            c = build_canopy(model, age=10, seed=1, library=lib, resolution=None)
            sun = intercept(c, sun=(60.0, 180.0), rays=400_000, seed=0)
            sky = intercept(c, sky="soc", sky_n=46, rays=60_000, seed=0)
            nverts = np.mean([len(t.vertices) for sp in lib.species() for t in lib[sp]])
            rows.append((acc, c.n_triangles, nverts, float(c.leaf_areas().sum()), sun, sky))
    base = rows[-1]
    print("soybean_rows.py, age 10: 6 plants, 60 leaves; LIN templates, seed's rule")
    print(f"{'fit':>5s} {'triangles':>9s} {'verts/leaf':>10s} {'leaf area mm2':>13s} "
          f"{'sun total':>9s} {'d sun':>7s} {'sky total':>9s} {'d sky':>7s} {'per-leaf r (sun)':>16s}")
    for acc, ntri, nv, area, sun, sky in rows:
        r = np.corrcoef(sun.fraction, base[4].fraction)[0, 1]
        print(f"{acc:>5s} {ntri:9d} {nv:10.0f} {area:13.0f} {sun.total:9.4f} "
              f"{100 * (sun.total / base[4].total - 1):+6.2f}% {sky.total:9.4f} "
              f"{100 * (sky.total / base[5].total - 1):+6.2f}% {r:16.4f}")
    print(f"(rays: sun {rows[0][4].rays}, sky {rows[0][5].rays}; {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    sys.exit(main())
