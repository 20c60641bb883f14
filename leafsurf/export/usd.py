"""USD export with usd-core (``pxr``): one ``UsdGeom.Mesh`` per leaf under a root Xform.

Layout of a written stage::

    /<root>                 Xform, defaultPrim, kind = component
        /<leaf name>        Mesh: points, faceVertexCounts/Indices, normals (vertex),
                            primvars:st (vertex, texCoord2f), primvars:displayColor (constant),
                            primvars:species (constant token, when the mesh records its
                            species, as a placed leaf does), extent, subdivisionScheme = none

Stage metadata: ``upAxis`` (Z by default, leafsurf's frame) and ``metersPerUnit``. The file
format follows the suffix: ``.usda`` text, ``.usdc`` crate, ``.usd`` crate.

Examples
--------
>>> import os, tempfile, trimesh
>>> path = os.path.join(tempfile.mkdtemp(), "box.usda")
>>> _ = write_usd(path, trimesh.creation.box(), meters_per_unit="mm")
>>> [(name, tris.shape) for name, tris in read_usd_meshes(path)]
[('/leaves/leaf', (12, 3, 3))]
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

from .._validate import check_choice
from ..units import UNITS
from ..units import meters_per_unit as _units_mpu
from . import (Items, MeshArrays, _atomic_path, as_items, leaf_info, mesh_arrays, sanitize_name,
               unique_names)

__all__ = ["write_usd", "read_usd_meshes", "read_usd_trimeshes", "open_stage", "meters_per_unit",
           "UNITS"]

_UP_AXES = ("Z", "Y")
_SUFFIXES = (".usda", ".usdc", ".usd")


def meters_per_unit(units: str | None) -> float:
    """The USD ``metersPerUnit`` of a length unit name ('mm', 'cm', 'm', 'in', ...).

    Names are case-insensitive and may be spelled out ('millimetre', 'inches'; plurals too);
    the table is :data:`leafsurf.units.UNITS`.

    No unit -- ``None``, ``''``, ``'unitless'`` -- gives 1.0: one file unit is then declared
    as one metre, which keeps the numbers in the file equal to the numbers in the scan.
    (USD's own fallback when metersPerUnit is not authored is 0.01, i.e. centimetres;
    leafsurf always authors it.) An unrecognized name is a :class:`leafsurf.LeafsurfError`
    (most likely a typo, which would otherwise be declared as metres).

    Examples
    --------
    >>> meters_per_unit("mm"), meters_per_unit("Inches"), meters_per_unit(None)
    (0.001, 0.0254, 1.0)
    """
    return _units_mpu(units)


_meters_per_unit = meters_per_unit      # write_usd's keyword of the same name shadows it


# --- building blocks ---------------------------------------------------------------------------

def _new_stage(*, mpu: float, up_axis: str, root_name: str) -> tuple[Usd.Stage, UsdGeom.Xform]:
    """An in-memory stage with upAxis, metersPerUnit and a root Xform as its defaultPrim."""
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if up_axis == "Z" else UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, mpu)
    root = UsdGeom.Xform.Define(stage, Sdf.Path.absoluteRootPath.AppendChild(root_name))
    Usd.ModelAPI(root.GetPrim()).SetKind("component")
    stage.SetDefaultPrim(root.GetPrim())
    return stage, root


def _define_mesh(stage: Usd.Stage, path: Sdf.Path, arr: MeshArrays,
                 color: tuple[float, float, float]) -> UsdGeom.Mesh:
    """Author one leaf as a ``UsdGeom.Mesh`` at ``path`` (points in float32, as USD stores them).

    Reused by every writer of this module (a future PointInstancer canopy defines its
    prototypes with it).
    """
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(arr.points.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(
        np.full(len(arr.triangles), 3, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(
        arr.triangles.astype(np.int32).ravel()))
    mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(arr.normals.astype(np.float32)))
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateDoubleSidedAttr(True)                  # a leaf blade is seen from both sides
    if arr.uvs is not None:
        st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar(
            "st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex)
        st.Set(Vt.Vec2fArray.FromNumpy(arr.uvs.astype(np.float32)))
    mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(
        Vt.Vec3fArray([Gf.Vec3f(*color)]))
    mesh.CreateExtentAttr(UsdGeom.Boundable.ComputeExtentFromPlugins(mesh,
                                                                      Usd.TimeCode.Default()))
    return mesh


def _save(stage: Usd.Stage, path: str | os.PathLike) -> Path:
    """Export the stage's root layer atomically; the suffix picks usda / usdc."""
    with _atomic_path(path) as tmp:
        if not stage.GetRootLayer().Export(tmp):
            raise OSError(f"{path}: USD could not write the layer")
    return Path(path)


# --- leaves as meshes --------------------------------------------------------------------------

