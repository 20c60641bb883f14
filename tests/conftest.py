"""Test-session settings: the per-user leaf library is a temporary directory (never the real
home's), for this process and the ``leafsurf`` subprocesses the tests start; numpy's BLAS runs
on one thread per test process; numba's cache is filled once before the xdist workers start."""

from __future__ import annotations

import os

# Before numpy is imported: one BLAS thread per process. The suite runs one process per core
# (``-n 2``) and its linear algebra is many small problems, where OpenBLAS's threads of two
# workers only wait for each other (the CLI does the same, ``leafsurf.cli._one_blas_thread``).
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True, scope="session")
def _user_library(tmp_path_factory):
    old = os.environ.get("LEAFSURF_LIBRARY")
    os.environ["LEAFSURF_LIBRARY"] = str(tmp_path_factory.mktemp("user-library") / "library")
    yield
    if old is None:
        os.environ.pop("LEAFSURF_LIBRARY", None)
    else:
        os.environ["LEAFSURF_LIBRARY"] = old


# ------------------------------------------------------------ the shared data beside the checkout
#: what a test module names when it reads ../shared (the real scans, plants, L-Py runs)
_SHARED_NAMES = ("SHARED_DIR", "SCAN_DIR", "scan_path", "default_fit", "scan_height_field")


def pytest_collection_modifyitems(config, items):
    _group_by_module(items)
    _skip_without_shared(items)


def _group_by_module(items) -> None:
    """Each module's tests run on one xdist worker (``--dist loadgroup`` sends a group to one
    worker), unless the module names a group of its own: its module-scoped fixtures and cached
    fits are then computed once, not once in each worker."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))


def _skip_without_shared(items) -> None:
    """Without ``../shared`` beside the checkout, the tests of every module that reads it are
    skipped with that reason (instead of erroring on a missing file); CI has it."""
    from common import SHARED_DIR

    if SHARED_DIR.is_dir():
        return
    reason = (f"the shared data is not at {SHARED_DIR} (clone the repository next to "
              "'shared/', as CI does)")
    reads_shared: dict[str, bool] = {}
    for item in items:
        path = str(item.fspath)
        if path not in reads_shared:
            try:
                text = open(path, encoding="utf-8").read()
            except OSError:
                text = ""
            reads_shared[path] = any(name in text for name in _SHARED_NAMES)
        if reads_shared[path]:
            item.add_marker(pytest.mark.skip(reason=reason))


# ------------------------------------------------------------ numba's cache, once per run
@pytest.hookimpl(tryfirst=True)
def pytest_sessionstart(session):
    """Before xdist starts its workers, fill numba's on-disk cache (``tests/_numba_warmup.py``):
    two processes compile disjoint halves of the fit's kernels at once, then two more the
    light engines' kernels and what the whole fits need beyond the first two. Otherwise
    each worker, and each ``leafsurf`` subprocess started before the cache is written, compiles
    the same kernels for itself (about 80 s of CPU each on a fresh checkout). A warm cache takes
    a few seconds. A failure here only costs time: the tests then compile and report."""
    config = session.config
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    script = str(Path(__file__).with_name("_numba_warmup.py"))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))
    start, failed = time.perf_counter(), []

    def run(*parts):
        procs = {p: subprocess.Popen([sys.executable, script, p], cwd=ROOT, env=env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                 for p in parts}
        for part, proc in procs.items():
            try:
                _, err = proc.communicate(timeout=900)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
                failed.append(f"{part}: over 900 s")
                continue
            if proc.returncode:
                last = err.strip().splitlines()[-1:] or [f"exit code {proc.returncode}"]
                failed.append(f"{part}: {last[0]}")

    run("reduce", "prep")
    run("light", "fit")
    config._numba_warmup = (time.perf_counter() - start, failed)


def pytest_report_header(config):
    if hasattr(config, "_numba_warmup"):
        seconds, failed = config._numba_warmup
        return (f"numba cache warmed in {seconds:.0f} s"
                + (f" (failed, the tests compile for themselves: {'; '.join(failed)})" if failed else ""))
    return None
