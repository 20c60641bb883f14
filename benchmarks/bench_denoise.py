"""The denoiser alone at scan scale: ``denoise()`` of synthetic leaves of 100,000 and 1,000,000
points (the leaves of bench_fit_scale.py before their tilt: ovate, cupped, noise 0.26 % of
the z-range, already in the height-field frame), in this tree and, for the sizes given by
``--baseline-sizes``, in another tree, each in its own process after a warm-up call (numba's
cache warm; its compile time not counted).

Run:  python benchmarks/bench_denoise.py
      python benchmarks/bench_denoise.py --baseline DIR --baseline-sizes 100000   (DIR: another
      source tree, e.g. `git archive 32dc502` unpacked)

Prints and records (``benchmarks/results/bench_denoise.md``) wall and CPU seconds (all
threads) and, against the baseline, the largest difference of the denoised heights over the
z-range and whether the ICI picks are the same. Never asserts.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _results import user_env, write_results

REPO = Path(__file__).resolve().parents[1]
NOISE = 0.02            # as bench_fit_scale.py: the blade's z-range is 7.5, 0.26 %

CHILD = r"""
import json, sys, time
import numpy as np
from leafsurf.fitting.denoise import denoise
from leafsurf.scans.synthetic import synthetic_leaf
n, noise, out = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
pts = synthetic_leaf("ovate", "cupped", n=n, noise=noise, seed=3).points
denoise(pts[:3000])
t0, c0 = time.perf_counter(), time.process_time()
s = denoise(pts)
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
np.savez(out, z=s.z_smooth, sel=s.scale_index)
print(json.dumps({"wall": wall, "cpu": cpu, "z_range": float(np.ptp(pts[:, 2]))}))
"""


def run(tree: Path, n: int, out: Path) -> dict:
    env = user_env(tree)
    load = os.getloadavg()[0]
    res = subprocess.run([sys.executable, "-c", CHILD, str(n), str(NOISE), str(out)],
                         env=env, cwd=str(tree), check=True, capture_output=True, text=True)
    return dict(json.loads(res.stdout.strip().splitlines()[-1]), load=load)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--baseline", type=Path, help="another source tree (its PYTHONPATH)")
    ap.add_argument("--baseline-sizes", type=int, nargs="*", default=[100_000])
    ap.add_argument("--out-dir", type=Path,
                    default=Path(tempfile.gettempdir()) / "leafsurf-bench-denoise")
    a = ap.parse_args(argv)
    import numpy as np

    a.out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for n in a.sizes:
        new = run(REPO, n, a.out_dir / f"new-{n}.npz")
        row = [f"{n:,}", "this", f"{new['wall']:.1f}", f"{new['cpu']:.1f}", f"{new['load']:.1f}"]
        if a.baseline is not None and n in a.baseline_sizes:
            base = run(a.baseline, n, a.out_dir / f"base-{n}.npz")
            zn, zb = (np.load(a.out_dir / f"{t}-{n}.npz") for t in ("new", "base"))
            fin = np.isfinite(zn["z"]) & np.isfinite(zb["z"])
            dz = float(np.max(np.abs(zn["z"][fin] - zb["z"][fin]))) / new["z_range"]
            same = np.array_equal(zn["sel"], zb["sel"]) and np.array_equal(fin, np.isfinite(
                zn["z"]) | np.isfinite(zb["z"]))
            rows.append(row + [f"{dz:.1e}", "yes" if same else "no"])
            rows.append([f"{n:,}", f"baseline ({a.baseline.name})", f"{base['wall']:.1f}",
                         f"{base['cpu']:.1f}", f"{base['load']:.1f}", "", ""])
        else:
            rows.append(row + ["", ""])
        print(" | ".join(rows[-1]), flush=True)
    write_results(
        "bench_denoise", "The denoiser at scan scale",
        ["points", "tree", "wall s", "CPU s", "load", "max z difference / z-range",
         "same picks and support"], rows,
        notes="`denoise(points)` (default options) of the synthetic ovate cupped leaves of "
              "bench_fit_scale.py in the height-field frame, each tree in its own process "
              "after a warm-up call; CPU seconds of all threads. 'load' is the 1-minute load "
              "average before the run: on a shared machine compare the CPU seconds.")


if __name__ == "__main__":
    main()