def write_usd(path: str | os.PathLike, items: Items, *,
              meters_per_unit: float | str | None = 1.0, up_axis: str = "Z",
              root_name: str = "leaves") -> Path:
    """Write leaf meshes as a USD stage, one ``UsdGeom.Mesh`` per item.

    Parameters
    ----------
    path : str or path-like
        ``.usda`` (text), ``.usdc`` or ``.usd`` (binary crate); written atomically.
    items : trimesh.Trimesh, SceneItem or sequence of them
        Coordinates in scene units. Points, normals and UVs are stored as float32 (USD's
        ``point3f``, ``normal3f``, ``texCoord2f``).
    meters_per_unit : float, str or None
        Size of one scene unit in metres, or a unit name for :func:`meters_per_unit`.
    up_axis : {'Z', 'Y'}
        The stage's up axis. leafsurf's frames are Z-up: for 'Y' the points and normals are
        turned into Y-up, (x, y, z) -> (x, z, -y) (as the glTF export does), so that a leaf
        lying flat lies flat in a Y-up application and reads back as it was.
    root_name : str
        Name of the root Xform, the stage's defaultPrim.

    Returns
    -------
    pathlib.Path
    """
    check_choice(Path(path).suffix.lower(), "path suffix", _SUFFIXES)
    check_choice(up_axis, "up_axis", _UP_AXES)
    mpu = (_meters_per_unit(meters_per_unit) if meters_per_unit is None
           or isinstance(meters_per_unit, str) else float(meters_per_unit))
    if not np.isfinite(mpu) or mpu <= 0:
        raise ValueError(f"meters_per_unit: expected a positive number, got {meters_per_unit!r}")
    items = as_items(items)
    arrays = [mesh_arrays(it.mesh, f"items[{i}].mesh") for i, it in enumerate(items)]
    if up_axis == "Y":
        from .mesh import _y_up

        arrays = [_y_up(a) for a in arrays]
    stage, root = _new_stage(mpu=mpu, up_axis=up_axis, root_name=sanitize_name(root_name))
    for item, name, arr in zip(items, unique_names(it.name for it in items), arrays):
        mesh = _define_mesh(stage, root.GetPath().AppendChild(name), arr, item.color)
        species = leaf_info(item.mesh, "species")
        if species:
            UsdGeom.PrimvarsAPI(mesh).CreatePrimvar(
                "species", Sdf.ValueTypeNames.Token, UsdGeom.Tokens.constant).Set(str(species))
    return _save(stage, path)


# --- canopies (PointInstancer) -----------------------------------------------------------------
# Canopies live in :mod:`leafsurf.canopy.usd`: ``write_usd_canopy`` builds on
# ``_new_stage``, ``_define_mesh`` (one Mesh per leaf shape under an ``over``
# ``/<root>/leaves/prototypes``) and ``_save``, with a ``UsdGeom.PointInstancer`` at
# ``/<root>/leaves``; ``read_usd_canopy_triangles`` expands the instances with
# ``PointInstancer.ComputeInstanceTransformsAtTime``.


# --- reading back ------------------------------------------------------------------------------

def open_stage(path: str | os.PathLike) -> Usd.Stage:
    """Open a USD stage for reading, raising :class:`leafsurf.FormatError` that names the file
    when it is missing or not a layer USD can read (instead of ``pxr.Tf.ErrorException``)."""
    from .._errors import FormatError

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FormatError(f"{path}: no such file")
    try:
        stage = Usd.Stage.Open(path)
    except Exception as exc:                  # pxr.Tf.ErrorException, one per failed layer
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        detail = lines[0].rsplit(" : ", 1)[-1] if lines else type(exc).__name__
        raise FormatError(f"{path}: not a USD stage USD can open ({detail})") from None
    if stage is None:
        raise FormatError(f"{path}: USD could not open the stage")
    return stage


# --- reading stages written by any tool ---------------------------------------------------------
# Readers take a stage at :func:`read_time`, in leafsurf's Z-up frame (:func:`to_z_up`), and
# refuse, naming the file and the prim, what they cannot read (:func:`mesh_triangles`).

#: row-vector matrix from a Y-up stage's world frame to leafsurf's Z-up one: (x, y, z) ->
#: (x, -z, y), the inverse of the glTF export's turn
Y_UP_TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])


def read_time(stage: Usd.Stage) -> Usd.TimeCode:
    """The time a stage is read at: its start time code where it declares a time range (an
    animation's first frame, as DCC tools write it), else the earliest time (each
    attribute's first time sample, or its default value)."""
    if stage.HasAuthoredTimeCodeRange():
        return Usd.TimeCode(stage.GetStartTimeCode())
    return Usd.TimeCode.EarliestTime()


def to_z_up(stage: Usd.Stage) -> np.ndarray:
    """(4, 4) row-vector matrix from the stage's world coordinates to Z-up ones: the
    identity for a Z-up stage, :data:`Y_UP_TO_Z_UP` for a Y-up one."""
    return Y_UP_TO_Z_UP if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y else np.eye(4)


