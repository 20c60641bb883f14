"""The whole ``leafsurf fit`` command, cold, against a baseline commit measured in the same run.

Run:  python benchmarks/bench_fit.py [--baseline REV] [--scans NAME ...] [--methods lin cub]
                                    [--baseline-tree DIR] [--no-midrib]

Each fit is a new process, ``python -m leafsurf fit sample:NAME --method M --json``, as a user
runs it (start-up, reading, cleaning, the fit and its statistics), once in this checkout and
once in a temporary ``git worktree`` of ``REV`` (default ``HEAD``: the uncommitted change
against the last commit). Both trees first fit one small scan so that numba's on-disk cache is
warm, as on any run but a fresh clone's first. Besides the eight scans, sugarbeet_ando_2 is fitted
in the midrib frame (``--frame midrib``: two centre lines, two fits; ``--no-midrib`` leaves it
out). Reported per scan and method: wall seconds and user CPU seconds (on a shared machine
the wall time grows with the load, the CPU time much less), peak memory (maximum resident set
size of the process), the number of points for both trees, the ratio of the wall times, and
whether the fits are the same: the same selected points (the scan indices of the vertices),
and the largest difference of a vertex coordinate. The table goes to
``benchmarks/results/bench_fit.md``.
"""

from __future__ import annotations

import argparse
import contextlib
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


def run_fit(tree: Path, scan: str, method: str, accuracy: str = "1%",
            options: tuple[str, ...] = ()) -> dict:
    """One cold ``leafsurf fit`` in ``tree``: wall and user CPU seconds, peak RSS (MiB),
    points, and the fit's vertices and their scan indices."""
    from _results import user_env

    env = user_env(tree)
    fd, out_path = tempfile.mkstemp(suffix=".json", prefix="leafsurf-bench-fit-")
    os.close(fd)
    cmd = [sys.executable, "-m", "leafsurf", "fit", f"sample:{scan}", "--method", method,
           "--accuracy", accuracy, *options, "--json", "-o", out_path]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=tree, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    try:
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)} failed in {tree} (exit {proc.returncode})")
        with open(out_path) as fh:
            fit = json.load(fh)
    finally:
        os.unlink(out_path)
    return {"seconds": seconds, "user": usage.ru_utime, "rss_mib": usage.ru_maxrss / 1024,
            "points": json.loads(out)["n_points"], "vertices": fit["vertices"],
            "selected": fit["vertex_source_index"]}


def same_fit(old: dict, new: dict) -> tuple[str, str]:
    """("yes"/"NO": the same selected scan points, in the same order; the largest difference
    of a vertex coordinate, scan units, or "-" when the counts differ)."""
    import numpy as np

    same = "yes" if old["selected"] == new["selected"] else "NO"
    a, b = np.asarray(old["vertices"]), np.asarray(new["vertices"])
    return same, (f"{np.abs(a - b).max():.1e}" if a.shape == b.shape else "-")


@contextlib.contextmanager
def baseline_tree(rev: str, tree: Path | None):
    """The baseline checkout: ``tree`` as given, or a temporary ``git worktree`` of ``rev``
    (removed after)."""
    if tree is not None:
        yield tree.resolve()
        return
    with tempfile.TemporaryDirectory(prefix="leafsurf-baseline-") as tmp:
        base = Path(tmp) / "tree"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(base), rev],
                       cwd=ROOT, check=True)
        try:
            yield base
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT,
                           check=False)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="HEAD", help="commit to compare with (default HEAD)")
    ap.add_argument("--scans", nargs="+", default=list(SCANS))
    ap.add_argument("--methods", nargs="+", default=["lin", "cub"], choices=("lin", "cub"))
    ap.add_argument("--baseline-tree", type=Path, default=None,
                    help="an existing checkout of the baseline to use instead of a temporary "
                         "worktree of --baseline (its numba cache then stays warm between runs)")
    ap.add_argument("--no-midrib", action="store_true",
                    help="leave out the midrib-frame fit of sugarbeet_ando_2")
    args = ap.parse_args(argv)
    cases = [(scan, method, ()) for scan in args.scans for method in args.methods]
    if not args.no_midrib:
        cases.append(("sugarbeet_ando_2", "lin", ("--frame", "midrib")))

    with baseline_tree(args.baseline, args.baseline_tree) as base:
        git = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=base,
                             capture_output=True, text=True)
        # a --baseline-tree that is an exported tree (git archive) is named by --baseline
        rev = git.stdout.strip() if git.returncode == 0 else args.baseline
        for tree in (ROOT, base):                         # numba's cache, as on a second run
            for method in args.methods:
                run_fit(tree, "soybean_ando_1", method, "5%")
        rows, ratios = [], []
        for scan, method, options in cases:
            new = run_fit(ROOT, scan, method, options=options)
            old = run_fit(base, scan, method, options=options)
            ratio = old["seconds"] / new["seconds"]
            ratios.append(ratio)
            same, dv = same_fit(old, new)
            rows.append([" ".join([scan, *options]), method.upper(),
                         f"{old['seconds']:.2f} ({old['user']:.2f})",
                         f"{new['seconds']:.2f} ({new['user']:.2f})", f"{ratio:.2f}x",
                         f"{old['rss_mib']:.0f} / {new['rss_mib']:.0f}",
                         f"{old['points']} / {new['points']}", same, dv])
            print(*rows[-1], sep="  ", flush=True)
    import numpy as np

    geo = float(np.exp(np.mean(np.log(ratios))))
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _results import write_results

    write_results("bench_fit", "The whole fit command, cold, against a baseline",
                  ["scan", "method", f"{rev} s (user s)", "now s (user s)", "speed-up (wall)",
                   "peak MiB (base / now)", "points (base / now)", "same points",
                   "max vertex change"], rows,
                  notes=f"Baseline: commit {rev}, measured in the same run. Geometric mean "
                        f"speed-up {geo:.2f}x. Each fit is a new process (`python -m leafsurf "
                        f"fit sample:NAME --method M --json`), numba's cache warm.")
    print(f"geometric mean speed-up {geo:.2f}x against {rev}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
