"""What an L-Py model imports: leafsurf leaves as PlantGL geometry drawn at the turtle.

Convention
----------
L-Py (``~``, ``surface``, ``@g``, ``PglShape``) draws a geometry at the turtle as
``Translated(position, Oriented(Up, -Left, Scaled(scale, geometry)))``: the geometry's local
+x goes along Up, +y along -Left (the turtle's right) and +z along Heading, its origin at the
turtle position. leafsurf's template frame (base at the origin, midrib +x, lateral +y, adaxial
+z) is mapped onto it by ``local = (z, -y, x)`` (:data:`leafsurf.library.instance.TEMPLATE_TO_SURFACE`,
a proper rotation). So **a leafsurf leaf extends from the turtle position along Heading, its
upper (adaxial) side faces Up and its +y side lies toward Left**; a positive ``bend`` droops it
toward -Up. Lengths are in the model's units: ``length`` is the blade length along the midrib;
surfaces registered for ``~`` have unit length and the ``~`` scale argument is the length.

Writing an .lpy that imports leafsurf::

    from leafsurf.lsystem.lpy import leaf_geometry, register_surface

    module Leaf
    Axiom: F(1) Leaf(3, 40)
    derivation length: 1
    production:
    interpretation:
    Leaf(l, b) --> PglShape(leaf_geometry('soybean', length=l, bend=b))
    endlsystem

or, with a surface for ``~`` (one letter: ``~s(2)``; longer names quoted: ``~('soy', 2)``)::

    register_surface(context(), 'soy', 'soybean', bend=30)
    Axiom: F(1) /(90) ~('soy', 2)

Species names are resolved by :meth:`leafsurf.library.store.Library.default` (``lib.mean(species)``);
pass ``library=`` for another library, or a :class:`~leafsurf.library.template.LeafTemplate` instead of
a name. Geometry is cached (see :func:`leafsurf.library.instance.instance`), so rules that draw many
leaves of a few shapes are cheap.

Without PlantGL (conda-only) :func:`leaf_geometry` and :func:`register_surface` raise
:class:`~leafsurf.MissingDependencyError` with the install command; :func:`leaf_mesh_local`
(the arrays they wrap) works without it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._errors import LeafsurfError
from ..library.instance import TEMPLATE_TO_SURFACE, instance

__all__ = ["LocalLeafMesh", "leaf_mesh_local", "leaf_geometry", "register_surface",
           "resolve_template"]


class LocalLeafMesh(NamedTuple):
    """A leaf mesh in the turtle-surface local frame (x = Up, y = -Left, z = Heading).

    Attributes
    ----------
    points : (n, 3) float
        Model units; the blade base at the origin, the midrib along +z.
    triangles : (m, 3) int
        Counter-clockwise seen from the adaxial side (+x).
    normals : (n, 3) float
        Unit vertex normals, adaxial side.
    uvs : (n, 2) float
        Normalized leaf coordinates: u = s (0 base, 1 tip), v = t / width + 0.5.
    """

    points: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray


_RESOLVED: dict = {}


def resolve_template(template_or_species, *, library=None, rank: int | None = None):
    """A LeafTemplate as is, or the species mean of ``library`` (default
    ``Library.default()``; of the leaves of that ``rank`` on the plant if given), resolved
    once per (library, species, rank). ``library``: a Library, or the path of one (opened
    as a Library; resolved once per real path)."""
    import os

    if not isinstance(template_or_species, str):
        return template_or_species
    if isinstance(library, (str, os.PathLike)):
        from ..library.store import Library

        ident = ("path", os.path.realpath(os.fspath(library)))
        key = (ident, template_or_species) if rank is None else (
            ident, template_or_species, int(rank))
        hit = _RESOLVED.get(key)
        if hit is not None:
            return hit[1]
        template = resolve_template(template_or_species, rank=rank,
                                    library=Library(os.fspath(library), create=False))
        _RESOLVED[key] = (ident, template)
        return template
    if library is not None and not callable(getattr(library, "mean", None)):
        raise TypeError(f"library: expected a Library or the path of one, got "
                        f"{type(library).__name__}")
    key = (id(library), template_or_species) if rank is None else (
        id(library), template_or_species, int(rank))
    hit = _RESOLVED.get(key)
    if hit is not None and hit[0] is library:
        return hit[1]
    if library is None:
        try:
            from ..library.store import Library
        except ImportError as exc:     # pragma: no cover - the library module is optional
            raise LeafsurfError("leafsurf.library.store is not available: pass a LeafTemplate "
                                "instead of a species name") from exc
        lib = Library.default()
    else:
        lib = library
    template = (lib.mean(template_or_species) if rank is None
                else lib.mean(template_or_species, rank=rank))
    _RESOLVED[key] = (library, template)
    return template


def leaf_mesh_local(template_or_species, length: float = 1.0, *, library=None,
                    **options) -> LocalLeafMesh:
    """The instanced leaf (:func:`leafsurf.library.instance.instance` with ``options``: width, bend,
    bend_profile, bending, twist, curl, resolution) in the turtle-surface local frame.

    The arrays are fresh (the cached mesh is not exposed).
    """
    mesh = instance(resolve_template(template_or_species, library=library), length, **options)
    r = TEMPLATE_TO_SURFACE
    return LocalLeafMesh(np.asarray(mesh.vertices) @ r.T, np.array(mesh.faces, np.int64),
                         np.asarray(mesh.vertex_normals) @ r.T, np.array(mesh.visual.uv))


def _triangle_set(pgl, local: LocalLeafMesh, name: str):
    ts = pgl.TriangleSet(pgl.Point3Array(local.points.tolist()),
                         pgl.Index3Array(local.triangles.tolist()),   # not an int array
                         normalList=pgl.Point3Array(local.normals.tolist()),
                         texCoordList=pgl.Point2Array(local.uvs.tolist()),
                         ccw=True, solid=False)
    ts.name = name
    return ts


def leaf_geometry(template_or_species, length: float = 1.0, *, library=None,
                  color=None, name: str = "leaf", rank: int | None = None, **options):
    """A ``pgl.TriangleSet`` of the leaf in the turtle-surface frame, for ``PglShape`` / ``@g``.

    Parameters
    ----------
    template_or_species : LeafTemplate or str
    length : float
        Blade length, model units.
    library : leafsurf.library.store.Library, optional
    color : (3,) float, optional
        Linear RGB in [0, 1]: then a ``pgl.Shape`` with that material is returned instead.
    name : str
        Geometry name (an identifier).
    rank : int, optional
        With a species name: the mean leaf of that rank on the plant (1 the lowest;
        :meth:`leafsurf.library.store.Library.mean`), interpolated between the neighbouring
        ranks where the library has none of it.
    **options
        ``width, bend, bend_profile, bending, twist, curl, resolution`` of
        :func:`leafsurf.library.instance.instance` (angles in degrees).

    Raises
    ------
    leafsurf.MissingDependencyError
        PlantGL is not installed (the message gives the conda command).
    """
    from ..export.plantgl import import_plantgl

    pgl = import_plantgl()
    if rank is not None:
        template_or_species = resolve_template(template_or_species, library=library, rank=rank)
    ts = _triangle_set(pgl, leaf_mesh_local(template_or_species, length, library=library,
                                            **options), name)
    if color is None:
        return ts
    from ..export.geom import color_to_material

    ambient, diffuse = color_to_material(tuple(color))
    return pgl.Shape(ts, pgl.Material(f"{name}_material", pgl.Color3(*ambient), diffuse))


def register_surface(turtle_or_context, name: str, template, *, length: float = 1.0,
                     library=None, **options):
    """Register the leaf as L-Py surface ``name`` (``turtle.setSurface``) and return it.

    The surface has blade length ``length`` (default 1: the ``~`` scale is then the blade
    length in model units). ``turtle_or_context`` is a PlantGL turtle or an L-Py context
    (``context()`` in the model, or ``context`` in ``__initialiseContext__``).

    Under leafsurf's own reader (:func:`leafsurf.lsystem.read_lpy`, no L-Py: ``context()``
    is its :class:`~leafsurf.lsystem.lpyruntime.ReaderContext`) the surface is only recorded
    (``context().turtle.surfaces[name]`` is the template, ``surface_options[name]`` the
    options): leafsurf draws its own leaves, and PlantGL is not needed; a canopy
    (:func:`leafsurf.build_canopy`) places a leaf of the model's species at each ``~`` of a
    surface registered with that species' name, ``scale x length`` long, bent by ``bend``.
    Returns None there.

    Raises
    ------
    leafsurf.MissingDependencyError
        PlantGL is not installed (and the model runs in L-Py).
    """
    from ..export.plantgl import import_plantgl

    if getattr(turtle_or_context, "leafsurf_reader", False):
        turtle_or_context.turtle.setSurface(name, template)
        turtle_or_context.turtle.surface_options[name] = dict(length=length, library=library,
                                                              **options)
        return None
    import_plantgl()
    geom = leaf_geometry(template, length, library=library, name=name, **options)
    turtle = getattr(turtle_or_context, "turtle", turtle_or_context)
    turtle.setSurface(name, geom)
    return geom
