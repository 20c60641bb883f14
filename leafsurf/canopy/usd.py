"""USD canopies: every leaf shape once, every leaf as one ``UsdGeom.PointInstancer`` instance.

Layout of a written stage (``flatten=False``)::

    /<root>                     Xform, defaultPrim, kind = assembly
        /leaves                 PointInstancer: protoIndices, positions (point3f),
                                orientations (quath) and orientationsf (quatf), scales (float3),
                                extent; per-instance primvars (interpolation 'vertex', one
                                value per instance): plant_id, leaf_id, rank (int[]),
                                species (token[], indexed)
            /prototypes         over (not defined: hidden from traversals and rendering,
                                drawn only through the instancer)
                /<shape name>   Mesh, the leaf in its own frame (see ``usd._define_mesh``)
        /stems                  Mesh of open frusta, primvar plant_id (uniform, per face)

With ``flatten=True`` the leaves are one ``/<root>/leaves`` Mesh in world coordinates instead,
with per-face (``uniform``) primvars instance, plant_id, leaf_id, rank and species.

The per-instance transform is what ``UsdGeomPointInstancer`` composes: scale, then
orientation, then translation, i.e. the canopy's ``M = T R S`` (see
:func:`leafsurf.canopy.scene.decompose`); non-uniform and negative scales are kept. The rotation is
written twice: ``orientationsf`` (quatf), which USD readers of 24.x and later use when it is
authored, and ``orientations``, USD's half-precision quaternion that every version reads
(about 3 significant digits: not quite a unit quaternion, so its rotation is off by ~1e-3 rad
and scales the leaf by up to ~1e-3: leaf areas 0.13 % low, measured on a canopy of
lsystem_examples/soybean_shoot.py).
``orientation_precision='half'`` or ``'float'`` writes only the one.

Examples
--------
>>> import os, tempfile, trimesh
>>> from leafsurf.canopy.scene import from_interpretations, layout
>>> pos, rot = layout(3, rotate=False)
>>> canopy = from_interpretations([[np.eye(4)]] * 3, [trimesh.creation.box()], positions=pos)
>>> path = write_usd_canopy(os.path.join(tempfile.mkdtemp(), "c.usda"), canopy)
>>> tris, labels = read_usd_canopy_triangles(path)
>>> tris.shape, labels.plant_id[::12].tolist()
((36, 3, 3), [0, 1, 2])
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, Vt

from .._errors import FormatError
from .._validate import check_choice
from ..units import meters_per_unit as units_mpu
from ..export import MeshArrays, mesh_arrays, sanitize_name, unique_names
from ..export.usd import (
    _define_mesh,
    _new_stage,
    _save,
    mesh_triangles,
    open_stage,
    read_time,
    row_matrix,
    to_z_up,
)

__all__ = ["write_usd_canopy", "read_usd_canopy_triangles", "write_leaf_primvar"]

_SUFFIXES = (".usda", ".usdc", ".usd")
_PRECISIONS = ("both", "half", "float")
_LEAF_COLOR = (0.2, 0.5, 0.1)
_STEM_COLOR = (0.45, 0.35, 0.2)


def _resolve_mpu(value, units) -> float:
    if value is None:
        mpu = units_mpu(units, what="the canopy's units")
    elif isinstance(value, str):
        mpu = units_mpu(value, what="meters_per_unit")
    else:
        mpu = float(value)
    if not np.isfinite(mpu) or mpu <= 0:
        raise ValueError(f"meters_per_unit: expected a positive number, got {value!r}")
    return mpu


def _int_primvar(api: UsdGeom.PrimvarsAPI, name: str, values: np.ndarray, interp) -> None:
    pv = api.CreatePrimvar(name, Sdf.ValueTypeNames.IntArray, interp)
    pv.Set(Vt.IntArray.FromNumpy(np.ascontiguousarray(values, dtype=np.int32)))


def _token_primvar(api: UsdGeom.PrimvarsAPI, name: str, values: np.ndarray, interp) -> None:
    """An indexed token primvar: the distinct strings once, an index per element."""
    uniq, inverse = np.unique(np.asarray(values, dtype=str), return_inverse=True)
    pv = api.CreatePrimvar(name, Sdf.ValueTypeNames.TokenArray, interp)
    pv.Set(Vt.TokenArray([str(u) for u in uniq]))
    pv.SetIndices(Vt.IntArray.FromNumpy(inverse.astype(np.int32).ravel()))


def _define_instancer(stage: Usd.Stage, path: Sdf.Path, canopy, precision: str
                      ) -> UsdGeom.PointInstancer:
    from .scene import decompose
    pi = UsdGeom.PointInstancer.Define(stage, path)
    protos_path = path.AppendChild("prototypes")
    targets = []
    for i, (name, mesh) in enumerate(zip(unique_names(canopy.prototype_names),
                                          canopy.prototypes)):
        arr = mesh_arrays(mesh, f"prototypes[{i}]")
        proto = _define_mesh(stage, protos_path.AppendChild(name), arr, _LEAF_COLOR)
        targets.append(proto.GetPath())
    # Define() authored the container as 'def'; an 'over' keeps the prototypes out of default
    # traversals (they are drawn only through the instancer)
    stage.GetPrimAtPath(protos_path).SetSpecifier(Sdf.SpecifierOver)
    pi.CreatePrototypesRel().SetTargets(targets)
    translation, quat, scale = decompose(canopy.matrix)
    pi.CreateProtoIndicesAttr(Vt.IntArray.FromNumpy(canopy.proto_index.astype(np.int32)))
    pi.CreatePositionsAttr(Vt.Vec3fArray.FromNumpy(translation.astype(np.float32)))
    xyzw = np.ascontiguousarray(quat[:, [1, 2, 3, 0]])              # Gf quaternions: (i, j, k, w)
    if precision in ("both", "half"):
        pi.CreateOrientationsAttr(Vt.QuathArray.FromNumpy(xyzw.astype(np.float16)))
    if precision in ("both", "float"):
        pi.CreateOrientationsfAttr(Vt.QuatfArray.FromNumpy(xyzw.astype(np.float32)))
    pi.CreateScalesAttr(Vt.Vec3fArray.FromNumpy(scale.astype(np.float32)))
    api = UsdGeom.PrimvarsAPI(pi)
    for name in ("plant_id", "leaf_id", "rank"):
        _int_primvar(api, name, getattr(canopy, name), UsdGeom.Tokens.vertex)
    _token_primvar(api, "species", canopy.species, UsdGeom.Tokens.vertex)
    t = Usd.TimeCode.Default()
    pi.CreateExtentAttr(pi.ComputeExtentAtTime(t, t))
    return pi


def _define_flat_leaves(stage: Usd.Stage, path: Sdf.Path, canopy) -> UsdGeom.Mesh:
    mesh, instance = canopy.flatten()
    mesh_usd = _define_mesh(stage, path, mesh_arrays(mesh, "leaves"), _LEAF_COLOR)
    api = UsdGeom.PrimvarsAPI(mesh_usd)
    labels = canopy.labels(instance)
    _int_primvar(api, "instance", instance, UsdGeom.Tokens.uniform)
    for name in ("plant_id", "leaf_id", "rank"):
        _int_primvar(api, name, getattr(labels, name), UsdGeom.Tokens.uniform)
    _token_primvar(api, "species", labels.species, UsdGeom.Tokens.uniform)
    return mesh_usd


def _define_stems(stage: Usd.Stage, path: Sdf.Path, canopy, sections: int) -> None:
    from .scene import stem_mesh
    mesh, segment = stem_mesh(canopy.stems, sections=sections)
    if len(mesh.faces) == 0:
        return
    arr = MeshArrays(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64),
                     np.asarray(mesh.vertex_normals, float), None)
    usd_mesh = _define_mesh(stage, path, arr, _STEM_COLOR)
    _int_primvar(UsdGeom.PrimvarsAPI(usd_mesh), "plant_id", canopy.stems.plant_id[segment],
                 UsdGeom.Tokens.uniform)


def write_usd_canopy(path: str | os.PathLike, canopy, *, flatten: bool = False,
                     meters_per_unit: float | str | None = None,
                     orientation_precision: str = "both", stems: bool = True,
                     stem_sections: int = 8, root_name: str = "canopy") -> Path:
    """Write a :class:`~leafsurf.canopy.scene.Canopy` as a USD stage, leaves instanced.

    Parameters
    ----------
    path : str or path-like
        ``.usda`` (text), ``.usdc`` or ``.usd`` (crate); written atomically.
    canopy : Canopy
        World coordinates, z up (declared as ``upAxis = Z``).
    flatten : bool
        Write the leaves as one world-space Mesh with per-face primvars instead of a
        PointInstancer.
    meters_per_unit : float, str or None
        Size of one canopy unit in metres, or a unit name; default from ``canopy.units``.
    orientation_precision : {'both', 'half', 'float'}
        Write ``orientationsf`` (quatf, what USD 24.x and later read when authored) and
        ``orientations`` (quath, read by every USD version), or only the one.
    stems : bool
        Write the stems (one Mesh of open frusta).
    stem_sections : int
        Vertices around each stem ring.
    root_name : str
        Name of the root Xform, the defaultPrim.

    Returns
    -------
    pathlib.Path
    """
    check_choice(Path(path).suffix.lower(), "path suffix", _SUFFIXES)
    check_choice(orientation_precision, "orientation_precision", _PRECISIONS)
    mpu = _resolve_mpu(meters_per_unit, canopy.units)
    stage, root = _new_stage(mpu=mpu, up_axis="Z", root_name=sanitize_name(root_name))
    Usd.ModelAPI(root.GetPrim()).SetKind("assembly")
    leaves = root.GetPath().AppendChild("leaves")
    if len(canopy):
        if flatten:
            _define_flat_leaves(stage, leaves, canopy)
        else:
            _define_instancer(stage, leaves, canopy, orientation_precision)
    if stems and len(canopy.stems):
        _define_stems(stage, root.GetPath().AppendChild("stems"), canopy, stem_sections)
    return _save(stage, path)


# --- reading back ------------------------------------------------------------------------------

def _primvar(prim: Usd.Prim, name: str, n: int, fill, dtype) -> np.ndarray:
    pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar(name)
    if not pv or not pv.HasValue():
        return np.full(n, fill, dtype=dtype)
    values = pv.ComputeFlattened()
    out = np.array([str(v) for v in values] if dtype is str else np.asarray(values), dtype=dtype)
    if out.shape != (n,):
        raise ValueError(f"{prim.GetPath()}: primvar {name} has {len(out)} values, "
                         f"expected {n}")
    return out


def visible_instances(pi: UsdGeom.PointInstancer, t) -> tuple[int, np.ndarray]:
    """(How many instances ``pi`` has, the rows of the visible ones): ``invisibleIds`` are
    left out, as ``ComputeInstanceTransformsAtTime`` leaves them out."""
    n = len(pi.GetProtoIndicesAttr().Get(t) or [])
    mask = np.asarray(pi.ComputeMaskAtTime(t), dtype=bool)          # empty: all visible
    return n, (np.flatnonzero(mask) if len(mask) else np.arange(n))


def instance_labels(pi: UsdGeom.PointInstancer, t, visible: np.ndarray) -> dict:
    """The visible instances' plant_id, leaf_id, rank (-1 where missing) and species ('')
    from ``pi``'s per-instance primvars."""
    n = len(pi.GetProtoIndicesAttr().Get(t) or [])
    prim = pi.GetPrim()
    labels = {name: _primvar(prim, name, n, -1, np.int64)[visible]
              for name in ("plant_id", "leaf_id", "rank")}
    labels["species"] = _primvar(prim, "species", n, "", str)[visible]
    return labels


