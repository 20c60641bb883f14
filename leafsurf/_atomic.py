"""Atomic file writing: a file is either written completely or not touched at all.

Examples
--------
>>> import os, tempfile
>>> target = os.path.join(tempfile.mkdtemp(), "out.txt")
>>> with atomic_write(target) as fh:
...     _ = fh.write("hello\\n")
>>> from pathlib import Path
>>> Path(target).read_text()
'hello\\n'
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import tempfile
from typing import IO, Iterator

__all__ = ["atomic_write", "finite_json", "read_json", "read_csv_rows", "check_document",
           "FieldError", "field_rows", "field_number", "field_integer", "field_text",
           "field_object", "json_excerpt",
           "temporary_prefix", "stale_temporaries", "stale_in_directory",
           "remove_stale_temporaries", "remove_paths", "pid_alive"]

_MODES = ("w", "wb")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: the process umask, read once: temporary files are created 0o600 and get the permissions a
#: plain ``open(path, "w")`` would have given them (or those of the file they replace).
_UMASK = _umask()


#: a temporary's name: ``.<name>.pid<pid>.<anything>`` (a second leading dot: a temporary
#: that usd-core made of ours)
_TEMP_RE = re.compile(r"^\.+(?P<base>.+?)\.pid(?P<pid>\d+)\.")


def temporary_prefix(path: str | os.PathLike) -> str:
    """The name prefix of this process's temporaries for ``path``: ``.<name>.pid<pid>.``, so
    a temporary left by a killed writer can be told from one being written
    (:func:`stale_temporaries`)."""
    return f".{os.path.basename(os.fspath(path))}.pid{os.getpid()}."


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (on this machine)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:                   # exists, owned by someone else
        return True
    except OSError:
        return False
    return True


def stale_in_directory(directory: str | os.PathLike, base: str | None = None) -> list[str]:
    """Temporaries in ``directory`` (of writes to ``base`` only, if given) whose writer is
    gone: entries ``.<name>.pid<pid>.*`` whose pid is not alive, sorted."""
    directory = os.fspath(directory)
    try:
        entries = os.listdir(directory)
    except OSError:
        return []
    out = []
    for entry in sorted(entries):
        m = _TEMP_RE.match(entry)
        if m is None or (base is not None and m["base"] != base):
            continue
        pid = int(m["pid"])
        if pid != os.getpid() and not pid_alive(pid):
            out.append(os.path.join(directory, entry))
    return out


def stale_temporaries(path: str | os.PathLike) -> list[str]:
    """Temporaries of writes to ``path`` whose writer is gone (killed before it could remove
    them): the entries ``.<name>.pid<pid>.*`` next to ``path`` whose pid is not alive."""
    directory, base = os.path.split(os.path.abspath(os.fspath(path)))
    return stale_in_directory(directory, base)


def remove_paths(paths) -> list[str]:
    """Remove files or directories (those that cannot be removed are skipped); returns the
    removed ones."""
    import shutil

    gone = []
    for tmp in paths:
        try:
            if os.path.isdir(tmp) and not os.path.islink(tmp):
                shutil.rmtree(tmp)
            else:
                os.unlink(tmp)
        except OSError:
            continue
        gone.append(os.fspath(tmp))
    return gone


def remove_stale_temporaries(path: str | os.PathLike) -> list[str]:
    """Remove :func:`stale_temporaries` of ``path`` (files or directories); returns them."""
    return remove_paths(stale_temporaries(path))


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", *,
                 encoding: str | None = "utf-8") -> Iterator[IO]:
    """Open a temporary file next to ``path``; on success move it onto ``path``.

    The temporary file lives in the same directory (so :func:`os.replace` is an atomic rename
    on one file system); it is flushed and fsync'ed before the rename. If the ``with`` block
    raises, the temporary file is removed, ``path`` is left as it was (absent or with its old
    content) and the exception propagates. The temporary is named ``.<name>.pid<pid>.*.tmp``;
    temporaries of earlier writes to ``path`` whose process is gone (killed) are removed
    first (:func:`remove_stale_temporaries`).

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
    remove_stale_temporaries(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=temporary_prefix(path), suffix=".tmp")
    except OSError as exc:                # (named for the file asked for, not the temporary)
        why = f"no folder {directory}" if (exc.errno == errno.ENOENT
                                           and not os.path.isdir(directory)) else exc.strerror
        raise type(exc)(exc.errno, why, path) from None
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


