"""Reading and writing leaf scans as point clouds.

A scan is read into a :class:`PointCloud`: an ``(n, 3)`` float64 array of points in the scan's
own units plus a little metadata (units, source file, which text columns were read). Every
supported format is in one registry, :data:`FORMATS`, mapping a format name to its file
extensions, its reader and (where there is one) its writer; :func:`formats` lists them.

Every reader ends in the same checks, so a scan that leafsurf accepts has at least
:data:`MIN_POINTS` finite points that are neither all coincident nor all on one line. Bad input
raises :class:`~leafsurf._errors.ScanReadError` naming the file and, for text, the 1-based line.

Examples
--------
>>> import os, tempfile
>>> import numpy as np
>>> from leafsurf.scans.synthetic import synthetic_leaf
>>> path = os.path.join(tempfile.mkdtemp(), "leaf.xyz")
>>> write_scan(path, PointCloud(synthetic_leaf(n=50).points, units="mm"))
>>> cloud = read_scan(path, units="mm")
>>> cloud.points.shape, cloud.units
((50, 3), 'mm')
>>> sorted(formats())
['las', 'npy', 'pcd', 'ply', 'text']
"""

from __future__ import annotations

import dataclasses
import functools
import io
import os
import re
import sys
from dataclasses import dataclass
from functools import cached_property
from typing import Callable, NamedTuple, Sequence

import numpy as np

from .._atomic import atomic_write
from .._errors import MissingDependencyError, OptionError, ScanReadError
from .._tol import tol
from .._validate import check_array, check_choice
from ..units import length_unit

__all__ = [
    "MIN_POINTS",
    "MAX_COORDINATE",
    "MIN_EXTENT",
    "FAR_FACTOR",
    "PointCloud",
    "ScanFormat",
    "FORMATS",
    "READERS",
    "WRITERS",
    "register_format",
    "formats",
    "read_scan",
    "write_scan",
    "check_scan_points",
]

#: fewest points a scan may have to be accepted.
MIN_POINTS = 10
#: largest coordinate magnitude (scan units) a scan may have: far beyond any leaf in any
#: length unit, and far enough from float64's overflow (1e308) for squared distances
MAX_COORDINATE = 1e12
#: smallest extent (largest side of the bounding box, scan units) a scan may have
MIN_EXTENT = 1e-12
#: a point this many times the scan's size away from the others is a corrupt value
FAR_FACTOR = 1e6


# --------------------------------------------------------------------------------------------
# the core type
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class PointCloud:
    """A scanned point cloud: points plus metadata. Immutable; derived values are cached.

    Parameters
    ----------
    points : (n, 3) float
        Points (x, y, z) in scan units. Stored as a read-only float64 copy-free view where
        possible.
    units : str or None
        Length unit of the coordinates ('mm', 'm', 'millimetres', ...), stored as its
        :func:`leafsurf.units.unit_key` ('mm'); None means unknown. Anything that is not a
        length unit is refused (:func:`leafsurf.units.length_unit`).
    source : str or None
        Path of the file the points came from.
    columns : (3,) tuple of int or None
        For text and ``.npy`` scans, the 0-based columns read as x, y, z.

    Examples
    --------
    >>> cloud = PointCloud([[0, 0, 0], [2, 1, 0], [0, 3, 1]], units="mm")
    >>> len(cloud), cloud.extent.tolist()
    (3, [2.0, 3.0, 1.0])
    """

    points: np.ndarray
    units: str | None = None
    source: str | None = None
    columns: tuple[int, int, int] | None = None

    def __post_init__(self):
        pts = check_array(self.points, "points", (None, 3))
        if pts.flags.writeable:
            pts = pts.copy() if pts is self.points else pts
            pts.flags.writeable = False
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "units", length_unit(self.units))
        if self.source is not None:
            object.__setattr__(self, "source", os.fspath(self.source))
        if self.columns is not None:
            object.__setattr__(self, "columns", tuple(int(c) for c in self.columns))

    def __len__(self) -> int:
        return len(self.points)

    def __repr__(self) -> str:
        units = self.units or "unknown units"
        src = f", source={self.source!r}" if self.source else ""
        return f"PointCloud({len(self)} points, {units}{src})"

    @cached_property
    def bounds(self) -> np.ndarray:
        """(2, 3) float: per-axis minimum (row 0) and maximum (row 1), scan units."""
        if len(self) == 0:
            return np.full((2, 3), np.nan)
        return np.vstack([self.points.min(axis=0), self.points.max(axis=0)])

    @cached_property
    def extent(self) -> np.ndarray:
        """(3,) float: size of the axis-aligned bounding box along x, y, z, scan units."""
        return self.bounds[1] - self.bounds[0]

    @cached_property
    def centroid(self) -> np.ndarray:
        """(3,) float: mean of the points, scan units."""
        return self.points.mean(axis=0)

    def subset(self, keep: np.ndarray) -> "PointCloud":
        """A new cloud with the points selected by a boolean mask or index array ``keep``;
        the metadata is kept."""
        return dataclasses.replace(self, points=self.points[np.asarray(keep)])


# --------------------------------------------------------------------------------------------
# checks shared by all readers
# --------------------------------------------------------------------------------------------

