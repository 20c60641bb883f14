"""Scans: leaf point clouds read, cleaned and synthesised.

The data type is :class:`PointCloud` (``points`` (n, 3) float in scan units, ``units``,
``source``). :func:`read_scan` reads text, PLY, PCD, ``.npy`` and LAS/LAZ files through one
format registry (:data:`FORMATS`); :func:`clean` removes duplicates, detached fragments and
outliers, each step reported in a :class:`CleanReport`; :mod:`~leafsurf.scans.labelled` reads
whole plants with an organ label per point (:class:`LabelledCloud`) and cuts them into leaves; :mod:`~leafsurf.scans.synthetic` makes
leaves with known surfaces for tests and benchmarks.

May import: the core modules only (``leafsurf._errors``, ``_tol``, ``_validate``, ``_atomic``,
``units``).
"""

from .._lazy import attach as _attach

__getattr__, __dir__, __all__ = _attach(__name__, {
    "cloud": ["PointCloud", "read_scan", "write_scan", "formats", "FORMATS", "ScanFormat",
              "MIN_POINTS"],
    "labelled": ["LabelledCloud", "Organ", "read_labelled", "split_organs",
                 "filename_metadata"],
    "clean": ["CleanReport", "clean", "median_spacing"],
    "synthetic": ["SyntheticLeaf", "synthetic_leaf"],
})
