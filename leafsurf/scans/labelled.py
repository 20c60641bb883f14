"""Whole-plant scans with one label per organ, and their leaves.

Public 3D plant datasets come as whole plants: a point cloud with an organ label per point
(TrackPlant3D-style text ``x y z label`` with 0 the stem and 1..n the leaves; PLY files with a
``label`` or ``instance`` vertex property; LAS point classes or an extra dimension).
:func:`read_labelled` reads such a file into a :class:`LabelledCloud`; :func:`split_organs`
cuts it into one :class:`Organ` per label, with the labels to skip (the stem, ...) and those
with too few points reported, and each leaf's rank on the plant: the order of the heights at
which the leaves are inserted on the stem, 1 the lowest (when the stem label is given).
:func:`filename_metadata` takes plant metadata (genotype, treatment, day, ...) from the file's
name.

Examples
--------
>>> import os, tempfile
>>> import numpy as np
>>> from leafsurf.scans.synthetic import synthetic_leaf
>>> leaf = synthetic_leaf(n=60).points
>>> rows = np.vstack([np.column_stack([leaf, np.full(60, 1)]),
...                   np.column_stack([leaf + 100, np.full(60, 2)])])
>>> path = os.path.join(tempfile.mkdtemp(), "wt_dry_d12.txt")
>>> np.savetxt(path, rows, header="x y z label", fmt="%.9g")
>>> cloud = read_labelled(path)
>>> cloud.label_name, sorted(cloud.counts().items())
('label', [(1, 60), (2, 60)])
>>> organs, skipped = split_organs(cloud, min_points=10)
>>> [(o.label, len(o.points)) for o in organs], skipped
([(1, 60), (2, 60)], [])
>>> filename_metadata(path, r"(?P<genotype>[^_]+)_(?P<treatment>[^_]+)_d(?P<day>\\d+)")
{'genotype': 'wt', 'treatment': 'dry', 'day': '12'}
"""

from __future__ import annotations

import functools
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .._errors import OptionError, ScanReadError
from .._limits import check_limit
from .._validate import check_array
from ..units import length_unit
from .cloud import (MIN_POINTS, _text_line, check_scan_points, ply_vertices, ply_xyz,
                    text_table)

__all__ = ["LabelledCloud", "Organ", "read_labelled", "split_organs", "filename_metadata",
           "MIN_ORGAN_POINTS", "LABEL_BOUND"]

#: default fewest points of a leaf label for it to be fitted (fewer: reported and skipped)
MIN_ORGAN_POINTS = 200
#: labels are read as float64 (text, LAS), exact only below 2**53 in magnitude: a larger one
#: is refused (two of them could read as one label). The most distinct labels of a file is
#: the limit ``labels`` (:mod:`leafsurf._limits`).
LABEL_BOUND = 2**53


@dataclass(frozen=True, eq=False)
class LabelledCloud:
    """A whole-plant point cloud with an organ label per point.

    Parameters
    ----------
    points : (n, 3) float
        Points (x, y, z), scan units.
    labels : (n,) int
        Organ label of each point.
    units : str or None
        Length unit, keyed and checked as :class:`~leafsurf.scans.cloud.PointCloud`'s.
    source : str or None
        The file read.
    label_name : str
        Where the labels came from: a header or property name, ``'column 3'``, ...
    """

    points: np.ndarray
    labels: np.ndarray
    units: str | None = None
    source: str | None = None
    label_name: str = "label"

    def __post_init__(self):
        pts = check_array(self.points, "points", (None, 3))
        lab = np.asarray(self.labels).reshape(-1)
        if len(lab) != len(pts):
            raise ValueError(f"labels: {len(lab)} labels for {len(pts)} points")
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "labels", lab.astype(np.int64))
        object.__setattr__(self, "units", length_unit(self.units))     # (as PointCloud's)

    def __len__(self) -> int:
        return len(self.points)

    def counts(self) -> dict[int, int]:
        """label -> number of points."""
        values, n = np.unique(self.labels, return_counts=True)
        return {int(v): int(c) for v, c in zip(values, n)}

    def __repr__(self) -> str:
        return (f"LabelledCloud({len(self)} points, {len(self.counts())} labels, "
                f"{self.units or 'unknown units'}, source={self.source!r})")


