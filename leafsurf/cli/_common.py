"""Helpers shared by the command modules: progress bars, scan and output paths, option parsing.

Each command module (``fit``, ``library``, ``canopy``) holds its commands' functions and a
``register(sub)`` that adds their parsers; :mod:`leafsurf.cli` assembles them.
"""

from __future__ import annotations

import sys

from .._errors import LeafsurfError

def _progress_bar(total: int, desc: str):
    """A tqdm progress callback ``(n_points, max_error)`` on stderr, or None if not a tty."""
    if not sys.stderr.isatty():
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit="pt", leave=False)

    def update(n_points: int, max_error: float) -> None:
        bar.update(n_points - bar.n)
        bar.set_postfix_str(f"max error {max_error:.4g}")

    return update, bar


def _scan_path(value: str) -> str:
    """A scan argument: a path, or ``sample:NAME`` for a bundled scan."""
    if value.startswith("sample:"):
        from ..data import sample_scan

        return str(sample_scan(value[len("sample:"):]))
    return value


def _out_path(value: str | None) -> str | None:
    """An output path; its directory is created (the file itself is written atomically)."""
    if value:
        from pathlib import Path

        Path(value).expanduser().resolve().parent.mkdir(parents=True, exist_ok=True)
    return value


def _library(path: str | None):
    """The existing library at ``path`` (default the bundled one)."""
    from ..library.store import Library

    return Library.default() if path is None else Library(path, create=False)


def _point(value: str | None, option: str):
    if value is None:
        return None
    try:
        p = [float(v) for v in value.split(",")]
    except ValueError:
        p = []
    if len(p) != 3:
        raise LeafsurfError(f"{option}: expected X,Y,Z in scan coordinates, got {value!r}")
    return p


def _initial(value: str | None):
    if value is None or value == "auto" or value.startswith("tol:") or value.isdigit():
        return value
    from pathlib import Path

    text = Path(value).read_text() if Path(value).exists() else value
    try:
        return [int(t) for t in text.replace(",", " ").split()]
    except ValueError:
        raise LeafsurfError(f"--initial: {value!r} is not 'auto', 'tol:T', a count, a list of "
                            "point indices or a file of them") from None


def _columns(value: str | None):
    if value is None:
        return None
    try:
        cols = tuple(int(c) for c in value.split(","))
    except ValueError:
        raise LeafsurfError(f"--columns: expected three 0-based column numbers like 0,1,2, "
                            f"got {value!r}") from None
    return cols
