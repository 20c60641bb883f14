"""Write a benchmark's table to ``benchmarks/results/NAME.md`` with the command and the machine.

The docs' benchmarks page includes every ``benchmarks/results/*.md``, so each figure there is
the one its script last measured (no number copied by hand). A script calls
:func:`write_results` at its end::

    from _results import write_results
    write_results("bench_reduce", "Greedy reduction at scan scale",
                  ["case", "target", "measured"], rows, notes="...")
"""

from __future__ import annotations

import os
import platform
import shlex
import sys
from pathlib import Path
from typing import Sequence

RESULTS = Path(__file__).resolve().parent / "results"
#: the 1-minute load average when this module was imported (the script's start)
try:
    _LOAD = os.getloadavg()[0]
except (OSError, AttributeError):
    _LOAD = float("nan")


def machine() -> str:
    """One line: CPU model, cores, memory, OS, Python and numpy versions."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem = ""
    try:
        pages, size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
        mem = f", {pages * size / 2**30:.0f} GB RAM"
    except (ValueError, OSError, AttributeError):
        pass
    load = ""
    try:
        load = f"; load average {_LOAD:.1f} when it started"
    except (TypeError, ValueError):
        pass
    import numpy

    return (f"{cpu}, {os.cpu_count()} cores{mem}; {platform.system()} {platform.release()}; "
            f"Python {platform.python_version()}, numpy {numpy.__version__}{load}")


def user_env(*paths: str | Path, **extra: str) -> dict[str, str]:
    """The environment of a command run as a user runs it, with ``paths`` first on
    ``PYTHONPATH`` and the ``extra`` variables: Python's default of writing bytecode caches
    (``PYTHONDONTWRITEBYTECODE`` unset, as in a user's shell; where this environment sets it,
    every process would compile the package's modules from source, 0.2-0.3 s of a fit's
    start-up measured here), so a timed run after an untimed one reads ``.pyc`` files."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    path = [str(p) for p in paths] + [p for p in [os.environ.get("PYTHONPATH")] if p]
    if path:
        env["PYTHONPATH"] = os.pathsep.join(path)
    env.update(extra)
    return env


def command() -> str:
    """The command that ran this script, as a user would type it from the repository root."""
    script = os.path.relpath(os.path.abspath(sys.argv[0]), RESULTS.parent.parent)
    return shlex.join(["python", script, *sys.argv[1:]])


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    lines = ["| " + " | ".join(map(str, header)) + " |",
             "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
    return "\n".join(lines)


def write_results(name: str, title: str, header: Sequence[str],
                  rows: Sequence[Sequence[object]], *, notes: str = "",
                  extra: str = "") -> Path:
    """Write ``benchmarks/results/{name}.md`` (atomically) and return its path.

    Parameters
    ----------
    name : str
        File stem, usually the script's name (``'bench_reduce'``).
    title : str
        Section heading on the benchmarks page.
    header, rows
        The table: column names, and one sequence of cells per row (already formatted).
    notes : str
        What the columns mean, in a sentence or two (Markdown).
    extra : str
        More Markdown after the table (a second table, say).
    """
    from leafsurf._atomic import atomic_write

    RESULTS.mkdir(exist_ok=True)
    parts = [f"## {title}", ""]
    if notes:
        parts += [notes.strip(), ""]
    parts += [markdown_table(header, rows), ""]
    if extra:
        parts += [extra.strip(), ""]
    parts += [f"Command: `{command()}`", "", f"Machine: {machine()}", ""]
    path = RESULTS / f"{name}.md"
    with atomic_write(path) as fh:
        fh.write("\n".join(parts))
    return path