def instancer_parts(pi: UsdGeom.PointInstancer, cache: UsdGeom.XformCache, t, up: np.ndarray,
                    path: str) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
    """What a PointInstancer instances, as the readers need it.

    Returns
    -------
    prototypes : list of (f, 3, 3) float
        Each prototype's triangles in its root's frame.
    proto_index : (k,) int
        The prototype of each visible instance (``invisibleIds`` are left out, as
        ``ComputeInstanceTransformsAtTime`` leaves them out).
    matrices : (k, 4, 4) float
        Their world matrices (row-vector convention), times ``up`` (:func:`to_z_up`).
    visible : (k,) int
        Their rows in the instancer's per-instance arrays (its primvars).

    Raises
    ------
    leafsurf.FormatError
        No prototypes, a prototype that does not exist, protoIndices out of range or not
        one per position, a prototype mesh that is not one: the file and the prim named.
    """
    where = f"{path}: {pi.GetPath()}"
    targets = pi.GetPrototypesRel().GetTargets()
    if not targets:
        raise FormatError(f"{where}: a PointInstancer without prototypes")
    stage = pi.GetPrim().GetStage()
    prototypes = []
    for target in targets:
        root = stage.GetPrimAtPath(target)
        if not root:
            raise FormatError(f"{where}: its prototype {target} does not exist")
        parts = []
        for prim in Usd.PrimRange(root, Usd.PrimAllPrimsPredicate):
            if prim.IsA(UsdGeom.Mesh):
                pts, tris, _ = mesh_triangles(UsdGeom.Mesh(prim), t, path)
                m = row_matrix(cache.ComputeRelativeTransform(prim, root)[0])
                parts.append((pts @ m[:3, :3] + m[3, :3])[tris])
        prototypes.append(np.concatenate(parts) if parts else np.zeros((0, 3, 3)))
    proto_index = np.asarray(pi.GetProtoIndicesAttr().Get(t) or [], dtype=np.int64)
    positions = pi.GetPositionsAttr().Get(t)
    n = len(proto_index)
    if positions is not None and len(positions) != n:
        raise FormatError(f"{where}: {n} protoIndices for {len(positions)} positions (one "
                          "each)")
    if n and (proto_index.min() < 0 or proto_index.max() >= len(prototypes)):
        bad = int(proto_index[(proto_index < 0) | (proto_index >= len(prototypes))][0])
        raise FormatError(f"{where}: protoIndices has {bad}, not one of its "
                          f"{len(prototypes)} prototypes")
    _, visible = visible_instances(pi, t)
    matrices = np.asarray(pi.ComputeInstanceTransformsAtTime(t, t), dtype=np.float64)
    matrices = matrices.reshape(-1, 4, 4)
    if len(matrices) != len(visible):
        raise FormatError(f"{where}: USD computes {len(matrices)} instance transforms for "
                          f"{len(visible)} visible instances (positions, orientations or "
                          "scales of the wrong length?)")
    matrices = matrices @ row_matrix(cache.GetLocalToWorldTransform(pi.GetPrim())) @ up
    return prototypes, proto_index[visible], matrices, visible


