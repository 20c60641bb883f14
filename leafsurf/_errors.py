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
]


class LeafsurfError(Exception):
    """Root of every error leafsurf raises on purpose."""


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


class NumericalWarning(UserWarning):
    """Numerical trouble that did not stop the computation (ill-conditioned fit, ...)."""
