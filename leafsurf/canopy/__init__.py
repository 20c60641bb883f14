"""Canopy: plants grown from L-system models, laid out on rows, written, and lit.

The data type is :class:`Canopy` (:mod:`~leafsurf.canopy.scene`): leaf shapes once, each leaf
an instance (shape, 4x4 transform, plant, rank), stems as tubes. :mod:`~leafsurf.canopy.plants`
loads a plant model (``.py`` or ``.lpy``) and grows it; :mod:`~leafsurf.canopy.usd` writes and
reads a canopy as a USD PointInstancer, :mod:`~leafsurf.canopy.caribu` as CARIBU ``.can``;
:mod:`~leafsurf.canopy.light` casts the sun's and the sky's rays and reports the light each
leaf intercepts and absorbs; :mod:`~leafsurf.canopy.scatter` follows what leaves and soil
scatter, :mod:`~leafsurf.canopy.sun` gives a site's sun and PAR over a day (pvlib),
:mod:`~leafsurf.canopy.daylight` integrates it per leaf, and :mod:`~leafsurf.canopy.turbid`
holds the turbid-medium theory the ray caster is checked against.

May import: :mod:`leafsurf.lsystem`, :mod:`leafsurf.library`, :mod:`leafsurf.export` and the
core modules.
"""

from .._lazy import attach as _attach

__getattr__, __dir__, __all__ = _attach(__name__, {
    "scene": ["Canopy", "Stems", "TriangleLabels", "layout", "write_canopy",
              "from_interpretations", "stem_mesh", "decompose"],
    "plants": ["PlantModel", "load_model", "grow", "build_canopy", "plot_canopy"],
    "light": ["LightResult", "LitScene", "intercept", "prepare", "sun_direction",
              "sky_directions"],
    "scatter": ["Optics"],
    "sun": ["DayIrradiance", "clear_sky_day", "weather_day"],
    "daylight": ["DayLight", "light_day", "write_day_csv", "plot_day"],
    "usd": ["write_usd_canopy", "read_usd_canopy_triangles", "write_leaf_primvar"],
    "caribu": ["write_can", "read_can"],
})