def _instancer_triangles(pi: UsdGeom.PointInstancer, cache: UsdGeom.XformCache, t,
                         up: np.ndarray, path: str):
    """World triangles of every visible instance, in instance order, the instance of each
    (0.. in the visible order) and the visible instances' rows (:func:`instancer_parts`)."""
    local, proto_index, inst_m, visible = instancer_parts(pi, cache, t, up, path)
    counts = np.array([len(x) for x in local], dtype=np.int64)
    per = counts[proto_index]
    offsets = np.concatenate([[0], np.cumsum(per)[:-1]]).astype(np.int64)
    out = np.empty((int(per.sum()), 3, 3))
    for p, tris in enumerate(local):
        inst = np.flatnonzero(proto_index == p)
        if not len(inst) or not len(tris):
            continue
        m = inst_m[inst]                                         # row-vector convention
        world = np.einsum("fcj,kji->kfci", tris, m[:, :3, :3]) + m[:, None, None, 3, :3]
        rows = offsets[inst, None] + np.arange(len(tris))[None, :]
        out[rows.ravel()] = world.reshape(-1, 3, 3)
    return out, np.repeat(np.arange(len(proto_index)), per), visible


def read_usd_canopy_triangles(path: str | os.PathLike, *, stems: bool = False):
    """World-space triangles of every leaf of a canopy stage, with their labels.

    Leaves are the instances of every ``UsdGeom.PointInstancer`` (expanded with
    ``ComputeInstanceTransformsAtTime``) and every Mesh with a ``leaf_id`` primvar (a
    flattened canopy); other meshes are left out, and so are the stems (the Mesh named
    ``stems`` that :func:`write_usd_canopy` writes) unless ``stems=True``: then they come
    last, with ``instance`` -1 (what :mod:`~leafsurf.canopy.light` takes as stems, as the
    'instanced' engine's reader does).

    Returns
    -------
    triangles : (m, 3, 3) float
        Stage units; for files from :func:`write_usd_canopy`, in the order of
        :meth:`Canopy.world_triangles` (float32 positions, half or float orientations).
    labels : leafsurf.canopy.scene.TriangleLabels
        ``instance`` counts instances across the stage's instancers (or is the flattened
        mesh's ``instance`` primvar); plant_id, leaf_id, rank, species from the primvars (-1 /
        '' where missing).
    """
    from .scene import TriangleLabels
    stage = open_stage(path)
    path = os.fspath(path)
    t = read_time(stage)
    up = to_z_up(stage)
    cache = UsdGeom.XformCache(t)
    tris_parts, labels_parts, stem_parts = [], [], []
    base = 0
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.PointInstancer):
            tris, inst, visible = _instancer_triangles(UsdGeom.PointInstancer(prim), cache, t,
                                                       up, path)
            lab = instance_labels(UsdGeom.PointInstancer(prim), t, visible)
            tris_parts.append(tris)
            labels_parts.append(TriangleLabels(inst + base, *(lab[name][inst] for name in (
                "plant_id", "leaf_id", "rank", "species"))))
            base += len(visible)
        elif prim.IsA(UsdGeom.Mesh) and UsdGeom.PrimvarsAPI(prim).HasPrimvar("leaf_id"):
            mesh = UsdGeom.Mesh(prim)
            pts, tris, face = mesh_triangles(mesh, t, path)
            m = row_matrix(cache.GetLocalToWorldTransform(prim)) @ up
            n_faces = len(mesh.GetFaceVertexCountsAttr().Get(t))
            inst = _primvar(prim, "instance", n_faces, -1, np.int64)
            per_face = [_primvar(prim, name, n_faces, -1, np.int64)
                        for name in ("plant_id", "leaf_id", "rank")]
            species = _primvar(prim, "species", n_faces, "", str)
            tris_parts.append((pts @ m[:3, :3] + m[3, :3])[tris])
            labels_parts.append(TriangleLabels(inst[face], *(a[face] for a in per_face),
                                               species[face]))
        elif stems and prim.IsA(UsdGeom.Mesh) and prim.GetName() == "stems":
            pts, tris, _ = mesh_triangles(UsdGeom.Mesh(prim), t, path)
            m = row_matrix(cache.GetLocalToWorldTransform(prim)) @ up
            stem_parts.append((pts @ m[:3, :3] + m[3, :3])[tris])
    for st in stem_parts:
        k = len(st)
        tris_parts.append(st)
        labels_parts.append(TriangleLabels(np.full(k, -1, np.int64), *(np.full(
            k, -1, np.int64),) * 3, np.full(k, "", dtype=str)))
    if not tris_parts:
        return np.zeros((0, 3, 3)), TriangleLabels(*(np.zeros(0, np.int64),) * 4,
                                                   np.zeros(0, str))
    return (np.concatenate(tris_parts),
            TriangleLabels(*(np.concatenate([getattr(lab, f) for lab in labels_parts])
                             for f in TriangleLabels._fields)))