@dataclass(frozen=True, eq=False)
class Organ:
    """One label of a plant: its points, and its rank when it is a leaf on a known stem.

    Attributes
    ----------
    label : int
    points : (m, 3) float
        Scan units.
    rank : int or None
        1 for the leaf inserted lowest on the stem, 2 the next, ...; None without a stem.
    insertion : (3,) float or None
        The leaf's point nearest to the stem (scan units), where its rank was measured.
    height : float or None
        The insertion's position along the stem axis (scan units, from the stem's lowest
        point).
    """

    label: int
    points: np.ndarray
    rank: int | None = None
    insertion: np.ndarray | None = None
    height: float | None = None
    metadata: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------ reading
def _labels_from(values: np.ndarray, path: str, what: str,
                 line_of: Callable[[int], int] | None = None) -> np.ndarray:
    """Integer labels from a column, or ScanReadError naming the first bad one.

    Parameters
    ----------
    values : (n,) number
        The label column.
    path : str
        The file, for the error.
    what : str
        Where the labels come from (``'label'``, ``'column 3'``), for the error.
    line_of : callable, optional
        ``line_of(row)``: the 1-based line of point ``row`` in a text file; without it the
        error names the 0-based point.

    Returns
    -------
    (n,) int64

    Raises
    ------
    ScanReadError
        A label that is not a finite integer, or not below :data:`LABEL_BOUND` in magnitude.
    """
    v = np.asarray(values, float)
    bad = ~np.isfinite(v) | (v != np.round(v))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ScanReadError(f"{what}: label {float(v[i]):g}{_at_point(i, line_of)} is not an "
                            "integer (is this the label column?)", path, _line(i, line_of))
    huge = np.abs(v) >= LABEL_BOUND
    if huge.any():
        i = int(np.flatnonzero(huge)[0])
        raise ScanReadError(f"{what}: label {float(v[i]):g}{_at_point(i, line_of)} is too "
                            f"large: labels must be under 2**53 = {LABEL_BOUND} in magnitude to "
                            "be read exactly (is this the label column?)", path,
                            _line(i, line_of))
    return v.astype(np.int64)


def _line(row: int, line_of: Callable[[int], int] | None) -> int | None:
    """The 1-based line of point ``row`` (None without ``line_of``: not a text file)."""
    return None if line_of is None else line_of(row)


def _at_point(row: int, line_of: Callable[[int], int] | None) -> str:
    """``' at point 12'`` where there is no line to name (PLY, LAS), else ``''``."""
    return f" at point {row}" if line_of is None else ""


def _read_text_labelled(path: str, label, columns) -> tuple[np.ndarray, np.ndarray, str]:
    """(points, labels, label name) of a text plant file; errors name the line. The header
    and the x, y, z columns are found as for a single leaf
    (:func:`leafsurf.scans.cloud.text_table`: ``--columns``, else the columns the header
    names x, y, z, else the first three)."""
    if columns is not None:
        cols = tuple(int(c) for c in columns)
        if len(cols) != 3 or len(set(cols)) != 3 or min(cols) < 0:
            raise ScanReadError(f"--columns: {cols} are not 3 distinct columns", path)
    table = text_table(path, columns)
    skipped, ncols, first_line = table.skipped, table.ncols, table.first_line
    names = list(table.names)
    if label is None:
        label = "label" if "label" in names else 3
    if isinstance(label, str) and not label.lstrip("-").isdigit():
        if label not in names:
            have = ", ".join(names[:ncols]) if names else "no header line"
            raise ScanReadError(f"--label-column: no column named {label!r} in the header "
                                f"({have})", path, skipped or None)
        col, what = names.index(label), label
    else:
        col, what = int(label), f"column {int(label)}"
    if not 0 <= col < ncols:
        raise ScanReadError(f"--label-column: column {col} (0-based) asked for but there are "
                            f"{ncols} column(s)", path, first_line)
    cols = table.columns
    if max(cols) >= ncols:
        raise ScanReadError(f"--columns: {cols} are not 3 distinct columns of the {ncols}",
                            path, first_line)
    if col in cols:
        raise ScanReadError(f"--label-column: column {col} is also an x, y, z column {cols}",
                            path)
    values = table.values((*cols, col))
    line_of = functools.partial(_text_line, path, columns=columns)
    pts = np.ascontiguousarray(values[:, :3])
    finite = np.isfinite(pts).all(axis=1)
    if not finite.all():          # (worded as the single-leaf reader's)
        row = int(np.flatnonzero(~finite)[0])
        raise ScanReadError(f"non-finite coordinate (NaN or inf); "
                            f"{int(np.count_nonzero(~finite))} point(s) affected", path,
                            line_of(row))
    return pts, _labels_from(values[:, 3], path, what, line_of), what


