"""The whole ``leafsurf fit`` command, cold, against a baseline commit measured in the same run.

Run:  python benchmarks/bench_fit.py [--baseline REV] [--scans NAME ...] [--methods lin cub]

Each fit is a new process, ``python -m leafsurf fit sample:NAME --method M --json``, as a user
runs it (start-up, reading, cleaning, the fit and its statistics), once in this checkout and
once in a temporary ``git worktree`` of ``REV`` (default ``HEAD``: the uncommitted change
against the last commit). Both trees first fit one small scan so that numba's on-disk cache is
warm, as on any run but a fresh clone's first. Reported per scan and method: seconds, peak
memory (maximum resident set size of the process) and the number of points, for both trees,
and the ratio of the times; the points must be the same (the speed changes keep the results).
The table goes to ``benchmarks/results/bench_fit.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCANS = ("soybean_ando_1", "soybean_ando_2", "soybean_ando_3", "soybean_ando_4",
         "sugarbeet_ando_1", "sugarbeet_ando_2", "sugarbeet_ando_3", "sugarbeet_ando_4")


def run_fit(tree: Path, scan: str, method: str, accuracy: str = "1%") -> dict:
    """One cold ``leafsurf fit`` in ``tree``: seconds, peak RSS (MiB), points."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, "-m", "leafsurf", "fit", f"sample:{scan}", "--method", method,
           "--accuracy", accuracy, "--json"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=tree, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed in {tree} (exit {proc.returncode})")
    return {"seconds": seconds, "rss_mib": usage.ru_maxrss / 1024,
            "points": json.loads(out)["n_points"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="HEAD", help="commit to compare with (default HEAD)")
    ap.add_argument("--scans", nargs="+", default=list(SCANS))
    ap.add_argument("--methods", nargs="+", default=["lin", "cub"], choices=("lin", "cub"))
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="leafsurf-baseline-") as tmp:
        base = Path(tmp) / "tree"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(base), args.baseline],
                       cwd=ROOT, check=True)
        try:
            rev = subprocess.run(["git", "rev-parse", "--short", args.baseline], cwd=ROOT,
                                 capture_output=True, text=True, check=True).stdout.strip()
            for tree in (ROOT, base):                     # numba's cache, as on a second run
                run_fit(tree, "soybean_ando_1", "lin", "5%")
            rows, ratios = [], []
            for scan in args.scans:
                for method in args.methods:
                    new = run_fit(ROOT, scan, method)
                    old = run_fit(base, scan, method)
                    ratio = old["seconds"] / new["seconds"]
                    ratios.append(ratio)
                    same = "yes" if new["points"] == old["points"] else "NO"
                    rows.append([scan, method.upper(), f"{old['seconds']:.2f}",
                                 f"{new['seconds']:.2f}", f"{ratio:.2f}x",
                                 f"{old['rss_mib']:.0f} / {new['rss_mib']:.0f}",
                                 f"{old['points']} / {new['points']}", same])
                    print(*rows[-1], sep="  ", flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT,
                           check=False)
    import numpy as np

    geo = float(np.exp(np.mean(np.log(ratios))))
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _results import write_results

    write_results("bench_fit", "The whole fit command, cold, against a baseline",
                  ["scan", "method", f"{rev} s", "now s", "speed-up", "peak MiB (base / now)",
                   "points (base / now)", "same points"], rows,
                  notes=f"Baseline: commit {rev}, measured in the same run. Geometric mean "
                        f"speed-up {geo:.2f}x. Each fit is a new process (`python -m leafsurf "
                        f"fit sample:NAME --method M --json`), numba's cache warm.")
    print(f"geometric mean speed-up {geo:.2f}x against {rev}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
