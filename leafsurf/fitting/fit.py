"""Fitting a leaf scan: the pipeline of Loch, Belward & Hanan, end to end.

``fit_leaf(scan)`` runs: cleaning (:mod:`leafsurf.scans.clean`) -> least-squares reference plane
(:mod:`leafsurf.fitting.frame`) -> height field z = f(x, y) over it -> concave outline and initial
points (:mod:`leafsurf.fitting.outline`) -> greedy reduction with a LIN or CUB interpolant inside the
outline (:mod:`leafsurf.fitting.reduce`). The result is a :class:`LeafFit`: the frame, the outline,
the selected points, their triangles and (CUB) gradients, the error statistics and history.

The fit file
------------
:meth:`LeafFit.save` writes JSON, readable without leafsurf::

    {"format": "leafsurf-fit", "version": 1,
     "method": "lin" | "cub", "rule": "max" | "rms" | "p99", "accuracy": 0.01,
     "units": "mm" | null, "source": "path" | null,
     "frame": {"kind": "plane", "origin": [3], "axes": [[3],[3],[3]], "singular_values": [3]},
     "vertices": [[x, y, z], ...],      # fitting frame, scan units; z = height over the plane
     "gradients": [[dz/dx, dz/dy], ...] | null,   # CUB vertex gradients
     "triangles": [[i, j, k], ...],     # counter-clockwise, indices into "vertices"
     "n_initial": int,                  # the first n_initial vertices are the initial points
     "vertex_source_index": [int, ...], # row of each vertex in the scan file
     "outline": [[x, y], ...],          # full concave outline, fitting frame
     "stats": {...}, "history": {...}, "cleaning": {...}}

``version`` is checked on load: a file of another version, or with a missing field, raises
:class:`leafsurf.FormatError`.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Callable, Sequence

import numpy as np

from .._atomic import (FieldError, atomic_write, check_document, field_integer, field_number,
                       field_object, field_rows, field_text, finite_json, read_json)
from .._errors import FittingError, FormatError, OptionError, cli_hint, option_hint
from .._limits import check_floor, check_limit
from .._tol import tol
from .._validate import (FrozenArrays, check_choice, check_count, check_flag,
                         check_resolution, freeze_arrays)
from .approximate import LP_MARGIN as _LP_MARGIN
from ..scans.clean import clean as clean_cloud
from .frame import PlaneFrame, check_height_field, fit_plane_frame
from .outline import Outline, leaf_outline, simplify_outline
from .reduce import METHODS, History, Reducer, snap_xy
from ..scans.cloud import MAX_COORDINATE, PointCloud, check_scan_points, read_scan
from .triangulation import LinMetric, subdivide

__all__ = ["LeafFit", "fit_leaf", "merge_duplicates", "load_fit", "FIT_FORMAT", "FIT_VERSION",
           "parse_accuracy", "initial_ring", "accuracy_range", "near_fold"]

FIT_FORMAT = "leafsurf-fit"
FIT_VERSION = 1


#: fewest points a fit takes: the noise estimate fits a quadric to each point's 12 neighbours
#: how a message names the midrib frame (the command line words it ``--frame midrib``)
_MIDRIB_HINT = option_hint("frame", "'midrib'")
#: how a message names fitting without the cleaning (the command line: ``--no-clean``)
_NO_CLEAN = cli_hint("clean=False", "--no-clean")
_MIN_FIT_POINTS = 13


#: a detached piece the cleaning drops is reported (:class:`leafsurf.DetachedPieceWarning`)
#: from this fraction of the kept points
LARGE_PIECE = 0.1

#: relative distance within which a query point is on the outline (:meth:`LeafFit.__call__`)
OUTLINE_TOLERANCE = 1e-4

#: the largest accuracy given as a bare fraction (25 %): a larger bare number is a
#: percentage without its sign (:func:`parse_accuracy`)
MAX_BARE_ACCURACY = 0.25


def parse_accuracy(value: float | str) -> float:
    """Accuracy as a fraction of the z-range: ``0.01``, ``'1%'`` and ``'0.01'`` all mean 1 %.

    A bare number is a fraction, so ``'1'`` would be 100 % and ``'0.5'`` 50 %: what a user
    who means a percentage types. Bare numbers above ``MAX_BARE_ACCURACY`` are refused with
    the percentage spelled out; with a ``%`` sign anything in (0, 100 %] is taken.

    Raises OptionError (a ValueError) for anything else.
    """
    text = str(value).strip()
    percent = text.endswith("%")
    try:
        acc = float(text[:-1]) / 100.0 if percent else float(text)
    except ValueError:
        raise OptionError(f"accuracy: {value!r} is not a number or a percentage like '1%'") from None
    if not percent and np.isfinite(acc) and acc > MAX_BARE_ACCURACY:
        raise OptionError(
            f"accuracy: a bare number is a fraction of the z-range, so {value!r} would be "
            f"{acc:.0%}; write '{text}%' for {text} percent (a bare number is taken up to "
            f"{MAX_BARE_ACCURACY:g}, a percentage up to 100%)")
    if not (0.0 < acc <= 1.0):
        raise OptionError(f"accuracy: must be in (0, 100%], got {value!r}")
    return acc


def merge_duplicates(xy: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge points whose (x, y) snap to the same grid point (:func:`leafsurf.fitting.reduce.snap_xy`),
    giving them their mean height: the least-squares value of a height field there.

    Returns
    -------
    xy : (m, 2) float, z : (m,) float
        The merged points (first occurrence's location).
    first : (m,) int
        Index of each merged point's first occurrence in the input.
    """
    ixy, _ = snap_xy(xy)
    key = ixy[:, 0] * (1 << 32) + ixy[:, 1]
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    if len(first) == len(xy):
        return xy, z, np.arange(len(xy))
    order = np.argsort(first)                 # keep input order
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    grp = rank[inverse.ravel()]
    zsum = np.bincount(grp, weights=z, minlength=len(first))
    cnt = np.bincount(grp, minlength=len(first))
    first = first[order]
    return xy[first], zsum / cnt, first


def parse_initial(initial: Any) -> tuple[str, Any]:
    """``fit_leaf``'s ``initial`` option, checked: ``('auto', None)``, ``('tolerance', t)``
    (t >= 0, finite), ``('count', n)`` (n >= 3) or ``('ids', (m,) int64)``.

    Raises
    ------
    OptionError
        ``initial`` is none of the forms :func:`initial_ring` takes, or out of range.
    """
    def bad(why: str) -> OptionError:
        return OptionError(f"initial: {initial!r} {why} (expected 'auto', a tolerance "
                           "'tol:T' or ('tolerance', T), a count N, 'N' or ('count', N), or "
                           "point ids)")

    if initial is None or (isinstance(initial, str) and initial == "auto"):
        return "auto", None
    if isinstance(initial, str):
        if initial.startswith("tol:"):
            kind, value = "tolerance", initial[4:]
        elif initial.isdigit():
            kind, value = "count", initial
        else:
            raise bad("is not one of its forms")
    elif isinstance(initial, tuple) and len(initial) == 2 and initial[0] in ("tolerance",
                                                                             "count"):
        kind, value = initial
    elif isinstance(initial, (bool, np.bool_)):
        raise bad("is not one of its forms")
    elif isinstance(initial, (int, np.integer)):
        kind, value = "count", initial
    else:
        try:
            ids = np.asarray(initial, dtype=np.int64).ravel()
        except (TypeError, ValueError, OverflowError):
            raise bad("is not one of its forms") from None
        if len(ids) < 3:
            raise bad("names fewer than 3 points")
        return "ids", ids
    try:
        number = float(value) if kind == "tolerance" else int(value)
    except (TypeError, ValueError, OverflowError):
        raise bad(f"has no {kind} number") from None
    if kind == "tolerance" and not (np.isfinite(number) and number >= 0):
        raise bad("needs a finite tolerance >= 0")
    if kind == "count" and number < 3:
        raise bad("needs a count of at least 3")
    return kind, number


def _check_initial_rows(initial: Any, n: int) -> None:
    """Raise :class:`OptionError` if ``initial`` lists point ids that are not rows 0..n-1 of
    the scan (before any work: later they would look like points the cleaning removed)."""
    kind, ids = parse_initial(initial)
    if kind != "ids":
        return
    bad = [int(i) for i in ids if not 0 <= int(i) < n]
    if bad:
        raise OptionError(f"initial: point ids {bad[:5]} are not rows of the scan (it has {n} "
                          f"points, rows 0 to {n - 1})")


def initial_ring(outline: Outline, initial: Any, *, spacing: float,
                 source_index: np.ndarray | None = None) -> np.ndarray:
    """The initial points, as a counter-clockwise ring of point ids.

    ``initial`` is one of: ``None`` or ``'auto'`` (the outline simplified to a tolerance of one
    point spacing), a float tolerance given as ``('tolerance', t)`` or ``'tol:T'``, a count
    ``int`` / ``('count', n)`` / ``'N'``, or a sequence of point ids (rows of the scan file when
    ``source_index`` is given) in outline order (:func:`parse_initial`).
    """
    kind, value = parse_initial(initial)
    if kind == "auto":
        return outline.indices[simplify_outline(outline, tolerance=spacing)]
    if kind in ("tolerance", "count"):
        return outline.indices[simplify_outline(outline, **{kind: value})]
    ids = value
    if source_index is not None:
        where = {int(s): i for i, s in enumerate(source_index)}
        missing = [int(i) for i in ids if int(i) not in where]
        if missing:
            raise FittingError(f"initial points {missing[:5]} are not among the fitted points "
                               "(removed by cleaning, merged as duplicates, cut off with the "
                               "petiole or outside the outline)")
        ids = np.asarray([where[int(i)] for i in ids], np.int64)
    return ids


def accuracy_range(frame, xy: np.ndarray, z: np.ndarray) -> float:
    """The z-range an accuracy is a fraction of (scan units), for points ``(xy, z)`` of ``frame``.

    It is the points' extent normal to their least-squares plane. In the plane frame that is
    ``ptp(z)``. In the midrib frame the height ``h`` spans only the relief left after
    straightening (sugarbeet_ando_2: 3.4 mm of h against 13.4 mm over the plane), so the
    range is measured over the points' own least-squares plane in scan coordinates: an
    accuracy then means the same length whichever frame the leaf is fitted in, and the
    noise is the same fraction of it.
    """
    if isinstance(frame, PlaneFrame):
        return float(np.ptp(z))
    pts = frame.to_scan(np.column_stack([xy, z]))
    return float(np.ptp(fit_plane_frame(pts).to_local(pts)[:, 2]))


def _orient_ring(ring: np.ndarray, xy: np.ndarray) -> np.ndarray:
    p = xy[ring]
    area = 0.5 * float(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1)))
    if area == 0:
        raise FittingError("the initial points enclose no area")
    return ring if area > 0 else ring[::-1].copy()


