"""The compact fit alone (``leafsurf.fitting.fit._compact``: the bisection over the greedy's
prefixes, the decimation, the band fit), in this tree and in a baseline tree, on the same
inputs, with the same result checked.

Run:  python benchmarks/bench_compact.py --baseline-tree DIR            (the eight shared scans)
      python benchmarks/bench_compact.py --baseline-tree DIR --leaves /tmp/leafsurf-bench-fit-scale/leaf100k.xyz
      python benchmarks/bench_compact.py --baseline-tree DIR --scans soybean_ando_1 --methods lin cub

DIR is a checkout of the baseline (``git worktree add``, or ``git archive REV`` unpacked).
Each case is fitted once by the baseline's ``leafsurf fit`` (default rule, 1 %) in a
subprocess that saves ``_compact``'s inputs (the greedy's reducer, the points, the denoised
target, the threshold); then each tree runs ``_compact`` on them in its own process, once
untimed (numba's kernels loaded) and ``--repeat`` times timed (the least CPU time kept), and
the results are compared: the same scan rows in the same order, the same triangles, the
largest difference of a vertex value. Whole commands are timed by ``bench_fit.py`` and
``bench_fit_scale.py``; on small leaves their time is mostly start-up and the denoiser, so a
change to the compact fit shows here. Prints and records, never asserts.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCANS = ("soybean_ando_1", "soybean_ando_2", "soybean_ando_3", "soybean_ando_4",
         "sugarbeet_ando_1", "sugarbeet_ando_2", "sugarbeet_ando_3", "sugarbeet_ando_4")

#: run by the baseline: ``leafsurf fit`` with _compact's arguments pickled (the last call's:
#: a fit that compares two frames compacts twice)
_CAPTURE = """
import pickle, sys
import leafsurf.fitting.fit as F
out, args = sys.argv[1], sys.argv[2:]
orig = F._compact
def capture(*a):
    with open(out, "wb") as fh:
        pickle.dump(a, fh, protocol=5)
    return orig(*a)
F._compact = capture
from leafsurf.cli import main
sys.argv = ["leafsurf", *args]
main()
"""

#: run by each tree: _compact on the saved inputs, the least CPU time of R runs, the result
_TIME = """
import pickle, sys, time
import numpy as np
import leafsurf.fitting.fit as F
src, dst, repeat = sys.argv[1], sys.argv[2], int(sys.argv[3])
with open(src, "rb") as fh:
    args = pickle.load(fh)
fit = F._compact(*args)
cpu = []
for _ in range(repeat):
    t = time.process_time()
    F._compact(*args)
    cpu.append(time.process_time() - t)
np.savez(dst, vertices=fit.vertices, triangles=fit.triangles,
         rows=np.asarray(fit.vertex_source_index), cpu=np.asarray(cpu),
         greedy=args[1].n_vertices, n=len(args[2]))
"""


def _run(tree: Path, code: str, *args: str) -> None:
    from _results import user_env

    env = user_env(tree)
    proc = subprocess.run([sys.executable, "-c", code, *args], cwd=str(tree), env=env,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{tree}: {' '.join(args)} failed: {proc.stderr[-2000:]}")


def compare(a, b) -> tuple[str, str]:
    """('yes' when both select the same rows in the same order with the same triangles, or
    what differs; the largest vertex difference)."""
    import numpy as np

    if a["rows"].tolist() != b["rows"].tolist():
        shared = len(set(a["rows"].tolist()) & set(b["rows"].tolist()))
        return f"no: {len(a['rows'])} / {len(b['rows'])} points, {shared} shared", ""
    same_tris = np.array_equal(a["triangles"], b["triangles"])
    dv = float(np.abs(a["vertices"] - b["vertices"]).max())
    return ("yes" if same_tris else "rows yes, triangles no"), f"{dv:.1e}"


def main(argv=None) -> int:
    import numpy as np

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline-tree", type=Path, required=True,
                    help="a checkout of the baseline (its numba cache warm or not)")
    ap.add_argument("--scans", nargs="*", default=list(SCANS))
    ap.add_argument("--methods", nargs="+", default=["lin"], choices=("lin", "cub"))
    ap.add_argument("--leaves", nargs="*", default=[], type=Path,
                    help="point files (xyz text) fitted with LIN as well")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    cases = [(f"sample:{s}", m) for s in a.scans for m in a.methods]
    cases += [(str(p), "lin") for p in a.leaves]
    rows = []
    with tempfile.TemporaryDirectory(prefix="leafsurf-bench-compact-") as tmp:
        for src, method in cases:
            name = Path(src.removeprefix("sample:")).stem
            inputs = Path(tmp) / f"{name}-{method}.pkl"
            _run(a.baseline_tree, _CAPTURE, str(inputs), "fit", src, "--method", method,
                 "--accuracy", "1%", "-o", str(Path(tmp) / "fit.json"))
            got = {}
            for tree_name, tree in (("base", a.baseline_tree), ("now", ROOT)):
                out = Path(tmp) / f"{name}-{method}-{tree_name}.npz"
                _run(tree, _TIME, str(inputs), str(out), str(a.repeat))
                got[tree_name] = np.load(out)
            base, now = got["base"], got["now"]
            same, dv = compare(base, now)
            cb, cn = float(base["cpu"].min()), float(now["cpu"].min())
            rows.append([name, method.upper(), f"{int(base['n']):,}", int(base["greedy"]),
                         f"{cb:.3f}", f"{cn:.3f}", f"{cb / cn:.2f}x",
                         f"{len(base['rows'])} / {len(now['rows'])}", same, dv])
            print(*rows[-1], sep="  ", flush=True)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _results import write_results

    geo = float(np.exp(np.mean([np.log(float(r[6][:-1])) for r in rows]))) if rows else 1.0
    write_results("bench_compact", "The compact fit alone, against a baseline tree",
                  ["case", "method", "points", "greedy points", "base CPU s", "now CPU s",
                   "speed-up (CPU)", "points kept (base / now)", "same fit", "max vertex change"],
                  rows,
                  notes=f"`_compact` on the inputs the baseline's `leafsurf fit CASE --accuracy 1%` "
                        f"gave it, in each tree's process: the least CPU time of {a.repeat} runs "
                        f"after an untimed one (numba's kernels loaded). Geometric mean speed-up "
                        f"{geo:.2f}x. Baseline: {a.baseline_tree}.")
    print(f"geometric mean speed-up {geo:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