# --- results back on the geometry --------------------------------------------------------------

def _colors(values: np.ndarray, cmap: str, vmax: float | None) -> np.ndarray:
    import matplotlib as mpl
    top = float(np.max(values)) if vmax is None and len(values) else (vmax or 1.0)
    scaled = np.clip(values / max(top, 1e-300), 0.0, 1.0)
    return np.asarray(mpl.colormaps[cmap](scaled))[:, :3].astype(np.float32)


def write_leaf_primvar(path: str | os.PathLike, values, *, name: str = "par_absorbed",
                       output: str | os.PathLike | None = None, color: bool = True,
                       cmap: str = "viridis", vmax: float | None = None,
                       doc: str = "") -> Path:
    """Write one value per leaf onto a canopy stage as a float primvar (and colours).

    Leaves are counted as :func:`read_usd_canopy_triangles` counts them: the visible
    instances of each PointInstancer in traversal order, then flattened meshes by their
    ``instance`` primvar; in a stage with neither, each Mesh with triangles is a leaf (a
    leaf from ``leafsurf place``). On a PointInstancer the primvar is per instance
    (``vertex`` interpolation, as its other primvars; NaN on invisible ones); on a
    flattened mesh per face (``uniform``); on a one-leaf Mesh ``constant``. With ``color``, the
    same goes into ``primvars:displayColor`` (colormap ``cmap`` over ``[0, vmax]``,
    ``vmax`` default the largest value), so a USD viewer colours the leaves by it.

    Parameters
    ----------
    path : str or path-like
        A canopy from :func:`write_usd_canopy` (or any stage it reads).
    values : (n,) float
        One per leaf, e.g. PAR absorbed, mol m-2 d-1.
    name : str
        Primvar name (a USD identifier).
    output : str or path-like, optional
        Where to write the stage (default ``path`` itself); written atomically.
    doc : str
        Documentation of the primvar (its unit), authored on the attribute.

    Returns
    -------
    pathlib.Path
    """
    values = np.asarray(values, dtype=float)
    if values.ndim != 1 or not np.all(np.isfinite(values)):
        raise ValueError(f"values: expected (n,) finite floats, got shape {values.shape}")
    if not Sdf.Path.IsValidIdentifier(name):
        raise ValueError(f"name: {name!r} is not a valid USD identifier")
    stage = open_stage(path)
    targets = _leaf_targets(stage, os.fspath(path))
    if not targets:
        raise ValueError(f"{path}: no PointInstancer and no Mesh with triangles to write "
                         f"{name} on")
    n_leaves = max((int(lf.max()) + 1 for _, _, lf in targets if np.any(lf >= 0)), default=0)
    if len(values) != n_leaves:
        raise ValueError(f"values: {len(values)} values for the {n_leaves} leaves of {path}")
    colors = _colors(values, cmap, vmax) if color else None
    for prim, interp, leaf in targets:
        api = UsdGeom.PrimvarsAPI(prim)
        per = np.where(leaf >= 0, values[np.maximum(leaf, 0)], np.nan)   # NaN: not a leaf
        pv = api.CreatePrimvar(name, Sdf.ValueTypeNames.FloatArray, interp)
        pv.Set(Vt.FloatArray.FromNumpy(per.astype(np.float32)))
        if doc:
            pv.GetAttr().SetDocumentation(doc)
        if colors is not None:
            rgb = np.where((leaf >= 0)[:, None], colors[np.maximum(leaf, 0)], 0.5)
            dc = api.CreatePrimvar("displayColor", Sdf.ValueTypeNames.Color3fArray, interp)
            dc.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(rgb, dtype=np.float32)))
    return _save(stage, path if output is None else output)


