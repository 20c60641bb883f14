"""The LIN fit's linear programs through highspy (``leafsurf.fitting._highs.linprog``) and
through ``scipy.optimize.linprog``, on the same programs in the same run, and what each costs
to import.

Run:  python benchmarks/bench_highs.py [--scans NAME ...] [--repeat 5]

The programs are recorded from the default LIN fit at 1 % of each scan (in this process; the
minimax programs of the compact fit and the decimation, and the least-absolute-error dual),
then each interface solves all of one scan's programs, ``--repeat`` times alternately (the
least CPU time kept), and the answers are compared (status; the largest difference of a value
or price; how many are scipy's to the bit). The imports are timed in new processes that have
imported the command's other libraries first (numpy, scipy's sparse, spatial and linalg,
shapely, numba): ``import scipy.optimize`` against ``import highspy``, the median of
``--repeat``. Prints and records, never asserts.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

SCANS = ("soybean_ando_1", "soybean_ando_2", "soybean_ando_3", "soybean_ando_4",
         "sugarbeet_ando_1", "sugarbeet_ando_2", "sugarbeet_ando_3", "sugarbeet_ando_4")
METHOD = {None: "highs", "simplex": "highs-ds", "ipm": "highs-ipm"}

_IMPORT = """
import time
import numpy, scipy.sparse, scipy.spatial, scipy.linalg, shapely, numba
t = time.perf_counter()
import {module}
print(time.perf_counter() - t)
"""


def record(scan: str) -> list[tuple]:
    """The (args, kwargs) of every linear program of ``scan``'s default LIN fit at 1 %."""
    import leafsurf.fitting._highs as highs
    from leafsurf.data import sample_scan
    from leafsurf.fitting.fit import fit_leaf

    seen, solve = [], highs.linprog

    def rec(*args, **kwargs):
        seen.append((args, kwargs))
        return solve(*args, **kwargs)

    highs.linprog = rec
    try:
        fit_leaf(sample_scan(scan), method="lin", accuracy="1%")
    finally:
        highs.linprog = solve
    return seen


def by_scipy(args, kwargs):
    """One program by scipy's linprog, as leafsurf's (status, x, eq marginals)."""
    from scipy.optimize import linprog

    kw = dict(kwargs)
    solver, iters = kw.pop("solver", None), kw.pop("max_iterations", None)
    res = linprog(*args, **kw, method=METHOD[solver],
                  options={} if iters is None else {"maxiter": iters})
    if res.status != 0:
        return res.status, None, None
    return res.status, res.x, res.eqlin.marginals


def by_highspy(args, kwargs):
    from leafsurf.fitting._highs import linprog

    return tuple(linprog(*args, **kwargs))


def timed(solve, programs) -> tuple[float, list]:
    """(CPU seconds, answers) of solving all ``programs`` with ``solve``."""
    t = time.process_time()
    out = [solve(a, kw) for a, kw in programs]
    return time.process_time() - t, out


def compare(ref: list, got: list) -> tuple[bool, int, float]:
    """(same statuses, answers scipy's to the bit, largest difference of a value or price)."""
    same_status, exact, diff = True, 0, 0.0
    for (s1, x1, m1), (s2, x2, m2) in zip(ref, got):
        same_status &= s1 == s2
        if s1 != 0 or s2 != 0:
            exact += x1 is None and x2 is None
            continue
        d = max(float(np.abs(x1 - x2).max(initial=0)), float(np.abs(m1 - m2).max(initial=0)))
        exact += d == 0
        diff = max(diff, d)
    return same_status, exact, diff


def import_time(module: str, repeat: int) -> float:
    runs = [float(subprocess.run([sys.executable, "-c", _IMPORT.format(module=module)],
                                 capture_output=True, text=True, check=True).stdout)
            for _ in range(repeat)]
    return statistics.median(runs)


def _version(module) -> str:
    return ".".join(str(getattr(module, f"HIGHS_VERSION_{part}", "?"))
                    for part in ("MAJOR", "MINOR", "PATCH"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", nargs="+", default=list(SCANS))
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()

    import highspy
    import scipy
    from scipy.optimize._highspy import _core      # (only for its HiGHS version)

    rows, total = [], [0.0, 0.0]
    for scan in args.scans:
        programs = record(scan)
        _, ref = timed(by_scipy, programs)              # (untimed: everything loaded)
        _, got = timed(by_highspy, programs)
        t_sp = t_hs = np.inf
        for _ in range(args.repeat):             # (alternately: the same machine state)
            t_sp = min(t_sp, timed(by_scipy, programs)[0])
            t_hs = min(t_hs, timed(by_highspy, programs)[0])
        ok, exact, diff = compare(ref, got)
        total[0] += t_sp
        total[1] += t_hs
        row = [scan, len(programs), f"{t_sp:.3f}", f"{t_hs:.3f}", f"{t_sp / t_hs:.2f}x",
               "yes" if ok else "NO", f"{exact} / {len(programs)}", f"{diff:.1e}"]
        rows.append(row)
        print("  ".join(map(str, row)), flush=True)
    imp_sp = import_time("scipy.optimize", args.repeat)
    imp_hs = import_time("highspy", args.repeat)
    print(f"import scipy.optimize {imp_sp:.3f} s, highspy {imp_hs:.3f} s")
    if not args.no_write:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from _results import write_results

        path = write_results(
            "bench_highs", "Linear programs of the LIN fit: highspy against scipy's linprog",
            ["scan", "programs", "scipy linprog cpu s", "highspy cpu s", "speed-up",
             "same status", "scipy's to the bit", "max difference"], rows,
            notes=f"Each scan's LIN fit at 1 %: its programs recorded, then solved by each "
                  f"interface alternately, the least CPU time of {args.repeat}. scipy "
                  f"{scipy.__version__} bundles HiGHS {_version(_core)}; highspy is HiGHS "
                  f"{_version(highspy)}. All programs: {total[0]:.3f} s against "
                  f"{total[1]:.3f} s ({total[0] / total[1]:.2f}x).",
            extra=f"Import, after numpy, scipy's sparse, spatial and linalg, shapely and numba "
                  f"(median of {args.repeat} new processes): `import scipy.optimize` "
                  f"{imp_sp:.3f} s, `import highspy` {imp_hs:.3f} s.")
        print(f"-> {path}")


if __name__ == "__main__":
    main()
