"""The ``leafsurf`` program (:func:`leafsurf.cli.run`) ends its process itself when a command
is done, without the interpreter's teardown of every loaded module, after doing what a normal
exit does that matters (the standard streams flushed, the atexit functions run, the exit code
kept); it exits normally under a profiler or while another thread runs. Each check runs the
program in a new process.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: in a child: the program as the ``leafsurf`` script runs it, with an atexit function and,
#: when asked, another thread still running
_PROGRAM = r"""
import atexit, sys, threading
atexit.register(lambda: print("atexit ran", flush=True))
if sys.argv[1] == "thread":
    stop = threading.Event()
    threading.Thread(target=stop.wait, args=(2.0,)).start()
sys.argv = ["leafsurf", "formats"]
from leafsurf.cli import run
code = run()
print("run returned", code, flush=True)
"""


def _program(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env,
                          cwd=ROOT, timeout=120)


def test_the_program_ends_itself_after_running_the_exit_functions():
    """run() (the ``leafsurf`` script's and ``python -m leafsurf``'s entry) ends the process
    when the command is done: the output complete, the atexit functions run, exit code 0,
    run never returns."""
    res = _program("-c", _PROGRAM, "plain")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[-1] == "atexit ran" and "run returned" not in res.stdout
    assert any(line.startswith(".xyz") or ".xyz" in line for line in lines)


def test_the_program_exits_normally_when_a_thread_still_runs():
    res = _program("-c", _PROGRAM, "thread")
    assert res.returncode == 0, res.stderr
    assert "run returned 0" in res.stdout and res.stdout.rstrip().endswith("atexit ran")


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
