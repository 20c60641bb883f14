"""The whole ``leafsurf fit`` command at scan scale (100,000 and 1,000,000 points), each run a
cold process, against a baseline tree (main at 32dc502) measured in the same run.

Run:  python benchmarks/bench_fit_scale.py              (about 15 minutes on 2 idle cores)
      python benchmarks/bench_fit_scale.py --quick      (100k only, both trees: ~3 minutes)
      python benchmarks/bench_fit_scale.py --no-baseline
      python benchmarks/bench_fit_scale.py --rule max  (one rule: bench_fit_scale_max.md)

Prints and records, never asserts. The targets (issue 21, item 3): 1M points to 1 % in < 30 s
with ``--rule max`` and < 60 s with the default rule; time(1M) / time(100k) <= 12; the same
selected points as the baseline (ties aside: the counts and the vertex rows are compared).

Each case runs ``python -m leafsurf fit LEAF --accuracy 1% [--rule max] -o OUT.json`` in a
fresh process with ``PYTHONPATH`` set to the tree under test, after one untimed warm-up fit
per tree (so numba's cache is warm and its compile time is not counted, but imports are).
Wall time, user CPU and peak RSS come from ``os.wait4`` on that process; the 1-minute load
average before each run is recorded with it, because on a shared machine the wall time grows
with the load while the user CPU hardly does.

The baseline tree is ``git archive 32dc502`` unpacked into ``--baseline-dir`` (made on first
use; its first fit compiles numba's kernels, about 80 s). The synthetic leaves (an ovate
cupped blade with Gaussian noise of 0.26 % of its z-range, tilted and moved in scan
coordinates) are written once to ``--data-dir``.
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

import numpy as np

from _results import user_env, write_results

REPO = Path(__file__).resolve().parents[1]
BASELINE = "32dc502"
NOISE = 0.02            # the blade's z-range is 7.5: 0.26 %


def make_leaf(n: int, path: Path) -> Path:
    """An n-point synthetic ovate cupped leaf with noise, in a tilted scan frame (xyz text)."""
    if path.exists():
        return path
    from leafsurf.scans.synthetic import synthetic_leaf

    p = synthetic_leaf("ovate", "cupped", n=n, noise=NOISE, seed=3).points
    a, b = 0.4, 0.25
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    rz = np.array([[np.cos(b), -np.sin(b), 0], [np.sin(b), np.cos(b), 0], [0, 0, 1]])
    p = p @ (rz @ rx).T + [10.0, -5.0, 3.0]
    tmp = path.with_suffix(".part")
    np.savetxt(tmp, p, fmt="%.6f")
    tmp.replace(path)
    return path


def baseline_tree(where: Path) -> Path:
    """The baseline commit's files, unpacked once into ``where``."""
    if (where / "leafsurf" / "__init__.py").exists():
        return where
    where.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(REPO), "archive", BASELINE],
                             check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(where)], input=archive, check=True)
    return where


def run_fit(tree: Path, leaf: Path, rule: str | None, out: Path) -> dict:
    """One cold ``leafsurf fit`` process: wall, user CPU, peak RSS, load before, the fit."""
    cmd = [sys.executable, "-m", "leafsurf", "fit", str(leaf), "--accuracy", "1%", "-o",
           str(out)] + (["--rule", rule] if rule else [])
    env = user_env(tree)
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=str(tree), env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): "
                           f"{err.decode(errors='replace')[-2000:]}")
    fit = json.loads(out.read_text())
    return {"wall": wall, "user": usage.ru_utime, "rss_mb": usage.ru_maxrss / 1024.0,
            "load": load, "n_points": fit["stats"]["n_points"],
            "rows": fit["vertex_source_index"], "max_error": fit["stats"]["max_error"]}


