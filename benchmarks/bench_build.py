"""Build a species library from whole labelled plants with ``leafsurf library build`` on 1 and 2
Dask workers (a ``LocalCluster`` of worker processes), each the whole command from a cold
process, in the same run, ``--repeat`` times interleaved (the table gives each count's median
run, and every run beside what a second core gave at that moment: two CPU-bound Python loops
together against one alone); write the table to ``benchmarks/results/bench_build.md``.

Run from the repository root (``../shared`` beside the checkout)::

    python benchmarks/bench_build.py [--workers 1,2] [--tomato-step 4] [--maize-step 32]
                                     [--ando-plants 1] [--repeat 2] [--out DIR]

The plants (subsampled so that the whole run takes minutes, with leaves of the 1k-7k points
of the single-leaf scans):

* the real labelled tomato seedling (``../shared/plant-scans``, 24,795 points), every
  ``--tomato-step``-th point (default 4: cotyledons of 10,964 and 8,552 points become 2,741
  and 2,138; the apex bud, 101, is below ``--min-points 500``, so skipped);
* the real labelled maize seedling, every ``--maize-step``-th point (default 32: its
  leaves of 86,082, 109,027 and 32,005 points become 2,690, 3,407 and 1,000);
* ``--ando-plants`` plants (1 to 8) assembled from the eight Ando scans of
  ``../shared/leaf-scans`` (soybean and sugar beet, 2.3k-7.3k points, all points), four
  leaves each, placed one above the other beside a synthetic stem (label 0), so they run
  anywhere the shared scans are; plants 3 and 4 are plants 1 and 2 with every leaf turned
  180 degrees about the vertical, plants 5-6 and 7-8 turned 90 and 270 degrees (other
  points, the same fitting work).

Every worker runs numba on one thread (``NUMBA_NUM_THREADS=1``), so that N workers use N
cores and the speed-up over 1 worker is what the added cores give: left to leafsurf's default
(cores / workers threads), a single worker's parallel kernels would use both cores of a
2-core machine.

Figures, from each run's ``build.json`` (fit seconds and peak RSS as measured on the workers):
leaves per minute of the whole command, speed-up over 1 worker, peak memory per worker,
and the overhead per leaf: (wall time of the build x workers - the sum of the fit times) /
leaves, as a % of the mean fit time, split by the workers' task times (``build.json``'s
``started``/``ended``) into the part between a worker's leaves and around each fit inside its
task (the scheduler's overhead per leaf: sending the leaf, returning and storing the
template), and the part before each worker's first leaf and after its last (the first plant
being read, and the idle tail when fewer leaves than workers remain; it does not grow with
the number of leaves).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
ANDO = ["soybean_ando_1", "soybean_ando_2", "soybean_ando_3", "soybean_ando_4",
        "sugarbeet_ando_1", "sugarbeet_ando_2", "sugarbeet_ando_3", "sugarbeet_ando_4"]


def read_xyz(path: Path) -> np.ndarray:
    return np.loadtxt(path, comments="#", ndmin=2)


#: exact rotations about the vertical by 0, 180, 90 and 270 degrees (x, y rows)
_QUARTER_TURNS = (np.array([[1, 0], [0, 1]]), np.array([[-1, 0], [0, -1]]),
                  np.array([[0, -1], [1, 0]]), np.array([[0, 1], [-1, 0]]))


def assembled_plant(scans: list[str], turn: int = 0) -> np.ndarray:
    """``x y z label`` rows: a synthetic stem (label 0) and the scans as leaves 1..n beside it,
    bottom to top; ``turn`` 0-3: each leaf and its place beside the stem turned about the
    vertical by 0, 180, 90 or 270 degrees (other points, the same fitting work)."""
    rng = np.random.default_rng(0)
    rot = _QUARTER_TURNS[turn]
    parts, top = [], 0.0
    for k, name in enumerate(scans, 1):
        pts = read_xyz(SHARED / "leaf-scans" / f"{name}.xyz")[:, :3]
        pts = pts - pts.mean(axis=0)
        ext = np.ptp(pts, axis=0)
        top += ext[2] + 10
        xy = (pts[:, :2] + [3 + ext[0] / 2 + 0.5, 0]) @ rot.T
        parts.append(np.column_stack([xy, pts[:, 2] + top, np.full(len(pts), k)]))
        top += ext[2] + 10
    a = rng.uniform(0, 2 * np.pi, 500)
    stem = np.column_stack([2 * np.cos(a), 2 * np.sin(a), rng.uniform(0, top + 10, 500),
                            np.zeros(500)])
    return np.vstack([stem] + parts)


def make_inputs(d: Path, tomato_step: int, maize_step: int, ando_plants: int) -> list[str]:
    plants = SHARED / "plant-scans"
    tomato = d / "tomato_0305.txt"
    np.savetxt(tomato, read_xyz(plants / "tomato_4dplantreg_0305_labelled.txt")[::tomato_step],
               header="x y z label", fmt="%.6f %.6f %.6f %d")
    maize = d / "maize_0313.txt"
    np.savetxt(maize, read_xyz(plants / "maize_4dplantreg_0313_labelled.txt")[::maize_step],
               header="x y z label", fmt="%.6f %.6f %.6f %d")
    out = [str(tomato), str(maize)]
    for i in range(ando_plants):
        p = d / f"ando_plant{i + 1}.txt"
        np.savetxt(p, assembled_plant(ANDO[i % 2::2], turn=i // 2), header="x y z label",
                   fmt="%.6f %.6f %.6f %d")
        out.append(str(p))
    return out


def run(inputs: list[str], workers: int, lib: Path) -> dict:
    cmd = [sys.executable, "-m", "leafsurf", "library", "build", *inputs, "--species", "bench",
           "--library", str(lib), "--workers", str(workers), "--stem-label", "0",
           "--min-points", "500"]
    # every worker's numba kernels on one thread, so that N workers use N cores and the
    # speed-up over 1 worker is what the added cores give (leafsurf's own default, cores /
    # workers threads, would let a single worker's parallel kernels use both cores)
    from _results import user_env

    env = user_env(ROOT, NUMBA_NUM_THREADS="1")
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if r.returncode not in (0, 3):
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr[-3000:]}")
    m = json.loads((lib / "build.json").read_text())
    leaves = [e for e in m["leaves"] if e["status"] in ("done", "failed")]
    fits = [e["seconds"] for e in leaves if e.get("seconds") is not None]
    cpus = [e["cpu_seconds"] for e in leaves if e.get("cpu_seconds") is not None]
    peaks = {}
    for e in leaves:
        if e.get("pid") is not None:
            peaks[e["pid"]] = max(peaks.get(e["pid"], 0), e["maxrss_kb"])
    n = len(leaves)
    overhead = (m["seconds"] * workers - sum(fits)) / n
    between, ends = timeline(leaves, m["started"], m["started"] + m["seconds"], workers)
    return {"workers": workers, "wall": wall, "build": m["seconds"], "leaves": n,
            "failed": sum(e["status"] == "failed" for e in leaves),
            "fit_mean": float(np.mean(fits)), "fit_sum": float(np.sum(fits)),
            "cpu_mean": float(np.mean(cpus)), "load": os.getloadavg()[0],
            "per_min": 60 * n / wall, "peak_mb": max(peaks.values()) / 1024,
            "overhead_s": overhead, "overhead_pct": 100 * overhead / float(np.mean(fits)),
            "between_s": between / n, "between_pct": 100 * between / n / float(np.mean(fits)),
            "ends_s": ends / n,
            "points": [e["n_points"] for e in leaves], "stdout": r.stdout.strip()}


def timeline(leaves: list[dict], t0: float, t1: float, workers: int) -> tuple[float, float]:
    """The workers' time not spent fitting, in seconds summed over the workers, split into
    (between a worker's leaves and inside a task around its fit: the scheduler's and the
    task's own overhead, per leaf), and (before a worker's first leaf and after its last:
    start-up while the first plant is read, and the idle tail when fewer leaves than workers
    remain). ``t0``, ``t1``: the build's start and end (epoch seconds)."""
    by_pid: dict = {}
    for e in leaves:
        if e.get("started") is not None:
            by_pid.setdefault(e["pid"], []).append(e)
    between = ends = 0.0
    for tasks in by_pid.values():
        tasks.sort(key=lambda e: e["started"])
        ends += (tasks[0]["started"] - t0) + (t1 - tasks[-1]["ended"])
        between += sum(b["started"] - a["ended"] for a, b in itertools.pairwise(tasks))
        between += sum(e["ended"] - e["started"] - e["seconds"] for e in tasks)
    ends += (workers - len(by_pid)) * (t1 - t0)        # a worker given no leaf at all
    return between, ends