def check_scan_points(points: np.ndarray, path: str | None = None, *,
                      line_of: Callable[[int], int] | None = None) -> np.ndarray:
    """Check that ``points`` make a usable scan, or raise :class:`ScanReadError`.

    A usable scan has at least :data:`MIN_POINTS` points, all finite, within
    :data:`MAX_COORDINATE` of the origin, with no point :data:`FAR_FACTOR` times the scan's
    size away from the others (a corrupt value), spanning at least :data:`MIN_EXTENT`, and
    neither all coincident nor all collinear. Degeneracy is judged from the singular values
    of the centred points: their RMS spread across the principal direction must exceed
    ``tol.degenerate`` times the cloud's extent (the largest side of its bounding box).

    Parameters
    ----------
    points : (n, 3) float
        Candidate points, scan units.
    path : str or None
        File named in the error.
    line_of : callable, optional
        ``line_of(row)``: the 1-based line of the 0-based point ``row`` in a text file, for
        the error.

    Returns
    -------
    (n, 3) float64
        ``points`` unchanged.

    Examples
    --------
    >>> from leafsurf.scans.synthetic import synthetic_leaf
    >>> pts = synthetic_leaf(n=50).points
    >>> check_scan_points(pts * 1e-300)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    leafsurf._errors.ScanReadError: the scan spans only ... scan units (x ...), less than the 1e-12 leafsurf accepts: are the units right?
    """
    def line(row: int) -> int | None:
        return None if line_of is None else line_of(row)

    n = len(points)
    if n == 0:
        raise ScanReadError("no points", path)
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        row = int(np.flatnonzero(~finite)[0])
        raise ScanReadError(f"non-finite coordinate (NaN or inf) at point {row}; "
                            f"{int(np.count_nonzero(~finite))} point(s) affected", path,
                            line(row))
    if n < MIN_POINTS:
        raise ScanReadError(f"only {n} point(s); a scan needs at least {MIN_POINTS}", path)
    far = _far_points(points)
    if far is not None:
        rows, size = far
        row = int(rows[0])
        raise ScanReadError(
            f"{len(rows)} point(s) lie more than {FAR_FACTOR:.0e} times the scan's size "
            f"({_g(size)} scan units) from the others, first point {row} at "
            f"({', '.join(_g(v) for v in points[row])}): a corrupt value or a stray point; "
            "remove it from the file", path, line(row))
    big = np.abs(points).max(axis=1)
    if big.max() > MAX_COORDINATE:
        row = int(np.argmax(big))
        raise ScanReadError(
            f"coordinates up to {_g(big[row])} (point {row}), beyond the "
            f"{MAX_COORDINATE:.0e} scan units from the origin leafsurf accepts: are the units "
            "right?", path, line(row))
    sides = np.ptp(points, axis=0)
    extent = float(sides.max())
    if extent == 0.0:
        raise ScanReadError(f"all {n} points coincide{float32_note(points)}", path)
    if extent <= tol.degenerate * float(np.abs(points).max()):
        raise ScanReadError(
            f"the scan spans only {_g(extent)} scan units but lies {_g(np.abs(points).max())} "
            f"from the origin, less than {tol.degenerate:.0e} of that distance: too "
            "little for accurate geometry in floating point; subtract an offset from the "
            "coordinates (or use finer units)", path)
    if extent < MIN_EXTENT:
        raise ScanReadError(
            f"the scan spans only {_g(extent)} scan units (x {_g(sides[0])}, y "
            f"{_g(sides[1])}, z {_g(sides[2])}), less than the {MIN_EXTENT:.0e} leafsurf "
            "accepts: are the units right?", path)
    sv = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if sv[1] / np.sqrt(n) <= tol.degenerate * extent:
        raise ScanReadError(f"all {n} points are collinear (on one line): not a surface"
                            f"{float32_note(points)}", path)
    return points


def float32_note(points: np.ndarray) -> str:
    """Why points may have collapsed onto a line or a point: ``'; the coordinates are float32
    values ...'`` when every coordinate is a float32 value and float32's spacing at their
    distance from the origin is over 1e-3 of the scan's size (a scan in metres at UTM
    offsets, stored as float32, keeps 2 distinct x); else ``''``."""
    pts = np.asarray(points, np.float64)
    if len(pts) == 0:
        return ""
    far = float(np.abs(pts).max())
    size = float(np.ptp(pts, axis=0).max())
    step = float(np.spacing(np.float32(far)))
    if step <= 1e-3 * size or not np.array_equal(pts.astype(np.float32), pts):
        return ""
    return (f"; the coordinates are float32 values (about 7 significant digits), which "
            f"{_g(far)} from the origin are {_g(step)} apart while the points span {_g(size)}: "
            "too coarse for the leaf; store them as float64 (double), or subtract an offset "
            "(the plot's origin) before storing float32")


def _g(value: float) -> str:
    return f"{float(value):.3g}"


