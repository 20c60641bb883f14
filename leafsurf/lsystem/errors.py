"""Errors of L-system models: where in the model file, which construct, which limit.

All are :class:`~leafsurf.lsystem.LSystemError` (so :class:`leafsurf.LeafsurfError`): the CLI
prints their message (one line naming the file and line) and exits 1.
"""

from __future__ import annotations

import os
import traceback

from .._errors import LimitError
from .._limits import LIMITS, available_memory, limit
from .lstring import LSystemError

__all__ = ["ModelFileError", "LpySyntaxError", "UnsupportedConstructError", "ModelRunError",
           "LSystemSizeError", "model_error", "max_modules_limit", "set_module_limit",
           "check_steps"]


class ModelFileError(LSystemError):
    """A problem at a place in a model file.

    Parameters
    ----------
    message : str
        What is wrong.
    path : str or None
        The model file.
    line : int or None
        1-based line in that file, where known.
    """

    def __init__(self, message: str, path: str | os.PathLike | None = None,
                 line: int | None = None):
        self.path = None if path is None else os.fspath(path)
        self.line = line
        self.reason = message
        where = ""
        if self.path is not None:
            where = self.path + (f", line {line}" if line is not None else "") + ": "
        super().__init__(where + message)


class LpySyntaxError(ModelFileError):
    """The ``.lpy`` text is not L-Py's file syntax (a rule without ``-->`` or ``:``, a bad
    predecessor, an unbalanced successor...)."""


class UnsupportedConstructError(ModelFileError):
    """An L-Py construct that leafsurf's reader does not implement: refused rather than
    deriving a different L-string than L-Py would. ``construct`` names it."""

    def __init__(self, construct: str, path=None, line=None, hint: str = ""):
        self.construct, self.hint = construct, hint
        super().__init__(f"{construct} is not supported by leafsurf's L-Py reader"
                         + (f" ({hint})" if hint else "")
                         + "; run the model with L-Py (conda install -c conda-forge -c openalea3 "
                           "openalea.lpy)", path, line)


class ModelRunError(ModelFileError):
    """The model's own Python code failed (a syntax error, an exception in a rule, in
    ``Start``/``End``, in ``lsystem(age)``); ``error`` is the original exception."""

    def __init__(self, message: str, path=None, line=None, error: BaseException | None = None):
        self.error = error
        super().__init__(message, path, line)


class LSystemSizeError(LSystemError, LimitError):
    """A derivation would grow past the module or step limit (or the machine's memory)."""


#: a rough size of one module of a derived string in memory (object, tuple of args, floats),
#: for the estimate against the machine's memory; the old and the new string are both alive
BYTES_PER_MODULE = 400


def check_steps(steps: int, what: str = "derivation length") -> int:
    """``steps`` if it is within the step limit (:mod:`leafsurf._limits` ``'steps'``,
    environment variable ``LEAFSURF_LIMIT_STEPS``), else :class:`LSystemSizeError` before any
    work."""
    cap = int(limit("steps"))
    if int(steps) > cap:
        raise LSystemSizeError(f"{what} {int(steps):,}: more than the limit of {cap:,} "
                               "derivation steps; raise it with the environment variable "
                               f"{LIMITS['steps'].env}", limit="steps")
    return int(steps)


def say_age(exc: LSystemSizeError, age: int) -> None:
    """Put in ``exc``'s message, where it is the step limit's, the age that gave the
    derivation length ('derivation length N at age A: more than the limit ...'): a model's
    steps usually follow its age, which the user gave."""
    if exc.limit == "steps" and exc.args:
        head, sep, tail = str(exc.args[0]).partition(": more than the limit")
        if sep:
            exc.args = (f"{head} at age {age:,}{sep}{tail}", *exc.args[1:])


#: (limit, the option that gave it) of :func:`set_module_limit`, or None
_OPTION_LIMIT: tuple[int, str] | None = None


def set_module_limit(limit_: int | None, source: str = "--max-modules") -> None:
    """Make ``limit_`` the module limit of every derivation of this process that asks for
    none (``.py`` models too), named ``source`` in the messages (the command line's
    ``--max-modules``); None: back to ``LEAFSURF_LIMIT_MODULES`` or the default.

    Raises
    ------
    LSystemError
        ``limit_`` is not a whole number >= 1.
    """
    global _OPTION_LIMIT
    if limit_ is None:
        _OPTION_LIMIT = None
        return
    if isinstance(limit_, bool) or int(limit_) != limit_ or limit_ < 1:
        raise LSystemError(f"{source}: expected a positive number of modules, got {limit_}")
    _OPTION_LIMIT = (int(limit_), source)


def max_modules_limit(requested: int | None = None) -> tuple[int, str]:
    """The module limit of a derivation and what it is, for the messages.

    ``requested`` (else the ``'modules'`` limit of :mod:`leafsurf._limits`, environment
    variable ``LEAFSURF_LIMIT_MODULES``), lowered to what the machine's available memory holds
    (two strings of ``BYTES_PER_MODULE`` per module). Returns ``(limit, explanation)``.
    """
    env = LIMITS["modules"].env
    if requested is None and _OPTION_LIMIT is not None:
        requested, source = _OPTION_LIMIT
    elif requested is None:
        source = env if os.environ.get(env, "").strip() else "the default"
        requested = int(limit("modules"))
    else:
        source = "max_modules"
    requested = int(requested)
    if requested < 1:
        raise LSystemError(f"{source}: the module limit must be >= 1, got {requested}")
    how = (f"limit: {requested:,} modules per derivation, from {source}; raise it with "
           f"--max-modules N or the environment variable {env}")
    avail = available_memory()
    if avail is not None and requested * 2 * BYTES_PER_MODULE > avail:
        fits = max(1, avail // (2 * BYTES_PER_MODULE))
        return int(fits), (f"limit: {fits:,} modules, what the {avail / 2**30:.1f} GiB of "
                           f"memory available holds; asked for {requested:,} from {source}")
    return requested, how


def model_error(exc: BaseException, path: str | os.PathLike, what: str = "") -> ModelRunError:
    """One :class:`ModelRunError` for an exception raised by a user's model file ``path``:
    the file, the line of the innermost frame in that file (or the syntax error's line), the
    exception's type and message."""
    path = os.fspath(path)
    line = None
    if isinstance(exc, SyntaxError) and exc.filename and _same(exc.filename, path):
        line = exc.lineno
    else:
        for frame, lineno in traceback.walk_tb(exc.__traceback__):
            if _same(frame.f_code.co_filename, path):
                line = lineno
    detail = (exc.msg if isinstance(exc, SyntaxError) else str(exc)) or ""
    text = type(exc).__name__ + (f": {detail}" if detail else "")
    return ModelRunError((f"{what}: " if what else "") + text, path, line, exc)


def _same(a: str, b: str) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)

