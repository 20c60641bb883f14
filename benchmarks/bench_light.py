"""The README's 50,000-leaf canopy through a day of sun and sky, from a cold process.

Run from the repository root::

    python benchmarks/bench_light.py [--rays 1000000] [--sky-n 16] [--out DIR]

Steps (each a ``leafsurf`` command in a fresh process, wall clock and the child's peak
resident memory):

1. build the canopy (``leafsurf canopy lsystem_examples/soybean_shoot.py --plants 1000
   --rows 20 --spacing 0.2 --age 50``: 50,000 leaves of 52 shapes, 57 million world
   triangles) unless ``--out`` already holds it;
2. a clear day at Montpellier (``leafsurf light ... --site 43.6,3.9 --date 2026-07-01
   --tz Europe/Paris --engine instanced``: hourly sun + standard overcast sky), writing the
   per-leaf PAR back onto the USD;
3. the per-leaf error: one sun direction (noon, elevation 65 azimuth 180) cast twice with
   different ray jitter seeds; the error of one cast is the spread of the two
   (``|a - b| / sqrt 2``), reported against the rays that hit the leaf;
4. the baseline, in the same run: a 40-plant (2,000-leaf) canopy of the same model through
   the same day with world triangles (``--engine auto``, Embree when installed) and with
   ``--engine instanced``.

Writes the table to ``benchmarks/results/bench_light.md``.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
MODEL = "lsystem_examples/soybean_shoot.py"
DAY = ["--site", "43.6,3.9", "--date", "2026-07-01", "--tz", "Europe/Paris"]


def run(args: list[str]) -> tuple[float, float, str]:
    """Wall seconds and peak RSS (MB) of ``python -m leafsurf.cli ARGS`` in a new process."""
    code = ("import resource, subprocess, sys, time; t = time.perf_counter(); "
            "r = subprocess.run(sys.argv[1:]); "
            "print(time.perf_counter() - t, "
            "resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024, r.returncode)")
    out = subprocess.run([sys.executable, "-c", code, sys.executable, "-m", "leafsurf.cli",
                          *args], capture_output=True, text=True, cwd=ROOT,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    lines = out.stdout.strip().splitlines()
    wall, rss, rc = lines[-1].split()
    if int(rc) != 0:
        raise SystemExit(f"leafsurf {' '.join(args)} failed:\n{out.stderr}")
    return float(wall), float(rss), "\n".join(lines[:-1])


def column(path: Path, name: str) -> np.ndarray:
    with path.open() as fh:
        return np.array([float(r[name]) for r in csv.DictReader(fh)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rays", type=int, default=1_000_000, help="rays per direction")
    ap.add_argument("--sky-n", type=int, default=8)
    ap.add_argument("--out", default=None, help="folder for the canopies and CSVs it writes "
                    "(default: a new temporary folder)")
    a = ap.parse_args()
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="leafsurf-bench-light-"))
    out.mkdir(parents=True, exist_ok=True)
    big, small = out / "big.usdc", out / "small.usdc"
    rows = []
    if not big.exists():
        w, m, _ = run(["canopy", MODEL, "--plants", "1000", "--rows", "20", "--spacing", "0.2",
                       "--age", "50", "-o", str(big)])
        rows.append(("build the 50,000-leaf canopy", w, m))
    if not small.exists():
        run(["canopy", MODEL, "--plants", "40", "--rows", "2", "--spacing", "0.2", "--age",
             "50", "-o", str(small)])
    common = [*DAY, "--rays", str(a.rays), "--sky-n", str(a.sky_n)]
    runs = {}
    w, m, msg = run(["light", str(big), *common, "--engine", "instanced", "-o",
                     str(out / "day0.csv"), "--write-usd", str(out / "lit.usdc")])
    rows.append(("50,000 leaves, a day, --engine instanced, --write-usd", w, m))
    runs[0] = msg
    print(rows[-1], msg, flush=True)
    for seed in (0, 1):
        w, m, msg = run(["light", str(big), "--sun", "65,180", "--rays", str(a.rays),
                         "--engine", "instanced", "--jitter", "--seed", str(seed), "-o",
                         str(out / f"sun{seed}.csv")])
        rows.append((f"50,000 leaves, one sun direction (seed {seed})", w, m))
        print(rows[-1], msg, flush=True)
    base = {}
    for engine in ("auto", "instanced"):
        w, m, msg = run(["light", str(small), *common, "--engine", engine, "-o",
                         str(out / f"small_{engine}.csv")])
        base[engine] = (w, m, msg)
        rows.append((f"2,000 leaves, a day, --engine {engine}", w, m))
        print(rows[-1], msg, flush=True)
    a0, a1 = (column(out / f"sun{s}.csv", "absorbed_area_m2") for s in (0, 1))
    hits = column(out / "sun0.csv", "rays_hit")
    day_hits = column(out / "day0.csv", "rays_hit")
    lit = (a0 + a1) > 0
    rel = np.abs(a0 - a1)[lit] / (0.5 * (a0 + a1)[lit]) / np.sqrt(2)
    bins = [(1, 10), (10, 30), (30, 100), (100, 300), (300, 10 ** 9)]
    err_rows = []
    for lo, hi in bins:
        sel = (hits[lit] >= lo) & (hits[lit] < hi)
        if sel.any():
            err_rows.append((f"{lo}-{hi if hi < 10 ** 9 else ''}", int(sel.sum()),
                             float(np.median(rel[sel])), float(np.percentile(rel[sel], 90))))
    cmd = f"python benchmarks/bench_light.py --rays {a.rays} --sky-n {a.sky_n}"
    lines = [
        "# bench_light: the 50,000-leaf canopy through a day", "",
        f"Command: `{cmd}` (written by the script).", "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, load average at the end "
        f"{os.getloadavg()[0]:.1f} (shared machine).", "",
        f"Each step is a `leafsurf` command in a cold process; wall clock and peak resident "
        f"memory of that process. Day: {' '.join(DAY)}, clear sky (Ineichen), hourly sun "
        f"steps + a standard overcast sky of {a.sky_n} directions, {a.rays:,} rays per "
        "direction.", "",
        "| step | wall, s | peak memory, MB |", "|---|---:|---:|",
        *[f"| {name} | {w:.1f} | {m:.0f} |" for name, w, m in rows], "",
        f"Baseline in the same run (2,000 leaves): instanced / world-triangle engine wall "
        f"clock {base['instanced'][0] / base['auto'][0]:.2f}, peak memory "
        f"{base['instanced'][1] / base['auto'][1]:.2f}.", "",
        f"Leaves hit by at least one ray over the day: {int((day_hits > 0).sum()):,} of "
        f"{len(day_hits):,}; rays per leaf over the day (all directions): median "
        f"{np.median(day_hits):.0f}, 5-95 % {np.percentile(day_hits, 5):.0f}-"
        f"{np.percentile(day_hits, 95):.0f}.", "",
        f"Per-leaf error of one direction at {a.rays:,} rays (absorbed flux, two seeds), by "
        "the rays that hit the leaf:", "",
        "| rays hitting the leaf | leaves | median error | 90th percentile |",
        "|---|---:|---:|---:|",
        *[f"| {b} | {n:,} | {100 * m:.1f} % | {100 * p:.1f} % |" for b, n, m, p in err_rows],
        "", "Output of the first day run:", "", "```", runs[0], "```", ""]
    res = ROOT / "benchmarks" / "results"
    res.mkdir(parents=True, exist_ok=True)
    (res / "bench_light.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