def _far_points(points: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Points :data:`FAR_FACTOR` times the scan's size away from the others, where the size
    is the largest distance from the coordinate-wise median among the nearest 90 % of the
    points (both from a regular subsample of about 4096 points, for speed). Returns (their rows, the size), or None if there are none (or they are most of
    the scan: then the scan has no core to measure from). Computed in a scale-free way, so
    that a point at 1e300 does not overflow."""
    step = max(1, len(points) // 4096)              # the median of a regular subsample
    sample = points[::step]
    med = np.median(sample, axis=0)
    size = float(np.quantile(np.abs(sample - med).max(axis=1), 0.9))   # Chebyshev: no overflow
    if size == 0.0:                 # most points coincide: the other checks judge that
        return None
    lo, hi = points.min(axis=0), points.max(axis=0)
    if np.all(hi - med <= FAR_FACTOR * size) and np.all(med - lo <= FAR_FACTOR * size):
        return None                                 # the common case: one cheap pass
    dev = np.abs(points - med).max(axis=1)
    far = np.flatnonzero(dev > FAR_FACTOR * size)
    if len(far) == 0 or len(far) > 0.1 * len(points):
        return None
    return far, size


def _pick_columns(columns, ncols: int, path, line) -> tuple[int, int, int]:
    if columns is None:
        columns = (0, 1, 2)
    try:
        cols = tuple(int(c) for c in columns) if not isinstance(columns, str) else ()
    except (TypeError, ValueError):
        cols = ()
    if len(cols) != 3 or len(set(cols)) != 3 or min(cols) < 0:
        raise OptionError(f"columns: expected 3 distinct non-negative column indices, "
                         f"got {columns!r}")
    if max(cols) >= ncols:
        raise ScanReadError(f"columns={cols} asks for column {max(cols)} (0-based) but there "
                            f"are only {ncols} column(s)", path, line)
    return cols


# --------------------------------------------------------------------------------------------
# text: .xyz .txt .csv .asc
# --------------------------------------------------------------------------------------------

def _unquote(field: bytes) -> bytes:
    """A field without the double quotes a spreadsheet may put around it (``"1.5"``)."""
    if len(field) >= 2 and field[:1] == b'"' and field[-1:] == b'"':
        return field[1:-1].strip()
    return field


def _fields(line: bytes, sep: bytes | None) -> list[bytes]:
    """The fields of one text line: separated by ``sep`` (b',' or b';', then stripped) or,
    with None, by whitespace; double quotes around a field removed."""
    if sep:
        fields = [_unquote(f.strip()) for f in line.split(sep)]
        return [] if fields == [b""] else fields
    return [_unquote(f) for f in line.split()]


def _line_sep(line: bytes) -> bytes | None:
    """A data line's separator: b';' if it has one, else b',' if it has one, else None
    (whitespace)."""
    return b";" if b";" in line else (b"," if b"," in line else None)


def header_names(line: bytes | None, sep: bytes | None) -> tuple[str, ...]:
    """The column names a header line gives (``#`` or ``//`` before them dropped), split
    as the data lines below it are (``sep``, see :func:`_fields`; with whitespace data,
    commas and semicolons separate names too); empty without a line.

    Examples
    --------
    >>> header_names(b"# x y z label", None), header_names(b'"id","x","y","z"', b",")
    (('x', 'y', 'z', 'label'), ('id', 'x', 'y', 'z'))
    """
    if line is None:
        return ()
    text = line.strip().lstrip(b"#/").strip()
    if sep is None:
        text = text.replace(b",", b" ").replace(b";", b" ")
    return tuple(f.decode("utf-8", errors="replace") for f in _fields(text, sep))


def xyz_columns(names: Sequence[str]) -> tuple[int, int, int] | None:
    """The columns a header names x, y and z (case-insensitive, each exactly once), or
    None."""
    lower = [n.lower() for n in names]
    if all(lower.count(c) == 1 for c in "xyz"):
        return lower.index("x"), lower.index("y"), lower.index("z")
    return None


def _is_number(field: bytes) -> bool:
    if not field or b"_" in field:          # float() accepts 1_000, numpy does not
        return False
    try:
        float(field)
    except ValueError:
        return False
    return True


#: a number with a Fortran double-precision exponent (1.5D+02), which numpy does not read
_FORTRAN_NUMBER = re.compile(rb"(?<![\w.])[-+]?(\d+\.?\d*|\.\d+)[dD][-+]?\d+(?![\w.])")

#: leading bytes of files that are not plain text, and what they are
_NOT_TEXT = {b"\x1f\x8b": "a gzip-compressed file: decompress it first (gunzip)",
             b"PK\x03\x04": "a zip archive: extract the scan from it first",
             b"\xff\xfe": "UTF-16 text: save it as UTF-8 (or ASCII)",
             b"\xfe\xff": "UTF-16 text: save it as UTF-8 (or ASCII)"}


def _refuse_non_text(data: bytes, path: str) -> None:
    """Raise :class:`ScanReadError` naming what ``data`` is if it is not plain text."""
    for magic, what in _NOT_TEXT.items():
        if data.startswith(magic):
            raise ScanReadError(f"not a text scan: {what}", path)
    if b"\x00" in data[:4096]:
        raise ScanReadError("not a text scan: binary data (NUL bytes); is the file's "
                            "extension right?", path)


def _xyz_for(columns, header: bytes | None, sep: bytes | None) -> tuple[int, ...]:
    """The x, y, z columns a data line is judged by: ``columns`` if given, else those the
    header line names, else the first three."""
    if columns is not None:
        return tuple(columns)
    return xyz_columns(header_names(header, sep)) or (0, 1, 2)


def _split_header(data: bytes, columns=None) -> tuple[int, int, bytes | None]:
    """Skip the leading header lines: blank, or without numbers in the x, y, z columns
    (``columns``, else those the last header line names, else the first three: the other
    columns of a data line may hold anything, ids or class names).

    Returns the byte offset of the first data line, the number of lines skipped and the
    last non-blank header line (None without one).
    """
    offset = 0
    skipped = 0
    header = None
    while offset < len(data):
        end = data.find(b"\n", offset)
        end = len(data) if end < 0 else end
        line = data[offset:end]
        sep = _line_sep(line)
        fields = _fields(line, sep)
        if fields:
            picked = [fields[c] for c in _xyz_for(columns, header, sep) if c < len(fields)]
            if picked and all(_is_number(f) for f in picked):
                break
            header = line
        offset = end + 1
        skipped += 1
    return offset, skipped, header


def _data_lines(body: bytes, first_line: int, sep: bytes | None):
    """Yield (1-based line number, fields) for the lines of ``body`` that are neither blank
    nor comments (``#`` first)."""
    for i, raw in enumerate(body.split(b"\n")):
        if raw.lstrip().startswith(b"#"):
            continue
        fields = _fields(raw, sep)
        if fields:
            yield first_line + i, fields


def _find_bad_line(body: bytes, first_line: int, path: str, ncols: int,
                   sep: bytes | None, columns: Sequence[int] | None = None) -> None:
    """Raise the ScanReadError for the first malformed line (slow; only after a failure):
    a field of ``columns`` (default: every field) that is not a number, or a line of
    another number of fields than ``ncols``. Returns when there is none."""
    for line, fields in _data_lines(body, first_line, sep):
        check = range(len(fields)) if columns is None else [c for c in columns
                                                            if c < len(fields)]
        for j in check:
            f = fields[j]
            if not _is_number(f):
                what = "empty field" if not f else \
                    f"non-numeric field {f.decode('utf-8', errors='replace')!r}"
                raise ScanReadError(f"{what} (field {j + 1})", path, line)
        if len(fields) != ncols:
            raise ScanReadError(f"{len(fields)} fields, expected {ncols} "
                                "(inconsistent column count)", path, line)


def _line_of_row(body: bytes, first_line: int, row: int, sep: bytes | None) -> int:
    """1-based line number of the ``row``-th (0-based) data line."""
    for k, (line, _) in enumerate(_data_lines(body, first_line, sep)):
        if k == row:
            return line
    raise IndexError(row)   # pragma: no cover


class TextTable(NamedTuple):
    """A text scan split into its header and its numeric body (:func:`text_table`)."""

    path: str
    data: bytes          # the whole file, without a UTF-8 byte-order mark
    offset: int          # where the body starts in ``data``
    skipped: int         # header lines before it
    body: bytes
    sep: bytes | None    # b";", b"," or None (whitespace)
    ncols: int           # fields on the body's first line
    first_line: int      # 1-based line number of the body's first line
    names: tuple[str, ...]          # the last header line's column names (() without one)
    columns: tuple[int, int, int]   # x, y, z: as asked, else as named, else 0, 1, 2

    def values(self, columns: Sequence[int]) -> np.ndarray:
        """The body's ``columns`` as an (n, len(columns)) float64 array. Only they must be
        numbers (other columns may hold anything, every line the same number of fields);
        :class:`ScanReadError` names the first bad line."""
        cols = [int(c) for c in columns]
        opts = dict(dtype=np.float64, delimiter=self.sep.decode() if self.sep else None,
                    comments="#", ndmin=2, quotechar='"')
        try:                       # (the common case: every field a number, in one pass)
            return np.loadtxt(io.BytesIO(self.body), **opts)[:, cols]
        except ValueError:
            pass
        _find_bad_line(self.body, self.first_line, self.path, self.ncols, self.sep, cols)
        try:                       # other columns that are not numbers: left unparsed
            return np.loadtxt(io.BytesIO(self.body), usecols=cols, **opts)
        except ValueError as exc:
            raise ScanReadError(f"cannot parse the numbers ({exc})", self.path) from None


def text_table(path: str, columns: Sequence[int] | None = None) -> TextTable:
    """Split a text scan into header and body and find its separator, column count and x,
    y, z columns (the first steps of :func:`read_text`, shared with the labelled-plant
    reader). The header is told from the data by ``columns`` (see :func:`_split_header`).

    Raises
    ------
    ScanReadError
        An empty file, or no numeric data after the header.
    OptionError
        Malformed ``columns``.
    """
    if columns is not None:
        columns = _pick_columns(columns, sys.maxsize, path, None)
    with open(path, "rb") as fh:
        data = fh.read()
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    if not data or data.isspace():
        raise ScanReadError("empty file", path)
    _refuse_non_text(data, path)
    if b"\n" not in data and b"\r" in data:      # classic Mac OS line ends (CR only)
        data = data.replace(b"\r", b"\n")
    offset, skipped, header = _split_header(data, columns)
    body = data[offset:]
    if not body or body.isspace():
        fortran = _FORTRAN_NUMBER.search(data)
        if fortran:
            raise ScanReadError(
                f"numbers written with a Fortran D exponent ({fortran.group().decode()}); "
                "write them with E (1.5E+02) and read the file again", path)
        raise ScanReadError(f"no numeric data after {skipped} header line(s)", path)
    first_line = skipped + 1
    end = body.find(b"\n")
    first = body if end < 0 else body[:end]
    sep = _line_sep(first)
    ncols = len(_fields(first, sep))
    names = header_names(header, sep)
    cols = columns if columns is not None else (xyz_columns(names) or (0, 1, 2))
    return TextTable(path, data, offset, skipped, body, sep, ncols, first_line, names, cols)


def _read_text(path: str, columns) -> tuple[np.ndarray, tuple[int, int, int], TextTable]:
    """:func:`read_text`, and the :class:`TextTable` it read."""
    table = text_table(path, columns)
    body, sep, ncols, first_line = table.body, table.sep, table.ncols, table.first_line
    if ncols < 3:
        raise ScanReadError(f"only {ncols} column(s); need at least 3 (x y z)", path,
                            first_line)
    cols = _pick_columns(table.columns, ncols, path, first_line)
    pts = np.ascontiguousarray(table.values(cols))
    finite = np.isfinite(pts).all(axis=1)
    if not finite.all():
        row = int(np.flatnonzero(~finite)[0])
        raise ScanReadError(f"non-finite coordinate (NaN or inf); "
                            f"{int(np.count_nonzero(~finite))} point(s) affected", path,
                            _line_of_row(body, first_line, row, sep))
    return pts, cols, table


def read_text(path: str, *, columns: Sequence[int] | None = None
              ) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Read a whitespace-, comma- or semicolon-separated text scan.

    The x, y, z columns are ``columns``, else those the header's last line names ``x``,
    ``y``, ``z`` (in any case: ``id,x,y,z`` reads columns 1, 2, 3; ``z,y,x`` reverses
    them), else the first three. Leading lines that are blank or without numbers in those
    columns are a header and are skipped; blank lines are ignored everywhere. Every other
    line must hold the same number (at least 3) of fields, separated by semicolons if the
    first data line has one, else by commas if it has one, else by whitespace; the x, y, z
    fields must be numbers (decimal points; double quotes around them are dropped), the
    other columns (normals, colour, ids, class names) are ignored. Parsing is numpy's C
    reader (about 1 s for 10**6 lines); a line-by-line pass runs only to locate an error
    or when the other columns are not all numbers.

    Parameters
    ----------
    path : str
        The file.
    columns : (3,) sequence of int or None
        0-based columns holding x, y, z; default: as the header names them, else (0, 1, 2).

    Returns
    -------
    points : (n, 3) float64
        Scan units, all finite.
    columns : (3,) tuple of int
        The columns read.

    Raises
    ------
    ScanReadError
        Empty file, no data, non-numeric or empty x, y or z field, fewer than 3 or
        inconsistent columns, NaN or inf; the message names the file and the 1-based line.
    """
    pts, cols, _ = _read_text(path, columns)
    return pts, cols


# --------------------------------------------------------------------------------------------
# binary formats
# --------------------------------------------------------------------------------------------

def _check_npy_size(path: str) -> None:
    """Refuse a ``.npy`` file whose header declares more data than the file holds (a
    header claiming shape (10**11, 3) in a 41 kB file was an 'out of memory' naming no
    file): ScanReadError naming the file, before anything is allocated. A malformed header
    raises numpy's ValueError."""
    fmt = np.lib.format
    with open(path, "rb") as fh:
        version = fmt.read_magic(fh)
        if version == (1, 0):
            shape, _, dtype = fmt.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, _, dtype = fmt.read_array_header_2_0(fh)
        else:           # (3.0 has no public reader; np.load refuses any other version)
            return
        offset = fh.tell()
    if dtype.hasobject:
        raise ScanReadError(f"the array holds Python objects (dtype {dtype}), not numbers",
                            path)
    need = dtype.itemsize
    for side in shape:
        need *= int(side)
    have = os.path.getsize(path) - offset
    if need > have:
        raise ScanReadError(f"the .npy header declares an array of shape {tuple(shape)} and "
                            f"dtype {dtype} ({need:,} bytes), but the file holds {have:,} "
                            "bytes of data: truncated or corrupt", path)


def read_npy(path: str, *, columns: Sequence[int] | None = None
             ) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Read an ``(n, >=3)`` numeric ``.npy`` array; ``columns`` picks x, y, z (default 0, 1, 2).

    Returns
    -------
    points : (n, 3) float64
    columns : (3,) tuple of int
    """
    try:
        _check_npy_size(path)
        arr = np.load(path, mmap_mode="r", allow_pickle=False)   # (only x, y, z are copied)
    except (ValueError, OSError, EOFError) as exc:
        raise ScanReadError(f"not a readable .npy array ({exc})", path) from None
    if arr.dtype.kind not in "iuf" or arr.ndim != 2 or arr.shape[1] < 3:
        raise ScanReadError(f"expected a numeric (n, >=3) array, got dtype {arr.dtype} and "
                            f"shape {arr.shape}", path)
    cols = _pick_columns(columns, arr.shape[1], path, None)
    return np.ascontiguousarray(arr[:, cols], dtype=np.float64), cols


def ply_xyz(vertex: np.ndarray, path: str) -> np.ndarray:
    """The (n, 3) float64 x, y, z of a PLY vertex element's records: the properties ``x``,
    ``y``, ``z``, or where one is missing its upper-case name (``X``) when exactly one
    property has that name in any case; else ScanReadError listing the properties there
    are."""
    names = vertex.dtype.names or ()
    picked, missing = [], []
    for c in "xyz":
        same = [n for n in names if n.lower() == c]
        name = c if c in names else (same[0] if len(same) == 1 else None)
        (picked if name else missing).append(name or c)
    if missing:
        raise ScanReadError(f"PLY vertex element lacks propert{'ies' if len(missing) > 1 else 'y'}"
                            f" {', '.join(missing)} (it has {', '.join(names) or 'none'})",
                            path)
    return np.column_stack([np.asarray(vertex[c], dtype=np.float64) for c in picked])


def read_ply(path: str) -> tuple[np.ndarray, str | None]:
    """Read the x, y, z vertex properties of an ascii or binary PLY file (with plyfile;
    ``X Y Z`` too, :func:`ply_xyz`).

    A header comment ``units <name>`` (as written by :func:`write_ply`) gives the units.

    Returns
    -------
    points : (n, 3) float64
    units : str or None
    """
    pts, units, _ = _read_ply(path)
    return pts, units


def ply_vertices(path: str):
    """A PLY file (plyfile's ``PlyData``) and its vertex element's records, or ScanReadError
    naming the file: not readable, or without a vertex element."""
    import plyfile

    try:
        ply = plyfile.PlyData.read(path)
    except Exception as exc:     # plyfile raises several types for malformed files
        raise ScanReadError(f"not a readable PLY file ({exc})", path) from None
    if "vertex" not in ply:
        raise ScanReadError("PLY file has no 'vertex' element", path)
    return ply, ply["vertex"].data


def _read_ply(path: str) -> tuple[np.ndarray, str | None, np.ndarray]:
    """:func:`read_ply`, and the vertex element's records."""
    ply, vertex = ply_vertices(path)
    pts = ply_xyz(vertex, path)
    units = None
    for comment in ply.comments:
        words = comment.split()
        if len(words) == 2 and words[0].lower() == "units":
            units = words[1]
    return pts, units, vertex


def _file_units(units: str | None, where: str, path: str) -> str | None:
    """Units a file declares (``where``: how), as :func:`leafsurf.units.length_unit` keys
    them, or ScanReadError naming the file and where they came from."""
    from .._errors import option_hint

    try:
        return length_unit(units)
    except OptionError:
        from ..units import UNITS

        raise ScanReadError(
            f"units {units!r} ({where}) is not a length unit leafsurf knows "
            f"({', '.join(UNITS)}, or spelled out); give the scan's units yourself, e.g. "
            f"{option_hint('units', repr('mm'))}", path) from None


_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4",
              ("I", 8): "i8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}
_PCD_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT",
             "POINTS", "DATA")


def _parse_pcd_header(fh, path: str) -> tuple[dict[str, list[str]], int]:
    header: dict[str, list[str]] = {}
    nline = 0
    while True:
        raw = fh.readline()
        nline += 1
        if not raw:
            raise ScanReadError("PCD header ends before its DATA line", path, nline)
        words = raw.decode("latin-1").split()
        if not words or words[0].startswith("#"):
            continue
        key = words[0].upper()
        if key not in _PCD_KEYS:
            raise ScanReadError(f"unknown PCD header entry {words[0]!r}", path, nline)
        header[key] = words[1:]
        if key == "DATA":
            return header, nline


def _pcd_compressed_xyz(data: bytes, npts: int, fields: list[str], dtype: np.dtype,
                        path: str) -> np.ndarray:
    """x, y, z of PCD ``DATA binary_compressed``: two little-endian uint32 (compressed and
    uncompressed size), then one LZF block holding the fields one after the other (all the
    points' first field, then all their second, ...), as PCL writes it."""
    try:
        import lzf
    except ImportError:
        raise ScanReadError("reading PCD 'DATA binary_compressed' needs the LZF codec: pip "
                            "install python-lzf (or leafsurf[pcd])", path) from None
    if len(data) < 8:
        raise ScanReadError("binary_compressed PCD data is truncated: no size words", path)
    packed, unpacked = (int(v) for v in np.frombuffer(data[:8], "<u4"))
    need = npts * dtype.itemsize
    if unpacked != need:
        raise ScanReadError(f"binary_compressed PCD: {unpacked} bytes uncompressed, but "
                            f"{npts} points of {dtype.itemsize} bytes are {need}", path)
    if len(data) - 8 < packed:
        raise ScanReadError(f"binary_compressed PCD data is truncated: {len(data) - 8} "
                            f"bytes for a block of {packed}", path)
    try:
        raw = lzf.decompress(data[8:8 + packed], unpacked) if unpacked else b""
    except ValueError:
        raw = None
    if raw is None or len(raw) != unpacked:
        raise ScanReadError("binary_compressed PCD data is corrupt (LZF block does not "
                            f"decompress to {unpacked} bytes)", path)
    starts = np.cumsum([0] + [dtype[i].itemsize * npts for i in range(len(fields))])
    cols = []
    for c in "xyz":
        i = fields.index(c)
        cols.append(np.frombuffer(raw, dtype[i], count=npts, offset=int(starts[i])))
    return np.column_stack(cols).astype(np.float64) if npts else np.empty((0, 3))


def read_pcd(path: str) -> np.ndarray:
    """Read the x, y, z fields of a PCL ``.pcd`` file (DATA ascii, binary or
    binary_compressed; the last needs the ``python-lzf`` package).

    Points with a non-finite x, y or z are dropped: in PCL they mark "no return" (an organised
    cloud from a depth camera stores one point per pixel).

    Returns
    -------
    (n, 3) float64
        The finite points, scan units.
    """
    with open(path, "rb") as fh:
        if not fh.read(1):
            raise ScanReadError("empty file", path)
        fh.seek(0)
        head, nhead = _parse_pcd_header(fh, path)
        rest = fh.read()
    try:
        fields = head["FIELDS"]
        sizes = [int(s) for s in head["SIZE"]]
        types = [t.upper() for t in head["TYPE"]]
        counts = [int(c) for c in head.get("COUNT", ["1"] * len(fields))]
        npts = int(head["POINTS"][0]) if "POINTS" in head else (
            int(head["WIDTH"][0]) * int(head.get("HEIGHT", ["1"])[0]))
        kind = head["DATA"][0].lower()
    except (KeyError, IndexError, ValueError) as exc:
        raise ScanReadError(f"malformed PCD header ({exc!r})", path) from None
    if not (len(fields) == len(sizes) == len(types) == len(counts)):
        raise ScanReadError("PCD header: FIELDS, SIZE, TYPE and COUNT differ in length", path)
    missing = [c for c in "xyz" if c not in fields]
    if missing:
        raise ScanReadError(f"PCD file has no field(s) {', '.join(missing)}", path)
    try:
        dtype = np.dtype([(f"{name}_{i}", "<" + _PCD_TYPES[(t, s)], (c,) if c > 1 else ())
                          for i, (name, s, t, c) in enumerate(zip(fields, sizes, types, counts))])
    except KeyError as exc:
        raise ScanReadError(f"PCD header: unsupported TYPE/SIZE {exc.args[0]}", path) from None
    offsets = np.cumsum([0] + counts)
    col = {name: int(offsets[i]) for i, name in enumerate(fields)}
    if kind == "ascii":
        ncols = int(offsets[-1])
        try:
            values = np.loadtxt(io.BytesIO(rest), dtype=np.float64, comments=None, ndmin=2)
            if values.size and values.shape[1] != ncols:
                raise ValueError("column count")
        except ValueError as exc:
            _find_bad_line(rest, nhead + 1, path, ncols, False)
            raise ScanReadError(f"cannot parse the numbers ({exc})", path) from None
        pts = values[:, [col["x"], col["y"], col["z"]]] if values.size else np.empty((0, 3))
    elif kind == "binary":
        if len(rest) < npts * dtype.itemsize:
            raise ScanReadError(f"binary PCD data is truncated: {len(rest)} bytes for "
                                f"{npts} points of {dtype.itemsize} bytes", path)
        rec = np.frombuffer(rest, dtype=dtype, count=npts)
        pts = np.column_stack([rec[f"{c}_{fields.index(c)}"] for c in "xyz"]).astype(np.float64)
    elif kind == "binary_compressed":
        pts = _pcd_compressed_xyz(rest, npts, fields, dtype, path)
    else:
        raise ScanReadError(f"unknown PCD DATA kind {kind!r}", path)
    if kind == "ascii" and len(pts) != npts:
        raise ScanReadError(f"header declares {npts} points, found {len(pts)}", path)
    return pts[np.isfinite(pts).all(axis=1)]


def _import_laspy():
    try:
        import laspy
    except ImportError:
        raise MissingDependencyError(
            "reading LAS/LAZ scans needs laspy: pip install leafsurf[las] "
            "(or pip install laspy; for .laz also pip install lazrs)") from None
    return laspy


def read_las(path: str) -> np.ndarray:
    """Read the scaled x, y, z of a LAS or LAZ file (needs the optional ``laspy``).

    Returns
    -------
    (n, 3) float64
        Coordinates in the file's units (often metres, not declared by leafsurf).
    """
    laspy = _import_laspy()
    try:
        las = laspy.read(path)
    except Exception as exc:   # laspy raises LaspyException and others
        hint = ("; reading .laz needs a LAZ backend: pip install lazrs"
                if path.lower().endswith(".laz") and "laz" in str(exc).lower() else "")
        raise ScanReadError(f"not a readable LAS/LAZ file ({exc}){hint}", path) from None
    return np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)]
                           ).astype(np.float64)


