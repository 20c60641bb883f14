"""Creases against the default rule (issue 20): synthetic strap leaves V-folded along their
midrib, or with a valley 1-3 point spacings wide (:func:`leafsurf.scans.synthetic.creased_leaf`),
clean and with noise of 0.1-3 % of the z-range, fitted at 1 % with the default rule
(``'denoised'``) and the seed's (``'max'``), against the TRUE surface.

Run:  python benchmarks/bench_creases.py           (LIN and CUB, every kind and noise: 6 min
                                                   idle, 40 leaves with 3 fits each)
      python benchmarks/bench_creases.py --quick   (LIN, clean and 1 % noise)
      python benchmarks/bench_creases.py --kinds vfold --noises 0 0.1 --methods lin
      python benchmarks/bench_creases.py --kinds valley2 --merge ...   (keep the rows of
                                                   earlier runs that this one does not redo)
Writes benchmarks/results/bench_creases.md (the rows it ran; with --merge also the earlier
rows it did not redo, and the earlier runs' commands).

Columns: rms% / max% the RMS and maximum deviation of the fit from the true surface over the
samples' (x, y), along the fit's normal, in % of the true z-range; pts the fitted points;
rms/noise the RMS deviation from the truth over the noise RMS (noisy rows); "no creases" the
default rule with ``creases=False`` (rms% max% pts: the surface smoothed over the creases).
Targets: clean: default rms within 10 % of the seed's, default max <= 3 x 1 %;
noisy: default rms <= 0.7 x the noise RMS.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def deviation(fit, leaf) -> tuple[float, float]:
    """RMS and max |fit - truth| (% of the true z-range) at the samples' (x, y), measured
    along the fit's frame normal."""
    xy = leaf.points[:, :2]
    truth = np.column_stack([xy, leaf.truth(xy[:, 0], xy[:, 1])])
    local = fit.frame.to_local(truth)
    f = np.asarray(fit(local[:, 0], local[:, 1]), float)
    ok = np.isfinite(f)
    d = np.abs(f[ok] - local[ok, 2])
    zr = float(np.ptp(truth[:, 2]))
    return 100 * float(np.sqrt(np.mean(d ** 2))) / zr, 100 * float(d.max()) / zr


def earlier_rows(path) -> tuple[list[list[str]], list[str]]:
    """The table rows (cells as strings) and the commands (the run's and those it kept rows
    of) of an earlier results file; nothing if there is none."""
    import re
    from pathlib import Path

    try:
        text = Path(path).read_text()
    except OSError:
        return [], []
    rows = [[c.strip() for c in line.strip().strip("|").split("|")]
            for line in text.splitlines() if line.startswith("| ")]
    return rows[1:], re.findall(r"`(python benchmarks/bench_creases\.py[^`]*)`", text)


def main(argv=None) -> int:
    from leafsurf.fitting.fit import fit_leaf
    from leafsurf.scans.synthetic import CREASES, creased_leaf

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--kinds", nargs="+", choices=sorted(CREASES), default=list(CREASES))
    ap.add_argument("--noises", nargs="+", type=float, default=None,
                    help="noise levels, %% of the z-range")
    ap.add_argument("--methods", nargs="+", choices=("lin", "cub"), default=None)
    ap.add_argument("--merge", action="store_true",
                    help="keep the rows of benchmarks/results/bench_creases.md that this run "
                    "does not redo")
    args = ap.parse_args(argv)
    methods = args.methods or (("lin",) if args.quick else ("lin", "cub"))
    noises = args.noises or ((0.0, 1.0) if args.quick else (0.0, 0.1, 0.5, 1.0, 3.0))
    rows = []
    print(f"{'leaf':8s} {'noise%':>6s} {'m':3s} | {'default rms% max% pts':>22s} | "
          f"{'seed rms% max% pts':>20s} | rms/noise def seed")
    for kind in args.kinds:
        for pct in noises:
            leaf = creased_leaf(kind, noise_percent=pct, seed=1)
            for method in methods:
                cols = []
                for rule, creases in (("denoised", True), ("max", False), ("denoised", False)):
                    fit = fit_leaf(leaf.points, method=method, accuracy="1%", rule=rule,
                                   creases=creases)
                    cols.append((*deviation(fit, leaf), fit.n_points))
                ratio = ("" if pct == 0 else
                         f"{cols[0][0] / pct:6.2f} {cols[1][0] / pct:6.2f}")
                print(f"{kind:8s} {pct:6.1f} {method:3s} | {cols[0][0]:7.2f} {cols[0][1]:6.2f} "
                      f"{cols[0][2]:6d} | {cols[1][0]:6.2f} {cols[1][1]:6.2f} {cols[1][2]:6d} | "
                      f"{ratio} | no creases {cols[2][0]:.2f} {cols[2][1]:.2f} {cols[2][2]}",
                      flush=True)
                rows.append([kind, f"{pct:g}", method.upper(),
                             *(f"{v:.2f}" for v in cols[0][:2]), str(cols[0][2]),
                             *(f"{v:.2f}" for v in cols[1][:2]), str(cols[1][2]),
                             "" if pct == 0 else f"{cols[0][0] / pct:.2f}",
                             "" if pct == 0 else f"{cols[1][0] / pct:.2f}",
                             *(f"{v:.2f}" for v in cols[2][:2]), str(cols[2][2])])
    from _results import RESULTS, command, write_results
    extra = ""
    if args.merge:
        old_rows, old_commands = earlier_rows(RESULTS / "bench_creases.md")
        done = {tuple(r[:3]) for r in rows}
        rows += [r for r in old_rows if tuple(r[:3]) not in done]
        order = {k: i for i, k in enumerate(CREASES)}
        rows.sort(key=lambda r: (order.get(r[0], 99), float(r[1]), r[2]))
        runs = [c for c in old_commands if c != command()]
        if runs:
            extra = "Rows of earlier runs kept (`--merge`): " + "; ".join(
                f"`{c}`" for c in runs)
    write_results("bench_creases", "Creased synthetic leaves at 1 %: default rule against the "
                  "seed's, against the true surface",
                  ["leaf", "noise %", "method", "default RMS %", "default max %",
                   "default points", "seed RMS %", "seed max %", "seed points",
                   "default RMS / noise", "seed RMS / noise", "no-creases RMS %",
                   "no-creases max %", "no-creases points"], rows,
                  notes="Deviations from the TRUE surface at the samples' (x, y), % of the "
                  "true z-range. Targets (issue 20): clean: default RMS within 10 % of the "
                  "seed's, default max <= 3 %; noisy: default RMS <= 0.7 x the noise.",
                  extra=extra)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
