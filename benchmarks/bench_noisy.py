"""Compact fits from noisy scans (issue 4): the seed's interpolating greedy against the
denoised / approximating fits, on all eight shared scans and on synthetic leaves with known
truth and noise. Also Delaunay against data-dependent triangulations for the same points.

Run:  python benchmarks/bench_noisy.py          (about 2 minutes on 2 cores)
      python benchmarks/bench_noisy.py --quick  (two scans, LIN only)

Columns (all at 1 % of the z-range, LIN and CUB):
  seed      points of the seed's rule (max over the raw points, interpolating them)
  plain     points of the plain interpolating greedy (Delaunay) on the denoised surface
  ours      points of the compact approximating fit at the same maximum error against the
            denoised surface (LIN: least-absolute-error vertex values within the band, a
            linear program, on triangles that are Delaunay under the Hessian metric,
            then flipped to follow the data; CUB: least squares Lawson-reweighted toward
            the minimax fit, Delaunay)
  oursD     LIN: the same with Delaunay triangles (what the metric adds; the flips keep
            the points)
  bound     LIN: asymptotic lower bound on the points of any LIN surface through the same
            outline ring with the same maximum error, from the denoised surface's Hessian
            (see lin_bound)
  fewer     1 - ours / plain          (target >= 20 %)
  %scan     ours / fitted points: the blade's, after cleaning   (target <= 5 %)
  %file     ours / points in the scan file (petiole and removed outliers included)
  noise%    noise RMS (12-neighbour quadric, tails included) as % of the z-range; sigma%: its
            robust core (median-based), for comparison: the scans' noise is heavy-tailed
  rms/noise RMS vertical distance from the raw points over the noise RMS (target <= 1.1)
Synthetic rows add the RMS distance of the fit from the TRUE surface and from the samples.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import time

import numpy as np

from _results import write_results

HERE = os.path.dirname(os.path.abspath(__file__))
SCANS = os.path.join(HERE, "..", "leafsurf", "data", "scans")


def row(source, method: str, truth=None) -> dict:
    from leafsurf.fitting.fit import fit_leaf, surface_errors

    seed = fit_leaf(source, method=method, accuracy="1%", rule="max")
    plain = fit_leaf(source, method=method, accuracy="1%", rule="denoised", approximate=False,
                     triangles="delaunay")
    ours = fit_leaf(source, method=method, accuracy="1%", rule="denoised")
    s = ours.stats
    ours_d, bound = s["n_points"], None
    if method == "lin":
        ours_d = fit_leaf(source, method=method, accuracy="1%", rule="denoised",
                          triangles="delaunay").stats["n_points"]
        bound = lin_bound(ours)
    out = {"seed": seed.stats["n_points"], "plain": plain.stats["n_points"],
           "ours": s["n_points"], "fewer": 1 - s["n_points"] / plain.stats["n_points"],
           "scan_pct": 100 * s["n_points"] / s["n_scan_points"],
           "file_pct": (100 * s["n_points"] / ours.cleaning["n_input"] if ours.cleaning
                        else float("nan")),
           "rms_noise": s["rms_over_noise"],
           "noise_pct": ours.extra["noise"]["rms_percent"],
           "sigma_pct": ours.extra["noise"]["sigma_percent"], "n": s["n_scan_points"],
           "max_dn": s["max_error_denoised"] / s["threshold"], "ours_d": ours_d,
           "bound": bound}
    if truth is not None:
        pts = ours.data
        scan_xyz = ours.to_scan(pts)
        true_local = ours.frame.to_local(np.column_stack([scan_xyz[:, :2], truth(scan_xyz[:, 0], scan_xyz[:, 1])]))
        out["rms_truth"] = float(np.sqrt(np.mean(surface_errors(ours, pts[:, :2], true_local[:, 2]) ** 2)))
        out["rms_samples"] = s["rms_error"]
    return out


#: largest area of a triangle over which the best affine approximation of a quadratic with
#: |det H| = 1 errs by at most 1: 3 sqrt(3) for an elliptic one (the equilateral triangle
#: in the metric H; exact), about 6.16 for a hyperbolic one (found numerically: an
#: optimisation of the triangle's shape, 20 starts; the bound uses the larger value)
_AREA_ELLIPTIC = 3 * np.sqrt(3)
_AREA_HYPERBOLIC = 6.2


def lin_bound(fit) -> int:
    """Asymptotic lower bound on the vertices of a LIN surface within ``fit``'s threshold of
    its denoised surface, with ``fit``'s initial ring as its outline.

    Each triangle errs at least as much as the best affine approximation of the local
    quadratic over it, so triangles near a point cover at most ``area / sqrt|det H|`` times
    the threshold; the triangles then number at least ``T = sum(point area x sqrt|det H| /
    (area constant x threshold))``, and a triangulated polygon with ``B`` outline vertices
    has ``(T + B + 2) / 2`` vertices. It is a bound for small triangles; where H varies
    within a triangle, or is parabolic (det H = 0: no bound), it says too little, so it is
    optimistic, never pessimistic."""
    from scipy.spatial import Delaunay

    from leafsurf.fitting.denoise import denoise
    from leafsurf.fitting.interpolate import local_quadratic_hessians

    d = fit.data
    xy = d[:, :2]
    target = denoise(d, sigma=fit.extra["noise"]["sigma"]).z_smooth
    target = np.where(np.isfinite(target), target, d[:, 2])
    h = local_quadratic_hessians(xy, target, xy, k=30)
    det = h[:, 0] * h[:, 2] - h[:, 1] ** 2
    # area per point: a third of its Delaunay triangles' (long margin triangles dropped)
    tri = Delaunay(xy).simplices
    p = xy[tri]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    longest = np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2).max(axis=1)
    keep = longest < 4 * np.median(longest)
    w = np.zeros(len(xy))
    np.add.at(w, tri[keep].ravel(), np.repeat(area[keep] / 3, 3))
    per = np.sqrt(np.abs(det)) / np.where(det > 0, _AREA_ELLIPTIC, _AREA_HYPERBOLIC)
    T = float(np.sum(w * per)) / fit.stats["threshold"]
    return int(np.ceil((T + fit.n_initial + 2) / 2))


def ddt_rows(scan: str) -> list[str]:
    """Delaunay vs data-dependent flips for the same points (the compact LIN fit's)."""
    from leafsurf.fitting.approximate import compare_triangulations, data_dependent_flips
    from leafsurf.fitting.fit import fit_leaf

    fit = fit_leaf(scan, method="lin", accuracy="1%", rule="denoised", approximate=False,
                   triangles="delaunay")
    xy, z = fit.data[:, :2], fit.data[:, 2]
    v, t = fit.vertices, fit.triangles
    out = []
    for crit in ("sse", "max"):
        flipped, _, _ = data_dependent_flips(xy, z, v[:, :2], v[:, 2], t, criterion=crit)
        cmp = compare_triangulations(xy, z, v[:, :2], v[:, 2], {"delaunay": t, "ddt": flipped})
        d, g = cmp["delaunay"], cmp["ddt"]
        out.append(f"  {os.path.basename(scan):20s} {crit:4s}: max {d['max']:.4g} -> {g['max']:.4g}, "
                   f"RMS {d['rms']:.4g} -> {g['rms']:.4g} (same {len(v)} points)")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    scans = sorted(glob.glob(os.path.join(SCANS, "*.xyz")))
    methods = ("lin", "cub")
    if a.quick:
        scans, methods = scans[:1] + scans[4:5], ("lin",)
    print(f"{'scan':20s} {'m':3s} {'points':>6s} {'noise%':>6s} {'sigma%':>6s} {'seed':>5s} "
          f"{'plain':>5s} "
          f"{'ours':>5s} {'oursD':>5s} {'bound':>5s} {'fewer':>6s} {'%scan':>6s} {'%file':>6s} "
          f"{'rms/noise':>9s} {'maxdn/thr':>9s}")
    t0 = time.perf_counter()
    table = []
    for scan in scans:
        for m in methods:
            r = row(scan, m)
            table.append([os.path.basename(scan)[:-4], m.upper(), r["n"], f"{r['noise_pct']:.2f}",
                          f"{r['sigma_pct']:.2f}", r["seed"], r["plain"], r["ours"],
                          r["ours_d"] if m == "lin" else "",
                          "" if r["bound"] is None else r["bound"], f"{100 * r['fewer']:.0f} %",
                          f"{r['scan_pct']:.1f}", f"{r['file_pct']:.1f}",
                          f"{r['rms_noise']:.2f}"])
            print(f"{os.path.basename(scan)[:-4]:20s} {m:3s} {r['n']:6d} {r['noise_pct']:6.2f} "
                  f"{r['sigma_pct']:6.2f} "
                  f"{r['seed']:5d} {r['plain']:5d} {r['ours']:5d} {r['ours_d']:5d} "
                  f"{'' if r['bound'] is None else r['bound']:>5} {100 * r['fewer']:5.0f}% "
                  f"{r['scan_pct']:5.1f}% {r['file_pct']:5.1f}% {r['rms_noise']:9.2f} {r['max_dn']:9.3f}")
    from leafsurf.scans.synthetic import synthetic_leaf

    print("\nsynthetic leaves (ovate, known truth, 5000 points):")
    for height, noise in (("cupped", 0.1), ("grooved", 0.1), ("grooved", 0.2)):
        leaf = synthetic_leaf("ovate", height, n=5000, noise=noise, seed=4)
        for m in methods:
            r = row(leaf.points, m, truth=leaf.truth)
            print(f"  {height:8s} noise {noise:.1f} {m}: ours {r['ours']} points "
                  f"({r['scan_pct']:.1f}%), plain {r['plain']}, seed {r['seed']}; RMS from truth "
                  f"{r['rms_truth']:.3f}, from samples {r['rms_samples']:.3f}; rms/noise "
                  f"{r['rms_noise']:.2f}")
    print("\nDelaunay vs data-dependent triangulation (LIN, same vertices, raw-point errors):")
    for scan in scans[:2] if a.quick else scans:
        for line in ddt_rows(scan):
            print(line)
    print(f"\n({time.perf_counter() - t0:.0f} s)")
    write_results(
        "bench_noisy", "Noisy scans: compact fits at 1 % of the z-range",
        ["scan", "method", "points", "noise %", "sigma %", "seed", "plain", "ours",
         "ours, Delaunay", "bound", "fewer", "% of points", "% of file", "RMS / noise"],
        table, notes=(
            "\"seed\": points of the seed's rule (maximum over the raw points, interpolating); "
            "\"plain\": the interpolating greedy on the denoised surface; \"ours\": the compact "
            "approximating fit (the default) at the same maximum error against it; \"ours, "
            "Delaunay\": LIN with Delaunay instead of metric triangles; \"bound\": an "
            "asymptotic lower bound for any LIN surface with the same outline ring and error "
            "(optimistic); \"fewer\": 1 - ours / plain; noise: the noise RMS (tails "
            "included) as % of the z-range, sigma its robust core; RMS / noise: RMS vertical "
            "distance from the raw points over the noise RMS."))


if __name__ == "__main__":
    sys.exit(main())
