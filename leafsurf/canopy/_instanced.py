"""The 'instanced' engine of :mod:`leafsurf.canopy.light`: parallel rays on a canopy whose
leaves stay prototypes + transforms (never expanded to world triangles).

The z-buffer of :mod:`._zbuffer`, but each triangle is transformed from its prototype's frame
as it is rasterized: memory is the prototypes and one 3x4 matrix per leaf, so a canopy of
50,000 leaves of 1,000 triangles each (57 million world triangles, 4 GB as float64) is cast
in a few hundred MB. First hits are per leaf (which triangle of it is not kept).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["InstancedScene", "from_canopy", "read_usd_instanced"]


@dataclass(eq=False)
class InstancedScene:
    """Prototype triangles once, a transform per leaf; stems as one more 'prototype'.

    Attributes
    ----------
    proto_tris : (P, 3, 3) float
        All prototypes' triangles in their own frames, concatenated.
    proto_start : (n_protos + 1,) int
        Prototype p's triangles are ``proto_tris[proto_start[p]:proto_start[p + 1]]``.
    inst_proto : (k,) int
        Prototype of each instance (leaves, then one identity instance of the stems).
    inst_m : (k, 3, 4) float
        World = ``m[:, :3] @ p + m[:, 3]``.
    inst_leaf : (k,) int
        Leaf index of each instance, -1 for the stems.
    n_leaves : int
    labels : dict of (n_leaves,) arrays
    leaf_area : (n_leaves,) float
        One-sided, scene units².
    lo, hi : (3,) float
        World bounding box.
    """

    proto_tris: np.ndarray
    proto_start: np.ndarray
    inst_proto: np.ndarray
    inst_m: np.ndarray
    inst_leaf: np.ndarray
    n_leaves: int
    labels: dict
    leaf_area: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


@numba.njit(cache=True)
def _areas_bounds(proto_tris, proto_start, inst_proto, inst_m):  # pragma: no cover
    k = inst_proto.shape[0]
    area = np.zeros(k)
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    w = np.empty((3, 3))
    for i in range(k):
        p = inst_proto[i]
        for t in range(proto_start[p], proto_start[p + 1]):
            for c in range(3):
                for r in range(3):
                    w[c, r] = (inst_m[i, r, 0] * proto_tris[t, c, 0]
                               + inst_m[i, r, 1] * proto_tris[t, c, 1]
                               + inst_m[i, r, 2] * proto_tris[t, c, 2] + inst_m[i, r, 3])
                    lo[r] = min(lo[r], w[c, r])
                    hi[r] = max(hi[r], w[c, r])
            ax, ay, az = w[1, 0] - w[0, 0], w[1, 1] - w[0, 1], w[1, 2] - w[0, 2]
            bx, by, bz = w[2, 0] - w[0, 0], w[2, 1] - w[0, 1], w[2, 2] - w[0, 2]
            cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
            area[i] += 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)
    return area, lo, hi


@numba.njit(cache=True)
def first_hits(proto_tris, proto_start, inst_proto, inst_m, u, v, d, su, sv, u0, v0, hu,
               hv):  # pragma: no cover - compiled
    """Instance of the nearest triangle containing each ray sample, or -1 ((nu, nv) int64;
    the grid as in :func:`._zbuffer.first_hits`, ``d`` the travel direction)."""
    nu, nv = su.shape
    hit = np.full((nu, nv), -1, dtype=np.int64)
    depth = np.full((nu, nv), np.inf)
    k = inst_proto.shape[0]
    pu = np.empty(3)
    pv = np.empty(3)
    pd = np.empty(3)
    mu = np.empty(4)
    mv = np.empty(4)
    md = np.empty(4)
    for i in range(k):
        # the instance's transform composed with the projection: one 3x4 per axis
        for c in range(4):
            mu[c] = u[0] * inst_m[i, 0, c] + u[1] * inst_m[i, 1, c] + u[2] * inst_m[i, 2, c]
            mv[c] = v[0] * inst_m[i, 0, c] + v[1] * inst_m[i, 1, c] + v[2] * inst_m[i, 2, c]
            md[c] = d[0] * inst_m[i, 0, c] + d[1] * inst_m[i, 1, c] + d[2] * inst_m[i, 2, c]
        p = inst_proto[i]
        for t in range(proto_start[p], proto_start[p + 1]):
            for c in range(3):
                x, y, z = proto_tris[t, c, 0], proto_tris[t, c, 1], proto_tris[t, c, 2]
                pu[c] = mu[0] * x + mu[1] * y + mu[2] * z + mu[3]
                pv[c] = mv[0] * x + mv[1] * y + mv[2] * z + mv[3]
                pd[c] = md[0] * x + md[1] * y + md[2] * z + md[3]
            ax, ay, bx, by, cx, cy = pu[0], pv[0], pu[1], pv[1], pu[2], pv[2]
            det = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
            if det == 0.0:
                continue
            i0 = max(int(np.floor((min(ax, bx, cx) - u0) / hu)), 0)
            i1 = min(int(np.floor((max(ax, bx, cx) - u0) / hu)), nu - 1)
            j0 = max(int(np.floor((min(ay, by, cy) - v0) / hv)), 0)
            j1 = min(int(np.floor((max(ay, by, cy) - v0) / hv)), nv - 1)
            for a in range(i0, i1 + 1):
                for b in range(j0, j1 + 1):
                    px, py = su[a, b], sv[a, b]
                    w1 = ((px - ax) * (cy - ay) - (cx - ax) * (py - ay)) / det
                    w2 = ((bx - ax) * (py - ay) - (px - ax) * (by - ay)) / det
                    w0 = 1.0 - w1 - w2
                    if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                        continue
                    zz = w0 * pd[0] + w1 * pd[1] + w2 * pd[2]
                    if zz < depth[a, b]:
                        depth[a, b] = zz
                        hit[a, b] = i
    return hit


def _build(protos: list, proto_index, matrix, labels: dict, stem_tris) -> InstancedScene:
    tris = [np.asarray(p, dtype=np.float64).reshape(-1, 3, 3) for p in protos]
    inst_proto = np.asarray(proto_index, dtype=np.int64)
    m = np.ascontiguousarray(np.asarray(matrix, dtype=np.float64)[:, :3, :4])
    n = len(inst_proto)
    leaf = np.arange(n, dtype=np.int64)
    if stem_tris is not None and len(stem_tris):
        tris.append(np.asarray(stem_tris, dtype=np.float64))
        inst_proto = np.append(inst_proto, len(tris) - 1)
        m = np.concatenate([m, np.eye(4)[None, :3]])
        leaf = np.append(leaf, -1)
    start = np.concatenate([[0], np.cumsum([len(t) for t in tris])]).astype(np.int64)
    proto_tris = np.ascontiguousarray(np.concatenate(tris))
    area, lo, hi = _areas_bounds(proto_tris, start, inst_proto, m)
    return InstancedScene(proto_tris, start, inst_proto, m, leaf, n, labels, area[:n], lo, hi)


def from_canopy(canopy, *, stems: bool = True) -> InstancedScene:
    """The :class:`InstancedScene` of a :class:`~leafsurf.canopy.scene.Canopy`."""
    from .scene import stem_mesh
    stem_tris = None
    if stems and len(canopy.stems):
        smesh, _ = stem_mesh(canopy.stems)
        stem_tris = np.asarray(smesh.triangles)
    labels = {"plant_id": canopy.plant_id, "leaf_id": canopy.leaf_id, "rank": canopy.rank,
              "species": canopy.species}
    return _build([np.asarray(p.triangles) for p in canopy.prototypes], canopy.proto_index,
                  canopy.matrix, labels, stem_tris)


def read_usd_instanced(path, *, stems: bool = True) -> InstancedScene:
    """An :class:`InstancedScene` straight from a canopy stage's PointInstancer(s): the
    prototypes' meshes and ``ComputeInstanceTransformsAtTime``, stems from the ``stems``
    Mesh; flattened leaf meshes are not read (use the other engines)."""
    from pxr import UsdGeom
    from ..export.usd import mesh_triangles, open_stage, read_time, row_matrix, to_z_up
    from .usd import instance_labels, instancer_parts

    stage = open_stage(path)
    path = os.fspath(path)
    t = read_time(stage)
    up = to_z_up(stage)
    cache = UsdGeom.XformCache(t)
    protos, proto_index, mats, labels, stem_parts = [], [], [], [], []
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.PointInstancer):
            pi = UsdGeom.PointInstancer(prim)
            local, idx, xf, visible = instancer_parts(pi, cache, t, up, path)
            proto_index.append(idx + len(protos))
            protos += local
            mats.append(np.transpose(xf, (0, 2, 1)))                # column-vector convention
            labels.append(instance_labels(pi, t, visible))
        elif stems and prim.IsA(UsdGeom.Mesh) and prim.GetName() == "stems":
            pts, tri, _ = mesh_triangles(UsdGeom.Mesh(prim), t, path)
            r = row_matrix(cache.GetLocalToWorldTransform(prim)) @ up
            stem_parts.append((pts @ r[:3, :3] + r[3, :3])[tri])
    if not protos:
        raise ValueError(f"{path}: no UsdGeom.PointInstancer (the 'instanced' engine reads "
                         "instanced canopies only)")
    lab = {k: np.concatenate([d[k] for d in labels]) for k in labels[0]}
    return _build(protos, np.concatenate(proto_index), np.concatenate(mats), lab,
                  np.concatenate(stem_parts) if stem_parts else None)
