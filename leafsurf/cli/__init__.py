"""The ``leafsurf`` command line: a thin layer over the library API.

Library code raises :class:`leafsurf.LeafsurfError`; here it is printed (``leafsurf: error:
...``) and the exit code is 1 (2 for usage errors, as argparse does). Output files are written
atomically, so a failed command leaves nothing half-written. One module per group of commands
(:mod:`~leafsurf.cli.fit`, :mod:`~leafsurf.cli.library`, :mod:`~leafsurf.cli.canopy`,
:mod:`~leafsurf.cli.lsystem`), each with
a ``register(subparsers)``; nothing heavy is imported until a command runs.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from .. import __version__
from .._errors import LeafsurfError
from . import canopy as _canopy
from . import fit as _fit
from . import library as _library
from . import lsystem as _lsystem

__all__ = ["main", "build_parser"]

#: the command modules, in the order of ``leafsurf --help``
COMMANDS = (_fit, _library, _canopy, _lsystem)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="leafsurf", description=(
        "Accurate, compact leaf surfaces from 3D leaf scans (after Loch, Belward & Hanan)."))
    p.add_argument("--version", action="version", version=f"leafsurf {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for module in COMMANDS:
        module.register(sub)
    return p


#: options that name a PNG figure to write (``library show -o`` too)
_PNG_OPTIONS = ("report", "png", "figure")


def _check_outputs_and_units(args: argparse.Namespace) -> None:
    """Refuse, before any work, a figure path that is not .png (the figures are PNG: a
    'report.pdf' would get PNG bytes) and a ``--units`` that is not a length unit leafsurf
    knows (it would be stored, then read as metres by the USD export)."""
    from pathlib import Path

    from ..units import meters_per_unit

    names = list(_PNG_OPTIONS)
    if getattr(args, "library_command", None) == "show":
        names.append("output")
    for name in names:
        value = getattr(args, name, None)
        if value is not None and Path(value).suffix.lower() != ".png":
            flag = "-o" if name == "output" else f"--{name}"
            raise LeafsurfError(f"{flag}: the figure is a PNG: expected a .png path, got "
                                f"{value!r}")
    if getattr(args, "units", None) is not None:
        meters_per_unit(args.units, strict=True, what="--units")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        _check_outputs_and_units(args)
        code = int(args.func(args) or 0)
        sys.stdout.flush()                      # a closed pipe shows here, not at exit
        return code
    except BrokenPipeError:
        # the reader of our stdout left (``leafsurf ... | head``): no traceback, no message;
        # stdout goes to devnull so that the interpreter's final flush does not fail again
        # (the Python docs' recipe, "Note on SIGPIPE")
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except (LeafsurfError, ValueError, OSError) as exc:
        print(f"leafsurf: error: {exc}", file=sys.stderr)
        return 1
