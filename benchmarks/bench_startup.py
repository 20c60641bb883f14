"""Start-up of ``leafsurf fit`` on the shared scans: the whole command from a cold process,
and how much of it comes before and around the fitting; write the table to
``benchmarks/results/bench_startup.md``.

Run from the repository root::

    python benchmarks/bench_startup.py [--methods lin,cub] [--repeat 3] [--checkout DIR]
                                       [--scans soybean_ando_1,...] [--no-write]
                                       [--idle SECONDS [--idle-wait SECONDS]]

Each run is ``python -m leafsurf fit sample:NAME --method M --accuracy 1% -o FILE`` (the
default rule) in a new process with numba's cache warm (a first, untimed run of each scan fills
it), started through a small probe that changes nothing in the command and records:

* ``wall`` and ``cpu`` (user + system, from the child's resource usage) of the process, and
  the main thread's CPU time (what remains on the critical path when numba's worker threads
  have a core of their own);
* ``to fit_leaf``: from the process's start to the call of :func:`leafsurf.fitting.fit.fit_leaf`
  (the interpreter, the imports, the parsing of the options);
* ``kernel loads``: the main thread's time in numba's ``Dispatcher.compile`` (loading cached
  kernels at their first call), and how many;
* ``start-up``: the sum of the two, the share of the wall time that is not fitting;
* ``libraries alone``: a process without leafsurf that imports the libraries the command
  imports (numpy, scipy's sparse, spatial and linalg, shapely, numba; highspy for LIN)
  and calls one trivial kernel from numba's on-disk cache, which sets up numba's target: the
  least that any command built on these libraries takes, the baseline of the start-up;
* ``warm fit``: the same fit run again in the process that has just run it (nothing left
  to import or load: the fitting alone).

* ``speed``: seconds of a fixed pure-Python loop around each round, the machine's speed
  then (``--idle S`` waits for at most S before each round: the machine idle).

The median of ``--repeat`` runs is shown. ``--checkout DIR`` measures another checkout (its
``leafsurf`` first on ``PYTHONPATH``), e.g. main's, for a before/after on the same machine;
the 1-minute load average is printed with each row, since the machine may be shared.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCANS = ("soybean_ando_1", "soybean_ando_2", "soybean_ando_3", "soybean_ando_4",
         "sugarbeet_ando_1", "sugarbeet_ando_2", "sugarbeet_ando_3", "sugarbeet_ando_4")

#: run in the child: time the first call of fit_leaf and the main thread's kernel loading
#: (patched in as the modules finish importing, so nothing is imported earlier than the
#: command imports it), then the command itself
PROBE = r"""
import sys, time, json, threading, importlib.util
T = {"t_fit_leaf": None, "loading": 0.0, "loads": 0}
_depth = threading.local()

def _patch_dispatcher(mod):
    orig = mod.Dispatcher.compile
    def compile(self, sig):
        if threading.current_thread() is not threading.main_thread():
            return orig(self, sig)
        d = getattr(_depth, "d", 0)
        _depth.d = d + 1
        t = time.perf_counter()
        try:
            return orig(self, sig)
        finally:
            _depth.d = d
            if d == 0:
                T["loading"] += time.perf_counter() - t
                T["loads"] += 1
    mod.Dispatcher.compile = compile

def _patch_fit(mod):
    orig = mod.fit_leaf
    def fit_leaf(*a, **k):
        if T["t_fit_leaf"] is None:
            T["t_fit_leaf"] = time.time()
        return orig(*a, **k)
    mod.fit_leaf = fit_leaf

WATCH = {"numba.core.dispatcher": _patch_dispatcher, "leafsurf.fitting.fit": _patch_fit}

class _Hook:
    def find_spec(self, name, path=None, target=None):
        if name not in WATCH:
            return None
        sys.meta_path.remove(self)
        try:
            spec = importlib.util.find_spec(name)
        finally:
            sys.meta_path.insert(0, self)
        run = spec.loader.exec_module
        def exec_module(module, _run=run, _then=WATCH[name]):
            _run(module)
            _then(module)
        spec.loader.exec_module = exec_module
        return spec

sys.meta_path.insert(0, _Hook())
out = sys.argv[1]

def _write():
    T["main_cpu"] = time.thread_time()
    with open(out, "w") as fh:
        json.dump(T, fh)

import atexit
atexit.register(_write)               # (the command ends the process itself, after these)
sys.argv = ["leafsurf", *sys.argv[2:]]
import leafsurf.cli as _cli
sys.exit(getattr(_cli, "run", _cli.main)())   # (the program's entry; main in older trees)
"""


#: run in the child for the "libraries alone" baseline: argv[1] is a directory holding
#: ``_floor_kernel.py``, argv[2] the method (LIN also imports highspy, HiGHS's interface)
FLOOR_PROBE = r"""
import sys
import numpy, scipy.sparse, scipy.spatial, scipy.linalg, shapely, numba
if sys.argv[2] == "lin":
    import highspy
