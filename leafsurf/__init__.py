"""leafsurf: accurate, compact leaf surfaces from 3D leaf scans.

The pipeline, one module per stage: :mod:`~leafsurf.scan` (reading) -> :mod:`~leafsurf.clean`
-> :mod:`~leafsurf.frame` (reference plane) -> :mod:`~leafsurf.outline` ->
:mod:`~leafsurf.triangulation` -> :mod:`~leafsurf.interpolate` (LIN, CUB) ->
:mod:`~leafsurf.reduce` (greedy) -> :mod:`~leafsurf.fit` (the whole fit and its file).
"""

from ._errors import (FittingError, FormatError, LeafsurfError, MissingDependencyError,
                      NumericalWarning, ScanReadError)

__version__ = "0.1.0"

from .scan import PointCloud, read_scan, write_scan  # noqa: E402
from .clean import CleanReport, clean  # noqa: E402
from .frame import PlaneFrame, check_height_field, fit_plane_frame  # noqa: E402
from .outline import Outline, leaf_outline, simplify_outline  # noqa: E402
from .triangulation import Triangulation, triangulate  # noqa: E402
from .interpolate import (CloughTocherInterpolant, LinearInterpolant,  # noqa: E402
                          local_quadratic_gradients)
from .reduce import History, Reducer, naive_reduce  # noqa: E402
from .fit import LeafFit, fit_leaf, load_fit  # noqa: E402

__all__ = [
    "LeafsurfError", "ScanReadError", "FormatError", "FittingError", "MissingDependencyError",
    "NumericalWarning",
    "PointCloud", "read_scan", "write_scan", "CleanReport", "clean",
    "PlaneFrame", "fit_plane_frame", "check_height_field",
    "Outline", "leaf_outline", "simplify_outline", "Triangulation", "triangulate",
    "LinearInterpolant", "CloughTocherInterpolant", "local_quadratic_gradients",
    "Reducer", "History", "naive_reduce", "LeafFit", "fit_leaf", "load_fit",
]