def row_matrix(m) -> np.ndarray:
    """A ``Gf.Matrix4d`` as a (4, 4) array (row-vector convention: p' = [p, 1] @ M)."""
    return np.array(m, dtype=np.float64).reshape(4, 4)


def mesh_triangles(mesh: UsdGeom.Mesh, t: Usd.TimeCode | None = None, path: str = ""
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A mesh's points (n, 3) at time ``t`` (default :func:`read_time`), its polygons fanned
    into triangles (m, 3) (counter-clockwise: a left-handed mesh's are turned), and the
    face of each triangle.

    Raises
    ------
    leafsurf.FormatError
        Points, counts and indices that do not make a mesh (missing points, counts that do
        not add up to the indices, an index past the points): the file ``path`` and the
        prim named.
    """
    from .._errors import FormatError

    t = read_time(mesh.GetPrim().GetStage()) if t is None else t
    where = f"{path}: {mesh.GetPath()}"
    raw = mesh.GetPointsAttr().Get(t)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(t) or [], dtype=np.int64)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(t) or [], dtype=np.int64)
    if raw is None or len(raw) == 0:
        if len(counts):
            raise FormatError(f"{where}: a Mesh with faces and no points")
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    points = np.asarray(raw, dtype=np.float64).reshape(-1, 3)
    if np.any(counts < 0) or int(counts.sum()) != len(indices):
        raise FormatError(f"{where}: faceVertexCounts add up to {int(counts.sum())} "
                          f"corners, faceVertexIndices has {len(indices)}")
    if len(indices) and (indices.min() < 0 or indices.max() >= len(points)):
        bad = int(indices[(indices < 0) | (indices >= len(points))][0])
        raise FormatError(f"{where}: faceVertexIndices has {bad}, not a point of its "
                          f"{len(points)}")
    if not np.isfinite(points).all():
        raise FormatError(f"{where}: non-finite points (NaN or inf)")
    if len(counts) and np.all(counts == 3):
        tris, face = indices.reshape(-1, 3), np.arange(len(counts))
    else:
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        face = np.repeat(np.arange(len(counts)), np.maximum(counts - 2, 0))
        k = np.concatenate([np.arange(1, c - 1) for c in counts if c >= 3]) if len(face) else \
            np.zeros(0, np.int64)
        s = starts[face]
        tris = np.column_stack([indices[s], indices[s + k], indices[s + k + 1]])
    if mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded:
        tris = tris[:, ::-1]
    return points, tris.reshape(-1, 3), face


def read_usd_meshes(path: str | os.PathLike) -> list[tuple[str, np.ndarray]]:
    """The world-space triangles of every ``UsdGeom.Mesh`` of a stage, Z-up.

    Polygons with more than 3 vertices are fanned. Each mesh's points are taken at
    :func:`read_time`, moved by its local-to-world transform and, in a Y-up stage, turned
    into leafsurf's Z-up frame (:func:`to_z_up`).

    Returns
    -------
    list of (str, (m, 3, 3) float)
        Prim path and triangles (corner coordinates), in stage order.

    Raises
    ------
    leafsurf.FormatError
        A mesh that is not one (:func:`mesh_triangles`), naming the file and the prim.
    """
    return [(str(prim.GetPath()), tris) for prim, tris in _world_meshes(open_stage(path),
                                                                         os.fspath(path))]


def _world_meshes(stage: Usd.Stage, path: str):
    """Yield (prim, world triangles (m, 3, 3), Z-up) for every Mesh of an open ``stage`` (the
    file ``path``, for errors): what :func:`read_usd_meshes` returns."""
    t = read_time(stage)
    cache = UsdGeom.XformCache(t)
    up = to_z_up(stage)
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Mesh):
            continue
        points, tris, _ = mesh_triangles(UsdGeom.Mesh(prim), t, path)
        m = row_matrix(cache.GetLocalToWorldTransform(prim)) @ up
        yield prim, (points @ m[:3, :3] + m[3, :3])[tris]


def read_usd_trimeshes(path: str | os.PathLike) -> list:
    """Every ``UsdGeom.Mesh`` of a stage with triangles, as a ``trimesh.Trimesh`` in world
    coordinates (corners not merged), in stage order (see :func:`read_usd_meshes`); a
    mesh's constant ``species`` primvar (what :func:`write_usd` writes for a placed leaf)
    is its ``metadata['leafsurf']['species']``."""
    import trimesh

    out = []
    for prim, tris in _world_meshes(open_stage(path), os.fspath(path)):
        if not len(tris):
            continue
        mesh = trimesh.Trimesh(vertices=tris.reshape(-1, 3),
                               faces=np.arange(3 * len(tris)).reshape(-1, 3), process=False)
        primvar = UsdGeom.PrimvarsAPI(prim).GetPrimvar("species")
        if primvar and primvar.GetInterpolation() == UsdGeom.Tokens.constant:
            species = primvar.Get()
            if species:
                mesh.metadata["leafsurf"] = {"species": str(species)}
        out.append(mesh)
    return out
