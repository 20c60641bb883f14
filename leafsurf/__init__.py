"""leafsurf: accurate, compact leaf surfaces from 3D leaf scans.

The pipeline, one module per stage:

* fitting: :mod:`~leafsurf.scan` (reading) -> :mod:`~leafsurf.clean` ->
  :mod:`~leafsurf.frame` (reference plane) or :mod:`~leafsurf.midrib` (curvilinear frame) ->
  :mod:`~leafsurf.outline` -> :mod:`~leafsurf.triangulation` -> :mod:`~leafsurf.interpolate`
  (LIN, CUB) -> :mod:`~leafsurf.reduce` (greedy; its core is :mod:`leafsurf._tin`), with
  :mod:`~leafsurf.denoise` and :mod:`~leafsurf.approximate` for noisy scans ->
  :mod:`~leafsurf.fit` (the whole fit and its file);
* library: :mod:`~leafsurf.template` -> :mod:`~leafsurf.library`, :mod:`~leafsurf.guide`;
* placing: :mod:`~leafsurf.instance` -> :mod:`~leafsurf.export` (USD, PlantGL .geom, meshes),
  :mod:`~leafsurf.lpy` (for .lpy models);
* canopies: :mod:`~leafsurf.lsystem` (L-strings, L-Py's turtle, Python L-systems) ->
  :mod:`~leafsurf.plants` -> :mod:`~leafsurf.canopy` -> :mod:`~leafsurf.light`.
"""

from ._errors import (FittingError, FormatError, LeafsurfError, MissingDependencyError,
                      NotFoundError, NumericalWarning, ScanReadError)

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
from .template import LeafTemplate, load_template, template_from_fit  # noqa: E402
from .library import Library, species_mean  # noqa: E402
from .guide import digitising_guide  # noqa: E402
from .instance import instance, to_turtle_frame  # noqa: E402
from .canopy import Canopy, layout, write_canopy  # noqa: E402
from .plants import build_canopy, grow, load_model  # noqa: E402
from .light import LightResult, intercept  # noqa: E402

__all__ = [
    "LeafsurfError", "ScanReadError", "FormatError", "FittingError", "MissingDependencyError",
    "NotFoundError", "NumericalWarning",
    "PointCloud", "read_scan", "write_scan", "CleanReport", "clean",
    "PlaneFrame", "fit_plane_frame", "check_height_field",
    "Outline", "leaf_outline", "simplify_outline", "Triangulation", "triangulate",
    "LinearInterpolant", "CloughTocherInterpolant", "local_quadratic_gradients",
    "Reducer", "History", "naive_reduce", "LeafFit", "fit_leaf", "load_fit",
    "LeafTemplate", "load_template", "template_from_fit", "Library", "species_mean",
    "digitising_guide", "instance", "to_turtle_frame", "Canopy", "layout", "write_canopy",
    "build_canopy", "grow", "load_model", "intercept", "LightResult",
]
