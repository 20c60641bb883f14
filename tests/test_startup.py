"""Start-up of a fit: the thread that loads a fit's numba kernels ahead
(:mod:`leafsurf.fitting._preload`) lists exactly the kernels a fit calls, loads them from
numba's cache without compiling anything, finds nothing to load in an empty cache, and
changes no result. Each check runs in a new process (numba's dispatchers are per process).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from common import scan_path

ROOT = Path(__file__).resolve().parents[1]

#: run in a child: fit a scan (preload on or off) and print the kernels called from Python,
#: in the order of their first calls, how many the main thread loaded, and a digest of the fit
_FIT = r"""
import hashlib, json, sys, threading
import numba.core.dispatcher as d
import leafsurf.fitting._preload as pre
method, rule, preload, scan = sys.argv[1], sys.argv[2], sys.argv[3] == "1", sys.argv[4]
pre.ENABLED = preload
called, main_loads = [], []
orig = d.Dispatcher._compile_for_args
def record(self, *args, **kws):
    name = (self.py_func.__module__, self.py_func.__name__)
    if name not in called:
        called.append(name)
    if threading.current_thread() is threading.main_thread():
        main_loads.append(name)
    return orig(self, *args, **kws)
d.Dispatcher._compile_for_args = record
from leafsurf.fitting.fit import fit_leaf
fit = fit_leaf(scan, method=method, rule=rule, accuracy="1%")
pre.stop()
digest = hashlib.sha256(fit.vertices.tobytes() + fit.triangles.tobytes()).hexdigest()
print(json.dumps({"called": called, "main_loads": len(main_loads), "digest": digest}))
"""


def _child(code: str, *args: str, env: dict | None = None) -> dict:
    environ = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))
    environ.update(env or {})
    res = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                         env=environ, cwd=ROOT, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("method, rule", [("lin", "denoised"), ("cub", "denoised"),
                                          ("lin", "max")])
def test_preload_lists_the_kernels_a_fit_calls(method, rule):
    """fit_kernels(method, rule) is the set of kernels a plane-frame fit of a real scan calls
    from Python, none missing (the main thread would load it) and none extra (the thread
    would load it for nothing): a kernel added, renamed or dropped shows here."""
    from leafsurf.fitting._preload import fit_kernels

    run = _child(_FIT, method, rule, "0", scan_path("soybean_ando_1"))
    called = {tuple(c) for c in run["called"] if c[0].startswith("leafsurf.")}
    listed = {(m, n) for m, names in fit_kernels(method, rule) for n in names}
    assert called - listed == set(), f"called but not preloaded: {sorted(called - listed)}"
    assert listed - called == set(), f"preloaded but not called: {sorted(listed - called)}"


def test_preload_changes_no_result_and_loads_ahead():
    """With the thread, the same fit (vertices and triangles bit for bit), and the main
    thread loads fewer kernels itself."""
    scan = scan_path("soybean_ando_1")
    off = _child(_FIT, "lin", "denoised", "0", scan)
    on = _child(_FIT, "lin", "denoised", "1", scan)
    assert on["digest"] == off["digest"]
    assert on["main_loads"] < off["main_loads"]


#: in a child: run the preload thread to its end, then say which listed kernels hold a
#: loaded specialisation and how many specialisations numba compiled (cache misses)
_LOAD = r"""
import importlib, json
import leafsurf.fitting._preload as pre
import leafsurf.fitting.fit          # (approximate's kernels: taken once the fit imported them)
thread = pre.start()
thread.join()
loaded, misses = [], 0
for module, names in pre.fit_kernels():
    mod = importlib.import_module(module)
    for name in names:
        disp = getattr(mod, name)
        if disp.overloads:
            loaded.append(name)
        misses += sum(disp._cache_misses.values())
print(json.dumps({"loaded": loaded, "misses": misses,
                  "listed": sum(len(n) for _, n in pre.fit_kernels())}))
"""


def test_preload_loads_only_from_the_cache(tmp_path):
    """In an empty numba cache the thread loads nothing and compiles nothing (the fit then
    compiles as usual); in the warm one it loads the kernels, still compiling nothing."""
    empty = _child(_LOAD, env={"NUMBA_CACHE_DIR": str(tmp_path)})
    assert empty["loaded"] == [] and empty["misses"] == 0
    # a fit fills the project's cache (already warm in a test run: then this is quick)
    _child(_FIT, "lin", "denoised", "0", scan_path("soybean_ando_1"))
    warm = _child(_LOAD)
    assert warm["misses"] == 0
    assert len(warm["loaded"]) == warm["listed"]


#: in a child: the program as the ``leafsurf`` script runs it, with an atexit function and,
#: when asked, another thread still running
_PROGRAM = r"""
import atexit, sys, threading
atexit.register(lambda: print("atexit ran", flush=True))
if sys.argv[1] == "thread":
    stop = threading.Event()
    threading.Thread(target=stop.wait, args=(2.0,)).start()
sys.argv = ["leafsurf", "formats"]
from leafsurf.cli import main
code = main()
print("main returned", code, flush=True)
"""


def _program(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env,
                          cwd=ROOT, timeout=120)


def test_the_program_ends_itself_after_running_the_exit_functions():
    """main() without arguments (the script's call) ends the process when the command is
    done: the output complete, the atexit functions run, exit code 0, main never returns."""
    res = _program("-c", _PROGRAM, "plain")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[-1] == "atexit ran" and "main returned" not in res.stdout
    assert any(line.startswith(".xyz") or ".xyz" in line for line in lines)


def test_the_program_exits_normally_when_a_thread_still_runs():
    res = _program("-c", _PROGRAM, "thread")
    assert res.returncode == 0, res.stderr
    assert "main returned 0" in res.stdout and res.stdout.rstrip().endswith("atexit ran")


def test_the_program_exits_normally_under_a_profiler(tmp_path):
    """cProfile writes its file at the normal exit: under it the program does not cut it
    short."""
    prof = tmp_path / "p.prof"
    res = _program("-m", "cProfile", "-o", str(prof), "-m", "leafsurf", "formats")
    assert res.returncode == 0, res.stderr
    assert prof.stat().st_size > 0


def test_the_program_keeps_its_exit_code():
    res = _program("-m", "leafsurf", "fit", "no-such-scan.xyz")
    assert res.returncode == 1
    assert "no-such-scan.xyz" in res.stderr
