"""Atomic file writing: a file is either written completely or not touched at all.

Examples
--------
>>> import os, tempfile
>>> target = os.path.join(tempfile.mkdtemp(), "out.txt")
>>> with atomic_write(target) as fh:
...     _ = fh.write("hello\\n")
>>> open(target).read()
'hello\\n'
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from typing import IO, Iterator

__all__ = ["atomic_write", "read_json", "check_document"]

_MODES = ("w", "wb")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: the process umask, read once: temporary files are created 0o600 and get the permissions a
#: plain ``open(path, "w")`` would have given them (or those of the file they replace).
_UMASK = _umask()


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", *,
                 encoding: str | None = "utf-8") -> Iterator[IO]:
    """Open a temporary file next to ``path``; on success move it onto ``path``.

    The temporary file lives in the same directory (so :func:`os.replace` is an atomic rename
    on one file system); it is flushed and fsync'ed before the rename. If the ``with`` block
    raises, the temporary file is removed, ``path`` is left as it was (absent or with its old
    content) and the exception propagates.

    Parameters
    ----------
    path : str or path-like
        Target file. Its directory must exist.
    mode : {'w', 'wb'}
        Text or binary.
    encoding : str or None
        Text encoding (ignored for ``'wb'``).

    Yields
    ------
    file object
        Open for writing; do not close it yourself.
    """
    if mode not in _MODES:
        raise ValueError(f"mode: {mode!r} is not one of {', '.join(map(repr, _MODES))}")
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix="." + os.path.basename(path) + ".",
                               suffix=".tmp")
    try:
        try:
            perm = os.stat(path).st_mode & 0o7777
        except FileNotFoundError:
            perm = 0o666 & ~_UMASK
        os.chmod(tmp, perm)
        kwargs = {"encoding": encoding} if mode == "w" else {}
        with os.fdopen(fd, mode, **kwargs) as fh:
            fd = -1                                   # now owned (and closed) by fh
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if fd != -1:
            os.close(fd)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def read_json(path: str | os.PathLike) -> object:
    """Load a JSON file, raising :class:`leafsurf.FormatError` that names the file when it
    is missing or not JSON."""
    import json

    from ._errors import FormatError

    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except FileNotFoundError:
        raise FormatError(f"{path}: no such file") from None
    except json.JSONDecodeError as exc:
        raise FormatError(f"{path}: not JSON ({exc})") from None


def check_document(d: object, *, format: str, version: int, fields, path: str | None,
                   what: str) -> str:
    """Check a loaded leafsurf JSON document's ``format`` tag, ``version`` and required
    ``fields``; raise :class:`leafsurf.FormatError` naming the file otherwise. Returns the
    ``"path: "`` prefix for further messages."""
    from ._errors import FormatError

    where = f"{path}: " if path else ""
    if not isinstance(d, dict) or d.get("format") != format:
        raise FormatError(f"{where}not a leafsurf {what} (format != {format!r})")
    if d.get("version") != version:
        raise FormatError(f"{where}unknown {what} version {d.get('version')!r}; this leafsurf "
                          f"reads version {version}")
    missing = [k for k in fields if k not in d]
    if missing:
        raise FormatError(f"{where}missing field(s) {', '.join(missing)}")
    return where
