"""The light model against theory and against Mitsuba 3: the tables behind the tests.

Run from the repository root::

    python benchmarks/bench_light_validation.py

1. Turbid medium: random layers of small square leaves (4 x 4 units, leaves 0.08, the
   tests' layers) for the four leaf angle distributions, LAI 0.5-5, sun zenith 0-75
   degrees: interception of the inner patch against 1 - exp(-G LAI / cos theta), as a ratio
   and in sampling standard deviations (Boolean model); a standard overcast sky; a clumped
   row canopy.
2. Scattering (Monte Carlo, Embree) in deep spherical layers against Goudriaan's
   approximation, PAR optics.
3. Mitsuba 3 (scalar_rgb): the tests' three leaves and the tests' 16-leaf canopy, per-leaf
   first hits (direct) and scattered flux (path tracer, irradiance meters) against ours,
   with the time each takes.

Writes ``benchmarks/results/bench_light_validation.md``.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from leafsurf.canopy.light import _grid, intercept, prepare, sky_directions, sun_direction  # noqa: E402
from leafsurf.canopy.scatter import Optics  # noqa: E402
from leafsurf.canopy.turbid import LADS, G, gap_fraction, random_layer  # noqa: E402
from test_light_theory import HEIGHT, LEAF, WIDTH, patch_gap, sampling_sd, with_patch  # noqa: E402


def turbid_rows():
    rows = []
    side = WIDTH / 2
    for lad in LADS:
        for lai in (0.5, 1.0, 2.0, 3.0, 5.0):
            lit = prepare(with_patch(random_layer(lai, lad, width=WIDTH, leaf=LEAF,
                                                  height=HEIGHT, seed=11), side), stems=False)
            for z in (0, 30, 45, 60, 75):
                r = intercept(lit, sun=(90 - z, 30), rays=300_000)
                g = G(lad, z)
                p0 = float(gap_fraction(lai, g, z))
                got = 1 - patch_gap(r)
                sd = sampling_sd(p0, g, z, side * side)
                rows.append((lad, lai, z, got, 1 - p0, got / (1 - p0), (got - 1 + p0) / sd))
    return rows


def main() -> None:
    t0 = time.perf_counter()
    lines = ["# bench_light_validation: the light model against theory and Mitsuba 3", "",
             "Command: `python benchmarks/bench_light_validation.py` (written by the script).",
             "", f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python "
             f"{platform.python_version()} (shared machine).", ""]
    rows = turbid_rows()
    ratio = np.array([r[5] for r in rows])
    zs = np.array([r[6] for r in rows])
    lines += ["## Turbid medium, direct beam", "",
              f"{len(rows)} cases (4 distributions x LAI 0.5, 1, 2, 3, 5 x zenith 0, 30, 45, "
              f"60, 75): ratio measured / theory {ratio.min():.3f}-{ratio.max():.3f}, "
              f"|z| median {np.median(np.abs(zs)):.2f}, max {np.abs(zs).max():.2f} "
              f"(sampling sd of the Boolean model).", "",
              "| distribution | LAI | zenith | measured | theory | ratio | z |",
              "|---|---:|---:|---:|---:|---:|---:|",
              *[f"| {a} | {b:g} | {c} | {d:.4f} | {e:.4f} | {f:.3f} | {g:+.2f} |"
                for a, b, c, d, e, f, g in rows], ""]
    # skies
    el, az, w = sky_directions("soc", 46)
    keep = el >= 15
    sky_rows = []
    for lad in ("spherical", "planophile", "erectophile"):
        for lai in (1.0, 3.0):
            lit = prepare(with_patch(random_layer(lai, lad, width=WIDTH, leaf=LEAF,
                                                  height=HEIGHT, seed=12), WIDTH / 2),
                          stems=False)
            r = intercept(lit, sky=(el[keep], az[keep], w[keep]), rays=30_000)
            wk = w[keep] / w[keep].sum()
            p0 = sum(wi * gap_fraction(lai, G(lad, 90 - e), 90 - e) for wi, e in
                     zip(wk, el[keep]))
            sky_rows.append((lad, lai, 1 - patch_gap(r), 1 - float(p0)))
    lines += ["## Standard overcast sky (zenith up to 75 degrees)", "",
              "| distribution | LAI | measured | theory | ratio |", "|---|---:|---:|---:|---:|",
              *[f"| {a} | {b:g} | {c:.4f} | {d:.4f} | {c / d:.3f} |" for a, b, c, d in sky_rows],
              ""]
    # scattering vs Goudriaan
    sc_rows = []
    o = Optics(0.10, 0.05, 0.0)
    for lai in (1.0, 3.0, 5.0):
        c = random_layer(lai, "spherical", width=WIDTH, leaf=LEAF, height=HEIGHT, seed=13)
        t = time.perf_counter()
        r = intercept(c, sun=(90, 0), rays=400_000, scatter=True, optics=o, seed=1,
                      stems=False)
        dt = time.perf_counter() - t
        inner = np.all(np.abs(c.matrix[:, :2, 3] - WIDTH / 2) < WIDTH / 4, axis=1)
        got = r.absorbed[inner].sum() * r.ground_area / (WIDTH / 2) ** 2
        root = np.sqrt(0.85)
        rho = 1 - np.exp(-2 * (1 - root) / (1 + root) * 0.5 / 1.5)
        expect = (1 - rho) * (1 - np.exp(-0.5 * root * lai))
        black = 0.85 * (1 - np.exp(-0.5 * lai))
        sc_rows.append((lai, got, expect, black, r.scatter["scattered_rays"], dt))
    lines += ["## Scattering in deep spherical layers (PAR: r 0.10, t 0.05, black soil)", "",
              "Absorbed by the leaves over the inner patch, vertical sun.", "",
              "| LAI | Monte Carlo | Goudriaan | no scattering | scattered rays | s |",
              "|---:|---:|---:|---:|---:|---:|",
              *[f"| {a:g} | {b:.4f} | {c:.4f} | {d:.4f} | {e:,} | {f:.1f} |"
                for a, b, c, d, e, f in sc_rows], ""]
    # Mitsuba
    from mitsuba_reference import first_hits, scattered_flux
    from test_light_mitsuba import SUN, leaves
    from test_light import small_canopy
    can = small_canopy()
    tris, lab = can.world_triangles()
    import trimesh
    can_meshes = [trimesh.Trimesh(tris[lab.instance == i].reshape(-1, 3),
                                  np.arange(3 * (lab.instance == i).sum()).reshape(-1, 3),
                                  process=False) for i in range(len(can))]
    mi_rows = []
    for name, meshes, (rr, tt) in (("3 leaves", leaves(), (0.3, 0.2)),
                                   ("16-leaf canopy", can_meshes, (0.3, 0.2)),
                                   ("16-leaf canopy, PAR", can_meshes, (0.10, 0.05))):
        d = sun_direction(*SUN)
        lit = prepare(meshes)
        origins, _ = _grid(d, lit.lo, lit.hi, 100_000, False, np.random.default_rng(0))
        ours_d = intercept(lit, sun=SUN, rays=100_000).hits
        t = time.perf_counter()
        theirs_d = first_hits(meshes, origins, -d)
        t_mi_d = time.perf_counter() - t
        t = time.perf_counter()
        r = intercept(meshes, sun=SUN, rays=1_000_000, scatter=True, seed=5,
                      optics=Optics(rr, tt, 0.0))
        t_ours = time.perf_counter() - t
        ours_s = (r.incident - r.fraction) * r.ground_area * np.sin(np.radians(SUN[0]))
        t = time.perf_counter()
        theirs_s = scattered_flux(meshes, d, reflectance=rr, transmittance=tt, soil=0.0,
                                  spp=32768)
        t_mi_s = time.perf_counter() - t
        ok = theirs_d > 0
        dd = np.abs(ours_d[ok] - theirs_d[ok]) / theirs_d[ok]
        big = theirs_s > 0.05 * theirs_s.max()
        ds = np.abs(ours_s[big] - theirs_s[big]) / theirs_s[big]
        mi_rows.append((name, len(meshes), f"r {rr}, t {tt}", dd.max(), np.median(ds),
                        ds.max(), int(big.sum()), t_ours, t_mi_s, t_mi_d))
    lines += ["## Mitsuba 3, leaf by leaf (sun elevation 55, azimuth 120; no soil)", "",
              "Direct: first hits of the same 100,000-ray grid (Mitsuba's intersector). "
              "Scattered: flux scattered onto each leaf, ours 1,000,000 primary rays, Mitsuba "
              "32,768 samples per irradiance meter and side (leaves receiving at least 5 % "
              "of the most-lit leaf's).", "",
              "| scene | leaves | optics | direct: max rel. diff | scattered: median | "
              "scattered: max | leaves compared | ours, s | Mitsuba scattered, s | "
              "Mitsuba direct, s |", "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|",
              *[f"| {a} | {b} | {c} | {100 * d:.2f} % | {100 * e:.1f} % | {100 * f:.1f} % | "
                f"{g} | {h:.1f} | {i:.1f} | {j:.1f} |" for a, b, c, d, e, f, g, h, i, j in
                mi_rows], "",
              f"Total {time.perf_counter() - t0:.0f} s.", ""]
    res = ROOT / "benchmarks" / "results"
    res.mkdir(parents=True, exist_ok=True)
    (res / "bench_light_validation.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