def _leaf_targets(stage: Usd.Stage, path: str) -> list[tuple[Usd.Prim, str, np.ndarray]]:
    """Where a stage's leaves take one value each, in the readers' leaf order: (prim,
    interpolation, leaf of each element, -1 where the element is no leaf).

    Each PointInstancer's instances (``vertex``; invisible ones -1: the readers leave them
    out) and each flattened leaf mesh's faces (``uniform``, by their ``instance``
    primvar); a stage with neither is leaves that are each one Mesh with triangles
    (``constant``, as ``leafsurf place`` writes them and
    :func:`leafsurf.export.usd.read_usd_trimeshes` reads them), in stage order."""
    t = read_time(stage)
    targets = []
    base = 0
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.PointInstancer):
            n, visible = visible_instances(UsdGeom.PointInstancer(prim), t)
            leaf = np.full(n, -1, dtype=np.int64)
            leaf[visible] = base + np.arange(len(visible))
            targets.append((prim, UsdGeom.Tokens.vertex, leaf))
            base += len(visible)
        elif prim.IsA(UsdGeom.Mesh) and UsdGeom.PrimvarsAPI(prim).HasPrimvar("leaf_id"):
            n_faces = len(UsdGeom.Mesh(prim).GetFaceVertexCountsAttr().Get(t) or [])
            targets.append((prim, UsdGeom.Tokens.uniform,
                            _primvar(prim, "instance", n_faces, -1, np.int64)))
    if targets:
        return targets
    meshes = [prim for prim in stage.Traverse() if prim.IsA(UsdGeom.Mesh)
              and len(mesh_triangles(UsdGeom.Mesh(prim), t, path)[1])]
    return [(prim, UsdGeom.Tokens.constant, np.array([i])) for i, prim in enumerate(meshes)]
