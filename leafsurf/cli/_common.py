"""Helpers shared by the command modules: progress bars, scan and output paths, option parsing.

Each command module (``fit``, ``library``, ``canopy``) holds its commands' functions and a
``register(sub)`` that adds their parsers; :mod:`leafsurf.cli` assembles them.

Option values are checked by argparse ``type=`` functions made here (:func:`number`,
:func:`integer`, :func:`numbers`, :func:`factor_or`): a bad value is a usage error (exit 2)
that names the option and says what it means, e.g. ``argument --spacing: expected a positive
number (metres between plants in a row), got 'nan'``.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
from typing import Callable

from .._errors import LeafsurfError


# --------------------------------------------------------------------------- signals
class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill PID``, a batch system's time limit), raised in the main thread by the
    ``leafsurf`` program's handler (:func:`terminate_as_interrupt`): a terminated command
    cleans up as an interrupted one does (no temporary file or empty folder left, a build's
    manifest saved and its cluster closed), and ends with exit code 143."""


def terminate_as_interrupt() -> None:
    """Make SIGTERM raise :class:`Terminated` in the main thread, where its handler is still
    the default one (the ``leafsurf`` program only: a program that calls :func:`main` keeps
    its own signal handling)."""
    import signal
    import threading

    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL):
        return

    def handler(signum, frame):
        raise Terminated()

    signal.signal(signal.SIGTERM, handler)


def interrupted(exc: KeyboardInterrupt) -> tuple[str, int]:
    """("interrupted" or "terminated", the exit code: 130 for Ctrl-C, 143 for SIGTERM)."""
    return ("terminated", 143) if isinstance(exc, Terminated) else ("interrupted", 130)


# --------------------------------------------------------------------------- option types
def _bad(meaning: str, value: str) -> argparse.ArgumentTypeError:
    return argparse.ArgumentTypeError(f"expected {meaning}, got {value!r}")


def _float(text: str) -> float | None:
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def _in_range(v: float, lo: float | None, hi: float | None, lo_open: bool) -> bool:
    if lo is not None and (v <= lo if lo_open else v < lo):
        return False
    return hi is None or v <= hi


def _range_words(lo, hi, lo_open) -> str:
    if lo == 0 and lo_open and hi is None:
        return "a positive number"
    if lo == 0 and not lo_open and hi is None:
        return "a number >= 0"
    if lo is None and hi is None:
        return "a finite number"
    left = "(" if lo_open else "["
    return f"a number in {left}{'-inf' if lo is None else f'{lo:g}'}, " \
           f"{'inf' if hi is None else f'{hi:g}'}]"


def number(meaning: str, *, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False) -> Callable[[str], float]:
    """An argparse ``type=``: a finite float in [lo, hi] (``lo_open``: lo excluded).

    ``meaning`` says what the option is, for the message (``"metres between plants"``).
    """
    what = f"{_range_words(lo, hi, lo_open)} ({meaning})"

    def parse(text: str) -> float:
        v = _float(text)
        if v is None or not _in_range(v, lo, hi, lo_open):
            raise _bad(what, text)
        return v

    parse.__name__ = "number"
    return parse


def positive(meaning: str) -> Callable[[str], float]:
    """An argparse ``type=``: a positive finite float."""
    return number(meaning, lo=0.0, lo_open=True)


def integer(meaning: str, *, lo: int | None = 1, hi: int | None = None) -> Callable[[str], int]:
    """An argparse ``type=``: an integer in [lo, hi] (``'1e3'`` is not one)."""
    lo_words = "" if lo is None else f" >= {lo}"
    hi_words = "" if hi is None else f" and <= {hi}"
    what = f"an integer{lo_words}{hi_words} ({meaning})"

    def parse(text: str) -> int:
        try:
            v = int(text.strip())
        except ValueError:
            raise _bad(what, text) from None
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise _bad(what, text)
        return v

    parse.__name__ = "integer"
    return parse


