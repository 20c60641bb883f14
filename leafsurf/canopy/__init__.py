"""Canopy: plants grown from L-system models, laid out on rows, written, and lit.

The data type is :class:`Canopy` (:mod:`~leafsurf.canopy.scene`): leaf shapes once, each leaf
an instance (shape, 4x4 transform, plant, rank), stems as tubes. :mod:`~leafsurf.canopy.plants`
loads a plant model (``.py`` or ``.lpy``) and grows it; :mod:`~leafsurf.canopy.usd` writes and
reads a canopy as a USD PointInstancer, :mod:`~leafsurf.canopy.caribu` as CARIBU ``.can``;
:mod:`~leafsurf.canopy.light` casts the sun's and the sky's rays and reports the light each
leaf intercepts.

May import: :mod:`leafsurf.lsystem`, :mod:`leafsurf.library`, :mod:`leafsurf.export` and the
core modules.
"""

from .._lazy import attach as _attach

__getattr__, __dir__, __all__ = _attach(__name__, {
    "scene": ["Canopy", "Stems", "TriangleLabels", "layout", "write_canopy",
              "from_interpretations", "stem_mesh", "decompose"],
    "plants": ["PlantModel", "load_model", "grow", "build_canopy", "plot_canopy"],
    "light": ["LightResult", "intercept", "sun_direction", "sky_directions"],
    "usd": ["write_usd_canopy", "read_usd_canopy_triangles"],
    "caribu": ["write_can", "read_can"],
})