def _read_ply_labelled(path: str, label) -> tuple[np.ndarray, np.ndarray, str]:
    _, v = ply_vertices(path)
    names = v.dtype.names or ()
    if label is None:
        label = next((n for n in ("label", "instance", "class", "scalar_label") if n in names),
                     None)
        if label is None:
            raise ScanReadError(f"no label property ('label', 'instance') in the PLY vertex "
                                f"element (it has {', '.join(names)}); name one with "
                                "--label-column", path)
    if str(label) not in names:
        raise ScanReadError(f"--label-column: no PLY vertex property {label!r} (there are "
                            f"{', '.join(names)})", path)
    pts = ply_xyz(v, path)
    return pts, _labels_from(v[str(label)], path, str(label)), str(label)


def _read_las_labelled(path: str, label) -> tuple[np.ndarray, np.ndarray, str]:
    from .cloud import _import_laspy

    laspy = _import_laspy()
    try:
        las = laspy.read(path)
    except Exception as exc:   # laspy raises LaspyException and others
        raise ScanReadError(f"not a readable LAS/LAZ file ({exc})", path) from None
    label = "classification" if label is None else str(label)
    dims = list(las.point_format.dimension_names)
    if label not in dims:
        raise ScanReadError(f"--label-column: no LAS dimension {label!r} (there are "
                            f"{', '.join(dims)})", path)
    pts = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)]
                          ).astype(np.float64)
    return pts, _labels_from(np.asarray(las[label], np.float64), path, label), label


#: the extensions of text plant files
_TEXT = (".txt", ".xyz", ".csv", ".asc")


