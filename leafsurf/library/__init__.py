"""Library: fitted leaves as normalized templates, species libraries, placed leaves.

The data type is :class:`LeafTemplate` (:mod:`~leafsurf.library.template`): base at the origin,
midrib along +x from 0 to 1, +y lateral, +z the upper side, its relief stored apart from its
bending. :class:`Library` (:mod:`~leafsurf.library.store`) is a folder of templates by species
with atomic writes and species means; :mod:`~leafsurf.library.instance` scales and bends a
template into a ``trimesh.Trimesh`` and maps it to L-Py's turtle frame;
:mod:`~leafsurf.library.guide` gives the points to digitise on a leaf of a species;
:mod:`~leafsurf.library.build` fits whole labelled plants into a library, leaf by leaf, in
this process or on a Dask cluster.

May import: :mod:`leafsurf.fitting`, :mod:`leafsurf.scans`, :mod:`leafsurf.export` and the core
modules.
"""

from .._lazy import attach as _attach

__getattr__, __dir__, __all__ = _attach(__name__, {
    "template": ["LeafTemplate", "load_template", "template_from_fit", "TEMPLATE_FORMAT",
                 "TEMPLATE_VERSION"],
    "store": ["Library", "MeanTemplate", "species_mean", "species_slug", "half_widths",
              "relief_at", "plot_mean", "rank_mean", "plot_ranks", "add_scans", "templates_from_scans", "library_rows",
              "LIBRARY_FORMAT", "LIBRARY_VERSION"],
    "build": ["build_library", "BuildReport", "LeafJob"],
    "guide": ["digitising_guide", "plot_guide", "write_guide_csv", "GuidePoint"],
    "instance": ["instance", "to_turtle_frame", "FoldError", "TEMPLATE_TO_SURFACE"],
})
