"""Leaf meshes as PlantGL objects, for L-Py (``turtle.setSurface``) and PlantGL scenes.

PlantGL and L-Py are conda-only (channel openalea3); they are imported on first use, and a
:class:`~leafsurf._errors.MissingDependencyError` (also an ImportError) tells how to install
them. Without them, :func:`leafsurf.export.geom.write_geom` writes files PlantGL reads.

Examples
--------
In an L-Py model (PlantGL present)::

    from leafsurf.export.plantgl import to_plantgl_geometry
    context().turtle.setSurface('leaf', to_plantgl_geometry(mesh, name='leaf'))
    # then ~('leaf', 2) or surface('leaf', 2) in the rules
"""

from __future__ import annotations

from types import ModuleType

from .._errors import MissingDependencyError
from . import DEFAULT_COLOR, Items, SceneItem, as_items, mesh_arrays, unique_names
from .geom import PLANTGL_KEYWORDS, color_to_material, plantgl_names

__all__ = ["to_plantgl_geometry", "to_plantgl", "to_plantgl_scene", "import_plantgl",
           "import_lpy", "PLANTGL_INSTALL", "LPY_INSTALL"]

PLANTGL_INSTALL = "conda install -c conda-forge -c openalea3 openalea.plantgl"
LPY_INSTALL = "conda install -c conda-forge -c openalea3 openalea.lpy"


def import_plantgl() -> ModuleType:
    """``openalea.plantgl.all``, or MissingDependencyError with the install command."""
    try:
        import openalea.plantgl.all as pgl
    except ImportError as exc:
        raise MissingDependencyError(
            f"PlantGL (openalea.plantgl) is needed for this; it is not pip-installable, "
            f"install it with: {PLANTGL_INSTALL}") from exc
    return pgl


def import_lpy() -> ModuleType:
    """``openalea.lpy``, or MissingDependencyError with the install command."""
    try:
        import openalea.lpy as lpy
    except ImportError as exc:
        raise MissingDependencyError(
            f"L-Py (openalea.lpy) is needed for this; it is not pip-installable, "
            f"install it with: {LPY_INSTALL}") from exc
    return lpy


def to_plantgl_geometry(mesh, *, name: str = "leaf"):
    """A named ``pgl.TriangleSet`` of ``mesh`` (points, triangles, normals, UVs; CCW, not solid).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        In the L-Py surface frame for ``setSurface``: base at the origin, midrib +Z, width ±Y,
        upper side +X.
    name : str
        Sanitized like :func:`~leafsurf.export.geom.write_geom` does.
    """
    pgl = import_plantgl()
    arr = mesh_arrays(mesh)
    tuples = lambda a: [tuple(row) for row in a.tolist()]       # plain lists work everywhere
    kwargs = dict(normalList=pgl.Point3Array(tuples(arr.normals)), ccw=True, solid=False)
    if arr.uvs is not None:
        kwargs["texCoordList"] = pgl.Point2Array(tuples(arr.uvs))
    ts = pgl.TriangleSet(pgl.Point3Array(tuples(arr.points)),
                         pgl.Index3Array(arr.triangles.tolist()),  # not an int array (TypeError)
                         **kwargs)
    ts.name = unique_names([name], reserved=PLANTGL_KEYWORDS)[0]
    return ts


def to_plantgl(mesh, *, name: str = "leaf", color=DEFAULT_COLOR, id: int = 0):
    """A ``pgl.Shape``: the TriangleSet of ``mesh`` with a Material of ``color``.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    name : str
        Shape name; the geometry is ``<name>_mesh`` and the material ``<name>_material``,
        as in :func:`~leafsurf.export.geom.write_geom`.
    color : (3,) float
        Linear RGB in [0, 1] -> ``Material(Ambient 0-255, Diffuse 1)``.
    id : int
        ``Shape.id``.
    """
    return _shapes(import_plantgl(), [SceneItem(name, mesh, tuple(color), id)])[0]


def to_plantgl_scene(items: Items):
    """A ``pgl.Scene`` of the items' Shapes, named as :func:`~leafsurf.export.geom.write_geom`
    names them."""
    pgl = import_plantgl()
    return pgl.Scene(_shapes(pgl, items))


def _shapes(pgl: ModuleType, items: Items) -> list:
    items = as_items(items)
    shapes = []
    for item, (name, gname, mname) in zip(items, plantgl_names([it.name for it in items])):
        ts = to_plantgl_geometry(item.mesh, name=gname)
        ambient, diffuse = color_to_material(item.color)
        shape = pgl.Shape(ts, pgl.Material(mname, pgl.Color3(*ambient), diffuse), item.id)
        shape.name = name
        shapes.append(shape)
    return shapes