@dataclass(frozen=True, eq=False)
class LeafFit(FrozenArrays):
    """A fitted, reduced leaf surface. Frozen, its arrays read-only (copies of those given),
    and so are those of its :attr:`frame` and :attr:`history`; the dictionaries
    :attr:`stats`, :attr:`extra` and :attr:`cleaning` are plain (mutable) dicts, not copies:
    editing them changes no geometry but does change what :meth:`save` writes.

    Attributes
    ----------
    frame : PlaneFrame or MidribFrame
        Scan coordinates <-> fitting frame: rigid for the plane (x, y, height z), curvilinear
        for the midrib frame (s, t, h). Frozen, its arrays (and its midrib's) read-only.
    method : {'lin', 'cub'}
        Piecewise linear, or Clough-Tocher cubic.
    rule : {'denoised', 'max', 'rms', 'p99'}
        The error measure that had to be within ``accuracy`` (:func:`fit_leaf`).
    accuracy : float
        The target, a fraction in (0, 1] of ``stats['z_range']``.
    vertices : (v, 3) float
        Selected points in the fitting frame (x, y, height), scan units; the first
        ``n_initial`` are the initial points, the rest in insertion order.
    triangles : (m, 3) int
        Counter-clockwise triangles, indices into ``vertices``.
    gradients : (v, 2) float or None
        Vertex gradients (dh/dx, dh/dy) in the fitting frame, dimensionless (CUB; None for LIN).
    n_initial : int
        Number of initial points (the outline simplified, :func:`initial_ring`), the first
        rows of ``vertices``.
    vertex_source_index : (v,) int
        For each vertex, the row of the scan (as read, before cleaning) it was taken from.
    outline : (b, 2) float
        The full concave outline of the leaf, fitting frame, scan units.
    stats : dict
        Error statistics over all fitted points, vertical in the fitting frame and scan
        units unless named 3D: ``max_error``, ``rms_error``, ``p99_error`` (against the raw
        points), ``max_error_denoised``, ``rms_error_denoised`` (against the denoised
        surface, ``rule='denoised'``), ``rule_error`` (the measure of ``rule``),
        ``threshold`` (``accuracy x z_range``), ``converged`` (``rule_error <=
        threshold``), ``greedy_converged``; ``rms_3d``, ``max_3d`` (3D distances from the
        points to the surface), ``median_spacing_3d``, ``rms_3d_over_spacing``,
        ``rms_over_noise``; counts ``n_points``, ``n_initial``, ``n_greedy_points``,
        ``n_scan_points``, ``n_outside``, ``n_blocked``; ``z_range`` is what the accuracy
        is a fraction of (:func:`accuracy_range`), ``height_range`` the span of the fitted
        heights in the fitting frame. A mutable dict.
    history : History
        The error after each greedy step (frozen, arrays read-only).
    units : str or None
        Units of the scan's coordinates (``'mm'``, ...), None if unknown.
    source : str or None
        Where the scan came from (its path), None for an array.
    cleaning : dict or None
        What :func:`leafsurf.scans.clean.clean` did (``n_input``, ``n_output``,
        ``removed``, ``steps``, ``spacing``, ...); None when not cleaned. A mutable dict.
    extra : dict
        Everything else the fit found: ``frame_reason``, ``noise``, ``petiole`` (None, or its
        ``length``, unit ``direction`` away from the blade and ``attachment`` point, scan
        coordinates and units), ``spacing``, ``triangles``, ``compact``, ... A mutable dict.
    data : (n, 3) float or None
        The fitted (cleaned, merged) points in the fitting frame, scan units, when the fit
        was just computed; None for a fit read from a file (which does not store them).
    """

    frame: PlaneFrame
    method: str
    rule: str
    accuracy: float
    vertices: np.ndarray
    triangles: np.ndarray
    gradients: np.ndarray | None
    n_initial: int
    vertex_source_index: np.ndarray
    outline: np.ndarray
    stats: dict
    history: History
    units: str | None = None
    source: str | None = None
    cleaning: dict | None = None
    extra: dict = field(default_factory=dict)
    #: (n, 3) the fitted (cleaned, merged) points in the fitting frame, when the fit was just
    #: computed (not stored in the fit file)
    data: np.ndarray | None = field(default=None, repr=False)

    #: the array fields, read-only (:meth:`__post_init__`)
    _ARRAYS = ("vertices", "triangles", "gradients", "vertex_source_index", "outline", "data")

    def __post_init__(self):
        """Make the arrays read-only, as the fit is frozen: an array edited in place would
        leave :attr:`surface` (cached) describing the old one (:func:`freeze_arrays`)."""
        freeze_arrays(self, self._ARRAYS)


    @property
    def n_points(self) -> int:
        """Number of selected (significant) points."""
        return len(self.vertices)

    @cached_property
    def surface(self) -> Callable:
        """The fitted height field as a scipy-style callable ``f(x, y)`` with
        ``f.gradient(x, y)``, in the fitting frame: the interpolant over the triangulation,
        NaN outside it (see :meth:`__call__` for the whole outline)."""
        from .interpolate import CloughTocherInterpolant, LinearInterpolant

        xy = self.vertices[:, :2]
        z = self.vertices[:, 2]
        if self.method == "lin":
            return LinearInterpolant(xy, z, self.triangles)
        return CloughTocherInterpolant(xy, z, self.triangles, self.gradients, edge_rule="mean")

    def __call__(self, x, y=None) -> np.ndarray:
        """The fitted height at ``(x, y)``, fitting frame and scan units, scipy-style:
        ``f(x, y)`` (broadcast), ``f((x, y))`` or ``f(xy)`` with ``xy`` of shape ``(..., 2)``.

        The triangulation covers the polygon of the selected boundary points, which cuts
        off a margin of the outline up to about a point spacing wide (the initial points
        are the outline simplified to that tolerance) and outer points the reduction left
        out. There the height is that of the nearest point of the triangulation's boundary:
        where the fit's error statistics measure those scan points. NaN outside both the
        outline (:attr:`outline`) and the triangulation (which, where it spans a concave
        stretch of the margin, reaches up to about a point spacing beyond the outline: there
        the height is the surface's own).
        """
        from .approximate import locate_points
        from .interpolate import _query_arrays

        xs, ys, shape = _query_arrays(x, y)
        surface = self.surface
        z = surface(xs, ys)
        miss = np.flatnonzero(np.isnan(z))
        if len(miss):
            import shapely

            polygon, tolerance = self._outline_polygon
            with np.errstate(invalid="ignore"):            # (NaN queries: not within)
                miss = miss[shapely.dwithin(polygon, shapely.points(xs[miss], ys[miss]),
                                            tolerance)]
        if len(miss):
            tri, at, _ = locate_points(np.column_stack([xs[miss], ys[miss]]), surface.points,
                                       surface.triangles, surface.neighbors)
            z[miss] = surface._eval(tri, np.ascontiguousarray(at[:, 0]),
                                    np.ascontiguousarray(at[:, 1]))
        return z.reshape(shape)

    @cached_property
    def _outline_polygon(self):
        """:attr:`outline` as a shapely polygon (repaired if it touches itself), and the
        distance within which a point is on it: ``OUTLINE_TOLERANCE`` of its size (the
        outline's vertices are the margin's points as the outline computed them, which can
        differ from :attr:`data` in the last digits: 3e-5 mm on sugarbeet_ando_2)."""
        import shapely

        polygon = shapely.Polygon(self.outline)
        if not polygon.is_valid:
            polygon = shapely.make_valid(polygon)
        return polygon, OUTLINE_TOLERANCE * float(np.ptp(self.outline, axis=0).max())

    def __repr__(self) -> str:
        units = f" {self.units}" if self.units else ""
        return (f"<LeafFit {self.method.upper()} {self.rule} at {self.accuracy:.3g} of the "
                f"z-range: {self.n_points} points, {len(self.triangles)} triangles, "
                f"{type(self.frame).__name__}{units}"
                + (f", from {os.path.basename(self.source)}" if self.source else "") + ">")

    def to_scan(self, local) -> np.ndarray:
        """Fitting-frame points (3,) or (n, 3) -> scan coordinates, the same shape, scan
        units (:attr:`frame`'s ``to_scan``)."""
        return self.frame.to_scan(local)

    @property
    def curved_between_vertices(self) -> bool:
        """Whether the surface in scan coordinates is curved inside its triangles: CUB, or
        any fit in a midrib frame (a LIN surface is flat in (s, t, h), not in the scan). Its
        :meth:`mesh` then needs a ``resolution`` to follow the surface."""
        return self.method == "cub" or not isinstance(self.frame, PlaneFrame)

    def mesh(self, *, resolution: int | None = None, frame: str = "scan"):
        """The fitted surface as a :class:`trimesh.Trimesh` in scan coordinates (or in the
        fitting frame with ``frame='local'``: the straightened leaf for a midrib fit).

        LIN: the reduced triangulation itself (in a midrib frame its corners mapped to the
        scan, flat between them: give a ``resolution`` to follow the bend). CUB: each
        triangle subdivided ``resolution`` times per edge (default 4) and the cubic
        evaluated at the new vertices. The mesh's arrays are its own (editing them leaves
        the fit as it is); ``mesh.metadata['leafsurf']['units']`` is the fit's units (what
        :func:`leafsurf.export.write` declares by default).
        """
        import trimesh

        mesh = trimesh.Trimesh(*self.mesh_arrays(resolution=resolution, frame=frame),
                               process=False)
        mesh.metadata["leafsurf"] = {"units": self.units, "frame": frame,
                                     "source": self.source}
        return mesh

    def mesh_arrays(self, *, resolution: int | None = None,
                    frame: str = "scan") -> tuple[np.ndarray, np.ndarray]:
        """The vertices (v, 3) and triangles (m, 3) of :meth:`mesh`, without trimesh (new
        arrays: not the fit's own)."""
        check_choice(frame, "frame", ("scan", "local"))
        resolution = check_resolution(resolution)
        to = self.to_scan if frame == "scan" else (lambda p: np.array(p, float))
        if self.method == "lin" and resolution is None:
            return to(self.vertices), self.triangles.copy()
        r = 4 if resolution is None else resolution
        pts, tris, tri_of = subdivide(self.vertices[:, :2], self.triangles, r)
        h = self.surface._eval(tri_of, pts[:, 0].copy(), pts[:, 1].copy())
        return to(np.column_stack([pts, h])), tris

    # ------------------------------------------------------------------ file
    def to_dict(self) -> dict:
        """The fit file's content as a JSON-compatible dictionary (arrays as lists, NaN as
        None; :attr:`data` left out); :meth:`from_dict` reads it back."""
        return {
            "format": FIT_FORMAT,
            "version": FIT_VERSION,
            "method": self.method,
            "rule": self.rule,
            "accuracy": self.accuracy,
            "units": self.units,
            "source": self.source,
            "frame": _frame_to_dict(self.frame),
            "vertices": self.vertices.tolist(),
            "gradients": None if self.gradients is None else self.gradients.tolist(),
            "triangles": self.triangles.tolist(),
            "n_initial": int(self.n_initial),
            "vertex_source_index": self.vertex_source_index.tolist(),
            "outline": self.outline.tolist(),
            # (the small parts: NaN as null, JSON has no NaN; the arrays above are finite)
            "stats": finite_json(self.stats),
            "history": finite_json(self.history.to_dict()),
            "cleaning": finite_json(self.cleaning),
            "extra": finite_json(self.extra),
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the fit file (JSON, see the module docstring), atomically."""
        # (json.dumps encodes in C in one go; json.dump to a file runs the pure-Python
        # encoder chunk by chunk: 1.2 s against 0.4 s for a fit of 37,636 vertices. Same text.)
        text = json.dumps(self.to_dict(), allow_nan=False)
        with atomic_write(path, "w") as fh:
            fh.write(text)

    @classmethod
    def from_dict(cls, d: dict, *, path: str | None = None) -> "LeafFit":
        """The fit of a fit file's dictionary (:meth:`to_dict`), checked.

        Parameters
        ----------
        d : dict
            The parsed JSON document.
        path : str, optional
            The file it was read from, for the messages.

        Returns
        -------
        LeafFit
            Without :attr:`data`.

        Raises
        ------
        FormatError
            Not a leafsurf fit file, another version, or a field missing, malformed or
            inconsistent with the others.
        """
        where = check_document(
            d, format=FIT_FORMAT, version=FIT_VERSION, path=path, what="fit file",
            fields=("method", "rule", "accuracy", "frame", "vertices", "gradients", "triangles",
                    "n_initial", "vertex_source_index", "outline", "stats", "history"))
        try:
            h = field_object(d["history"], "history")
            hist = History(field_rows(h["n_points"], "history.n_points", None, integer=True),
                           field_rows(h["max_error"], "history.max_error", None),
                           field_rows(h["rms_error"], "history.rms_error", None),
                           field_rows(h["p99_n_points"], "history.p99_n_points", None,
                                      integer=True),
                           field_rows(h["p99_error"], "history.p99_error", None))
            fit = cls(
                frame=_frame_from_dict(field_object(d["frame"], "frame")), method=d["method"],
                rule=field_text(d["rule"], "rule"),
                accuracy=field_number(d["accuracy"], "accuracy"),
                vertices=field_rows(d["vertices"], "vertices", 3),
                triangles=field_rows(d["triangles"], "triangles", 3, integer=True),
                gradients=None if d["gradients"] is None
                else field_rows(d["gradients"], "gradients", 2),
                n_initial=field_integer(d["n_initial"], "n_initial"),
                vertex_source_index=field_rows(d["vertex_source_index"],
                                               "vertex_source_index", None, integer=True),
                outline=field_rows(d["outline"], "outline", 2),
                stats=field_object(d["stats"], "stats"), history=hist,
                units=_stored_units(d.get("units")),
                source=field_text(d.get("source"), "source", none=True),
                cleaning=None if d.get("cleaning") is None
                else field_object(d["cleaning"], "cleaning"),
                extra=field_object(d.get("extra") or {}, "extra"))
        except KeyError as exc:
            raise FormatError(f"{where}malformed fit file: no field {exc} (in its frame or "
                              "history)") from None
        except (TypeError, ValueError, OverflowError) as exc:           # FieldError too
            raise FormatError(f"{where}malformed fit file: {exc}") from None
        problem = _inconsistency(fit)
        if problem:
            raise FormatError(f"{where}malformed fit file: {problem}")
        return fit


def _stored_units(units):
    """A fit file's units as their :func:`leafsurf.units.unit_key` ('millimetres' -> 'mm');
    a name that is no length unit stays as it is, for :func:`_inconsistency` to refuse."""
    from ..units import unit_key

    return unit_key(units) if isinstance(units, str) else units


def _inconsistency(fit: LeafFit) -> str | None:
    """What makes a fit read from a file unusable (its method, triangles, gradients or
    vertex rows disagreeing), or None; so that a bad file fails when read, not when used."""
    n = len(fit.vertices)
    if fit.method not in METHODS:
        return f"method {fit.method!r} is not one of {', '.join(METHODS)}"
    if fit.vertices.ndim != 2 or fit.vertices.shape[1] != 3:
        return f"vertices of shape {fit.vertices.shape}, expected (n, 3)"
    if not np.isfinite(fit.vertices).all():
        return "non-finite (null, NaN or inf) vertex coordinates"
    if fit.gradients is not None and not np.isfinite(fit.gradients).all():
        return "non-finite (null, NaN or inf) gradients"
    if isinstance(fit.frame, PlaneFrame):
        why = _plane_frame_inconsistency(fit.frame)
        if why:
            return f"frame: {why}"
    if fit.units is not None:
        from ..units import UNITS, unit_key

        if unit_key(fit.units) not in UNITS:
            return f"units {fit.units!r} is not a length unit leafsurf knows"
    if len(fit.triangles) == 0:
        return "no triangles"
    if fit.triangles.min() < 0 or fit.triangles.max() >= n:
        return f"triangles index vertices outside 0..{n - 1}"
    if fit.method == "cub" and (fit.gradients is None or fit.gradients.shape != (n, 2)):
        return f"a CUB fit needs gradients of shape ({n}, 2)"
    if len(fit.vertex_source_index) != n:
        return f"vertex_source_index has {len(fit.vertex_source_index)} rows for {n} vertices"
    if not 3 <= fit.n_initial <= n:
        return f"n_initial {fit.n_initial} is not in 3..{n}"
    if not 0 < fit.accuracy <= 1:
        return f"accuracy {fit.accuracy!r} is not a fraction of the z-range in (0, 1]"
    if len(fit.outline) < 3 or not np.isfinite(fit.outline).all():
        return (f"outline: need at least 3 points, all finite (got {len(fit.outline)}, "
                f"{int(np.count_nonzero(~np.isfinite(fit.outline).all(axis=1)))} not finite)")
    if np.abs(fit.vertices).max() > MAX_COORDINATE:            # (a scan's limit too)
        return (f"vertex coordinates up to {np.abs(fit.vertices).max():.3g}, over "
                f"{MAX_COORDINATE:g}")
    h = fit.history
    if not (len(h.n_points) == len(h.max_error) == len(h.rms_error)) \
            or len(h.p99_n_points) != len(h.p99_error):
        return ("history: n_points, max_error and rms_error (or p99_n_points and p99_error) "
                "differ in length")
    from .interpolate import _check_nondegenerate

    try:
        _check_nondegenerate(fit.vertices[:, :2], fit.triangles)
    except ValueError as exc:
        return str(exc)
    return None


def _plane_frame_inconsistency(frame: PlaneFrame) -> str | None:
    """What makes a plane frame read from a file unusable: an origin that is not 3 finite
    numbers, axes that are not an orthonormal 3 x 3 matrix (to 1e-6)."""
    origin, axes = np.asarray(frame.origin, float), np.asarray(frame.axes, float)
    if origin.shape != (3,) or not np.isfinite(origin).all():
        return f"origin of shape {origin.shape}, expected 3 finite numbers"
    if axes.shape != (3, 3) or not np.isfinite(axes).all():
        return f"axes of shape {axes.shape}, expected a finite 3 x 3 matrix"
    if not np.allclose(axes @ axes.T, np.eye(3), atol=1e-6):
        return "axes are not orthonormal"
    return None


def _frame_to_dict(frame) -> dict:
    d = frame.to_dict()
    d.setdefault("kind", "plane")
    return d


def _frame_from_dict(d: dict):
    kind = d.get("kind", "plane")
    if kind == "plane":
        return PlaneFrame.from_dict(d)
    if kind == "midrib":
        from .midrib import MidribFrame
        return MidribFrame.from_dict(d)
    raise FieldError(f"frame: unknown kind {kind!r} (not 'plane' or 'midrib')")


def load_fit(path: str | os.PathLike) -> LeafFit:
    """Read a fit file written by :meth:`LeafFit.save`."""
    path = os.fspath(path)
    return LeafFit.from_dict(read_json(path), path=path)


RULE_CHOICES = ("denoised", "max", "rms", "p99")
TRIANGLE_CHOICES = ("auto", "delaunay", "metric", "data")


def _scan_name(scan) -> str | None:
    """The file a ``fit_leaf`` scan argument came from, if any."""
    if isinstance(scan, (str, os.PathLike)):
        return os.fspath(scan)
    return getattr(scan, "source", None) or None


def _names_the_scan(func):
    """Prefix a FittingError's message with the scan's file when it does not name it yet
    (the frame, midrib and reduction stages do not know the file)."""
    @functools.wraps(func)
    def wrapper(scan, *args, **kwargs):
        try:
            return func(scan, *args, **kwargs)
        except FittingError as exc:
            name = _scan_name(scan)
            if name is None or str(exc).startswith(name):
                raise
            raise FittingError(f"{name}: {exc}") from exc
    return wrapper


@_names_the_scan
def fit_leaf(scan: str | os.PathLike | PointCloud | np.ndarray, *, method: str = "lin",
             accuracy: float | str = 0.01, rule: str = "denoised", frame: str = "auto",
             initial: Any = None, k: int = 1, max_points: int | None = None,
             clean: bool = True, approximate: bool | None = None, units: str | None = None,
             columns: Sequence[int] | None = None, base=None, blade_only: bool = False,
             compact: bool | None = None, triangles: str = "auto",
             gradient_neighbors: int = 20, creases: bool = True,
             progress: Callable[[int, float], None] | None = None) -> LeafFit:
    """Fit a leaf scan with the greedy reduction.

    Parameters
    ----------
    scan : path, PointCloud or (n, 3) array
        The scan (scan units).
    method : {'lin', 'cub'}
        Piecewise linear or Clough-Tocher cubic interpolant.
    accuracy : float or str
        Target, as a fraction of the z-range (``0.01`` or ``'1%'``): the fitted points'
        extent normal to their least-squares plane (:func:`accuracy_range`), the same
        length in either frame. At least the limit ``min_accuracy`` (0.01 %,
        ``LEAFSURF_LIMIT_MIN_ACCURACY``), as on the command line.
    rule : {'denoised', 'max', 'rms', 'p99'}
        What must be within ``accuracy x z-range``. ``'max'`` is the seed's rule: the maximum
        vertical error over the raw points, the surface interpolating them. ``'denoised'``:
        the maximum against a denoised reference surface (:func:`leafsurf.fitting.denoise.denoise`),
        so that noise is not interpolated. ``'rms'`` and ``'p99'``: the RMS and the 99th
        percentile of the vertical errors over the raw points.
    frame : {'auto', 'plane', 'midrib'}
        The fitting frame: the least-squares plane (height z over it), or the curvilinear
        midrib frame (s, t, h) for leaves that bend or fold over their plane. ``'auto'`` takes
        the plane where the cloud is a single-valued height field over it. In the midrib
        frame the leaf is fitted along the refined centre line and, where it differs, along
        the unrefined one, and the fit with fewer points is kept (ties: the refined line);
        ``extra['frame_reason']`` gives both counts. Where the plane frame's fold check is
        near its thresholds or the leaf is edge-on in it (:func:`near_fold`), ``'auto'``
        fits in both frames and keeps the fit with the lower 3D RMS over the point spacing
        (within 10 %: the fewer points); ``extra['frame_comparison']`` reports both.
    initial : see :func:`initial_ring`
        The initial points (default: the outline simplified to one point spacing).
    k : int
        Points inserted per greedy step.
    max_points : int, optional
        Budget of selected points.
    clean : bool
        Remove duplicates, detached fragments and outliers first (:func:`leafsurf.scans.clean.clean`).
    approximate : bool, optional
        Choose the vertex heights (and CUB gradients) by least squares over all raw points
        of their triangles instead of interpolating samples (:mod:`leafsurf.fitting.approximate`).
        Default: on for every rule but the seed's ``'max'``.
    units : str, optional
        Units of the scan's coordinates (overrides what the file says).
    columns : (3,) int, optional
        Columns of a text scan to read as x, y, z.
    base : (3,) float, 'auto' or None
        A point near the blade's base (petiole attachment), scan coordinates, for the midrib
        frame when the ends are ambiguous; ``'auto'`` or None (default): the base is chosen
        automatically (:func:`leafsurf.fitting.midrib.find_midrib`).
    compact : bool, optional
        With ``rule='denoised'`` (the default there): keep the greedy's order of points but
        only the shortest prefix of it whose approximating fit is still within the accuracy
        of the denoised surface (LIN: vertex values of least absolute error within it, by
        linear programming; CUB: least squares Lawson-reweighted toward the minimax fit,
        then moved back toward plain least squares as far as the band allows).
        LIN then also drops the prefix's vertices that the band no longer needs
        (:func:`leafsurf.fitting.decimate.decimate_lin`). An interpolating fit touches the surface
        at its vertices and errs to one side between them; the approximating one balances
        the error, so it needs fewer points for the same maximum error (CUB 21-45 %, LIN
        33-53 % with its metric triangles and decimation, on the shared scans:
        benchmarks/bench_noisy.py). Where the scan is clean for the accuracy (its robust
        noise sigma at most :data:`CLEAN_NOISE` of the threshold) and the heights of all
        the greedy's points by least squares against the denoised surface stay within the
        accuracy of it, those are kept instead (``extra['compact']`` False): a few more points,
        but a smaller RMS from the true surface (on clean creased leaves the compact fit's
        was 1.5-2.9x the seed rule's).
    triangles : {'auto', 'delaunay', 'metric', 'data'}
        How the selected points are triangulated: Delaunay, or Delaunay under the metric
        of the surface's Hessian (:func:`leafsurf.fitting.triangulation.lin_metric`: long triangles
        where the leaf is straight, short across its bends), which a LIN surface needs fewer
        points with; ``'data'`` (LIN with the compact fit only): that metric, then edges of
        the final fit flipped where that lowers the squared error against the denoised
        surface within the accuracy, the heights moved toward least squares in between
        (:func:`_flipped_within`: a valley's walls come to lie along edges;
        ``extra['n_flips']``).
        ``'auto'``: ``'data'`` for LIN with ``rule='denoised'`` and the compact fit
        (``'metric'`` without it), else Delaunay (the seed's; CUB's error is not governed by
        the Hessian, and measured it gains nothing).
    blade_only : bool
        Leave a scanned petiole out of a plane-frame fit too (found with
        :func:`leafsurf.fitting.midrib.find_midrib`); the midrib frame always fits the blade alone.
    gradient_neighbors : int
        Neighbours of the local quadratic fit that estimates CUB vertex gradients.
    creases : bool
        With ``rule='denoised'``: keep the line features the data resolves (a V-fold
        midrib's crease, a valley a few spacings wide; not a second layer of the scan, as
        stem points under the blade) in the denoised surface instead of rounding them
        (:func:`leafsurf.fitting.denoise.denoise`, **Creases**);
        ``extra['n_crease_points']`` counts the points taken for such features. On by
        default; none of the eight shared scans has one (their fits are unchanged). On a
        scan with such features that is clean for the accuracy, the greedy also goes on
        past the accuracy until the least squares of its points is within half the noise
        sigma of the denoised surface in RMS (:data:`CREASE_RMS`; ``extra['crease_rounds']``
        says how many rounds it took).
    progress : callable, optional
        ``progress(n_points, max_error)``, called during long reductions.

    Returns
    -------
    LeafFit
        The fitted surface in its fitting frame (``fit.frame``; ``fit.mesh()`` in scan
        coordinates and units), its error statistics (``fit.stats``, scan units), the
        greedy's ``history`` and the fitted points (``fit.data``).

    Raises
    ------
    ScanReadError
        The scan cannot be read.
    FittingError
        ``frame='plane'`` and the leaf folds over its reference plane, or the data is
        degenerate.
    LimitError
        ``accuracy`` under the limit ``min_accuracy``, or ``k`` over ``fit_points``.
    """
    method = check_choice(method, "method", METHODS)
    rule = check_choice(rule, "rule", RULE_CHOICES)
    check_choice(frame, "frame", ("auto", "plane", "midrib"))
    triangles = check_choice(triangles, "triangles", TRIANGLE_CHOICES)
    acc = check_floor("min_accuracy", parse_accuracy(accuracy), what=f"accuracy={accuracy!r}")
    parse_initial(initial)                   # (checked before the work)
    k = check_limit("fit_points", check_count(k, "k"), what=f"k={k}")
    units = _known_units(units)
    if max_points is not None:
        max_points = check_count(max_points, "max_points")
    gradient_neighbors = check_count(gradient_neighbors, "gradient_neighbors", minimum=6)
    clean, blade_only, creases = (check_flag(v, name) for v, name in (
        (clean, "clean"), (blade_only, "blade_only"), (creases, "creases")))
    approximate, compact = (check_flag(v, name, none=True) for v, name in (
        (approximate, "approximate"), (compact, "compact")))
    if base is not None:                  # (checked whatever the frame: not only when used)
        from .midrib import _parse_base

        _parse_base(base)
    if progress is not None and not callable(progress):
        raise OptionError(f"progress: expected a callable progress(n_points, max_error) or "
                          f"None, got {progress!r}")
    if approximate is None:
        approximate = rule != "max"
    if compact is None:
        compact = rule == "denoised" and approximate
    if compact and rule != "denoised":
        raise OptionError("compact: only with rule='denoised' (the maximum against a smooth "
                         "surface is what the shortened fit keeps)")
    if triangles == "auto":
        triangles = (("data" if compact else "metric") if method == "lin" and rule == "denoised"
                     else "delaunay")
    if triangles == "data" and not (method == "lin" and compact):
        raise OptionError("triangles: 'data' only for LIN with the compact fit of "
                          "rule='denoised' (its flips keep the maximum against the denoised "
                          "surface within the accuracy)")
    cloud = _as_cloud(scan, units=units, columns=columns)
    _check_initial_rows(initial, len(cloud))
    source_index = np.arange(len(cloud))
    cleaning = None
    neighbours = None        # the cleaning's 3D neighbour lists, for the fold check
    if clean:
        cloud, report = clean_cloud(cloud)
        source_index = np.flatnonzero(report.keep)
        _check_cleaned(cloud, report)
        _warn_large_pieces(report)
        cleaning = report.to_dict()
        cleaning.pop("keep", None)
        neighbours = report.knn
        del report
    opts = dict(method=method, accuracy=acc, rule=rule, initial=initial, k=k,
                max_points=max_points, approximate=approximate, compact=compact,
                triangles=triangles, gradient_neighbors=gradient_neighbors,
                progress=progress, cloud=cloud, source_index=source_index,
                cleaning=cleaning, creases=bool(creases))
    fr, frame_reason, blade, fold = _choose_frame(cloud.points, frame, base, neighbours)
    del neighbours           # (208 MB at a million points: not kept through the fit)
    fit = _fit_chosen(fr, frame_reason, blade, base=base, blade_only=blade_only, **opts)
    if frame == "auto" and isinstance(fr, PlaneFrame) and near_fold(fold):
        fit = _compared_with_midrib(fit, cloud.points, base, opts)
    _warn_beyond_outline(fit)
    return fit


def _compared_with_midrib(fit: "LeafFit", points: np.ndarray, base, opts: dict) -> "LeafFit":
    """A plane-frame fit whose fold check is near its thresholds, fitted in the midrib frame
    too: the better of the two (:func:`_better_frame`)."""
    from .midrib import choose_frame

    try:                                     # near the thresholds: fit in both, keep the better
        mf, why = choose_frame(points, frame="midrib",
                               **({} if base is None else {"base": base}))
        why = why.replace("(asked for)", "(compared with the plane frame)")
        blade2 = np.asarray(mf.midrib.blade_mask, bool)
        other = _fit_chosen(mf, why, blade2, base=base, blade_only=False, **opts)
    except FittingError as exc:
        return _with_comparison(fit, None, f"the midrib frame failed: {exc}")
    return _better_frame(fit, other)


#: a fit warns (:class:`leafsurf.NotOneLeafWarning`) when more than this share of its
#: points lies beyond the leaf's outline: the sparse strips and patches the alpha shape
#: leaves out are 0-4 % of the eight shared scans and 12 % of sugarbeet_ando_4 (LIN, 1 %);
#: the tomato plant of PRBonn's labelled scans, fitted as one leaf, 59 %
BEYOND_OUTLINE = 0.25


def beyond_outline(fit: "LeafFit") -> tuple[int, float]:
    """(number, share) of the points of a fit's blade that lie beyond its outline and were
    not fitted (``extra['n_outside_outline']`` of them and the fitted ones)."""
    n = int(fit.extra.get("n_outside_outline", 0) or 0)
    total = n + int(fit.stats.get("n_scan_points", 0))
    return n, (n / total if total else 0.0)


def _warn_beyond_outline(fit: "LeafFit") -> None:
    """:class:`leafsurf.NotOneLeafWarning` when more than :data:`BEYOND_OUTLINE` of the
    points lie beyond the outline: the fit then represents only part of the scan."""
    import warnings

    from .._errors import NotOneLeafWarning

    n, share = beyond_outline(fit)
    if share <= BEYOND_OUTLINE:
        return
    where = f"{fit.source}: " if fit.source else ""
    build = cli_hint("leafsurf.library.build.build_library", "leafsurf library build")
    warnings.warn(NotOneLeafWarning(
        f"{where}{n} of {n + fit.stats['n_scan_points']} points ({100 * share:.1f}%) lie "
        "beyond the outline of the surface fitted and were left out: the scan may not be "
        f"one leaf (several organs, as in a labelled plant, which {build} fits leaf by "
        "leaf; or not a leaf at all), so the fit covers only part of it"), stacklevel=3)


#: a plane-frame fit is compared with the midrib frame's when its fold check is this close to
#: the thresholds (fractions of ``tol.fold_fraction`` and ``tol.thickness_ratio``) or this many
#: of its points are near-vertical (edge-on in the plane frame): the Ando height-field scans
#: score at most 0.4, 0.78 and 4.7 %, the arched leaves of issue 20 0.9-1.0 and 19-25 %
_NEAR_FOLD, _NEAR_THICK, _NEAR_STEEP = 0.5, 0.8, 0.10
#: 3D RMS / spacing within this factor counts as equal: then the fit with fewer points wins
_RMS_TIE = 1.1


def near_fold(fold) -> bool:
    """Whether a plane frame's :class:`~leafsurf.fitting.frame.FoldCheck` is close enough to
    the fold thresholds (or edge-on enough) that :func:`fit_leaf` with ``frame='auto'`` fits
    the leaf in the midrib frame too and keeps the better fit."""
    return (fold.fold_fraction >= _NEAR_FOLD * tol.fold_fraction
            or fold.thickness_ratio >= _NEAR_THICK * tol.thickness_ratio
            or fold.steep_fraction >= _NEAR_STEEP)


def _frame_summary(fit: "LeafFit") -> dict:
    st = fit.stats
    return {"kind": "plane" if isinstance(fit.frame, PlaneFrame) else "midrib",
            "n_points": int(fit.n_points),
            "rms_3d_over_spacing": float(st.get("rms_3d_over_spacing", np.nan)),
            "rms_over_noise": float(st.get("rms_over_noise", np.nan)),
            "noise_rms_percent": float(fit.extra["noise"]["rms_percent"])}


def _better_frame(plane: "LeafFit", midrib: "LeafFit") -> "LeafFit":
    """Of two fits of one leaf, the one that represents the scan better: lower 3D RMS over
    the point spacing, and when those are within :data:`_RMS_TIE` of each other, fewer
    points (ties: the plane frame). Both are reported in ``extra['frame_comparison']``."""
    a = plane.stats["rms_3d_over_spacing"]
    b = midrib.stats["rms_3d_over_spacing"]
    if max(a, b) <= _RMS_TIE * min(a, b):
        keep_midrib = midrib.n_points < plane.n_points
        how = "3D RMS / spacing within 10 %, so the fewer points"
    else:
        keep_midrib = b < a
        how = "the lower 3D RMS / spacing"
    kept, lost = (midrib, plane) if keep_midrib else (plane, midrib)
    note = (f"fitted in both frames (the plane frame's fold check is near its thresholds), "
            f"kept the {'midrib' if keep_midrib else 'plane'} frame by {how}: "
            f"{kept.n_points} points, 3D RMS {kept.stats['rms_3d_over_spacing']:.2f} x spacing; "
            f"the {'plane' if keep_midrib else 'midrib'} frame: {lost.n_points} points, "
            f"{lost.stats['rms_3d_over_spacing']:.2f} x spacing")
    return _with_comparison(kept, lost, note)


def _with_comparison(kept: "LeafFit", other: "LeafFit | None", note: str) -> "LeafFit":
    extra = dict(kept.extra)
    extra["frame_reason"] = extra["frame_reason"] + "; " + note
    extra["frame_comparison"] = {"kept": _frame_summary(kept),
                                 "other": None if other is None else _frame_summary(other),
                                 "note": note}
    return dataclasses.replace(kept, extra=extra)


def _fit_chosen(fr, frame_reason: str, blade: np.ndarray, *, base, blade_only: bool,
                **opts) -> "LeafFit":
    """:func:`fit_leaf` in a chosen frame: the petiole left out where asked, and in a midrib
    frame the more compact of the fits along the refined and the unrefined centre lines."""
    cloud = opts["cloud"]
    petiole = _petiole_record(fr.midrib) if hasattr(fr, "midrib") else None
    if blade_only and blade.all():
        from .midrib import find_midrib

        mid = find_midrib(cloud.points, **({} if base is None else {"base": base}))
        if mid.petiole_length > 0:
            blade = np.asarray(mid.blade_mask, bool)
            fr = fit_plane_frame(cloud.points[blade])
            frame_reason += f"; petiole ({mid.petiole_length:.3g} long) left out"
            petiole = _petiole_record(mid)
    fit = _fit_in_frame(fr, blade, frame_reason, petiole, **opts)
    other = _unrefined_alternative(cloud.points, fr)
    if other is not None:                      # two centre lines: the more compact fit
        fr2, blade2 = other
        fit2 = _fit_in_frame(fr2, blade2, frame_reason, _petiole_record(fr2.midrib), **opts)
        n1, n2 = fit.n_points, fit2.n_points
        if n2 < n1:
            m = fr2.midrib
            return _with_frame_note(fit2, f"; fitted along the unrefined centre line instead"
                                          f" (blade {m.length:.3g} long, petiole "
                                          f"{m.petiole_length:.3g}): {n2} points, {n1} along "
                                          "the refined one")
        return _with_frame_note(fit, f"; fitted along the refined centre line: {n1} points, "
                                     f"{n2} along the unrefined one")
    return fit


def _check_cleaned(cloud: PointCloud, report) -> None:
    """The cleaned cloud must still make a scan (:func:`check_scan_points`), or FittingError
    saying that the cleaning left too little."""
    from .._errors import ScanReadError

    try:
        check_scan_points(cloud.points)
    except ScanReadError as exc:
        raise FittingError(f"after cleaning ({report.removed} of "
                           f"{report.removed + len(cloud)} points removed): {exc.reason}; "
                           f"try {_NO_CLEAN}") from None


def _warn_large_pieces(report) -> None:
    """Warn (:class:`leafsurf.DetachedPieceWarning`) when the cleaning dropped a detached
    piece of at least ``LARGE_PIECE`` of the kept points: stray points and patches are a
    few percent (57 of 3,466 on soybean_ando_2), a second leaf or a part of this one
    behind a gap is not, and a fit of what is left is then not the user's leaf."""
    import warnings

    from .._errors import DetachedPieceWarning

    step = next((st for st in report.steps if st.name == "fragments" and st.enabled), None)
    sizes = [] if step is None else step.params.get("dropped_sizes", [])
    large = [size for size in sizes if size >= LARGE_PIECE * report.n_output]
    if large:
        where = f"{report.source}: " if report.source else ""
        radius = step.params["radius"]
        warnings.warn(DetachedPieceWarning(
            f"{where}the cleaning dropped {len(large)} detached piece(s) of "
            f"{', '.join(map(str, large[:5]))} points (the leaf kept has {report.n_output}), "
            f"apart from it by more than {radius:.4g}{' ' + report.units if report.units else ''}:"
            " a second leaf in the scan, or a part of this one cut off by a gap; fit one "
            f"leaf per scan, or keep every piece with {_NO_CLEAN}"), stacklevel=3)


def _with_frame_note(fit: "LeafFit", note: str) -> "LeafFit":
    extra = dict(fit.extra)
    extra["frame_reason"] = extra["frame_reason"] + note
    return dataclasses.replace(fit, extra=extra)


def _unrefined_alternative(points: np.ndarray, fr):
    """The frame along the unrefined centre line of a midrib frame ``fr``
    (``fr.midrib.unrefined``), and its blade mask; None for a plane frame, or when there is
    no such line (the refinement was dropped), it takes the other end as the base, or is no
    sheet in its (s, t, h). The two lines suit different leaves (README, *Bent leaves*):
    :func:`fit_leaf` fits along both and keeps the fit with fewer points."""
    from .midrib import MidribFrame

    rib = getattr(fr, "midrib", None)
    plain = None if rib is None else rib.unrefined
    if plain is None or np.linalg.norm(plain.base - rib.base) > 0.25 * rib.length:
        return None
    mf = MidribFrame(plain)
    blade = np.asarray(plain.blade_mask, bool)
    if not check_height_field(mf.to_local(points[blade]), spacing=rib.spacing).is_height_field:
        return None
    return mf, blade


def _fit_in_frame(fr, blade: np.ndarray, frame_reason: str, petiole: dict | None, *,
                  method: str, accuracy: float, rule: str, initial, k: int,
                  max_points: int | None, approximate: bool, compact: bool, triangles: str,
                  gradient_neighbors: int, progress, cloud: PointCloud,
                  source_index: np.ndarray, cleaning: dict | None,
                  creases: bool = False) -> "LeafFit":
    """:func:`fit_leaf` once its frame is chosen: the blade's points ``cloud.points[blade]``
    in frame ``fr``, their outline, noise, denoised surface, reduction and 3D statistics."""
    from .denoise import denoise, noise_estimate

    local = fr.to_local(cloud.points[blade])
    source_index = source_index[blade]
    xy, z, first = merge_duplicates(local[:, :2], local[:, 2])
    source_index = source_index[first]
    outline, inside = _outline_and_inside(xy)
    n_excluded = int(np.count_nonzero(~inside))
    xy, z, source_index = xy[inside], z[inside], source_index[inside]
    data = np.column_stack([xy, z])
    z_range = accuracy_range(fr, xy, z)
    if len(data) < _MIN_FIT_POINTS:
        after = "cleaning and the outline" if cleaning is not None else "the outline"
        raise FittingError(f"only {len(data)} points to fit (after {after}); a "
                           f"fit needs at least {_MIN_FIT_POINTS} (the noise estimate's 12 "
                           "neighbours of each point)")
    noise = noise_estimate(data, z_range=z_range)
    surf = None
    target = z
    n_crease = 0
    if rule == "denoised":
        surf = denoise(data, noise=noise, creases=creases)   # (its neighbourhoods too)
        target = np.where(np.isfinite(surf.z_smooth), surf.z_smooth, z)
        n_crease = int(surf.crease_points.sum())
    ring = _orient_ring(initial_ring(outline, initial, spacing=outline.alpha / 2.5,
                                     source_index=source_index), xy)
    gradients = None
    if method == "cub":
        from .interpolate import local_quadratic_gradients
        gradients = local_quadratic_gradients(xy, target, xy, k=gradient_neighbors)
    # (the metric at the points the greedy inserts, computed as it inserts them: the same
    # tensors as lin_metric's over all points: 11 s of CPU on a 10^6-point leaf, at load 5)
    metric = LinMetric(xy, target) if triangles in ("metric", "data") else None
    # a flat leaf's z-range is rounding noise: never ask for less than that
    extent = float(np.ptp(xy, axis=0).max())
    threshold = max(accuracy * z_range, tol.degenerate * extent)
    core_rule = "max" if rule == "denoised" else rule
    red = Reducer(xy, target, ring, method=method, gradients=gradients, threshold=threshold,
                  rule=core_rule, k=k, max_points=max_points,
                  metric=metric).run(progress=progress)
    crease_rounds = 0
    crease_limit = _crease_rms_limit(n_crease > 0, noise.sigma, threshold) if compact else None
    if crease_limit is not None:
        crease_rounds = _greedy_for_creases(red, xy, target, threshold, crease_limit)
    fit = _fit_from_reducer(red, frame=fr, method=method, rule=rule, accuracy=accuracy,
                            z_range=z_range, threshold=threshold, source_index=source_index,
                            outline=outline, cloud=cloud, cleaning=cleaning, raw=z,
                            extra={"frame_reason": frame_reason,
                                   "noise": {"sigma": noise.sigma,
                                             "sigma_percent": noise.sigma_percent,
                                             "rms": noise.rms,
                                             "rms_percent": noise.rms_percent,
                                             "k": noise.k, "model": noise.model,
                                             "noisier_share": _noisier_share(surf)},
                                   "spacing": noise.spacing,
                                   "n_merged": int(len(local) - len(first)),
                                   "n_crease_points": n_crease,
                                   "crease_rounds": crease_rounds,
                                   "n_outside_outline": n_excluded,
                                   "approximate": bool(approximate),
                                   "triangles": triangles,
                                   "petiole": petiole})
    if compact:
        fit = _compact_or_least_squares(fit, red, xy, target, threshold, noise.sigma,
                                        creased=n_crease > 0)
        if triangles == "data":
            fit = _flipped_within(fit, xy, target, threshold)
    elif approximate:
        fit = _approximate(fit, xy, z)
    fit = _with_error_stats(fit, xy, z, target if rule == "denoised" else None)
    return _with_3d_stats(fit, fit.to_scan(fit.data))


def _petiole_record(midrib) -> dict:
    """``extra['petiole']`` of a fit: the petiole's length, its unit direction away from the
    blade and its attachment (the blade's base), scan coordinates and units."""
    return {"length": float(midrib.petiole_length),
            "direction": midrib.petiole_direction.tolist(), "attachment": midrib.base.tolist()}


def distances_3d(fit: LeafFit, points: np.ndarray, *, order: np.ndarray | None = None
                 ) -> np.ndarray:
    """Distance (scan units) from each scan point (n, 3) to the fitted surface in scan
    coordinates: to its mesh, refined 4 times per edge for CUB and for any fit in a midrib
    frame (there flat triangles in (s, t, h) are curved in scan coordinates, and the mesh of
    their corners alone cuts across the bend).

    Exact to rounding (:func:`leafsurf.fitting._distance.mesh_distances`, a numba kernel over a
    grid of triangles). trimesh's ``closest_point``, used before, now and then missed the
    nearest triangle of a subdivided CUB mesh by up to 5e-8 mm (soybean_ando_1, measured).
    """
    from ._distance import mesh_distances

    verts, faces = fit.mesh_arrays(resolution=4 if fit.curved_between_vertices else None)
    return mesh_distances(verts, faces, np.asarray(points, float), order=order)


def _with_3d_stats(fit: LeafFit, points: np.ndarray) -> LeafFit:
    """Add the 3D distances from the fitted points (scan coordinates) to the surface."""
    from ..scans._knn import SortedTree

    tree = SortedTree(points)        # (its grid order serves the distances too)
    d = distances_3d(fit, points, order=tree.order)
    nn, _ = tree.self_knn(2)
    spacing = float(np.median(nn[:, 1]))
    st = dict(fit.stats)
    st.update(rms_3d=float(np.sqrt(np.mean(d ** 2))), max_3d=float(d.max()),
              median_spacing_3d=spacing, rms_3d_over_spacing=float(np.sqrt(np.mean(d ** 2)))
              / spacing)
    return dataclasses.replace(fit, stats=st)


def _noisier_share(surf) -> float | None:
    """Share of the fitted points where the denoiser found the scan locally noisier than its
    typical and smoothed more (:func:`leafsurf.fitting.denoise.denoise`'s local noise); None without
    a denoised surface."""
    if surf is None:
        return None
    if surf.point_noise is None:
        return 0.0
    return float(np.mean(surf.point_noise > surf.noise_rms))


def _outline_and_inside(xy: np.ndarray) -> tuple[Outline, np.ndarray]:
    """The leaf's concave outline, and which points to fit: those inside it or within half
    a point spacing of it. Points farther out (isolated points, sparse strips the alpha
    shape left out) are not fitted, so no triangle reaches out to them. The outline's
    indices are remapped to the kept points."""
    import shapely

    outline = leaf_outline(xy)
    tol = 0.5 * outline.alpha / 2.5
    zone = outline.polygon.buffer(tol)
    shapely.prepare(zone)            # (prepared: 0.15 s for 100,000 points instead of 3.2 s)
    # covers = contains or on the boundary: point objects only for the few not contained
    inside = shapely.contains_xy(zone, xy[:, 0], xy[:, 1])
    rest = np.flatnonzero(~inside)
    inside[rest] = shapely.covers(zone, shapely.points(xy[rest]))
    inside[outline.indices] = True
    remap = np.cumsum(inside) - 1
    return Outline(remap[outline.indices], outline.xy, outline.alpha), inside


def _known_units(units: Any) -> str | None:
    """``units`` as its :func:`leafsurf.units.unit_key` ('Millimetres' -> 'mm'), None for
    none; an OptionError for anything that is not a length unit
    (:func:`leafsurf.units.length_unit`)."""
    from ..units import length_unit

    return length_unit(units)


def _as_cloud(scan, *, units, columns) -> PointCloud:
    if isinstance(scan, (str, os.PathLike)):
        return read_scan(scan, units=units, columns=columns)
    if isinstance(scan, PointCloud):
        cloud = scan if units is None else PointCloud(scan.points, units, scan.source,
                                                      scan.columns)
    else:
        if np.iscomplexobj(scan):
            raise OptionError("scan: complex-valued points; give real (x, y, z) coordinates")
        points = np.asarray(scan, float)
        if columns is not None and points.ndim == 2:      # (the npy reader's choice)
            from ..scans.cloud import _pick_columns

            points = points[:, list(_pick_columns(columns, points.shape[1], None, None))]
        cloud = PointCloud(points, units)
    check_scan_points(cloud.points, cloud.source)
    return cloud



def _choose_frame(points: np.ndarray, frame: str, base, neighbours=None):
    """(frame object, reason, blade mask over ``points``, the plane frame's
    :class:`~leafsurf.fitting.frame.FoldCheck` or None when the midrib frame was asked for).
    ``neighbours``: the 3D nearest neighbours of ``points`` that the cleaning found
    (:attr:`leafsurf.scans.clean.CleanReport.knn`), for the fold check.
    (Errors do not name the scan: :func:`fit_leaf`'s wrapper does.)"""
    if frame == "midrib":
        plane_check = None
    else:                     # (checked once: the near-fold test of fit_leaf reuses it)
        plane = fit_plane_frame(points)
        plane_check = (plane, check_height_field(plane.to_local(points),
                                                 neighbours=neighbours))
    if frame == "plane":
        fr, fold = plane_check
        if not fold.is_height_field:
            raise FittingError(f"the leaf folds over its reference plane ({fold}); a "
                               "height field over the plane would fit it wrongly: use the "
                               f"midrib frame ({_MIDRIB_HINT})")
        return fr, f"plane frame (asked for): {fold}", np.ones(len(points), bool), fold
    from .midrib import choose_frame

    opts = {} if base is None else {"base": base}
    fr, reason = choose_frame(points, frame=frame, plane_check=plane_check, **opts)
    blade = np.ones(len(points), bool)
    if hasattr(fr, "midrib") and fr.midrib.blade_mask is not None:
        blade = np.asarray(fr.midrib.blade_mask, bool)
    return fr, reason, blade, None if plane_check is None else plane_check[1]


def _fit_from_reducer(red: Reducer, *, frame, method, rule, accuracy, z_range, threshold,
                      source_index, outline, cloud, cleaning, raw, extra) -> LeafFit:
    verts, tris = red.vertices, red.vertex_triangles
    xyz = np.column_stack([red.xy[verts], red.z[verts]])
    grads = None if method == "lin" else red.gradients[verts]
    stats = {
        "n_scan_points": int(len(red.z)),
        "n_initial": int(len(red.ring)),
        "n_points": int(len(verts)),
        "z_range": z_range,
        "height_range": float(np.ptp(raw)),
        "threshold": threshold,
        "n_outside": int(np.count_nonzero(red.outside)),
        "n_blocked": red.n_blocked,
        "greedy_converged": bool(_rule_value(red, "max" if rule == "denoised" else rule)
                                 <= threshold),
    }
    return LeafFit(frame=frame, method=method, rule=rule, accuracy=accuracy, vertices=xyz,
                   triangles=tris, gradients=grads, n_initial=len(red.ring),
                   vertex_source_index=source_index[verts], outline=outline.xy, stats=stats,
                   history=red.history, units=cloud.units, source=cloud.source,
                   cleaning=cleaning, extra=extra, data=np.column_stack([red.xy, raw]))


def _approximate(fit: LeafFit, xy: np.ndarray, z: np.ndarray) -> LeafFit:
    """Replace the vertex values (and CUB gradients) by least squares over the points
    ``(xy, z)`` (the raw points, or the denoised surface at them)."""
    from .approximate import fit_vertex_values

    values, grads = fit_vertex_values(xy, z, fit.vertices[:, :2], fit.triangles,
                                      method=fit.method, gradients=fit.gradients,
                                      initial_values=fit.vertices[:, 2], outside="project")
    v = fit.vertices.copy()
    v[:, 2] = values
    return dataclasses.replace(fit, vertices=v, gradients=grads if fit.method == "cub" else None)


#: Lawson iterations of the compact fit: reweighting the least squares by the residuals
#: moves it toward the minimax (smallest maximum error) fit
MINIMAX_ITERATIONS = 8
#: damping toward the initial values (CUB: the local-quadratic gradients) in the compact
#: fit's least squares, relative to the data's weight per unknown (see
#: :func:`leafsurf.fitting.approximate.fit_vertex_values`). The Lawson reweighting leaves a few
#: gradients nearly unconstrained: with the default 1e-6 they ran to slopes of 54
#: (sugarbeet_ando_4 CUB at 5 %) and 13 (soybean_ando_3 at 1 %), spikes in the surface; 1e-3
#: keeps every slope of the eight scans' fits at 5 and 1 % below 7 and needs the same or fewer
#: points (measured)
COMPACT_DAMPING = 1e-3
#: simplex iterations a linear program of the LIN band fit may take, per row of its
#: constraints (past it: the minimax program falls back to least squares, the refinement keeps
#: the minimax values). A count, not seconds, so that a fit's result never depends on how busy
#: the machine is (a 30 s wall-clock limit did: soybean_ando_2's least-absolute-error program,
#: 7,609 iterations over 11,850 rows and 3.3 s of CPU, ran out of time under load and the fit
#: came out different). The eight shared scans' programs need at most 0.7 per row (measured).
_LP_ITERATIONS_PER_ROW = 10


def _lp_iterations(rows: int) -> int:
    return int(_LP_ITERATIONS_PER_ROW * max(rows, 1000))
#: above this many points the LIN band fit's refinement is least squares moved into the band
#: instead of the least-absolute-error program (which has an unknown per point: it took 55 s
#: on a 300,000-point leaf, measured)
LAE_MAX_POINTS = 20_000


def _prefix_mesh(red: Reducer, n: int, xy: np.ndarray):
    """The triangulation of the first ``n`` selected points of ``red`` (the initial ring
    first): (vertex ids into ``xy``, triangles into them, the vertices' (x, y))."""
    from .approximate import compact_triangulation
    from .triangulation import triangulate

    # (on the prefix's points alone, on the Reducer's grid: the same triangles as over all
    # points, without a scan-sized Reducer per prefix)
    order = red.vertices[:n]
    tri = triangulate(red.xy[order], np.arange(len(red.ring)),
                      interior=np.arange(len(red.ring), n),
                      metric=None if red.metric is None else red.metric[order],
                      grid=red.ixy[order])
    ids, tris = compact_triangulation(order[tri.triangles])
    return ids, tris, red.xy[ids]


def _lin_program(xy: np.ndarray, vxy: np.ndarray, tris: np.ndarray):
    """The LIN program of a triangulation: (design matrix (points, vertices) CSR, the
    vertices no point depends on (bool), each point's triangle and where it is measured)."""
    from .approximate import design_matrix, locate_points

    ti, at, _ = locate_points(xy, vxy, tris, outside="project")
    A = design_matrix(vxy, tris, ti, at, method="lin").tocsr()
    free = np.asarray(abs(A).sum(axis=0)).ravel() == 0
    return A, free, ti, at


def _lin_band_fit(xy: np.ndarray, target: np.ndarray, vxy: np.ndarray, ids: np.ndarray,
                  tris: np.ndarray, threshold: float, refine: bool = True,
                  hulls: dict | None = None):
    """LIN vertex values with every error within ``threshold``, by linear programming.

    ``refine``: among all values that keep every error within the threshold, the ones of
    least total absolute error (so the surface stays as close to the target as the band
    allows, not anywhere inside it). Otherwise, or where that program has no solution (no
    values are within the threshold) or is not solved, the minimax values (smallest maximum
    error ``e``; a linear program in the values and ``e``). Vertices no point depends on
    keep their target value. ``refine=False`` is enough to know whether the threshold can be
    met. Returns the :func:`_prefix_fit` tuple (its error is ``e`` when that misses the
    threshold), or None when the solver does not finish (the caller then uses least
    squares). ``hulls``: a cache for :func:`leafsurf.fitting.approximate.binding_points`
    shared by the calls of one fit.
    """
    from .approximate import binding_points, fit_vertex_values, lp_scale, minimax_values

    A, free, ti, at = _lin_program(xy, vxy, tris)
    npt, nv = A.shape

    def values_of(x):
        v = x[:nv].copy()
        v[free] = target[ids][free]
        return v, float(np.abs(target - A @ v).max())

    band = threshold * (1 - _LP_MARGIN)      # inside, for the solver's feasibility tolerance
    lae = refine and npt <= LAE_MAX_POINTS
    if lae:
        # least absolute error within the band (its values are kept whatever the minimax
        # ones would be, so those are not asked for)
        scale = lp_scale(target)              # heights near unit size for HiGHS's tolerances
        res = _least_absolute_error(A, target / scale, band / scale)
        if res is not None:
            values, err = values_of(res * scale)
            if err <= threshold:
                return ids, tris, values, None, err
    # minimax: the smallest maximum error e, over the points that can bind it (exact)
    rows = binding_points(ti, at, target, cache=hulls)
    mm = minimax_values(A[rows], target[rows], max_iterations=_lp_iterations(2 * len(rows)))
    if mm is None:
        return None
    values, err = values_of(mm[0])
    if err > band or not refine or lae:
        return ids, tris, values, None, err
    # (a least-absolute-error program has an unknown per point: on large scans, the
    # least-squares values moved toward the minimax ones just far enough to be in the band)
    ls, _ = fit_vertex_values(xy, target, vxy, tris, method="lin", initial_values=values,
                              outside="project", regularization=1e-9)
    values = _toward_band(A, target, ls, values, band)
    return ids, tris, values, None, float(np.abs(target - A @ values).max())


#: how the LIN band fit's least-absolute-error program is solved, first (then by the
#: 'inequality' form if HiGHS does not finish it): 'dual' (its dual program, a row per vertex,
#: by HiGHS's dual simplex; the values are the dual's row prices), 'standard' (the
#: least-absolute-deviations standard form, a row per point, by HiGHS's interior point method
#: and crossover) or 'inequality' (two rows per point, by HiGHS's simplex). The optimum is
#: unique, and the three give the same values. Measured on the nine programs of the eight
#: shared scans' LIN fits at 1 % (1,824-7,287 points, 35-161 vertices; idle, one process,
#: after a first solve): 'dual' 0.024-0.115 s, 'standard' 0.078-0.447 s, 'inequality'
#: 0.24-2.7 s; the largest difference of a value from the 'standard' form's 2.0e-12
#: (soybean_ando_2, z-range 16.7)
LAE_FORM = "dual"


def _least_absolute_error(A, target: np.ndarray, band: float) -> np.ndarray | None:
    """The values ``v`` minimising ``sum |target - A v|`` with every ``|target - A v| <= band``
    (a linear program), or None if it has no solution (no values are within ``band``) or
    HiGHS does not finish.

    Solved in the form :data:`LAE_FORM` names, else (where HiGHS stops short: iteration
    limit, numerical trouble) in the 'inequality' form; all have the same optimum:

    - 'inequality': unknowns ``(v, s)``, ``-s <= target - A v <= s``, ``0 <= s <= band``,
      minimise ``sum(s)`` (``2n`` inequality rows for ``n`` points).
    - 'standard': unknowns ``(v, p, q)``, ``A v + p - q = target``, ``0 <= p, q <= band``,
      minimise ``sum(p + q)`` (``n`` equality rows).
    - 'dual': its dual, with an unknown ``y_i = s_i + a_i - b_i`` per point
      (``-1 <= s_i <= 1``, ``a_i, b_i >= 0``): maximise ``target . y - band sum(a + b)``
      subject to ``A^T y = 0`` (a row per vertex, a few dozen to a few hundred, where the
      others have one or two per point). ``v`` is the prices of those rows at the optimum.
    """
    for form in dict.fromkeys([LAE_FORM, "inequality"]):
        status, v = _LAE_FORMS[form](A, target, band)
        if status in (0, 2):           # solved, or infeasible (another form cannot help)
            return v
    return None


def _lae_dual(A, target: np.ndarray, band: float) -> tuple[int, np.ndarray | None]:
    """:func:`_least_absolute_error`'s 'dual' form."""
    import scipy.sparse as sp

    from ._highs import linprog

    npt, nv = A.shape
    at = sp.csc_matrix(A).T.tocsr()
    a_eq = sp.hstack([at, at, -at]).tocsc()
    bounds = np.zeros((3 * npt, 2))
    bounds[:npt] = (-1.0, 1.0)
    bounds[npt:, 1] = np.inf
    res = linprog(-np.concatenate([target, target - band, -target - band]), A_eq=a_eq,
                  b_eq=np.zeros(nv), bounds=bounds, solver="simplex",
                  max_iterations=_lp_iterations(3 * npt))
    # (the prices are d(objective)/d(b_eq) of the minimised negative: v = -prices; an
    # unbounded dual is an infeasible primal)
    status = 2 if res.status == 3 else res.status
    return status, (-res.eq_marginals if res.status == 0 else None)


def _lae_standard(A, target: np.ndarray, band: float) -> tuple[int, np.ndarray | None]:
    """:func:`_least_absolute_error`'s 'standard' form."""
    import scipy.sparse as sp

    from ._highs import free_then_box, linprog

    npt, nv = A.shape
    eye = sp.identity(npt, format="csr")
    a_eq = sp.hstack([A, eye, -eye]).tocsc()
    res = linprog(np.concatenate([np.zeros(nv), np.ones(2 * npt)]), A_eq=a_eq, b_eq=target,
                  bounds=free_then_box(nv, 2 * npt, band), solver="ipm",
                  max_iterations=_lp_iterations(2 * npt))
    return res.status, (res.x[:nv] if res.status == 0 else None)


def _lae_inequality(A, target: np.ndarray, band: float) -> tuple[int, np.ndarray | None]:
    """:func:`_least_absolute_error`'s 'inequality' form."""
    import scipy.sparse as sp

    from ._highs import free_then_box, linprog

    npt, nv = A.shape
    eye = sp.identity(npt, format="csr")
    a_ub = sp.vstack([sp.hstack([A, -eye]), sp.hstack([-A, -eye])]).tocsc()
    res = linprog(np.concatenate([np.zeros(nv), np.ones(npt)]), A_ub=a_ub,
                  b_ub=np.concatenate([target, -target]),
                  bounds=free_then_box(nv, npt, band),
                  max_iterations=_lp_iterations(a_ub.shape[0]))
    return res.status, (res.x[:nv] if res.status == 0 else None)


#: each form: (A, target, band) -> (:func:`leafsurf.fitting._highs.linprog` status, values or
#: None)
_LAE_FORMS = {"dual": _lae_dual, "standard": _lae_standard, "inequality": _lae_inequality}


def _nearest_within(r_ls: np.ndarray, r_ok: np.ndarray, band: float) -> float:
    """The smallest ``t`` in [0, 1] with every ``|r_ls + t (r_ok - r_ls)| <= band``: the
    residuals of unknowns moved from the least-squares ones (``r_ls``) toward ones within the
    band (``r_ok``, at t = 1). The residuals are linear in the unknowns, so the maximum error
    is convex along the segment and bisection finds it."""
    def worst(t):
        return float(np.abs(r_ls + t * (r_ok - r_ls)).max())

    if worst(0.0) <= band:
        return 0.0
    lo, hi = 0.0, 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if worst(mid) <= band else (mid, hi)
    return hi


def _toward_band(A, target: np.ndarray, ls: np.ndarray, minimax: np.ndarray,
                 band: float) -> np.ndarray:
    """The least-squares values ``ls``, moved along the segment to the (feasible) minimax
    values until every error is within ``band`` (:func:`_nearest_within`)."""
    t = _nearest_within(target - A @ ls, target - A @ minimax, band)
    return ls + t * (minimax - ls)


def _prefix_fit(red: Reducer, n: int, xy: np.ndarray, target: np.ndarray, method: str,
                threshold: float | None = None, refine: bool = True,
                hulls: dict | None = None):
    """Approximating fit of ``target`` on the first ``n`` selected points of ``red``:
    (vertex ids, triangles into them, values, gradients or None, max |error|).

    LIN with a ``threshold``: the values are the least-absolute-error ones within it
    (:func:`_lin_band_fit`, a linear program: the exact minimax question). Otherwise the
    vertex values are least squares, then Lawson-reweighted toward the minimax fit
    (weights multiplied by the absolute residuals, ``MINIMAX_ITERATIONS`` times); the fit of
    smallest maximum error is kept. (Data-dependent flips were tried here too: on the shared
    scans they did not lower the maximum, see benchmarks/bench_noisy.py.)"""
    from .approximate import _ls_setup, _ls_solve

    ids, tris0, vxy = _prefix_mesh(red, n, xy)
    if method == "lin" and threshold is not None:
        band = _lin_band_fit(xy, target, vxy, ids, tris0, threshold, refine, hulls)
        if band is not None:
            return band
    best = None
    weights = np.ones(len(target))
    # (the triangulation is the same in every round: its points are located once)
    prep = _ls_setup(xy, target, vxy, tris0, method=method,
                     gradients=None if method == "lin" else red.gradients[ids],
                     initial_values=target[ids], outside="project")
    first = None
    for _ in range(MINIMAX_ITERATIONS + 1):
        tris = tris0
        values, grads = _ls_solve(prep, weights=weights, regularization=COMPACT_DAMPING)
        res = np.abs(prep.residuals(values, grads))
        err = float(res.max())
        if first is None:                              # plain least squares
            first = (values, grads)
        if best is None or err < best[4]:
            best = (ids, tris, values, grads, err)
        if err == 0.0:                                 # exact (a plane): nothing to reweight
            break
        weights = weights * res
        weights = weights / weights.mean() + 1e-3
    if refine and threshold is not None and best[4] <= threshold:
        # (the Lawson weights that bring the maximum down spread the error over the band:
        # CUB valley 3 spacings wide, 0.5 % noise, benchmarks/bench_creases.py)
        best = (ids, tris0, *_toward_least_squares(prep, first, best[2:4], threshold))
    return best


def _toward_least_squares(prep, ls, ok, threshold: float):
    """Unknowns ``ok`` (values, gradients or None; every error within ``threshold``) moved
    toward the plain least-squares ones ``ls`` as far as every error stays within it
    (:func:`_nearest_within`), on the problem ``prep`` (made by
    :func:`leafsurf.fitting.approximate._ls_setup`): the same points with a smaller RMS.
    Returns (values, gradients, max |error|)."""
    (v0, g0), (v1, g1) = ls, ok
    r0, r1 = prep.residuals(v0, g0), prep.residuals(v1, g1)
    t = _nearest_within(r0, r1, threshold)     # t: 0 the least squares, 1 as they were
    grads = None if g1 is None else g0 + t * (g1 - g0)
    return v0 + t * (v1 - v0), grads, float(np.abs(r0 + t * (r1 - r0)).max())


def _decimated(red: Reducer, best, xy: np.ndarray, target: np.ndarray, threshold: float,
               pos: dict, hulls: dict | None = None):
    """The LIN prefix fit ``best`` without the vertices it does not need
    (:func:`leafsurf.fitting.decimate.decimate_lin`, latest-inserted first: ``pos`` maps a point id
    to its place in the greedy's order), then the least-absolute-error values within the
    threshold on what is left."""
    from .decimate import decimate_lin

    ids, tris, values, _, _ = best
    order = np.argsort([-pos[int(v)] for v in ids], kind="stable")
    try:
        keep, tris, values = decimate_lin(
            xy, target, red.xy[ids], values, tris, threshold=threshold, order=order,
            metric=None if red.metric is None else red.metric[ids])
    except ValueError:
        # (the prefix's values miss the threshold by rounding: refine them, keep the vertices)
        keep = np.ones(len(ids), bool)
    new_id = np.cumsum(keep) - 1
    ids, tris = ids[keep], new_id[tris]
    band = _lin_band_fit(xy, target, red.xy[ids], ids, tris, threshold, hulls=hulls)
    if band is not None and band[4] <= threshold:
        return band
    # (the solver ran out of time: the decimation's own values are within the threshold)
    from .approximate import surface_residuals

    err = np.abs(surface_residuals(xy, target, red.xy[ids], values[keep], tris, method="lin",
                                   outside="project")).max()
    return ids, tris, values[keep], None, float(err)


#: prefixes of more vertices than this are decided by HiGHS alone: the exact solver keeps a
#: dense basis inverse of (vertices + 1)^2 numbers, where HiGHS factorises sparsely.
#: Measured at load 5 on the prefixes of soybean_ando_1's fit at 0.5 % (``leafsurf fit
#: sample:soybean_ando_1 --accuracy 0.5%``, 3,466 points, each prefix's decision timed
#: alone): 300-400 vertices 0.10-0.24 s, HiGHS over the points that can bind 0.11-0.19 s:
#: about even there (at 1 %, 121-218 vertices: 0.015-0.066 s against 0.07-0.14 s; on a
#: 10^6-point leaf HiGHS's program needs the convex hulls of all points first)
EXACT_MAX_VERTICES = 400
#: larger prefixes are decided by the exact solver too where the points are many for their
#: vertices (``n^3 <= EXACT_ROWS_FACTOR * points``, up to ``EXACT_LARGEST_VERTICES``): its
#: time grows with the vertices (its dense basis inverse's updates, about as ``n^3``),
#: HiGHS's with the points that can bind. Measured (CPU of each decision, idle; the same
#: decisions and fit either way): the real maize leaf1 at 1 % (85,511 points, prefixes of
#: 495-718 vertices) exact 0.12-1.32 s against HiGHS about 1.6 s, the whole LIN fit 33.8 s
#: -> 24.5 s; soybean_ando_1 at 0.25 % (3,466 points, 551-726 vertices) exact 0.16-1.12 s
#: against HiGHS 0.18-0.46 s, so HiGHS there (``n^3 / points`` 4.8e4-1.1e5 against the
#: maize's 1.4e3-4.3e3)
EXACT_ROWS_FACTOR = 10_000
EXACT_LARGEST_VERTICES = 3000          # (a basis inverse of 72 MB)


def _lin_prefix_exact(red: Reducer, n: int, xy: np.ndarray, target: np.ndarray,
                      threshold: float):
    """Can the LIN approximating fit on the first ``n`` selected points of ``red`` meet
    ``threshold``? Decided by the exact minimax solver over all points, by constraint
    generation (:func:`leafsurf.fitting._chebyshev.chebyshev_rows`: the simplex on the rows
    that bind, found from each triangle's extreme points; the same optimum as over all rows):
    (False, None) when its certified lower bound exceeds the threshold (HiGHS's feasible
    answer can be no better, so :func:`_prefix_fit` says no too); (True, fit) when its
    values' maximum error over all points is within ``threshold * (1 - LP_MARGIN)``, ``fit``
    the :func:`_prefix_fit` tuple of those values; (None, None) in between or when the
    solver does not finish (the caller asks :func:`_prefix_fit`).

    The bisection of :func:`_compact` needs only this decision for all but the chosen
    prefix. No convex hulls (:func:`leafsurf.fitting.approximate.binding_points`), no
    scan-sized program: a prefix of a 10^6-point leaf is decided in a few simplex solves
    over a few hundred rows and as many passes over the points."""
    from ._chebyshev import chebyshev_rows
    from .approximate import design_matrix, locate_points

    if n > EXACT_MAX_VERTICES and not (n <= EXACT_LARGEST_VERTICES
                                       and n ** 3 <= EXACT_ROWS_FACTOR * len(xy)):
        return None, None
    ids, tris, vxy = _prefix_mesh(red, n, xy)
    ti, at, _ = locate_points(xy, vxy, tris, outside="project")
    A = design_matrix(vxy, tris, ti, at, method="lin")      # (3 entries a row)
    margin = threshold * (1 - _LP_MARGIN)
    got = chebyshev_rows(A.indices.reshape(-1, 3), A.data.reshape(-1, 3), target, len(ids),
                         group=ti, x0=target[ids], refuse_above=threshold,
                         accept_below=margin)
    if got is None:
        return None, None
    x, _, lower, _ = got
    if lower > threshold:
        return False, None
    values = x.copy()
    free = np.asarray(abs(A).sum(axis=0)).ravel() == 0      # (no point depends on them)
    values[free] = target[ids][free]
    err = float(np.abs(target - A @ values).max())
    if err <= margin:
        return True, (ids, tris, values, None, err)
    return None, None


def _compact(fit: LeafFit, red: Reducer, xy: np.ndarray, target: np.ndarray,
             threshold: float, rms_limit: float = np.inf) -> LeafFit:
    """The shortest prefix of the greedy order whose approximating fit meets ``threshold``
    (bisection on the prefix length; the error is nearly monotone in it), LIN without the
    vertices it then does not need, as a LeafFit. CUB: its RMS error must also be within
    ``rms_limit`` (unless even all the greedy's points miss that).

    LIN: each step of the bisection is decided by the exact solver
    (:func:`_lin_prefix_exact`), HiGHS only where that cannot decide; the chosen prefix's
    values are HiGHS's (:func:`_prefix_fit`, as before: the decimation starts from them)."""
    lo, hi = len(red.ring), red.n_vertices
    # (LIN: the bisection needs only the minimax values; the chosen prefix is decimated and
    # refined after)
    hulls: dict = {}                          # binding points by triangle, for every prefix

    def meets(n: int):
        """(whether the prefix of n points meets the threshold, its fit, whether that fit
        is the exact solver's)"""
        if fit.method == "lin":
            ok, cand = _lin_prefix_exact(red, n, xy, target, threshold)
            if ok is not None:
                return ok, cand, True
        # (LIN: HiGHS's minimax values only; CUB: moved toward least squares as far as the
        # band allows, a few vector operations, so the chosen prefix's fit is final)
        cand = _prefix_fit(red, n, xy, target, fit.method, threshold,
                           refine=fit.method != "lin", hulls=hulls)
        return cand[4] <= threshold and (limit == np.inf or rms(cand) <= limit), cand, False

    def rms(cand) -> float:
        """The RMS error of a CUB prefix fit against ``target``."""
        from .approximate import surface_residuals
        ids, tris, values, grads, _ = cand
        r = surface_residuals(xy, target, red.xy[ids], values, tris, method="cub",
                              gradients=grads)
        return float(np.sqrt(np.mean(r * r)))

    limit = np.inf                   # (the RMS limit, once all the greedy's points meet it)
    ok, best, best_exact = meets(hi)
    if ok and fit.method == "cub" and rms_limit < np.inf and rms(best) <= rms_limit:
        limit = rms_limit
    if not ok:
        # least squares does not meet the maximum with all the greedy's points: keep the
        # interpolating fit, which does
        return dataclasses.replace(fit, extra=dict(fit.extra, compact=False))
    while hi - lo > max(1, (hi - lo) // 64 if hi - lo > 256 else 1):
        mid = (lo + hi) // 2
        ok, cand, cand_exact = meets(mid)
        if ok:
            hi, best, best_exact = mid, cand, cand_exact
        else:
            lo = mid
    if best_exact:
        # the chosen prefix's values from HiGHS, as before (the decimation starts from
        # them); the exact ones if HiGHS's miss the threshold (it stopped short of the
        # optimum)
        highs = _prefix_fit(red, hi, xy, target, "lin", threshold, refine=False, hulls=hulls)
        if highs[4] <= threshold:
            best = highs
    # a point id's place in the greedy's order (the initial ring first)
    pos = {int(v): i for i, v in enumerate(red.vertices)}
    if fit.method == "lin":
        best = _decimated(red, best, xy, target, threshold, pos, hulls)
    ids, tris, values, grads, _ = best
    # keep the fit's vertex order: the initial ring first, then the greedy's insertion order
    order = np.argsort([pos[int(v)] for v in ids], kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    ids, values, tris = ids[order], np.asarray(values)[order], rank[tris]
    grads = None if grads is None else np.asarray(grads)[order]
    vertices = np.column_stack([red.xy[ids], values])
    st = dict(fit.stats, n_points=int(len(ids)), n_greedy_points=int(red.n_vertices))
    return dataclasses.replace(
        fit, vertices=vertices, triangles=tris, gradients=grads, stats=st,
        vertex_source_index=fit.vertex_source_index[[pos[int(v)] for v in ids]],
        n_initial=int(np.count_nonzero(np.isin(ids, red.ring))),
        extra=dict(fit.extra, compact=True))


#: the compact fit is for scans whose noise is near the accuracy: where the robust noise
#: sigma is at most this fraction of the threshold, the greedy's points do not chase noise,
#: and their heights of least squares against the denoised surface are kept when they stay
#: within the threshold of it. On the creased synthetic strap leaves
#: (``python benchmarks/bench_creases.py``) the compact fit's RMS from the true surface was
#: 1.5-2.9x the seed rule's on clean data; the least-squares fit's (LIN with its flips) is
#: 0.15-0.86x with at most one point more. The eight shared scans' sigmas are 0.8-4.3 % of the
#: z-range: at 1 % they keep the compact fit.
CLEAN_NOISE = 0.25


def _clean_for(sigma: float, threshold: float) -> bool:
    """Whether a scan of robust noise ``sigma`` is clean for ``threshold``
    (:data:`CLEAN_NOISE`; both in scan units)."""
    return sigma <= CLEAN_NOISE * threshold
#: on a scan with creases (the denoised surface keeps line features, ``n_crease_points`` > 0),
#: the compact CUB fit's RMS error against the denoised surface at most this fraction of the
#: robust noise sigma. A C1 surface rounds a crease, and the shortest prefix that meets the
#: maximum spreads its error over the band: valley 3 spacings wide at 0.5 % noise, RMS from
#: the true surface 0.72x the noise's with the maximum alone, 0.54x with this (1,157 -> 1,376
#: points; ``python benchmarks/bench_creases.py``). Not on scans without creases:
#: sugarbeet_ando_1's CUB fit at 1 % is at 0.48 of sigma, and 0.3 would take it from 50 to 60
#: points (measured with the limit on every scan)
COMPACT_RMS = 0.3


def _compact_or_least_squares(fit: LeafFit, red: Reducer, xy: np.ndarray,
                              target: np.ndarray, threshold: float,
                              sigma: float, creased: bool = False) -> LeafFit:
    """The default rule's fit: on a scan clean for the accuracy (robust noise ``sigma`` at
    most :data:`CLEAN_NOISE` x ``threshold``) the greedy's points with the heights (and CUB
    gradients) of least squares against the denoised ``target``, if every error against it
    is within ``threshold``; else the compact fit (:func:`_compact`). ``extra['compact']``
    says which (the compact CUB fit on a scan with creases also keeps its RMS error within
    :data:`COMPACT_RMS` x ``sigma``)."""
    if _clean_for(sigma, threshold):
        ls = _approximate(fit, xy, target)
        if np.abs(surface_errors(ls, xy, target)).max() <= threshold:
            return dataclasses.replace(ls, extra=dict(ls.extra, compact=False))
    limit = COMPACT_RMS * sigma if creased and fit.method == "cub" else np.inf
    return _compact(fit, red, xy, target, threshold, rms_limit=limit)


#: on a scan with creases that is clean for the accuracy (robust noise sigma at most
#: :data:`CLEAN_NOISE` x the threshold, and the least squares of the greedy's points within
#: it), the default rule's greedy goes on past the threshold until the least-squares fit of
#: its points has an RMS error against the denoised surface of at most this fraction of
#: sigma (:func:`_greedy_for_creases`). A fit that meets the
#: maximum spreads its error along a crease: the V-fold strap at 0.1 % noise, LIN at 1 %,
#: was 1.27x the noise RMS from its true surface with the greedy's 58 points, 0.29x with 79
#: (valley 2 and 3 spacings wide: 0.58x and 0.65x before, 0.36x and 0.35x with 545 and 560
#: points instead of 466 and 422; valley 3 wide CUB 0.61x -> 0.52x, 1,449 -> 1,593 points;
#: ``python benchmarks/bench_creases.py``)
CREASE_RMS = 0.5
#: ... where that RMS error, ``CREASE_RMS x sigma``, is at least this fraction of the
#: threshold: below it the noise is too small to matter at the accuracy (a clean scan's
#: sigma is near 0), the greedy's points are kept, and the rounds needed are bounded
#: (:data:`_CREASE_SHRINK`)
CREASE_RMS_FLOOR = 0.04
#: ... with about this many times the greedy's points at the accuracy at most. A creased
#: scan can be clean for a coarse accuracy, where half the noise sigma is far below the
#: threshold: the V-fold of :func:`leafsurf.scans.synthetic.creased_leaf` at 0.5 % noise
#: and 5 % took 126 LIN points without this bound, 83 with it (at 1 % noise and 10 %: 81
#: and 56). The creased synthetic leaves at 0.1 % noise and 1 % needed 1.10-1.36x
#: (measured)
CREASE_GROWTH = 1.5
#: the greedy's threshold shrinks by this factor a round: with :data:`CREASE_RMS_FLOOR`, at
#: most 20 rounds (a fit's RMS error is at most its maximum)
_CREASE_SHRINK = 0.85


def _crease_rms_limit(creased: bool, sigma: float, threshold: float) -> float | None:
    """The RMS error against the denoised surface that the default rule's points must allow
    on this scan (:data:`CREASE_RMS`), or None where the greedy's points are kept."""
    limit = CREASE_RMS * sigma
    if creased and _clean_for(sigma, threshold) and limit >= CREASE_RMS_FLOOR * threshold:
        return limit
    return None


def _greedy_for_creases(red: Reducer, xy: np.ndarray, target: np.ndarray, threshold: float,
                        limit: float) -> int:
    """Where the least squares of the greedy ``red``'s points against the denoised
    ``target`` keeps every error within ``threshold`` (the default rule then keeps those
    points rather than the compact fit), run it on past ``threshold`` (a smaller threshold
    each round) until the least squares of its points (heights, CUB also
    gradients) has an RMS error of at most ``limit`` (:func:`_crease_rms_limit`), or it
    has :data:`CREASE_GROWTH` times its points at ``threshold`` (a round is finished, so
    that every error is within the round's threshold: at most one round's points more), or
    it is done. Returns the rounds run (0: the greedy's points already met it; the caller
    fits the points it leaves again)."""
    from .approximate import _ls_setup, _ls_solve

    t, rounds = threshold, 0
    budget = int(CREASE_GROWTH * red.n_vertices)
    while True:
        verts, tris = red.vertices, red.vertex_triangles
        # (fit_vertex_values's least squares, with its points located once for the residuals)
        prep = _ls_setup(xy, target, red.xy[verts], tris, method=red.method,
                         gradients=None if red.method == "lin" else red.gradients[verts],
                         initial_values=red.z[verts], outside="project")
        r = prep.residuals(*_ls_solve(prep))
        if rounds == 0 and np.abs(r).max() > threshold:
            return 0                   # (the compact fit then: no rounds)
        if np.sqrt(np.mean(r * r)) <= limit or t <= limit or red.n_vertices >= budget:
            return rounds
        t *= _CREASE_SHRINK
        red.run_to(t)
        rounds += 1
        if red.max_error > t:          # the point budget is spent, or no point is left
            return rounds


#: rounds of (data-dependent flips, heights toward least squares) of the LIN default fit
#: (:func:`_flipped_within`): valley 3 spacings wide at 0.1 % noise flips 140, 16, 2 and 1
#: edges in its four; the eight shared scans flip 5-28 in the first, none in the second; the
#: flips take 3-25 ms a round (measured)
FLIP_ROUNDS = 4
#: degrees: the flips make no triangle with a sharper angle than this unless the pair they
#: replace had one as sharp. Without it the V-fold at 0.1 % noise came to 0.21x the noise
#: RMS from its truth, but through slivers of 0.02-0.3 degrees (three points along the
#: crease or a margin), and soybean_ando_1's LIN template at 5 % (slivers of 0.9 degrees)
#: crossed itself 1-4 times bent by 150-180 degrees (tests/test_instance.py). With 5: no
#: crossing, the V-fold 1.27x (1.33x without flips), valley 3 wide 0.65x (0.71x; measured)
FLIP_MIN_ANGLE = 5.0


def _flipped_within(fit: LeafFit, xy: np.ndarray, target: np.ndarray,
                    threshold: float) -> LeafFit:
    """The LIN fit with a data-dependent triangulation of its points: edge flips that lower
    the sum of squared errors against the denoised ``target`` and keep every error within
    ``threshold`` (:func:`leafsurf.fitting.approximate.data_dependent_flips`), alternated
    with the heights moved toward the least-squares ones on the new triangles as far as the
    threshold allows (:func:`_toward_least_squares`). Same points, same maximum bound, a
    smaller RMS: a Delaunay triangle that straddles a crease averages it away; flipped, the
    crease runs along edges, as far as no flip makes a sliver (:data:`FLIP_MIN_ANGLE`)."""
    from .approximate import _ls_setup, _ls_solve, data_dependent_flips

    vxy = fit.vertices[:, :2]
    values, tris = fit.vertices[:, 2], fit.triangles
    n_flips = 0
    for _ in range(FLIP_ROUNDS):
        tris, nb, info = data_dependent_flips(xy, target, vxy, values, tris, band=threshold,
                                              min_angle=FLIP_MIN_ANGLE)
        n_flips += info["n_flips"]
        if not info["n_flips"]:
            break
        prep = _ls_setup(xy, target, vxy, tris, initial_values=values, neighbors=nb,
                         outside="project")
        values, _, _ = _toward_least_squares(prep, _ls_solve(prep), (values, None), threshold)
    v = fit.vertices.copy()
    v[:, 2] = values
    return dataclasses.replace(fit, vertices=v, triangles=np.asarray(tris, np.int64),
                               extra=dict(fit.extra, n_flips=int(n_flips)))


def surface_errors(fit: LeafFit, xy: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Signed vertical errors ``z - f(x, y)`` of points (fitting frame) against the fit.

    Points outside the fitted outline are measured at their projection onto the nearest
    outline edge, with that edge's triangle, as the greedy reduction measures them."""
    from .approximate import surface_residuals

    return surface_residuals(xy, z, fit.vertices[:, :2], fit.vertices[:, 2], fit.triangles,
                             method=fit.method, gradients=fit.gradients, outside="project")


def _with_error_stats(fit: LeafFit, xy: np.ndarray, z: np.ndarray,
                      target: np.ndarray | None) -> LeafFit:
    """The fit with its final error statistics (vertical, fitting frame) filled in."""
    from .reduce import p99

    err = np.abs(surface_errors(fit, xy, z))
    st = dict(fit.stats)
    st.update(max_error=float(err.max()), rms_error=float(np.sqrt(np.mean(err ** 2))),
              p99_error=p99(err))
    if target is not None:
        et = np.abs(surface_errors(fit, xy, target))
        st.update(max_error_denoised=float(et.max()),
                  rms_error_denoised=float(np.sqrt(np.mean(et ** 2))))
    measure = {"max": st["max_error"], "rms": st["rms_error"], "p99": st["p99_error"],
               "denoised": st.get("max_error_denoised", np.nan)}[fit.rule]
    st["rule_error"] = float(measure)
    # the greedy's stop rule holds for the surface it built ("greedy_converged"); after a
    # least-squares refit of the vertex values the same measure is reported here again
    st["converged"] = bool(measure <= st["threshold"] * (1 + 1e-9))
    # the RMS from the raw points against the noise RMS (tails included): like with like
    noise_rms = fit.extra.get("noise", {}).get("rms")
    if noise_rms:
        st["rms_over_noise"] = st["rms_error"] / noise_rms
    return dataclasses.replace(fit, stats=st)


def _rule_value(red: Reducer, rule: str) -> float:
    if rule == "max":
        err = red.errors[~red.blocked_mask]
        return float(err.max()) if len(err) else 0.0
    return red.rms_error if rule == "rms" else red.p99_error
