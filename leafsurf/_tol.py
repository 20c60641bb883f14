"""All numerical tolerances of leafsurf in one place (after trimesh's ``tol``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    #: relative size (to the cloud's extent) below which a singular value counts as zero:
    #: used to detect coincident or collinear point sets.
    degenerate: float = 1e-9
    #: the fitting frame snaps (x, y) to a grid of ``2**snap_bits`` steps over the leaf's
    #: extent, so that the triangulation's orientation and in-circle tests are exact.
    snap_bits: int = 20
    #: relative tolerance for floating comparisons of errors against the stop threshold.
    stop_rtol: float = 1e-12
    #: a cloud whose fraction of points lying over a second sheet exceeds this is not a
    #: height field over its plane (see :func:`leafsurf.fitting.frame.check_height_field`).
    fold_fraction: float = 0.15
    #: ... or whose thickness along the plane normal exceeds this fraction of its width.
    thickness_ratio: float = 0.75


tol = Tolerances()