# --------------------------------------------------------------------------------------------
# writers
# --------------------------------------------------------------------------------------------

def write_text(path: str, cloud: PointCloud) -> None:
    """Write ``x y z`` per line (``.csv``: comma-separated with an ``x,y,z`` header), with 17
    significant digits so that a read gives back the same float64 values."""
    csv = path.lower().endswith(".csv")
    sep = "," if csv else " "
    with atomic_write(path, "w") as fh:
        if csv:
            fh.write("x,y,z\n")
        np.savetxt(fh, cloud.points, fmt="%.17g", delimiter=sep)


def write_npy(path: str, cloud: PointCloud) -> None:
    """Write the ``(n, 3)`` float64 points as ``.npy``."""
    with atomic_write(path, "wb") as fh:
        np.save(fh, np.asarray(cloud.points), allow_pickle=False)


def write_ply(path: str, cloud: PointCloud, *, binary: bool = True) -> None:
    """Write a PLY vertex element with double x, y, z; units go in a ``units`` comment."""
    import plyfile

    vertex = np.empty(len(cloud), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    for i, c in enumerate("xyz"):
        vertex[c] = cloud.points[:, i]
    comments = [f"units {cloud.units}"] if cloud.units and " " not in cloud.units else []
    ply = plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex")], text=not binary,
                          comments=comments)
    with atomic_write(path, "wb") as fh:
        ply.write(fh)


