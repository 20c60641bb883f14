"""Mesh files through trimesh: glTF binary ``.glb``, ``.ply``, ``.obj`` and ``.stl``.

``.glb`` keeps the scene: one node per leaf, named, with its colour as the PBR base colour and
its UVs as ``TEXCOORD_0``. The other formats hold one mesh, so the leaves are concatenated
(names and colours are lost): ``.ply`` (binary, float32 points, normals, UVs as
``texture_u``/``texture_v``), ``.obj`` (points, ``vt``, ``vn``; no ``.mtl`` side file) and
``.stl`` (float32 triangles only, vertices unshared).

Units and axes: glTF 2.0 is in metres and Y-up by its specification, so ``.glb`` is written in
metres, converted from the items' ``units``, and turned from leafsurf's Z-up frame (L-Py's and
USD's here) into Y-up (:data:`Z_UP_TO_Y_UP`: a leaf lying flat stays flat in Blender or
three.js); PLY, OBJ and STL carry no unit or axis convention and are written as they are, in
``output_units`` (default: the items' own units). Without ``units`` the coordinates are
written unscaled.

Examples
--------
>>> import os, tempfile, trimesh
>>> path = os.path.join(tempfile.mkdtemp(), "box.ply")
>>> _ = write_mesh(path, trimesh.creation.box())
>>> trimesh.load(path, process=False).faces.shape
(12, 3)
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh
from trimesh.exchange.obj import export_obj
from trimesh.visual import TextureVisuals
from trimesh.visual.material import PBRMaterial

from .._atomic import atomic_write
from .._errors import LeafsurfError
from .._validate import check_choice
from ..units import meters_per_unit, unit_key
from . import Items, MeshArrays, SceneItem, as_items, mesh_arrays, unique_names

__all__ = ["write_mesh", "mesh_units", "FILE_TYPES"]

FILE_TYPES = ("glb", "ply", "obj", "stl")

#: decimals of OBJ coordinates (fixed-point text)
OBJ_DIGITS = 10


def mesh_units(file_type: str, units: str | None, output_units: str | None = None
               ) -> tuple[float, str | None]:
    """The scale factor from ``units`` to the file's units, and the file's units.

    Parameters
    ----------
    file_type : {'glb', 'ply', 'obj', 'stl'}
    units : str or None
        Units of the items' coordinates; None: unknown (written as they are).
    output_units : str or None
        Units to write PLY, OBJ and STL in (default ``units``); for glb only metres.

    Returns
    -------
    factor : float
        Multiply the coordinates by it.
    units : str or None
        The units of the written file ('m' for glb when ``units`` is known).

    Raises
    ------
    LeafsurfError
        An unknown unit, a unit other than metres for glb, or ``output_units`` without
        ``units``.

    Examples
    --------
    >>> mesh_units("glb", "mm"), mesh_units("ply", "mm", "cm"), mesh_units("stl", None)
    ((0.001, 'm'), (0.1, 'cm'), (1.0, None))
    """
    if file_type == "glb":
        if output_units is not None and unit_key(output_units) != "m":
            raise LeafsurfError(f"output_units: glTF is in metres by its specification; "
                                f"got {output_units!r} for a .glb")
        output_units = "m"
    if unit_key(units) is None:
        if output_units is not None and file_type != "glb":
            raise LeafsurfError(f"output_units: {output_units!r} asked for, but the items' "
                                "units are unknown (nothing to convert from)")
        return 1.0, None
    src = meters_per_unit(units, strict=True, what="units")
    if output_units is None:
        return 1.0, unit_key(units)
    dst = meters_per_unit(output_units, strict=True, what="output_units")
    return src / dst, unit_key(output_units)


def _scaled(arr: MeshArrays, factor: float) -> MeshArrays:
    return arr if factor == 1.0 else arr._replace(points=arr.points * factor)


def _trimesh(arr: MeshArrays, color=None) -> trimesh.Trimesh:
    """A fresh, unprocessed Trimesh of ``arr`` (vertex order kept), UVs and colour as visuals."""
    material = None
    if color is not None:
        material = PBRMaterial(baseColorFactor=[*(float(c) for c in color), 1.0],
                               doubleSided=True)
    visual = TextureVisuals(uv=arr.uvs, material=material) if (
        arr.uvs is not None or material is not None) else None
    return trimesh.Trimesh(arr.points, arr.triangles, vertex_normals=arr.normals,
                           visual=visual, process=False)


def _concatenated(items: list[SceneItem], factor: float = 1.0) -> trimesh.Trimesh:
    """All leaves in one mesh, coordinates times ``factor``; UVs kept only if every leaf has
    them."""
    arrays = [_scaled(mesh_arrays(it.mesh, f"items[{i}].mesh"), factor)
              for i, it in enumerate(items)]
    offsets = np.cumsum([0] + [len(a.points) for a in arrays[:-1]])
    uvs = None
    if all(a.uvs is not None for a in arrays):
        uvs = np.vstack([a.uvs for a in arrays])
    joined = MeshArrays(np.vstack([a.points for a in arrays]),
                        np.vstack([a.triangles + o for a, o in zip(arrays, offsets)]),
                        np.vstack([a.normals for a in arrays]), uvs)
    return _trimesh(joined)


#: leafsurf's Z-up frame (x, y, z) -> glTF's Y-up frame (x, z, -y): a rotation of -90 degrees
#: about x (glTF 2.0, "Coordinate System and Units": +Y is up)
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _y_up(arr: MeshArrays) -> MeshArrays:
    """``arr`` with points and normals in glTF's Y-up frame (:data:`Z_UP_TO_Y_UP`)."""
    return arr._replace(points=arr.points @ Z_UP_TO_Y_UP.T,
                        normals=None if arr.normals is None else arr.normals @ Z_UP_TO_Y_UP.T)