def read_labelled(path: str | os.PathLike, *, label: int | str | None = None,
                  columns: Sequence[int] | None = None,
                  units: str | None = None) -> LabelledCloud:
    """Read a labelled whole-plant scan.

    Parameters
    ----------
    path : str or path-like
        Text (``.txt .xyz .csv .asc``), PLY or LAS/LAZ, by extension.
    label : int or str, optional
        Text: the 0-based label column, or its name in the header line (default: the column
        named ``label``, else column 3). PLY: the vertex property (default ``label``, else
        ``instance``). LAS: the dimension (default ``classification``; or an extra
        dimension's name).
    columns : (3,) int, optional
        Text only: 0-based x, y, z columns (default: those the header names ``x``, ``y``,
        ``z``, else 0, 1, 2).
    units : str, optional
        Length unit of the coordinates (metadata).

    Raises
    ------
    ScanReadError
        Unreadable file, no such label column or property, non-integer labels or labels not
        under :data:`LABEL_BOUND` in magnitude, or points that are not a scan (see
        :func:`leafsurf.scans.cloud.check_scan_points`); the message names the file, and in
        a text file the line.
    LimitError
        More distinct labels than the limit ``labels`` (``LEAFSURF_LIMIT_LABELS``).
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ScanReadError("no such file" if not os.path.exists(path) else "not a file", path)
    ext = os.path.splitext(path)[1].lower()
    if columns is not None and ext not in _TEXT:
        raise ValueError("columns: applies to text plant scans only")
    try:
        if ext in _TEXT:
            pts, lab, what = _read_text_labelled(path, label, columns)
        elif ext == ".ply":
            pts, lab, what = _read_ply_labelled(path, label)
        elif ext in (".las", ".laz"):
            pts, lab, what = _read_las_labelled(path, label)
        else:
            raise ScanReadError(f"unknown labelled scan format {ext!r}; supported: .txt .xyz "
                                ".csv .asc .ply .las .laz", path)
    except OSError as exc:
        raise ScanReadError(f"cannot read ({exc.strerror or exc})", path) from None
    check_scan_points(pts, path, line_of=functools.partial(_text_line, path, columns=columns)
                      if ext in _TEXT else None)
    check_limit("labels", len(np.unique(lab)), what=f"{path}: {what!r}")
    return LabelledCloud(pts, lab, units=units, source=path, label_name=what)


# ------------------------------------------------------------------------------ organs
#: a stem farther than this from the up direction (degrees) gets a StemAxisWarning: which
#: of its ends is the base is then a guess
MAX_STEM_TILT = 45.0


def _check_up(up) -> np.ndarray:
    """``up`` as a unit (3,) vector, or OptionError (a ValueError) naming it."""
    u = check_array(up, "up", (3,))
    norm = float(np.linalg.norm(u))
    if norm == 0.0:
        raise OptionError("up: expected a direction (the plant's up direction in the scan's "
                          "frame), got (0, 0, 0)")
    return u / norm


def _check_stem_tilt(axis: np.ndarray, up: np.ndarray, stem_label: int, source) -> None:
    """Warn (:class:`~leafsurf.StemAxisWarning`) when the stem's axis is more than
    :data:`MAX_STEM_TILT` degrees from ``up`` (unit): a scan that is not z-up given without
    its up direction, whose leaves would be ranked from an arbitrary end."""
    import warnings

    from .._errors import StemAxisWarning, option_hint

    tilt = float(np.degrees(np.arccos(min(1.0, abs(float(axis @ up))))))
    if tilt > MAX_STEM_TILT:
        where = f"{source}: " if source else ""
        hint = option_hint("up", "(0, 1, 0)", cli_value="0,1,0")
        warnings.warn(f"{where}the stem (label {stem_label}) runs {tilt:.0f} degrees from the "
                      f"up direction ({', '.join(f'{v:g}' for v in up)}): which end is its "
                      "base, and so the order of the leaves' ranks, is a guess; give the "
                      f"scan's up direction (e.g. {hint} for a y-up scan)", StemAxisWarning,
                      stacklevel=3)


def _stem_axis(stem: np.ndarray, up) -> tuple[np.ndarray, np.ndarray]:
    """(origin, direction) of the stem: its principal axis, pointing along ``up``, from its
    lowest point."""
    c = stem.mean(axis=0)
    _, _, vt = np.linalg.svd(stem - c, full_matrices=False)
    d = vt[0]
    if d @ np.asarray(up, float) < 0:
        d = -d
    origin = c + d * float(np.min((stem - c) @ d))
    return origin, d


def split_organs(cloud: LabelledCloud, *, skip_labels: Sequence[int] = (),
                 stem_label: int | None = None, min_points: int = MIN_ORGAN_POINTS,
                 up: Sequence[float] = (0.0, 0.0, 1.0)) -> tuple[list[Organ], list[tuple]]:
    """The leaves of a plant: one :class:`Organ` per label, in label order.

    Parameters
    ----------
    cloud : LabelledCloud
    skip_labels : sequence of int
        Labels that are not leaves (stem, buds, soil); the stem label is skipped too.
    stem_label : int, optional
        The stem's label: each leaf's insertion is its point nearest to the stem, its height
        that point's position along the stem's principal axis (oriented along ``up``), and
        the ranks are the order of those heights (1 the lowest) among all the plant's labels
        but the stem's, those skipped (``skip_labels``, fewer than ``min_points``) included:
        a leaf's rank does not depend on which other labels are fitted. Without it, ranks
        are None.
    min_points : int
        A label with fewer points is skipped and reported (at least
        :data:`leafsurf.scans.cloud.MIN_POINTS`).
    up : (3,) float
        Which way the stem grows, scan frame (default +z). A stem more than
        :data:`MAX_STEM_TILT` degrees from it gets a :class:`~leafsurf.StemAxisWarning`.

    Returns
    -------
    organs : list of Organ
    skipped : list of (label, reason)
        Labels not returned and why (``'skip-labels'``, ``'stem'``, ``'12 points < 200'``).

    Raises
    ------
    ScanReadError
        A stem label that the plant does not have, or with too few points for an axis.
    OptionError
        ``up`` is not 3 finite numbers, not all 0 (a ValueError).
    """
    if int(min_points) < MIN_POINTS:
        raise ValueError(f"min_points: must be at least {MIN_POINTS}, got {min_points}")
    up = _check_up(up)
    counts = cloud.counts()
    skip = {int(s) for s in skip_labels}
    skipped: list[tuple] = []
    stem = None
    if stem_label is not None:
        stem_label = int(stem_label)
        if stem_label not in counts:
            raise ScanReadError(f"stem label {stem_label} not in the plant (labels: "
                                f"{', '.join(map(str, counts))})", cloud.source)
        stem = cloud.points[cloud.labels == stem_label]
        if len(stem) < MIN_POINTS:
            raise ScanReadError(f"stem label {stem_label} has only {len(stem)} points: too "
                                "few for a stem axis", cloud.source)
    leaves = []
    for lab, n in counts.items():
        if lab == stem_label:
            skipped.append((lab, "stem"))
        elif lab in skip:
            skipped.append((lab, "skip-labels"))
        elif n < min_points:
            skipped.append((lab, f"{n} point{'' if n == 1 else 's'} < {int(min_points)}"))
        else:
            leaves.append(lab)
    organs = []
    heights = {}
    inserts = {}
    if stem is not None and leaves:
        from scipy.spatial import cKDTree

        origin, axis = _stem_axis(stem, up)
        _check_stem_tilt(axis, up, stem_label, cloud.source)
        tree = cKDTree(stem)
        # the ranks count every label but the stem's (those skipped, and too small, too):
        # a leaf's rank does not depend on which others are fitted, so a plant fitted a few
        # leaves at a time (--skip-labels, --min-points) gets the ranks of a whole build
        ranked = [lab for lab in counts if lab != stem_label]
        for lab in ranked:
            pts = cloud.points[cloud.labels == lab]
            dist, _ = tree.query(pts)
            p = pts[int(np.argmin(dist))]
            inserts[lab] = p
            heights[lab] = float((p - origin) @ axis)
        order = sorted(ranked, key=lambda lab: (heights[lab], lab))
        ranks = {lab: i + 1 for i, lab in enumerate(order)}
    else:
        ranks = {}
    for lab in leaves:
        organs.append(Organ(label=lab, points=cloud.points[cloud.labels == lab],
                            rank=ranks.get(lab), insertion=inserts.get(lab),
                            height=heights.get(lab)))
    return organs, skipped


# ------------------------------------------------------------------------------ metadata
_BRACE = re.compile(r"\{([A-Za-z_][A-Za-z0-9_]*)\}")


def filename_metadata(path: str | os.PathLike, pattern: str | None) -> dict[str, str]:
    """Plant metadata from a file name (its base name without the extension).

    Parameters
    ----------
    path : str or path-like
    pattern : str or None
        A regular expression with named groups (``(?P<genotype>[^_]+)_d(?P<day>\\d+)``),
        searched in the name; or a template with ``{name}`` fields separated by literal text
        (``'{genotype}_{treatment}_{day}'``: each field matches up to the next separator).
        None gives ``{}``.

    Returns
    -------
    dict of str
        The named groups that matched.

    Raises
    ------
    ValueError
        A malformed pattern, one without named fields, or a name it does not match.
    """
    if pattern is None:
        return {}
    stem = os.path.splitext(os.path.basename(os.fspath(path)))[0]
    if _BRACE.search(pattern) and "(?P<" not in pattern:
        parts = _BRACE.split(pattern)
        rx = "".join(re.escape(p) if i % 2 == 0 else f"(?P<{p}>.+?)"
                     for i, p in enumerate(parts))
        rx = "^" + rx + "$"
    else:
        rx = pattern
    try:
        compiled = re.compile(rx)
    except re.error as exc:
        raise ValueError(f"--metadata-pattern: {pattern!r} is not a valid pattern ({exc})"
                         ) from None
    if not compiled.groupindex:
        raise ValueError(f"--metadata-pattern: {pattern!r} names no field (use (?P<name>...) "
                         "or {name})")
    m = compiled.search(stem)
    if m is None:
        raise ValueError(f"--metadata-pattern: {pattern!r} does not match the file name "
                         f"{stem!r}")
    return {k: v for k, v in m.groupdict().items() if v is not None}