sys.path.insert(0, sys.argv[1])
import _floor_kernel
_floor_kernel.total(numpy.ones(3))
import os
os._exit(0)             # (no interpreter teardown: leafsurf's command ends the same way)
"""

FLOOR_KERNEL = """import numba


@numba.njit(cache=True)
def total(a):
    s = 0.0
    for x in a:
        s += x
    return s
"""

#: run in the child for the "warm fit": the command twice in one process, the second timed
WARM_PROBE = r"""
import contextlib, io, json, sys, time
import leafsurf.cli as cli
argv = sys.argv[2:]
with contextlib.redirect_stdout(io.StringIO()):
    cli.main(argv)
t = time.perf_counter()
with contextlib.redirect_stdout(io.StringIO()):
    cli.main(argv)
with open(sys.argv[1], "w") as fh:
    json.dump({"warm": time.perf_counter() - t}, fh)
"""


def _timed(cmd: list[str], env: dict, cwd: Path) -> tuple[float, float]:
    """Wall and CPU (user + system) seconds of a child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, cwd=cwd)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def floor_run(method: str, tmp: Path) -> float:
    """Wall seconds of the "libraries alone" baseline (:data:`FLOOR_PROBE`) in a new
    process, numba's cache of its kernel warm."""
    from _results import user_env

    kernel_dir = tmp / "floor"
    cmd = [sys.executable, "-c", FLOOR_PROBE, str(kernel_dir), method]
    if not (kernel_dir / "_floor_kernel.py").exists():
        kernel_dir.mkdir(exist_ok=True)
        (kernel_dir / "_floor_kernel.py").write_text(FLOOR_KERNEL)
        _timed(cmd, user_env(), tmp)                  # (fills numba's cache of the kernel)
    return _timed(cmd, user_env(), tmp)[0]


def warm_run(scan: str, method: str, checkout: Path, tmp: Path) -> float:
    """Seconds of the fit run a second time in one process (:data:`WARM_PROBE`)."""
    from _results import user_env

    out = tmp / "warm.json"
    _timed([sys.executable, "-c", WARM_PROBE, str(out), "fit", f"sample:{scan}", "--method",
            method, "--accuracy", "1%", "-o", str(tmp / f"{scan}-{method}-warm.json")],
           user_env(checkout), tmp)
    return json.loads(out.read_text())["warm"]


def run_once(scan: str, method: str, checkout: Path, tmp: Path, keep: Path | None = None
             ) -> dict:
    """One cold ``leafsurf fit`` of ``sample:scan``: wall, cpu, time to fit_leaf, kernel
    loading in the main thread, the main thread's CPU (seconds). ``keep``: a directory to
    write the fit file to (``{scan}-{method}.json``)."""
    from _results import user_env

    env = user_env(checkout)
    probe_out = tmp / "probe.json"
    cmd = [sys.executable, "-c", PROBE, str(probe_out), "fit", f"sample:{scan}",
           "--method", method, "--accuracy", "1%",
           "-o", str((keep or tmp) / f"{scan}-{method}.json")]
    t0 = time.time()                  # (the epoch: the probe stamps fit_leaf's call so)
    wall, cpu = _timed(cmd, env, tmp)
    probe = json.loads(probe_out.read_text())
    to_fit = probe["t_fit_leaf"] - t0
    return {"wall": wall, "cpu": cpu, "to_fit_leaf": to_fit, "loading": probe["loading"],
            "loads": probe["loads"], "startup": to_fit + probe["loading"],
            "main_cpu": probe["main_cpu"], "load_avg": os.getloadavg()[0]}


def speed() -> float:
    """Seconds of a fixed pure-Python loop (``sum(range(3 * 10**7))``) in this process: how
    fast the machine runs now. This project's shared machine took 0.42-0.55 s when idle and
    up to twice that when its host was busy, changing within minutes."""
    t0 = time.perf_counter()
    sum(range(3 * 10**7))
    return time.perf_counter() - t0


def wait_for_speed(limit: float | None, timeout: float) -> float:
    """:func:`speed` once it is at most ``limit`` (tried every 10 s for up to ``timeout``
    seconds; the last one then), or at once without a limit."""
    s = speed()
    end = time.monotonic() + timeout
    while limit is not None and s > limit and time.monotonic() < end:
        time.sleep(10)
        s = speed()
    return s


