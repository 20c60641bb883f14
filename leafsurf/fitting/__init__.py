"""Fitting: a leaf scan to a compact LIN or CUB surface, after Loch, Belward & Hanan.

The stages, one module each, in pipeline order: :mod:`~leafsurf.fitting.frame` (least-squares
reference plane, fold checks) or :mod:`~leafsurf.fitting.midrib` (the curvilinear midrib
frame) -> :mod:`~leafsurf.fitting.outline` (alpha-shape outline, initial points) ->
:mod:`~leafsurf.fitting.triangulation` (constrained Delaunay) ->
:mod:`~leafsurf.fitting.interpolate` (LIN, Clough-Tocher CUB; scipy-style callables) ->
:mod:`~leafsurf.fitting.reduce` (the greedy reduction; numba core in ``_tin``, the oracle in
:mod:`~leafsurf.fitting.naive`) with :mod:`~leafsurf.fitting.denoise`,
:mod:`~leafsurf.fitting.approximate` and :mod:`~leafsurf.fitting.decimate` for noisy scans ->
:mod:`~leafsurf.fitting.fit` (the whole fit, :class:`LeafFit`, and its JSON file);
:mod:`~leafsurf.fitting.report` draws a fit, :mod:`~leafsurf.fitting.table` makes the seed's
Table 1.

May import: :mod:`leafsurf.scans` and the core modules.
"""

from .._lazy import attach as _attach

__getattr__, __dir__, __all__ = _attach(__name__, {
    "frame": ["PlaneFrame", "fit_plane_frame", "check_height_field"],
    "midrib": ["Midrib", "MidribFrame", "find_midrib"],
    "outline": ["Outline", "leaf_outline", "simplify_outline"],
    "triangulation": ["Triangulation", "triangulate", "lin_metric"],
    "interpolate": ["LinearInterpolant", "CloughTocherInterpolant", "local_quadratic_gradients"],
    "reduce": ["Reducer", "History"],
    "naive": ["naive_reduce"],
    "denoise": ["denoise", "noise_estimate"],
    "fit": ["LeafFit", "fit_leaf", "load_fit", "parse_accuracy"],
    "report": ["plot_fit"],
    "table": ["leaf_table", "format_table"],
})
