"""The ``leafsurf`` command line: a thin layer over the library API.

Library code raises :class:`leafsurf.LeafsurfError`; here it is printed (``leafsurf: error:
...``, with the library's keyword phrases such as ``frame='midrib'`` worded as options,
``--frame midrib``) and the exit code is 1 (2 for usage errors, as argparse does: option
values are checked by the ``type=`` functions of :mod:`leafsurf.cli._common`, naming the
option). Before any work, each command's outputs are checked (an existing directory, an
unwritable place, a wrong suffix) and so are the sizes it is asked for
(:mod:`leafsurf._limits`). Output files are written atomically, so a failed command leaves
nothing half-written. One module per group of commands
(:mod:`~leafsurf.cli.fit`, :mod:`~leafsurf.cli.library` with :mod:`~leafsurf.cli.build`,
:mod:`~leafsurf.cli.canopy`,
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
    from .._limits import LIMITS, _env_value

    limits = "\n".join(f"  {lim.env}={_env_value(lim.default)}: {lim.meaning}"
                       for lim in LIMITS.values())
    p = argparse.ArgumentParser(
        prog="leafsurf", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Accurate, compact leaf surfaces from 3D leaf scans (after Loch, Belward "
                    "& Hanan).",
        epilog="limits, checked before the work (raise one with its environment variable):\n"
               + limits + "\nper-user library: $LEAFSURF_LIBRARY (default: the user data "
               "directory's leafsurf/library); the bundled library is always read too")
    p.add_argument("--version", action="version", version=f"leafsurf {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for module in COMMANDS:
        module.register(sub)
    _record_long_options(sub)
    return p


def _record_long_options(sub: argparse._SubParsersAction) -> None:
    """Give every (sub)command's namespace the set of its long options' names, as keyword
    spellings (``max_points`` for ``--max-points``), for :func:`error_message`."""
    for parser in sub.choices.values():
        nested = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if nested:
            _record_long_options(nested[0])
            continue
        names = {o[2:].replace("-", "_") for a in parser._actions for o in a.option_strings
                 if o.startswith("--")}
        parser.set_defaults(long_options=frozenset(names))


def _suffixes(kind: str | tuple[str, ...] | None) -> tuple[str, ...] | None:
    """The suffixes an output of ``kind`` may have: a tuple as is; ``'mesh'`` the export
    writers', ``'canopy'`` the canopy writers'."""
    if kind == "mesh":
        from ..export import writers

        return tuple(writers())
    if kind == "canopy":
        from ..canopy.scene import canopy_writers

        return tuple(canopy_writers())
    return kind


def _check_outputs_and_units(args: argparse.Namespace) -> None:
    """Refuse, before any work, an output that cannot be written as asked: each command lists
    its outputs (``set_defaults(outputs=((dest, flag, suffixes), ...))``), and each is checked
    by :func:`leafsurf.cli._common.check_output` (an existing directory, an unwritable place,
    a wrong suffix: a 'report.pdf' would get PNG bytes). A ``--units`` that is not a length
    unit leafsurf knows is refused too (it would be stored, then read as metres by the USD
    export)."""
    import os

    from ._common import check_output

    for dest, flag, kind in getattr(args, "outputs", ()):
        value = getattr(args, dest, None)
        if value is not None:
            check_output(str(value), flag, _suffixes(kind))
            # the path checked is the one written and printed: '~' expanded (a shell does
            # not expand it in --output=~/f.json; unexpanded it was written under ./~)
            setattr(args, dest, os.path.expanduser(str(value)))
    if getattr(args, "units", None) is not None:
        from ..units import meters_per_unit

        meters_per_unit(args.units, strict=True, what="--units")


def error_message(exc: BaseException, long_options: frozenset[str] = frozenset()) -> str:
    """The one-line message the command line prints for ``exc``: library wording of options
    (``frame='midrib'``) turned into the command line's (``--frame midrib``), and a message
    that starts with the keyword of one of the command's options (``max_points: ...``) with
    the option (``--max-points: ...``)."""
    import re

    from .._errors import cli_wording

    message = cli_wording(str(exc))
    keyword = re.match(r"([a-z][a-z0-9_]*):", message)
    if keyword and keyword.group(1) in long_options:
        name = keyword.group(1)
        message = f"--{name.replace('_', '-')}" + message[len(name):]
    return message


#: the BLAS libraries' thread-count variables that :func:`main` sets to 1 unless the user set
#: them (OpenBLAS, MKL, BLIS)
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")


def _one_blas_thread() -> None:
    """Run numpy's BLAS on one thread in this process (and in the worker processes it starts),
    unless the user chose otherwise, by setting :data:`BLAS_THREAD_VARIABLES` before numpy is
    imported (the variables are read when the library loads; afterwards this changes nothing).

    A fit's linear algebra is thousands of small problems (least squares on a few hundred
    rows): OpenBLAS's threads only wait for each other there. A 1000 x 25 lstsq took 1.5 ms
    on one thread and 345 ms on two on this project's 2-core machine under load 13
    (measured, when the decimation still used such lstsq lower bounds).
    """
    import os

    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line on ``argv`` (default ``sys.argv[1:]``) and return its exit code."""
    return _main(argv)