def numbers(n: int, meaning: str, *, check: Callable[[list], str | None] | None = None
            ) -> Callable[[str], list]:
    """An argparse ``type=``: ``n`` comma-separated finite floats (``'X,Y,Z'``); ``check``
    returns a reason to refuse them, or None."""
    def parse(text: str) -> list:
        vals = [_float(t) for t in text.split(",")]
        if len(vals) != n or any(v is None for v in vals):
            raise _bad(f"{n} finite numbers separated by commas ({meaning})", text)
        why = check(vals) if check is not None else None
        if why:
            raise argparse.ArgumentTypeError(f"{why}; got {text!r}")
        return vals

    parse.__name__ = "numbers"
    return parse


def factor_or(words: tuple[str, ...], meaning: str) -> Callable[[str], "str | float"]:
    """An argparse ``type=``: one of ``words``, or a finite float."""
    def parse(text: str):
        if text in words:
            return text
        v = _float(text)
        if v is None:
            raise _bad(f"{', '.join(words)} or a finite number ({meaning})", text)
        return v

    parse.__name__ = "factor_or"
    return parse


def negative_values_joined(argv: list[str]) -> list[str]:
    """``argv`` with an option's value that starts with '-' and holds a comma
    (``--sun -10,0``) joined to it (``--sun=-10,0``): argparse would take it for an option
    (it takes ``-10`` alone for a number, not ``-10,0``)."""
    out: list[str] = []
    for tok in argv:
        if (out and out[-1].startswith("--") and "=" not in out[-1] and tok.startswith("-")
                and "," in tok and (tok[1:2].isdigit() or tok[1:2] == ".")):
            out[-1] = f"{out[-1]}={tok}"
        else:
            out.append(tok)
    return out


# --------------------------------------------------------------------------- outputs
#: output option dest -> accepted suffixes, per command (None: any suffix); the figures are PNG
def _probe_writable(directory) -> str | None:
    """Why nothing can be written in ``directory`` (an existing directory), or None: tried
    by creating and removing a temporary file there (``os.access`` says yes to root even on a
    read-only file system)."""
    import os
    import tempfile

    from .._atomic import temporary_prefix

    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=temporary_prefix("probe"),
                                   suffix=".tmp")
    except OSError as exc:
        return exc.strerror or str(exc)
    os.close(fd)
    os.unlink(tmp)
    return None


def check_output(value: str | None, option: str, suffixes: tuple[str, ...] | None) -> None:
    """Refuse, before any work, an output path that is an existing directory, whose suffix is
    not one of ``suffixes``, or where nothing can be written (:class:`LeafsurfError` naming
    ``option``)."""
    if value is None:
        return
    from pathlib import Path

    p = Path(value).expanduser()
    if p.is_dir():
        raise LeafsurfError(f"{option}: {value} is a directory; give a file name")
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise LeafsurfError(f"{option}: expected a path ending in {' '.join(suffixes)}, got "
                            f"{value!r}")
    parent = p.resolve().parent
    while not parent.exists() and parent != parent.parent:  # it will be created from here
        parent = parent.parent
    if not parent.is_dir():
        raise LeafsurfError(f"{option}: cannot write {value}: {parent} is not a directory")
    why = _probe_writable(parent)
    if why:
        raise LeafsurfError(f"{option}: cannot write {value} in {parent}: {why}")


#: seconds between the progress lines printed when stderr is not a terminal (none before)
PROGRESS_EVERY = 10.0


def add_template_fit_options(parser: argparse.ArgumentParser) -> None:
    """The fit options of the commands that fit scans into a library (``library add``,
    ``library build``): ``--method`` (default CUB, a template's), ``--accuracy``,
    ``--rule``, ``--frame``, ``--units``, ``--no-clean``."""
    parser.add_argument("--method", choices=("lin", "cub"), default="cub")
    parser.add_argument("--accuracy", default="1%")
    parser.add_argument("--rule", choices=("denoised", "max", "rms", "p99"), default="denoised")
    parser.add_argument("--frame", choices=("auto", "plane", "midrib"), default="auto")
    parser.add_argument("--units", default=None)
    parser.add_argument("--no-clean", action="store_true",
                        help="skip duplicate/fragment/outlier removal")


