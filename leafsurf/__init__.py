"""leafsurf: accurate, compact leaf surfaces from 3D leaf scans.

The subpackages follow the pipeline; each may import only those before it (and the core
modules ``_errors``, ``_tol``, ``_validate``, ``_atomic``, ``units``, ``_lazy``):

1. :mod:`leafsurf.export` -- writers for meshes: USD, PlantGL ``.geom``, glTF, PLY, OBJ, STL;
2. :mod:`leafsurf.scans` -- reading, cleaning and synthesising leaf point clouds;
3. :mod:`leafsurf.fitting` -- frame, outline, triangulation, LIN / CUB interpolants, greedy
   reduction, denoising, the whole fit and its report;
4. :mod:`leafsurf.library` -- leaf templates, species libraries, placed (bent) leaves,
   digitising guides;
5. :mod:`leafsurf.lsystem` -- L-strings, L-Py's turtle, ``.lpy`` files, the L-Py adapter;
6. :mod:`leafsurf.canopy` -- plant models, canopies, their USD / CARIBU files, light.

The command line (:mod:`leafsurf.cli`) is a thin layer over these. Every public name below is
imported on first use, so ``import leafsurf`` is cheap.
"""

from ._errors import (DetachedPieceWarning, FittingError, FormatError, LeafsurfError,
                      LimitError, MissingDependencyError, NotFoundError, NotOneLeafWarning,
                      NumericalWarning, OptionError, ScanReadError, SkippedScanWarning,
                      StemAxisWarning)
from ._lazy import attach as _attach

__version__ = "0.1.0"

_ERRORS = ["LeafsurfError", "OptionError", "ScanReadError", "FormatError", "FittingError",
           "MissingDependencyError", "NotFoundError", "LimitError", "NumericalWarning",
           "SkippedScanWarning", "DetachedPieceWarning", "NotOneLeafWarning",
           "StemAxisWarning"]

__getattr__, _dir, _public = _attach(__name__, {
    "scans.cloud": ["PointCloud", "read_scan", "write_scan"],
    "scans.clean": ["CleanReport", "clean"],
    "fitting.frame": ["PlaneFrame", "check_height_field", "fit_plane_frame"],
    "fitting.outline": ["Outline", "leaf_outline", "simplify_outline"],
    "fitting.triangulation": ["Triangulation", "triangulate"],
    "fitting.interpolate": ["CloughTocherInterpolant", "LinearInterpolant",
                            "local_quadratic_gradients"],
    "fitting.reduce": ["History", "Reducer"],
    "fitting.naive": ["naive_reduce"],
    "fitting.fit": ["LeafFit", "fit_leaf", "load_fit"],
    "library.template": ["LeafTemplate", "load_template", "template_from_fit"],
    "library.store": ["Library", "species_mean"],
    "library.guide": ["digitising_guide"],
    "library.instance": ["instance", "to_turtle_frame"],
    "canopy.scene": ["Canopy", "layout", "write_canopy"],
    "canopy.plants": ["build_canopy", "grow", "load_model"],
    "canopy.light": ["LightResult", "intercept"],
})
__all__ = _ERRORS + _public


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_public))


from . import _compat  # noqa: E402,F401  (old flat module names, e.g. leafsurf.fit)