def same_points(a: dict, b: dict) -> str:
    """'same' when both fits select the same scan rows; else how many they share."""
    ra, rb = a["rows"], b["rows"]
    if ra == rb:
        return "same"
    shared = len(set(ra) & set(rb))
    return f"{len(ra)} vs {len(rb)} points, {shared} shared"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="100k points only")
    ap.add_argument("--rule", choices=("max", "default"), default=None,
                    help="one rule only (results then in bench_fit_scale_RULE.md)")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--baseline-1m-default", action="store_true",
                    help="also run the baseline's default rule at 1M points (long)")
    ap.add_argument("--baseline-dir", type=Path,
                    default=Path(tempfile.gettempdir()) / f"leafsurf-baseline-{BASELINE}")
    ap.add_argument("--tree", type=Path, default=REPO,
                    help="the tree under test (default: this checkout)")
    ap.add_argument("--data-dir", type=Path,
                    default=Path(tempfile.gettempdir()) / "leafsurf-bench-fit-scale")
    a = ap.parse_args()
    a.data_dir.mkdir(parents=True, exist_ok=True)
    sizes = (100_000,) if a.quick else (100_000, 1_000_000)
    leaves = {n: make_leaf(n, a.data_dir / f"leaf{n // 1000}k.xyz") for n in sizes}
    warm = make_leaf(5_000, a.data_dir / "leaf5k.xyz")
    trees = {"new": a.tree}
    if not a.no_baseline:
        trees["baseline"] = baseline_tree(a.baseline_dir)
    rules = {None: ("max", None), "max": ("max",), "default": (None,)}[a.rule]
    for name, tree in trees.items():            # warm numba's cache, untimed
        for rule in rules:
            run_fit(tree, warm, rule, a.data_dir / f"warm-{name}.json")
    cases = []
    for n in sizes:                   # the smaller leaf first, each rule on both trees
        for rule in rules:
            for name in trees:
                if (name == "baseline" and n >= 1_000_000 and rule is None
                        and not a.baseline_1m_default):
                    continue
                cases.append((n, rule, name))
    res: dict = {}
    for n, rule, name in cases:
        r = run_fit(trees[name], leaves[n], rule, a.data_dir / f"{name}-{n}-{rule}.json")
        res[n, rule, name] = r
        print(f"{name:8s} n={n:>9,d} rule={rule or 'default':8s} wall {r['wall']:6.1f} s, user "
              f"{r['user']:6.1f} s, peak {r['rss_mb']:5.0f} MB, load {r['load']:.1f}: "
              f"{r['n_points']} points", flush=True)
        record(res, sizes, trees, done=len(res) == len(cases), rules=rules,
               stem="bench_fit_scale" + ("" if a.rule is None else f"_{a.rule}"))


def record(res: dict, sizes, trees, *, done: bool, rules=("max", None),
           stem: str = "bench_fit_scale") -> None:
    """Write the table of the cases measured so far (after each one: a long run cut short
    still leaves its results)."""
    rows = []
    for (n, rule, name), r in res.items():
        base = res.get((n, rule, "baseline"))
        cmp = "" if name == "baseline" or base is None else same_points(r, base)
        target = ""
        if n >= 1_000_000 and name == "new":
            target = "< 30 s" if rule == "max" else "< 60 s"
        rows.append([f"{n:,}", rule or "default (denoised)", name, f"{r['wall']:.1f}",
                     f"{r['user']:.1f}", f"{r['rss_mb']:.0f}", f"{r['load']:.1f}",
                     r["n_points"], cmp, target])
    extra = [] if done else ["(run cut short: the cases not in the table were not measured)"]
    if len(sizes) == 2:
        for rule in rules:
            for tree in trees:
                big, small = res.get((sizes[1], rule, tree)), res.get((sizes[0], rule, tree))
                if big and small:
                    extra.append(f"- time(1M) / time(100k), {tree}, rule "
                                 f"{rule or 'default'}: wall {big['wall'] / small['wall']:.1f}, "
                                 f"user CPU {big['user'] / small['user']:.1f} (target <= 12)")
    if done:
        for line in extra:
            print(line)
    write_results(
        stem, "The whole fit command at scan scale" + ("" if stem == "bench_fit_scale" else
                                                        f" ({stem.rsplit('_', 1)[1]} rule)"),
        ["points", "rule", "tree", "wall s", "user CPU s", "peak MB", "load", "points kept",
         "same points as baseline", "target"], rows,
        notes=f"`leafsurf fit LEAF --accuracy 1%` on synthetic ovate cupped leaves with noise "
              f"(0.26 % of the z-range), each run a cold process (numba's cache warm); "
              f"'baseline' is main at {BASELINE}, measured in the same run. 'load' is the "
              f"1-minute load average before the run: the machine is shared, so compare the "
              f"user CPU where the load differs.",
        extra="\n".join(extra))

if __name__ == "__main__":
    main()