def show_warnings(caught) -> None:
    """Show the warnings a command recorded (``warnings.catch_warnings(record=True)``, to
    keep them apart from a progress bar), now: leafsurf's as one ``leafsurf: warning:``
    line each (:func:`leafsurf.cli._warning_printer`), others as Python shows them."""
    import warnings

    for w in caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def _progress_bar(total: int, desc: str, unit: str = "pt"):
    """A progress callback ``(n, max_error)`` on stderr and the tqdm bar to close (None).

    On a terminal, a tqdm bar. Otherwise (a log, a pipe) one line every
    :data:`PROGRESS_EVERY` seconds once the work has taken that long, so a long run shows
    that it is going on, and a short one prints nothing.
    """
    if not sys.stderr.isatty():
        import time

        state = {"next": time.monotonic() + PROGRESS_EVERY}

        def report(n: int, max_error: float) -> None:
            now = time.monotonic()
            if now < state["next"]:
                return
            state["next"] = now + PROGRESS_EVERY
            of = f" of {total}" if total else ""
            err = f", max error {max_error:.4g}" if max_error else ""
            print(f"leafsurf: {desc}: {n}{of} {unit}{err}", file=sys.stderr, flush=True)

        return report, None
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit=unit, leave=False)

    def update(n_points: int, max_error: float) -> None:
        bar.update(n_points - bar.n)
        if max_error:
            bar.set_postfix_str(f"max error {max_error:.4g}")

    return update, bar


@contextlib.contextmanager
def counting_progress(total: int, desc: str, unit: str):
    """A ``(done, total)`` progress callback for the library's loops (the build of a
    canopy's plants, the light's directions): :func:`_progress_bar`'s, its bar closed at the
    end."""
    report, bar = _progress_bar(total, desc, unit)
    try:
        yield lambda done, _total: report(done, 0.0)
    finally:
        if bar is not None:
            bar.close()


def _scan_path(value: str) -> str:
    """A scan argument: a path, or ``sample:NAME`` for a bundled scan."""
    if value.startswith("sample:"):
        from ..data import sample_scan

        return str(sample_scan(value[len("sample:"):]))
    return value


#: folders :func:`_out_path` created during this command, outermost first (removed again,
#: when empty, by :func:`remove_created_folders` if the command fails)
_CREATED_FOLDERS: list = []


def _out_path(value: str | None) -> str | None:
    """An output path with '~' expanded (as :func:`check_output` checked it); its missing
    folders are created (the file itself is written atomically) and recorded, so that a
    command that fails later leaves none of them behind."""
    if value:
        from pathlib import Path

        path = Path(value).expanduser()
        parent = path.resolve().parent
        missing = [d for d in (parent, *parent.parents) if not d.exists()][::-1]
        parent.mkdir(parents=True, exist_ok=True)
        _CREATED_FOLDERS.extend(missing)
        return str(path)
    return value


def remove_created_folders() -> None:
    """Remove the folders :func:`_out_path` created, innermost first, where they are still
    empty (after a failed command: nothing of it stays behind)."""
    for folder in reversed(_CREATED_FOLDERS):
        try:
            folder.rmdir()
        except OSError:
            pass
    _CREATED_FOLDERS.clear()


def _library_path(path: str) -> str:
    """A ``--library`` value with '~' expanded (the shell leaves ``--library=~/x`` alone)."""
    from pathlib import Path

    try:
        return str(Path(path).expanduser())
    except RuntimeError as exc:                # '~nouser/x': no such user's home
        raise LeafsurfError(f"--library: cannot expand {path!r} ({exc})") from None


def _library(path: str | None):
    """The existing library at ``path`` ('~' expanded; default your own library searching
    the bundled one)."""
    from ..library.store import Library

    return Library.default() if path is None else Library(_library_path(path), create=False)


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


def count(n: int, singular: str, plural: str | None = None) -> str:
    """``n`` and the noun in its number: ``count(1, 'leaf', 'leaves')`` is '1 leaf'."""
    return f"{n} {singular if n == 1 else (plural or singular + 's')}"