def save_png(fig, path: str | os.PathLike, *, dpi: int) -> None:
    """Render a matplotlib figure as PNG and write it to ``path`` atomically (the whole image
    rendered first, then :func:`atomic_write`: a figure that fails to draw leaves no file,
    and no reader ever sees half of one). The figure is left open."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    with atomic_write(path, "wb") as fh:
        fh.write(buf.getvalue())


def finite_json(obj: object) -> object:
    """``obj`` (dicts, lists, tuples, numbers, strings, None) with every non-finite float
    (NaN, inf) replaced by None: JSON has no NaN, and readers other than Python's refuse the
    bare ``NaN`` that ``json.dumps`` writes. Other values are returned as they are."""
    if isinstance(obj, float):
        return obj if obj - obj == 0.0 else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v) for v in obj]
    return obj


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
    except IsADirectoryError:
        raise FormatError(f"{path}: a directory, not a JSON file") from None
    except UnicodeDecodeError as exc:
        raise FormatError(f"{path}: not a text (JSON) file: byte {exc.start} is not UTF-8 "
                          "(a binary file?)") from None
    except json.JSONDecodeError as exc:
        raise FormatError(f"{path}: not JSON ({exc})") from None
    except RecursionError:
        raise FormatError(f"{path}: not JSON this reader can take (nested too deeply)") from None


def read_csv_rows(path: str | os.PathLike, what: str, error: type | None = None
                  ) -> list[list[str]]:
    """The rows of a UTF-8 CSV file (:func:`csv.reader`; a byte-order mark, as spreadsheets
    write "CSV UTF-8", is skipped), raising ``error`` (default
    :class:`leafsurf.FormatError`) that names the file and ``what`` it is when it cannot be
    read, is not text, or is not CSV (e.g. a field over the csv module's size limit)."""
    import csv

    from ._errors import FormatError

    error = FormatError if error is None else error
    path = os.fspath(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            return list(csv.reader(fh))
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not a UTF-8 text CSV") from None
    except csv.Error as exc:
        raise error(f"{path}: not a CSV {what} ({exc})") from None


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


# ---------------------------------------------------------------------------- document fields
# The readers of leafsurf's JSON documents (fit files, templates) check each field's type and
# shape as written, so that a file edited by hand or cut short fails when it is read, with the
# file and the field named, not later with a numpy message or silently (a flat list reshaped,
# a float index truncated).

class FieldError(ValueError):
    """A field of a leafsurf JSON document of the wrong type or shape (the reader names the
    file)."""


def json_excerpt(value) -> str:
    """The first 40 characters of ``value`` as JSON, for messages."""
    import json

    return json.dumps(value, default=repr)[:40]


def field_rows(value, name: str, columns: int | None, *, integer: bool = False):
    """A JSON list as a numpy array of ``columns`` numbers per row ((n,) for None), of the
    shape as written (an empty list is (0, columns)); int64 of whole numbers where
    ``integer``."""
    import numpy as np

    if not isinstance(value, list):
        raise FieldError(f"{name}: expected a list, got {json_excerpt(value)}")
    try:
        a = np.asarray(value, float)
    except (TypeError, ValueError):
        raise FieldError(f"{name}: expected a list of numbers"
                         + ("" if columns is None else f", {columns} per row")) from None
    want = (len(value),) if columns is None else (len(value), columns)
    if a.shape != want and value:
        shape = "(n,)" if columns is None else f"(n, {columns})"
        raise FieldError(f"{name}: expected shape {shape}, got {a.shape}")
    a = a.reshape(want if value else (0,) + want[1:])
    if integer:
        if not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
            raise FieldError(f"{name}: expected whole numbers")
        return a.astype(np.int64)
    return a


def field_number(value, name: str) -> float:
    """A JSON number (not a bool, a string or null) as a float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FieldError(f"{name}: expected a number, got {json_excerpt(value)}")
    return float(value)


def field_integer(value, name: str, *, minimum: int | None = None) -> int | None:
    """A JSON integer (a whole float too), at least ``minimum``; None stays None."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or (isinstance(value, float) and not value.is_integer()):
        raise FieldError(f"{name}: expected an integer, got {json_excerpt(value)}")
    if minimum is not None and value < minimum:
        raise FieldError(f"{name}: expected an integer >= {minimum}, got {int(value)}")
    return int(value)


def field_text(value, name: str, *, none: bool = False, empty: bool = False) -> str | None:
    """A JSON string: None too where ``none``, '' only where ``empty``."""
    if value is None and none:
        return None
    if not isinstance(value, str) or (not value and not empty):
        want = "a non-empty string" if not empty else "a string"
        raise FieldError(f"{name}: expected {want}{' or null' if none else ''}, got "
                         f"{json_excerpt(value)}")
    return value


def field_object(value, name: str) -> dict:
    """A JSON object, as a new dict."""
    if not isinstance(value, dict):
        raise FieldError(f"{name}: expected an object (JSON {{...}}), got {json_excerpt(value)}")
    return dict(value)