def median_run(scan: str, method: str, checkout: Path, repeat: int, tmp: Path,
               keep: Path | None = None, idle: float | None = None,
               idle_wait: float = 600.0) -> dict:
    """Medians of ``repeat`` rounds, each a cold fit (:func:`run_once`), the libraries alone
    (:func:`floor_run`) and the warm fit (:func:`warm_run`), interleaved so that a change
    of the machine's load weighs on all three alike. With ``idle`` (seconds of
    :func:`speed`), each round waits for the machine to be that fast, and is run again (up
    to 3 times) when it was slower than 1.2 x that at its end; ``speed`` in the result is
    the slower of the two measures, the median over the rounds."""
    runs = []
    for _ in range(repeat):
        for _attempt in range(3):
            before = wait_for_speed(idle, idle_wait)
            r = run_once(scan, method, checkout, tmp, keep)
            r["floor"] = floor_run(method, tmp)
            r["warm"] = warm_run(scan, method, checkout, tmp)
            r["speed"] = max(before, speed())
            if idle is None or r["speed"] <= 1.2 * idle:
                break
        runs.append(r)
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--methods", default="lin,cub")
    ap.add_argument("--scans", default=",".join(SCANS))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--checkout", type=Path, default=ROOT,
                    help="the checkout whose leafsurf runs (default this one)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--no-warm", action="store_true",
                    help="no untimed first run (numba's cache is known to be warm)")
    ap.add_argument("--keep", type=Path, default=None,
                    help="a directory to keep the fit files in ({scan}-{method}.json)")
    ap.add_argument("--idle", type=float, default=None, metavar="SECONDS",
                    help="run each round when the speed loop takes at most this long (the "
                         "machine idle; e.g. 0.55), again if it took over 1.2x that at its end")
    ap.add_argument("--idle-wait", type=float, default=600.0, metavar="SECONDS",
                    help="longest wait for --idle before a round runs anyway (default 600)")
    args = ap.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _results import write_results      # (now: it notes the load when the runs start)

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for scan in args.scans.split(","):
            for method in args.methods.split(","):
                if not args.no_warm:
                    run_once(scan, method, args.checkout, tmp)      # numba's cache warm
                r = median_run(scan, method, args.checkout, args.repeat, tmp, args.keep,
                               args.idle, args.idle_wait)
                row = [scan, method.upper(), f"{r['wall']:.2f}", f"{r['cpu']:.2f}",
                       f"{r['main_cpu']:.2f}",
                       f"{r['to_fit_leaf']:.2f}", f"{r['loading']:.2f} ({r['loads']:.0f})",
                       f"{r['startup']:.2f} ({100 * r['startup'] / r['wall']:.0f} %)",
                       f"{r['floor']:.2f}", f"{r['warm']:.2f}",
                       f"{r['floor'] + r['warm']:.2f}", f"{r['load_avg']:.1f}",
                       f"{r['speed']:.2f}"]
                rows.append(row)
                print("  ".join(row), flush=True)
    if args.no_write:
        return
    write_results(
        "bench_startup", "Start-up of the fit command (cold process, warm numba cache)",
        ["scan", "method", "wall s", "cpu s", "main thread cpu s", "to fit_leaf s",
         "kernel loads s (n)", "start-up s (share)", "libraries alone s", "warm fit s",
         "libraries + warm fit s", "load", "speed s"], rows,
        notes=f"Median of {args.repeat} cold processes each"
              + ("" if args.checkout.resolve() == ROOT else f", checkout {args.checkout}") + ". "
              "'to fit_leaf': process start to the call of fit_leaf (interpreter, imports, "
              "options); 'kernel loads': the main thread's time in numba's Dispatcher.compile "
              "(cached kernels loaded at their first call); 'start-up': their "
              "sum; 'libraries alone': a process without leafsurf that imports numpy, scipy "
              "(sparse, spatial, linalg), shapely, numba (and highspy for LIN) and calls one "
              "trivial cached numba kernel (the baseline: the least a command on these "
              "libraries takes); 'warm fit': the same fit again in the process that has just "
              "run it (the fitting alone); 'libraries + warm fit': what the command would "
              "take if leafsurf's own imports and kernel loads cost nothing; "
              "'main thread cpu': the main thread's CPU time (the critical path when "
              "numba's threads have a core of their own). 'load': the 1-minute load "
              "average after the runs (a shared machine inflates wall times; this one shares "
              "its 2 cores between sessions, each getting its share whatever its niceness). "
              "'speed': seconds of a fixed pure-Python loop (sum(range(3e7))) around each "
              "round, the slower of before and after (0.42-0.55 s idle on this machine, up "
              "to twice that when its host is busy)"
              + (f"; each round waited for a speed of at most {args.idle:g} s (--idle) and "
                 "was run again when it ended over 1.2x that" if args.idle else "") + ".")


if __name__ == "__main__":
    main()