def _glb_bytes(items: list[SceneItem], factor: float = 1.0) -> bytes:
    scene = trimesh.Scene()
    for i, (item, name) in enumerate(zip(items, unique_names(it.name for it in items))):
        arr = _y_up(_scaled(mesh_arrays(item.mesh, f"items[{i}].mesh"), factor))
        scene.add_geometry(_trimesh(arr, item.color), geom_name=name, node_name=name)
    return trimesh.exchange.gltf.export_glb(scene, include_normals=True)


def _obj_text(mesh: trimesh.Trimesh) -> str:
    text, _ = export_obj(mesh, include_normals=True, include_color=False, include_texture=True,
                         return_texture=True, write_texture=False, digits=OBJ_DIGITS)
    # no .mtl is written, so drop the lines that would refer to one
    return "".join(line for line in text.splitlines(keepends=True)
                   if not line.startswith(("mtllib ", "usemtl ")))


def write_mesh(path: str | os.PathLike, items: Items, *, file_type: str | None = None,
               units: str | None = None, output_units: str | None = None) -> Path:
    """Write leaf meshes as ``.glb``, ``.ply``, ``.obj`` or ``.stl`` via trimesh.

    Parameters
    ----------
    path : str or path-like
        Target file, written atomically.
    items : trimesh.Trimesh, SceneItem or sequence of them
        Coordinates in scene units (``units``).
    file_type : {'glb', 'ply', 'obj', 'stl'}, optional
        Defaults to the suffix of ``path``.
    units : str, optional
        Units of the items' coordinates ('mm', 'm', ...; see :mod:`leafsurf.units`). glb is
        then written in metres (glTF's unit), the others in ``output_units``. None: unknown,
        the coordinates are written as they are.
    output_units : str, optional
        Units to write PLY, OBJ and STL in (default ``units``); for glb only 'm'. See
        :func:`mesh_units`.

    Returns
    -------
    pathlib.Path

    Notes
    -----
    Precision: glb, ply and stl store float32; obj stores ``OBJ_DIGITS`` decimals.

    Examples
    --------
    >>> import os, tempfile, trimesh
    >>> path = os.path.join(tempfile.mkdtemp(), "leaf.glb")
    >>> _ = write_mesh(path, trimesh.creation.box(extents=(120, 40, 1)), units="mm")
    >>> trimesh.load(path).extents.round(6).tolist()             # metres, Y-up: z is y
    [0.12, 0.001, 0.04]
    """
    file_type = check_choice((file_type or Path(path).suffix.lstrip(".")).lower(),
                             "file_type", FILE_TYPES)
    factor, _ = mesh_units(file_type, units, output_units)
    items = as_items(items)
    if file_type == "glb":
        data: bytes | str = _glb_bytes(items, factor)
    else:
        mesh = _concatenated(items, factor)
        if file_type == "obj":
            data = _obj_text(mesh)
        else:
            data = mesh.export(file_type=file_type)
    with atomic_write(path, "wb") as fh:
        fh.write(data.encode("utf-8") if isinstance(data, str) else data)
    return Path(path)
