"""The exception hierarchy of leafsurf.

Library code raises these; only :mod:`leafsurf.cli` prints them and sets exit codes.
"""

from __future__ import annotations

__all__ = [
    "LeafsurfError",
    "OptionError",
    "ScanReadError",
    "FormatError",
    "FittingError",
    "NumericalWarning",
    "MissingDependencyError",
    "NotFoundError",
    "LimitError",
    "SkippedScanWarning",
    "option_hint",
    "cli_hint",
    "cli_wording",
    "NotOneLeafWarning",
]

#: python phrase -> command-line phrase of every hint made by :func:`option_hint`
_HINTS: dict[str, str] = {}


def option_hint(keyword: str, value: str, *, cli_value: str | None = None) -> str:
    """The phrase naming a keyword argument in a message (``frame='midrib'``), registered so
    that the command line words it as its option (``--frame midrib``: :func:`cli_wording`).

    Parameters
    ----------
    keyword : str
        The Python keyword (``'frame'``, ``'base'``).
    value : str
        Its value as Python source (``"'midrib'"``, ``"(x, y, z)"``).
    cli_value : str, optional
        The option's value on the command line (default: ``value`` without quotes).

    Examples
    --------
    >>> option_hint("frame", "'midrib'")
    "frame='midrib'"
    >>> cli_wording("use frame='midrib'")
    'use --frame midrib'
    """
    cli = cli_value if cli_value is not None else value.strip("'\"")
    return cli_hint(f"{keyword}={value}", f"--{keyword.replace('_', '-')} {cli}")


def cli_hint(python: str, cli: str) -> str:
    """Register a phrase of a message in Python's words (``clean=False``) with its command
    line's (``--no-clean``), for :func:`cli_wording`; returns ``python``.

    Examples
    --------
    >>> cli_wording("try " + cli_hint("clean=False", "--no-clean"))
    'try --no-clean'
    """
    _HINTS[python] = cli
    return python


def cli_wording(message: str) -> str:
    """``message`` with every registered :func:`option_hint` phrase in its command-line
    form."""
    for python, cli in _HINTS.items():
        message = message.replace(python, cli)
    return message


class LeafsurfError(Exception):
    """Root of every error leafsurf raises on purpose.

    ``option`` (optional, class or instance attribute): the keyword argument (and command
    line option) the error is about, e.g. ``'accuracy'``.
    """

    option: str | None = None


class OptionError(LeafsurfError, ValueError):
    """An argument or option has a bad value: the message names it (``accuracy: ...``). A
    ``ValueError`` too, as Python's convention for a bad argument value."""


class ScanReadError(LeafsurfError):
    """A scan file cannot be read: missing, empty, malformed or degenerate.

    Parameters
    ----------
    message : str
        What is wrong.
    path : str or None
        The file concerned.
    line : int or None
        1-based line number in a text file, where known.
    """

    def __init__(self, message: str, path: str | None = None, line: int | None = None):
        self.path = None if path is None else str(path)
        self.line = line
        where = ""
        if self.path is not None:
            where = f"{self.path}"
            if line is not None:
                where += f", line {line}"
            where += ": "
        super().__init__(where + message)
        self.reason = message


class FormatError(LeafsurfError):
    """A leafsurf file (fit, template, library) is malformed or of an unknown version."""


class FittingError(LeafsurfError):
    """The data cannot be fitted as asked (degenerate geometry, impossible parameter, ...)."""


class MissingDependencyError(LeafsurfError, ImportError):
    """An optional dependency (PlantGL, L-Py, laspy, ...) is needed but not installed."""


class NotFoundError(LeafsurfError, KeyError):
    """A name looked up in a collection is not there: a species or template of a library, a
    bundled scan. A ``KeyError`` (libraries are mappings), printed as its message."""

    def __str__(self) -> str:                 # KeyError's would quote the message
        return str(self.args[0]) if self.args else ""


class LimitError(LeafsurfError, ValueError):
    """A size asked for is over a limit of :mod:`leafsurf._limits` (the message says which
    and the environment variable that raises it). ``limit`` names the limit."""

    def __init__(self, message: str, *, limit: str | None = None):
        super().__init__(message)
        self.limit = limit


class SkippedScanWarning(UserWarning):
    """A scan of a batch could not be used and was skipped (``errors='skip'``): the message
    says the scan and why; ``path`` and ``error`` (the :class:`LeafsurfError`) are kept."""

    def __init__(self, message: str, path: str | None = None,
                 error: BaseException | None = None):
        super().__init__(message)
        self.path = path
        self.error = error


class DetachedPieceWarning(UserWarning):
    """The cleaning of a scan dropped a detached piece as large as a leaf's part
    (:data:`leafsurf.fitting.fit.LARGE_PIECE` of the kept points or more): a second leaf in
    the scan, or a part of this one cut off by a gap. The message says its size and what
    to do."""


class NotOneLeafWarning(UserWarning):
    """The scan may not be one leaf: its header names an organ label column that a fit of
    one leaf ignores (a labelled plant: ``leafsurf library build`` fits each leaf), or a
    large share of its points lies beyond the fitted leaf's outline
    (:data:`leafsurf.fitting.fit.BEYOND_OUTLINE`). The message says which and what to
    do."""


class StemAxisWarning(UserWarning):
    """A labelled plant's stem runs far from the up direction given (or +z): which end is
    its base, and so the order of the leaves' ranks, is then a guess. Give the scan's up
    direction (``up=``, ``--up``)."""


class NumericalWarning(UserWarning):
    """Numerical trouble that did not stop the computation (ill-conditioned fit, ...)."""