def write_pcd(path: str, cloud: PointCloud, *, binary: bool = True) -> None:
    """Write a PCD v0.7 file with double (F 8) fields x y z, DATA binary or ascii."""
    n = len(cloud)
    header = ("# .PCD v0.7 - Point Cloud Data file format (written by leafsurf)\n"
              "VERSION 0.7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\n"
              f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n"
              f"DATA {'binary' if binary else 'ascii'}\n")
    with atomic_write(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        if binary:
            fh.write(np.ascontiguousarray(cloud.points, dtype="<f8").tobytes())
        else:
            np.savetxt(fh, cloud.points, fmt="%.17g")


# --------------------------------------------------------------------------------------------
# the registry
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ScanFormat:
    """One scan file format.

    Attributes
    ----------
    name : str
        Short name ('text', 'ply', ...), accepted by ``read_scan(format=...)``.
    extensions : tuple of str
        Lower-case file extensions with the dot.
    reader : callable
        ``reader(path, columns=...) -> dict`` with key ``points`` and optional ``columns``,
        ``units`` (private protocol, see :func:`read_scan`).
    writer : callable or None
        ``writer(path, cloud, binary=...)``; None if leafsurf cannot write the format.
    description : str
        One line for listings.
    """

    name: str
    extensions: tuple[str, ...]
    reader: Callable[..., dict]
    writer: Callable[..., None] | None
    description: str


#: format name -> ScanFormat
FORMATS: dict[str, ScanFormat] = {}
#: extension -> reader, for every registered format
READERS: dict[str, Callable[..., dict]] = {}
#: extension -> writer, for the formats leafsurf can write
WRITERS: dict[str, Callable[..., None]] = {}


def register_format(name: str, extensions: Sequence[str], reader: Callable[..., dict],
                    writer: Callable[..., None] | None = None, description: str = "") -> None:
    """Add (or replace) a scan format in :data:`FORMATS`, :data:`READERS` and :data:`WRITERS`."""
    exts = tuple(e.lower() if e.startswith(".") else "." + e.lower() for e in extensions)
    FORMATS[name] = ScanFormat(name, exts, reader, writer, description)
    for e in exts:
        READERS[e] = reader
        if writer is not None:
            WRITERS[e] = writer


def formats(*, writable: bool = False) -> dict[str, tuple[str, ...]]:
    """Supported formats: name -> extensions (only those leafsurf can write, if ``writable``)."""
    return {f.name: f.extensions for f in FORMATS.values() if f.writer or not writable}


def _text_reader(path, *, columns=None):
    pts, cols, table = _read_text(path, columns)
    label = _label_column(table.names[:table.ncols], cols)
    many = label is not None and _organ_labels(_text_column(table, label[1]), len(pts))
    return {"points": pts, "columns": cols,
            "line_of": functools.partial(_text_line, path, columns=columns),
            "label_column": f"its header's column {label[1]} (0-based), {label[0]!r}, holds "
                            f"{many} distinct values" if many else None}


#: header names of a column that labels organs (a labelled whole plant, for
#: ``leafsurf library build``), lower-case
LABEL_NAMES = ("label", "labels", "instance", "instance_id", "organ", "organ_id", "class",
               "classification", "segment", "segment_id", "leaf_id", "scalar_label",
               "semantic", "semantic_label")


def _label_column(names: Sequence[str], xyz: Sequence[int]) -> tuple[str, int] | None:
    """(name, column) of the first column other than x, y, z that a header names like an
    organ label (:data:`LABEL_NAMES`), or None."""
    return next(((n, i) for i, n in enumerate(names)
                 if i not in xyz and n.lower() in LABEL_NAMES), None)


def _text_column(table: TextTable, col: int) -> np.ndarray:
    """Column ``col`` of a text scan's body: numbers, or where they are not, the fields as
    bytes."""
    try:
        return table.values((col,))[:, 0]
    except ScanReadError:
        return np.array([f[col] for _, f in _data_lines(table.body, table.first_line,
                                                        table.sep) if col < len(f)])


def _organ_labels(values: np.ndarray, n: int) -> int:
    """How many organs a label column names: its distinct values when there are several
    and as few as organs are (at most one per :data:`MIN_POINTS` points: not a per-point
    index), else 0."""
    distinct = len(np.unique(values))
    return distinct if 2 <= distinct <= n // MIN_POINTS else 0


def _text_line(path: str, row: int, columns=None) -> int:
    """1-based line of the ``row``-th point of a text scan read with ``columns`` (reads the
    file again: only for an error message)."""
    table = text_table(path, columns)
    return _line_of_row(table.body, table.first_line, row, table.sep)


def _npy_reader(path, *, columns=None):
    pts, cols = read_npy(path, columns=columns)
    return {"points": pts, "columns": cols}


def _ply_reader(path, *, columns=None):
    pts, units, vertex = _read_ply(path)
    label = _label_column(vertex.dtype.names or (), ())
    many = label is not None and _organ_labels(np.asarray(vertex[label[0]]), len(pts))
    return {"points": pts, "units": units,
            "units_from": f"from the PLY header's comment 'units {units}'",
            "label_column": f"its vertex property {label[0]!r} holds {many} distinct "
                            "values" if many else None}


def _pcd_reader(path, *, columns=None):
    return {"points": read_pcd(path)}


def _las_reader(path, *, columns=None):
    return {"points": read_las(path)}


def _text_writer(path, cloud, *, binary=True):
    write_text(path, cloud)


def _npy_writer(path, cloud, *, binary=True):
    write_npy(path, cloud)


register_format("text", [".xyz", ".txt", ".csv", ".asc"], _text_reader, _text_writer,
                "text, whitespace, comma or semicolon separated, optional header, extra columns "
                "ignored")
register_format("ply", [".ply"], _ply_reader, write_ply, "PLY ascii or binary (vertex x y z)")
register_format("pcd", [".pcd"], _pcd_reader, write_pcd,
                "PCL point cloud data, ascii, binary or binary_compressed")
register_format("npy", [".npy"], _npy_reader, _npy_writer, "NumPy (n, >=3) array")
register_format("las", [".las", ".laz"], _las_reader, None,
                "LAS/LAZ lidar (needs the optional laspy)")


def _format_for(path: str, format: str | None, table: dict) -> Callable:
    if format is not None:
        by_ext = {e: f.name for f in FORMATS.values() for e in f.extensions}
        name = by_ext.get(format.lower() if format.startswith(".") else "." + format.lower(),
                          format)
        check_choice(name, "format", FORMATS)
        ext = FORMATS[name].extensions[0]
        if table is WRITERS and FORMATS[name].writer is None:
            raise OptionError(f"format: leafsurf cannot write {name!r}; writable formats: "
                             f"{', '.join(formats(writable=True))}")
        return table[ext]
    ext = os.path.splitext(path)[1].lower()
    if ext not in table:
        what = f"extension {ext!r}" if ext else "no extension"
        listed = ", ".join(sorted(table))
        if table is WRITERS:
            raise OptionError(f"path: cannot write scans with {what}; writable: {listed}")
        if str(path).startswith("sample:"):
            raise ScanReadError("'sample:NAME' names a bundled scan on the command line; in "
                                "Python it is leafsurf.data.sample_scan(NAME)", path)
        raise ScanReadError(f"unknown scan format ({what}); supported: {listed}", path)
    return table[ext]


def read_scan(path: str | os.PathLike, *, columns: Sequence[int] | None = None,
              units: str | None = None, format: str | None = None) -> PointCloud:
    """Read a scan file into a :class:`PointCloud`.

    Parameters
    ----------
    path : str or path-like
        The scan. Its extension picks the reader (see :func:`formats`) unless ``format`` is
        given.
    columns : (3,) sequence of int or None
        For text and ``.npy`` scans, the 0-based columns holding x, y, z (default 0, 1, 2;
        for text, the columns its header names x, y, z if it does: :func:`read_text`).
    units : str or None
        Length unit of the coordinates, kept as metadata (as its
        :func:`leafsurf.units.unit_key`: 'millimetres' is 'mm'); None (default) means
        unknown, or what the file declares (PLY ``units`` comment), checked the same way.
    format : str or None
        Format name (``'text'``, ``'ply'``, ``'pcd'``, ``'npy'``, ``'las'``) or extension,
        overriding the file's extension.

    Returns
    -------
    PointCloud
        ``points`` (n, 3) float64 in scan units, n >= :data:`MIN_POINTS`.

    Warns
    -----
    NotOneLeafWarning
        A text header column or PLY vertex property named like an organ label (``label``,
        ``instance``, ...: :data:`LABEL_NAMES`) holding several labels, as few as organs:
        a labelled plant, whose leaves ``leafsurf library build`` fits one by one.

    Raises
    ------
    ScanReadError
        Missing, empty, malformed, too small or degenerate scan, or unknown extension; the
        message names the file (and, for text, the 1-based line).
    MissingDependencyError
        A LAS/LAZ file without laspy installed.
    ValueError
        Malformed arguments (``columns``, ``format``, ``units``).
    """
    path = os.fspath(path)
    units = length_unit(units)
    if os.path.isdir(path):            # (before the extension: a folder has none)
        raise ScanReadError("is a directory, not a scan file", path)
    reader = _format_for(path, format, READERS)
    if columns is not None and reader not in (_text_reader, _npy_reader):
        raise OptionError("columns: applies to text and .npy scans only")
    if not os.path.exists(path):
        raise ScanReadError("no such file", path)
    try:
        got = reader(path, columns=columns)
    except OSError as exc:
        raise ScanReadError(f"cannot read ({exc.strerror or exc})", path) from None
    if units is None:
        units = _file_units(got.get("units"), got.get("units_from", "from the file"), path)
    pts = check_scan_points(got["points"], path, line_of=got.get("line_of"))
    if got.get("label_column"):
        _warn_label_column(path, got["label_column"])
    return PointCloud(pts, units=units, source=path, columns=got.get("columns"))


def _warn_label_column(path: str, what: str) -> None:
    """:class:`~leafsurf.NotOneLeafWarning`: the scan has an organ label column a fit of one
    leaf ignores (``what``: "its header's column 3 (0-based), 'label', holds 4 distinct
    values")."""
    import warnings

    from .._errors import NotOneLeafWarning, cli_hint

    build = cli_hint("leafsurf.library.build.build_library", "leafsurf library build")
    warnings.warn(NotOneLeafWarning(
        f"{path}: {what}, as organ labels would, which a fit of one leaf ignores: if the "
        f"scan is a labelled plant of several organs, fit each leaf with {build} (it reads "
        "the labels)"), stacklevel=3)


def write_scan(path: str | os.PathLike, cloud: PointCloud | np.ndarray, *,
               format: str | None = None, binary: bool = True) -> None:
    """Write a cloud (or an ``(n, 3)`` array) atomically: the target is complete or untouched.

    Parameters
    ----------
    path : str or path-like
        Target; its extension picks the writer unless ``format`` is given.
    cloud : PointCloud or (n, 3) float
        Points, scan units.
    format : str or None
        Format name or extension overriding the path's extension.
    binary : bool
        For PLY and PCD, binary (default) or ascii data.
    """
    path = os.fspath(path)
    if not isinstance(cloud, PointCloud):
        cloud = PointCloud(cloud)
    writer = _format_for(path, format, WRITERS)
    writer(path, cloud, binary=binary)