#: a CPU-bound loop of pure Python (no memory traffic to speak of), ~2 s on this machine
_SPIN = "s = 0\nfor i in range(40_000_000):\n    s += i * i\n"


def core_scaling() -> tuple[float, float]:
    """What a second core gives at this moment, for comparison with the build's speed-up:
    (seconds of one CPU-bound process alone, speed-up of two run together = 2 x alone /
    the two's makespan). 2.0 on two idle cores; less where the cores are shared."""
    def spin(n: int) -> float:
        t0 = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", _SPIN]) for _ in range(n)]
        for p in procs:
            p.wait()
        return time.perf_counter() - t0

    alone = spin(1)
    return alone, 2 * alone / spin(2)


def machine() -> str:
    mem = "?"
    try:
        with open("/proc/meminfo") as fh:
            kb = int(fh.readline().split()[1])
        mem = f"{kb / 2**20:.1f} GiB"
    except OSError:
        pass
    load = os.getloadavg()
    return (f"{os.cpu_count()} cores, {mem} memory, Python {platform.python_version()}, "
            f"{platform.system()}; load average at the start {load[0]:.1f} (1 min), "
            f"{load[2]:.1f} (15 min)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--tomato-step", type=int, default=4)
    ap.add_argument("--maize-step", type=int, default=32)
    ap.add_argument("--ando-plants", type=int, default=1, choices=range(1, 9))
    ap.add_argument("--repeat", type=int, default=2,
                    help="runs of each worker count, interleaved (the table gives the median)")
    ap.add_argument("--out", default=None, help="scratch directory (default: a temporary one)")
    ap.add_argument("--results", default=str(ROOT / "benchmarks" / "results" / "bench_build.md"))
    args = ap.parse_args()
    workers = [int(w) for w in args.workers.split(",")]
    d = Path(args.out or tempfile.mkdtemp(prefix="bench_build_"))
    d.mkdir(parents=True, exist_ok=True)
    where = machine()
    inputs = make_inputs(d, args.tomato_step, args.maize_step, args.ando_plants)
    if not 1 <= args.repeat <= 10:
        raise SystemExit("--repeat: 1 to 10")
    runs: dict[int, list[dict]] = {w: [] for w in workers}
    scaling = []
    for k in range(args.repeat):
        # the worker counts interleaved, and what a second core gives measured beside them,
        # so that a change in the machine's load shows in all of them
        scaling.append(core_scaling())
        for w in workers:
            res = run(inputs, w, d / f"lib_w{w}_{k}")
            runs[w].append(res)
            print(f"{w} worker(s), run {k + 1}: {res['leaves']} leaves in {res['wall']:.1f} s, "
                  f"{res['per_min']:.1f} leaves/min, fit {res['fit_mean']:.1f} s/leaf, "
                  f"overhead {res['overhead_pct']:.1f} % (between leaves "
                  f"{res['between_pct']:.1f} %), peak {res['peak_mb']:.0f} MB/worker",
                  flush=True)
    # each worker count's median run (by the whole command's time)
    rows = [sorted(runs[w], key=lambda r: r["wall"])[(len(runs[w]) - 1) // 2] for w in workers]
    base = rows[0]
    cmd = "python benchmarks/bench_build.py " + " ".join(sys.argv[1:])
    lines = [
        "# bench_build: a species library from whole labelled plants on Dask", "",
        f"Command: `{cmd.strip()}` (each row: `leafsurf library build ... --workers N "
        "--stem-label 0 --min-points 500`, default fit options: CUB, 1 %, denoised; a cold "
        "process and a new LocalCluster each; numba on one thread per worker, "
        "`NUMBA_NUM_THREADS=1`, so that N workers use N cores). Each row is the median of "
        f"{args.repeat} run(s) of that worker count (by the whole command's time).", "",
        f"Machine: {where}.", "",
        f"Plants: the real tomato seedling every {args.tomato_step}th point (2 cotyledons), "
        f"the real maize seedling every {args.maize_step}th point (3 leaves), "
        f"{args.ando_plants} plant(s) of 4 Ando leaves on a synthetic stem: {base['leaves']} leaves of {min(base['points'])}-{max(base['points'])} "
        f"points.", "",
        "| workers | leaves | failed | whole command (s) | leaves / min | speed-up | mean fit "
        "(s/leaf, wall) | mean fit (CPU s/leaf) | peak RSS per worker (MB) | overhead per leaf "
        "(s) | overhead (% of fit) | of it between leaves (s) | between leaves (% of fit) "
        "| of it at start and end (s) | load after |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['workers']} | {r['leaves']} | {r['failed']} | {r['wall']:.1f} | "
                     f"{r['per_min']:.2f} | {base['wall'] / r['wall']:.2f} | "
                     f"{r['fit_mean']:.2f} | {r['cpu_mean']:.2f} | {r['peak_mb']:.0f} | "
                     f"{r['overhead_s']:.2f} | {r['overhead_pct']:.1f} | "
                     f"{r['between_s']:.2f} | {r['between_pct']:.1f} | {r['ends_s']:.2f} | "
                     f"{r['load']:.1f} |")
    lines += ["", f"Every run ({args.repeat} of each, interleaved), whole command in s, and "
              "what a second core gave just before each round (two CPU-bound Python loops "
              "together against one alone: 2.00 on two idle cores):", "",
              "| round | " + " | ".join(f"{w} worker(s)" for w in workers)
              + " | speed-up | build phase: " + " | ".join(f"{w} worker(s)" for w in workers)
              + " | its speed-up | second core |", "|---" * (2 * len(workers) + 4) + "|"]
    paired, phase = [], []
    for k in range(args.repeat):
        walls = [runs[w][k]["wall"] for w in workers]
        builds = [runs[w][k]["build"] for w in workers]
        paired.append(walls[0] / walls[-1])
        phase.append(builds[0] / builds[-1])
        lines.append(f"| {k + 1} | " + " | ".join(f"{x:.1f}" for x in walls)
                     + f" | {paired[-1]:.2f} | " + " | ".join(f"{x:.1f}" for x in builds)
                     + f" | {phase[-1]:.2f} | {scaling[k][1]:.2f} |")
    # a round's runs follow each other, so under nearly the same load: their ratio is the
    # paired estimate of the speed-up, less sensitive to the load drifting between rounds
    # than the ratio of the medians in the first table. The build phase (the manifest's
    # time: from the cluster being up to the last leaf stored) leaves out the start-up that
    # every run pays once (imports, the cluster), which a build of thousands of leaves
    # amortizes
    lines += ["", f"Speed-up on {workers[-1]} workers, the whole command: the median of the "
              f"rounds' {float(np.median(paired)):.2f} (rounds {min(paired):.2f}-"
              f"{max(paired):.2f}; of the first table's medians "
              f"{base['wall'] / rows[-1]['wall']:.2f}). The build phase alone (the manifest's "
              f"time, from the cluster being up to the last leaf stored): {float(np.median(phase)):.2f} (rounds "
              f"{min(phase):.2f}-{max(phase):.2f})."]
    # on paper, N workers on N idle cores: the fit's CPU time (1-worker row) + the overhead
    # per leaf (widest row) per leaf, divided by N, after the widest row's start-up
    r = rows[-1]
    over = max(r["between_s"], 0.0)
    per_leaf = base["cpu_mean"] + over
    # start-up: the cluster's, and each worker's wait for the first plant and for the last leaf
    start = r["wall"] - r["build"] + r["ends_s"] * r["leaves"] / r["workers"]
    lines += ["", "On paper, for N workers on N otherwise idle cores: time = start-up + leaves x "
              f"(fit CPU time + overhead between leaves) / N = {start:.0f} s + leaves x "
              f"({base['cpu_mean']:.1f} + {over:.2f}) s / N (the CPU time of the 1-worker "
              f"row's fits; the overhead between leaves, and the start-up with the time at "
              f"start and end, of the {r['workers']}-worker row). "
              "On a busy machine a fit also waits for a core: its wall time over its CPU time "
              "above says how much.", "",
              "Speed-up and overhead are wall-clock figures: where the load average exceeds "
              "the cores (the table's load), they measure how the cores were shared with other "
              "work at the time as much as the build.", "",
              "| leaves | 1 worker | 8 workers | 32 workers | 128 workers |", "|---|---|---|---|---|"]
    for n, label in ((3000, "3,000 (300 plants x 10)"), (100_000, "100,000")):
        cells = []
        for w in (1, 8, 32, 128):
            t = start + n * per_leaf / w
            cells.append(f"{t / 3600:.1f} h" if t >= 3600 else f"{t / 60:.0f} min")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    Path(args.results).parent.mkdir(parents=True, exist_ok=True)
    Path(args.results).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
