"""Mesh files through trimesh: glTF binary ``.glb``, ``.ply``, ``.obj`` and ``.stl``.

``.glb`` keeps the scene: one node per leaf, named, with its colour as the PBR base colour and
its UVs as ``TEXCOORD_0``. The other formats hold one mesh, so the leaves are concatenated
(names and colours are lost): ``.ply`` (binary, float32 points, normals, UVs as
``texture_u``/``texture_v``), ``.obj`` (points, ``vt``, ``vn``; no ``.mtl`` side file) and
``.stl`` (float32 triangles only, vertices unshared).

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
from .._validate import check_choice
from . import Items, MeshArrays, SceneItem, as_items, mesh_arrays, unique_names

__all__ = ["write_mesh", "FILE_TYPES"]

FILE_TYPES = ("glb", "ply", "obj", "stl")

#: decimals of OBJ coordinates (fixed-point text)
OBJ_DIGITS = 10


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


def _concatenated(items: list[SceneItem]) -> trimesh.Trimesh:
    """All leaves in one mesh; UVs kept only if every leaf has them."""
    arrays = [mesh_arrays(it.mesh, f"items[{i}].mesh") for i, it in enumerate(items)]
    offsets = np.cumsum([0] + [len(a.points) for a in arrays[:-1]])
    uvs = None
    if all(a.uvs is not None for a in arrays):
        uvs = np.vstack([a.uvs for a in arrays])
    joined = MeshArrays(np.vstack([a.points for a in arrays]),
                        np.vstack([a.triangles + o for a, o in zip(arrays, offsets)]),
                        np.vstack([a.normals for a in arrays]), uvs)
    return _trimesh(joined)


def _glb_bytes(items: list[SceneItem]) -> bytes:
    scene = trimesh.Scene()
    for i, (item, name) in enumerate(zip(items, unique_names(it.name for it in items))):
        scene.add_geometry(_trimesh(mesh_arrays(item.mesh, f"items[{i}].mesh"), item.color),
                           geom_name=name, node_name=name)
    return trimesh.exchange.gltf.export_glb(scene, include_normals=True)


def _obj_text(mesh: trimesh.Trimesh) -> str:
    text, _ = export_obj(mesh, include_normals=True, include_color=False, include_texture=True,
                         return_texture=True, write_texture=False, digits=OBJ_DIGITS)
    # no .mtl is written, so drop the lines that would refer to one
    return "".join(line for line in text.splitlines(keepends=True)
                   if not line.startswith(("mtllib ", "usemtl ")))


def write_mesh(path: str | os.PathLike, items: Items, *, file_type: str | None = None) -> Path:
    """Write leaf meshes as ``.glb``, ``.ply``, ``.obj`` or ``.stl`` via trimesh.

    Parameters
    ----------
    path : str or path-like
        Target file, written atomically.
    items : trimesh.Trimesh, SceneItem or sequence of them
        Coordinates in scene units, written as they are.
    file_type : {'glb', 'ply', 'obj', 'stl'}, optional
        Defaults to the suffix of ``path``.

    Returns
    -------
    pathlib.Path

    Notes
    -----
    Precision: glb, ply and stl store float32; obj stores ``OBJ_DIGITS`` decimals.
    """
    file_type = check_choice((file_type or Path(path).suffix.lstrip(".")).lower(),
                             "file_type", FILE_TYPES)
    items = as_items(items)
    if file_type == "glb":
        data: bytes | str = _glb_bytes(items)
    else:
        mesh = _concatenated(items)
        if file_type == "obj":
            data = _obj_text(mesh)
        else:
            data = mesh.export(file_type=file_type)
    with atomic_write(path, "wb") as fh:
        fh.write(data.encode("utf-8") if isinstance(data, str) else data)
    return Path(path)
