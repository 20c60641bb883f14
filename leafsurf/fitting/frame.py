"""The leaf frame: least-squares reference plane and the height-field coordinates over it.

A :class:`PlaneFrame` maps scan coordinates (the scanner's x, y, z, scan units) to the fitting
frame (x along the leaf's main axis, y across it, z the signed distance to the least-squares
plane) and back. It is a rigid motion, so distances and units are unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._errors import FittingError, OptionError
from .._tol import tol
from .._validate import FrozenArrays, check_array, freeze_arrays

__all__ = ["PlaneFrame", "fit_plane_frame", "FoldCheck", "check_height_field"]


@dataclass(frozen=True, eq=False)
class PlaneFrame(FrozenArrays):
    """A rigid frame: ``local = (scan - origin) @ axes.T`` and ``scan = local @ axes + origin``.

    Frozen, its arrays read-only (copies of those given, float): editing them in place
    would move a fit made in this frame without its cached surface knowing.

    Attributes
    ----------
    origin : (3,) float
        Centroid of the scan, scan units.
    axes : (3, 3) float
        Rows are the frame's unit x (main axis), y and z (plane normal) in scan coordinates;
        a proper rotation (det = +1).
    singular_values : (3,) float
        RMS extent of the cloud along each axis (singular values / sqrt(n)), scan units.
    """

    origin: np.ndarray
    axes: np.ndarray
    singular_values: np.ndarray

    #: the array fields, read-only copies (:meth:`__post_init__`)
    _ARRAYS = ("origin", "axes", "singular_values")

    def __post_init__(self) -> None:
        """Make the arrays read-only float copies (:func:`leafsurf._validate.freeze_arrays`)."""
        freeze_arrays(self, self._ARRAYS, dict.fromkeys(self._ARRAYS, float))


    def to_local(self, points) -> np.ndarray:
        """Scan coordinates -> frame coordinates (x, y, z), scan units.

        Parameters
        ----------
        points : (3,) or (n, 3) float
            Points in scan coordinates (any ``(..., 3)`` array).

        Returns
        -------
        ndarray
            The same shape as ``points``: a new array.
        """
        return (_points(points, "points") - self.origin) @ self.axes.T

    def to_scan(self, points) -> np.ndarray:
        """Frame coordinates (x, y, z) -> scan coordinates, scan units.

        Parameters
        ----------
        points : (3,) or (n, 3) float
            Points in this frame (any ``(..., 3)`` array).

        Returns
        -------
        ndarray
            The same shape as ``points``: a new array.
        """
        return _points(points, "points") @ self.axes + self.origin

    @property
    def normal(self) -> np.ndarray:
        """(3,) unit normal of the reference plane in scan coordinates (the frame's +z)."""
        return self.axes[2]

    def to_dict(self) -> dict:
        """JSON-compatible dictionary: ``origin``, ``axes`` and ``singular_values`` as lists."""
        return {"origin": self.origin.tolist(), "axes": self.axes.tolist(),
                "singular_values": self.singular_values.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "PlaneFrame":
        """The frame of :meth:`to_dict`'s dictionary."""
        return cls(np.asarray(d["origin"], float), np.asarray(d["axes"], float),
                   np.asarray(d["singular_values"], float))


def _points(points, name: str) -> np.ndarray:
    """``points`` as a float array of shape ``(..., 3)``: a single point (3,) or rows
    (n, 3); :class:`~leafsurf.OptionError` (a ValueError) naming ``name`` otherwise."""
    try:
        arr = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise OptionError(f"{name}: expected an array of numbers, got {points!r:.60}") from None
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise OptionError(f"{name}: expected shape (3,) or (n, 3), got {tuple(arr.shape)}")
    return arr


def fit_plane_frame(points) -> PlaneFrame:
    """Least-squares reference plane by SVD of the centred points.

    The frame's x axis is the direction of largest extent (the leaf's main axis), z the plane
    normal (smallest extent), y = z x x. Signs are fixed so results are reproducible: z points
    to the scanner's +z side (z . (0, 0, 1) >= 0, ties broken on +y then +x), and x is chosen
    so that the third moment along it is positive (the wider, heavier end of the blade toward -x).

    Parameters
    ----------
    points : (n, 3) float
        Scan points, scan units.

    Raises
    ------
    FittingError
        Fewer than 3 points, or all points coincident or collinear.
    """
    pts = check_array(points, "points", (None, 3))
    if len(pts) < 3:
        raise FittingError(f"need at least 3 points for a reference plane, got {len(pts)}")
    origin = pts.mean(axis=0)
    centred = pts - origin
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    extent = float(np.ptp(pts, axis=0).max())
    if extent == 0 or s[0] <= tol.degenerate * extent * np.sqrt(len(pts)):
        raise FittingError("all points coincide: no reference plane")
    if s[1] <= tol.degenerate * extent * np.sqrt(len(pts)):
        raise FittingError("all points are collinear: no reference plane")
    x, z = vt[0], vt[2]
    for ref in (np.array([0.0, 0, 1]), np.array([0.0, 1, 0]), np.array([1.0, 0, 0])):
        if abs(z @ ref) > 1e-12:
            z = z if z @ ref > 0 else -z
            break
    u = centred @ x
    if np.mean(u ** 3) < 0:
        x = -x
    y = np.cross(z, x)
    axes = np.vstack([x, y, z])
    return PlaneFrame(origin, axes, s / np.sqrt(len(pts)))


@dataclass(frozen=True)
class FoldCheck:
    """Whether a cloud is a single-valued height field over its frame's plane.

    Attributes
    ----------
    thickness_ratio : float
        RMS extent along the plane normal over RMS extent across the main axis (s3 / s2 of
        the SVD). A flat or cupped blade is a thin sheet (ratio below 0.6 for the shared
        scans that are height fields); a blade arched or rolled so much that it is as thick
        as it is wide has no well-defined reference plane.
    fold_fraction : float
        Fraction of points that have a neighbour within ``spacing`` in (x, y) but more than
        ``sheet_gap`` x spacing away in 3D: a second sheet of the surface above or below.
    steep_fraction : float
        Fraction of points whose local normal is within about 11 degrees of the plane.
    is_height_field : bool
        ``fold_fraction <= tol.fold_fraction`` and ``thickness_ratio <= tol.thickness_ratio``.
    over_sheet : (n,) bool or None
        The points counted in ``fold_fraction``.
    """

    thickness_ratio: float
    fold_fraction: float
    steep_fraction: float
    spacing: float
    is_height_field: bool
    #: (n,) bool, which points lie over another sheet (None when not computed)
    over_sheet: np.ndarray | None = field(default=None, repr=False, compare=False)

    def __str__(self) -> str:
        verdict = "single-valued height field" if self.is_height_field else "FOLDS over its plane"
        return f"{verdict}: {self.summary()}"

    def summary(self) -> str:
        """The measurements alone: share over another sheet, near-vertical, thickness/width."""
        return (f"{100 * self.fold_fraction:.1f}% of points lie over another sheet, "
                f"{100 * self.steep_fraction:.1f}% are near-vertical, thickness/width "
                f"{self.thickness_ratio:.2f}")


def check_height_field(local_points, *, spacing: float | None = None, sheet_gap: float = 8.0,
                       neighbours: tuple[np.ndarray, np.ndarray] | None = None) -> FoldCheck:
    """Detect a leaf that folds back over its reference plane.

    Parameters
    ----------
    local_points : (n, 3) float
        Points in the fitting frame (z = height over the plane).
    spacing : float, optional
        Median point spacing; measured if not given.
    sheet_gap : float
        Two points closer than ``spacing`` in (x, y) are on different sheets when more than
        ``sheet_gap * spacing`` apart in 3D. 8 separates the shared scans cleanly: the flat and
        cupped ones score at most 6%, the arched sugar beet leaves above 40%.
    neighbours : ((n, j) float, (n, j) int), optional
        The nearest neighbours in 3D of each point, itself first (distances in scan units,
        indices into ``local_points``), ``j >= 12``, when the caller has them (from any
        rigid frame: distances do not depend on it; :func:`leafsurf.scans.clean.clean`
        reports them): the 12 nearest are not queried again.
    """
    q = check_array(local_points, "local_points", (None, 3))
    sv = np.linalg.svd(q - q.mean(axis=0), compute_uv=False)
    thickness = float(sv[2] / sv[1]) if sv[1] > 0 else np.inf
    from ..scans._knn import SortedTree
    from ._frame_kernels import normal_z

    k = min(12, len(q))
    if (neighbours is not None and neighbours[1].shape[1] >= k
            and neighbours[1].shape[0] == len(q)):
        d, nb = neighbours[0][:, :k], np.ascontiguousarray(neighbours[1][:, :k])
    else:
        d, nb = SortedTree(q).self_knn(k)
    if spacing is None:              # (the nearest neighbour is the 12-query's second column)
        spacing = float(np.median(d[:, 1]))
    xy = SortedTree(q[:, :2])     # (in grid order: built 3x faster, the same pairs)
    pairs = xy.to_input(xy.tree.query_pairs(spacing, output_type="ndarray"))
    bad = np.zeros(len(q), bool)
    if len(pairs):
        far = np.linalg.norm(q[pairs[:, 0]] - q[pairs[:, 1]], axis=1) > sheet_gap * spacing
        bad[pairs[far, 0]] = True
        bad[pairs[far, 1]] = True
    steep = float(np.mean(np.abs(normal_z(np.ascontiguousarray(q), nb)) < 0.2))
    frac = float(bad.mean())
    ok = frac <= tol.fold_fraction and thickness <= tol.thickness_ratio
    return FoldCheck(thickness, frac, steep, float(spacing), ok, bad)