def run() -> int:
    """The ``leafsurf`` program (the console script and ``python -m leafsurf``): run the
    command line on ``sys.argv[1:]``, then end the process with its exit code
    (:func:`_end_process`), without the interpreter's teardown of every module. Returns the
    exit code only where the process must end normally (see :func:`_end_process`)."""
    from ._common import terminate_as_interrupt

    terminate_as_interrupt()
    code = _main(None)
    _end_process(code)
    return code


def _end_process(code: int) -> None:
    """End the process now with exit code ``code``, as a normal exit would but without the
    interpreter's teardown of every loaded module (numba's, scipy's, LLVM's objects): after a
    fit of sugarbeet_ando_3 at load 5.6, 0.1-0.5 s of CPU and 0.1-1.5 s of wall (medians 0.35 s
    and 1.3 s of 5 interleaved pairs, the same command ending normally and by ``os._exit``).

    What a normal exit does that matters is done first: the standard streams are flushed and
    the :mod:`atexit` functions run (logging, multiprocessing, temporary directories, Dask).
    Returns (and the exit is the normal one) when anything else could need the teardown: a
    profiler or tracer (cProfile, coverage write their data at exit), ``python -i``, another
    non-daemon thread still running, or a stream that cannot be flushed.
    """
    import atexit
    import os
    import threading

    monitoring = getattr(sys, "monitoring", None)     # (Python 3.12's tools, coverage's too)
    if (sys.getprofile() is not None or sys.gettrace() is not None or sys.flags.inspect
            or (monitoring is not None
                and any(monitoring.get_tool(i) is not None for i in range(6)))):
        return
    if any(t is not threading.main_thread() and t.is_alive() and not t.daemon
           for t in threading.enumerate()):
        return
    run_exit_functions = getattr(atexit, "_run_exitfuncs", None)
    if run_exit_functions is None:
        return
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        return
    run_exit_functions()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        pass
    os._exit(code)


def _main(argv: Sequence[str] | None) -> int:
    from ._common import _CREATED_FOLDERS, remove_created_folders

    code = 1
    try:
        code = _run_command(argv)
        return code
    finally:
        if code == 0:
            _CREATED_FOLDERS.clear()
        else:                                  # a failed command leaves no new empty folder
            remove_created_folders()


def _run_command(argv: Sequence[str] | None) -> int:
    from ._common import negative_values_joined

    _one_blas_thread()

    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(negative_values_joined([str(a) for a in argv]))
    import warnings

    shown = warnings.showwarning
    warnings.showwarning = _warning_printer()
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
        print(f"leafsurf: error: {error_message(exc, getattr(args, 'long_options', frozenset()))}",
              file=sys.stderr)
        return 1
    except MemoryError:
        print("leafsurf: error: out of memory; make the job smaller (the limits are in "
              "'leafsurf --help')", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        from ._common import interrupted

        word, code = interrupted(exc)
        print(f"leafsurf: {word}", file=sys.stderr)
        return code
    finally:
        warnings.showwarning = shown


def _warning_printer():
    """A ``warnings.showwarning`` for one command: leafsurf's own warnings as one
    ``leafsurf: warning: ...`` line in the command line's wording, each text once (their
    text says where; the line of leafsurf's source that issued them is no use to a user),
    others as Python shows them."""
    import warnings

    from .._errors import cli_wording

    seen: set[str] = set()

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        if not getattr(category, "__module__", "").startswith("leafsurf."):
            (file or sys.stderr).write(warnings.formatwarning(message, category, filename,
                                                              lineno, line))
            return
        text = f"leafsurf: warning: {cli_wording(str(message))}"
        if text not in seen:
            seen.add(text)
            print(text, file=file or sys.stderr)
    return show
