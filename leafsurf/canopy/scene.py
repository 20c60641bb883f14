"""A placed canopy: distinct leaf shapes once, and one transform per leaf (instancing).

A :class:`Canopy` does not care how its leaves were made (scan templates, synthetic leaves,
any mesh): it holds each distinct leaf shape once, in its own local frame, and per leaf
*instance* the index of its shape, a 4x4 local-to-world matrix and labels (plant, leaf, rank,
species). Writers (USD PointInstancer, CARIBU ``.can``, glTF/PLY) and the light model read this
one type.

Frames: world coordinates, z up, in the canopy's ``units``. Matrices act on column vectors,
``p_world = M[:3, :3] @ p_local + M[:3, 3]``, and are rigid motions times a positive or
negative per-axis scale in the *local* frame: ``M = T R S`` (``S`` diagonal). That is exactly
what a ``UsdGeom.PointInstancer`` can store (positions, orientations, scales).

:func:`layout` places plants on rows; :func:`from_interpretations` composes, for every leaf,
plant transform o turtle frame o scale.

Examples
--------
>>> import trimesh
>>> square = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
>>> pos, rot = layout(4, rows=2, spacing=2.0, rotate=False)
>>> pos[:, :2].tolist()
[[-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]]
>>> canopy = from_interpretations([[np.eye(4)]] * 4, [square], positions=pos, rotations=rot)
>>> tris, labels = canopy.world_triangles()
>>> tris.shape, labels.plant_id.tolist()
((8, 3, 3), [0, 0, 1, 1, 2, 2, 3, 3])
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np
import trimesh

from .._validate import check_array, check_count, check_positive

__all__ = [
    "Canopy",
    "Stems",
    "TriangleLabels",
    "layout",
    "from_interpretations",
    "plant_transform",
    "frame_matrix",
    "decompose",
    "stem_mesh",
    "write_canopy",
    "canopy_writers",
]

#: relative tolerance for a matrix's rotation part to count as orthonormal (after dividing out
#: the per-axis scale): larger deviations mean shear, which no instancer can store.
ORTHO_RTOL = 1e-6


# --- labels and stems --------------------------------------------------------------------------

class TriangleLabels(NamedTuple):
    """Per-triangle labels of world triangles (all (m,) arrays).

    Attributes
    ----------
    instance : (m,) int
        Index of the leaf instance the triangle belongs to (``-1`` for stems where they are
        included).
    plant_id, leaf_id, rank : (m,) int
    species : (m,) str
    """

    instance: np.ndarray
    plant_id: np.ndarray
    leaf_id: np.ndarray
    rank: np.ndarray
    species: np.ndarray


@dataclass(frozen=True, eq=False)
class Stems:
    """Stem segments as frusta (open cylinders), world coordinates.

    Attributes
    ----------
    start, end : (k, 3) float
        Axis end points, canopy units.
    radius : (k,) float
        Radius at ``start``.
    top_radius : (k,) float
        Radius at ``end``.
    plant_id : (k,) int
        Plant of each segment (``-1`` if unknown).
    """

    start: np.ndarray
    end: np.ndarray
    radius: np.ndarray
    top_radius: np.ndarray
    plant_id: np.ndarray

    def __post_init__(self):
        start = check_array(self.start, "stems.start", (None, 3))
        k = len(start)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "end", check_array(self.end, "stems.end", (k, 3)))
        radius = check_array(self.radius, "stems.radius", (k,))
        object.__setattr__(self, "radius", radius)
        object.__setattr__(self, "top_radius",
                           check_array(self.top_radius, "stems.top_radius", (k,)))
        object.__setattr__(self, "plant_id",
                           check_array(self.plant_id, "stems.plant_id", (k,), dtype=np.int64))
        if np.any(self.radius < 0) or np.any(self.top_radius < 0):
            raise ValueError("stems: radii must be >= 0")

    def __len__(self) -> int:
        return len(self.start)

    def __repr__(self) -> str:
        return f"<Stems {len(self)} segments of {len(np.unique(self.plant_id))} plant(s)>"

    @classmethod
    def empty(cls) -> "Stems":
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0),
                   np.zeros(0, np.int64))

    @classmethod
    def from_segments(cls, segments: Sequence[Any], plant_id: int | Sequence[int] = -1
                      ) -> "Stems":
        """Stems from ``(start, end, radius[, top_radius])`` tuples or objects with ``start``,
        ``end``, ``radius`` (and optionally ``top_radius``) attributes, e.g.
        :class:`leafsurf.lsystem.StemSegment`."""
        rows = [_segment_tuple(s) for s in segments]
        if not rows:
            return cls.empty()
        start, end, r, tr = (np.array([row[i] for row in rows], dtype=float) for i in range(4))
        pid = np.broadcast_to(np.asarray(plant_id, dtype=np.int64), (len(rows),))
        return cls(start, end, r, tr, pid.copy())

    def transformed(self, matrix: np.ndarray) -> "Stems":
        """The stems moved by a rigid 4x4 ``matrix`` (radii unchanged)."""
        m = np.asarray(matrix, dtype=float)
        return Stems(self.start @ m[:3, :3].T + m[:3, 3], self.end @ m[:3, :3].T + m[:3, 3],
                     self.radius, self.top_radius, self.plant_id)

    @staticmethod
    def concatenate(parts: Sequence["Stems"]) -> "Stems":
        parts = [p for p in parts if len(p)]
        if not parts:
            return Stems.empty()
        return Stems(*(np.concatenate([getattr(p, f) for p in parts])
                       for f in ("start", "end", "radius", "top_radius", "plant_id")))


def _segment_tuple(s) -> tuple:
    if hasattr(s, "start"):
        r = float(s.radius)
        return (np.asarray(s.start, float), np.asarray(s.end, float), r,
                float(getattr(s, "top_radius", r)))
    s = tuple(s)
    if len(s) not in (3, 4):
        raise ValueError(f"stems: expected (start, end, radius[, top_radius]), got {len(s)} "
                         "values")
    r = float(s[2])
    return (np.asarray(s[0], float), np.asarray(s[1], float), r,
            float(s[3]) if len(s) == 4 else r)


def stem_mesh(stems: Stems, *, sections: int = 8) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Open frusta around the stem axes, as one mesh.

    Parameters
    ----------
    stems : Stems
    sections : int
        Vertices around each ring (>= 3).

    Returns
    -------
    mesh : trimesh.Trimesh
        ``2 * sections`` vertices and faces per segment with a non-zero length, outward
        normals, canopy units.
    segment : (f,) int
        Index of the segment of each face.
    """
    if sections < 3:
        raise ValueError(f"sections: expected >= 3, got {sections}")
    axis = stems.end - stems.start
    length = np.linalg.norm(axis, axis=1)
    keep = np.flatnonzero(length > 0)
    if len(keep) == 0:
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64),
                               process=False), np.zeros(0, np.int64)
    w = axis[keep] / length[keep, None]
    # a unit vector not parallel to w, then an orthonormal pair (u, v) around the axis
    helper = np.where(np.abs(w[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    u = np.cross(w, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(w, u)
    ang = 2 * np.pi * np.arange(sections) / sections
    ring = (np.cos(ang)[None, :, None] * u[:, None, :]
            + np.sin(ang)[None, :, None] * v[:, None, :])              # (k, s, 3)
    bottom = stems.start[keep, None, :] + stems.radius[keep, None, None] * ring
    top = stems.end[keep, None, :] + stems.top_radius[keep, None, None] * ring
    verts = np.concatenate([bottom, top], axis=1).reshape(-1, 3)
    i = np.arange(sections)
    j = (i + 1) % sections
    s = sections
    quad = np.concatenate([np.column_stack([i, j, j + s]), np.column_stack([i, j + s, i + s])])
    offsets = (2 * s * np.arange(len(keep)))[:, None, None]
    faces = (quad[None] + offsets).reshape(-1, 3)
    seg = np.repeat(keep, len(quad))
    return trimesh.Trimesh(verts, faces, process=False), seg


# --- matrices ----------------------------------------------------------------------------------

def frame_matrix(placement) -> np.ndarray:
    """The (4, 4) local-to-world matrix of a placement.

    Accepts a (4, 4) array, an object with a ``matrix`` attribute (e.g.
    :class:`leafsurf.lsystem.LeafPlacement`), or one with ``position``, ``heading``, ``left``
    and ``up`` (mapped as L-Py draws surfaces: local x -> Up, y -> -Left, z -> Heading).
    """
    if isinstance(placement, np.ndarray) or isinstance(placement, (list, tuple)):
        return check_array(placement, "placement", (4, 4))
    if hasattr(placement, "matrix"):
        return check_array(placement.matrix, "placement.matrix", (4, 4))
    if all(hasattr(placement, a) for a in ("position", "heading", "left", "up")):
        m = np.eye(4)
        m[:3, :3] = np.column_stack([np.asarray(placement.up, float),
                                     -np.asarray(placement.left, float),
                                     np.asarray(placement.heading, float)])
        m[:3, 3] = np.asarray(placement.position, float)
        return m
    raise TypeError(f"placement: expected a (4, 4) matrix, an object with .matrix or with "
                    f"position/heading/left/up, got {type(placement).__name__}")


def plant_transform(position, rotation: float = 0.0) -> np.ndarray:
    """(4, 4) plant-to-world matrix: rotation by ``rotation`` radians about the vertical (z,
    counter-clockwise seen from above), then translation to ``position`` (3,)."""
    p = check_array(position, "position", (3,))
    c, s = np.cos(rotation), np.sin(rotation)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:3, 3] = p
    return m


def decompose(matrices: np.ndarray, *, rtol: float = ORTHO_RTOL
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split local-to-world matrices ``M = T R S`` into translation, rotation and scale.

    Parameters
    ----------
    matrices : (n, 4, 4) float
        Column-vector convention; bottom row (0, 0, 0, 1).
    rtol : float
        Allowed deviation of ``R`` from orthonormality (shear is refused).

    Returns
    -------
    translation : (n, 3) float
    quaternion : (n, 4) float
        Unit quaternions ``(w, x, y, z)`` of ``R``, with ``w >= 0``.
    scale : (n, 3) float
        Per-axis scale in the local frame; a reflection (det < 0) is carried by a negative
        x scale.

    Raises
    ------
    ValueError
        A matrix with shear, a zero scale or a projective bottom row, naming its index.
    """
    m = check_array(matrices, "matrices", (None, 4, 4))
    bad = np.flatnonzero(np.any(np.abs(m[:, 3] - [0, 0, 0, 1]) > 1e-12, axis=1))
    if len(bad):
        raise ValueError(f"matrices[{bad[0]}]: bottom row must be (0, 0, 0, 1)")
    a = m[:, :3, :3]
    scale = np.linalg.norm(a, axis=1)                                  # column norms
    if np.any(scale <= 0):
        raise ValueError(f"matrices[{np.flatnonzero(np.any(scale <= 0, axis=1))[0]}]: "
                         "zero scale")
    r = a / scale[:, None, :]
    flip = np.linalg.det(r) < 0
    r[flip, :, 0] *= -1
    scale[flip, 0] *= -1
    err = np.abs(np.einsum("nki,nkj->nij", r, r) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero(err > rtol)
    if len(bad):
        raise ValueError(f"matrices[{bad[0]}]: not a rotation times a per-axis scale "
                         f"(shear {err[bad[0]]:.2g}); an instancer cannot store it")
    return m[:, :3, 3].copy(), _quaternions(r), scale


def _quaternions(r: np.ndarray) -> np.ndarray:
    """(n, 4) unit quaternions (w, x, y, z), w >= 0, of rotation matrices (n, 3, 3).

    Shepperd's method: use the largest of w, x, y, z as the pivot for stability.
    """
    n = len(r)
    tr = np.trace(r, axis1=1, axis2=2)
    diag = np.stack([tr, r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]], axis=1)
    k = np.argmax(diag, axis=1)
    q = np.empty((n, 4))
    for case in range(4):
        i = np.flatnonzero(k == case)
        if not len(i):
            continue
        R = r[i]
        if case == 0:
            s = 2 * np.sqrt(1 + tr[i])
            q[i] = np.column_stack([s / 4, (R[:, 2, 1] - R[:, 1, 2]) / s,
                                    (R[:, 0, 2] - R[:, 2, 0]) / s, (R[:, 1, 0] - R[:, 0, 1]) / s])
        elif case == 1:
            s = 2 * np.sqrt(1 + R[:, 0, 0] - R[:, 1, 1] - R[:, 2, 2])
            q[i] = np.column_stack([(R[:, 2, 1] - R[:, 1, 2]) / s, s / 4,
                                    (R[:, 0, 1] + R[:, 1, 0]) / s, (R[:, 0, 2] + R[:, 2, 0]) / s])
        elif case == 2:
            s = 2 * np.sqrt(1 + R[:, 1, 1] - R[:, 0, 0] - R[:, 2, 2])
            q[i] = np.column_stack([(R[:, 0, 2] - R[:, 2, 0]) / s, (R[:, 0, 1] + R[:, 1, 0]) / s,
                                    s / 4, (R[:, 1, 2] + R[:, 2, 1]) / s])
        else:
            s = 2 * np.sqrt(1 + R[:, 2, 2] - R[:, 0, 0] - R[:, 1, 1])
            q[i] = np.column_stack([(R[:, 1, 0] - R[:, 0, 1]) / s, (R[:, 0, 2] + R[:, 2, 0]) / s,
                                    (R[:, 1, 2] + R[:, 2, 1]) / s, s / 4])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    return q


# --- the canopy --------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Canopy:
    """Leaf shapes once, leaf instances as transforms and labels, stems, units.

    Parameters
    ----------
    prototypes : list of trimesh.Trimesh
        Each distinct leaf shape once, in its own local frame (for L-Py templates: base at the
        origin, midrib along +z, upper side +x).
    prototype_names : list of str
        One per prototype (writers sanitize them).
    proto_index : (n,) int
        Prototype of each leaf instance.
    matrix : (n, 4, 4) float
        Local-to-world transform of each instance, ``T R S`` (see the module docstring).
    plant_id, leaf_id, rank : (n,) int
        Plant of the leaf, leaf number within its plant (0-based), and rank (phytomer or
        insertion order; defaults to ``leaf_id``).
    species : (n,) str
        Species (or genotype) name of each leaf.
    stems : Stems
        Stem segments, world coordinates.
    units : str or None
        Length unit of the world coordinates ('m', 'cm', 'mm', ...).
    """

    prototypes: list
    prototype_names: list
    proto_index: np.ndarray
    matrix: np.ndarray
    plant_id: np.ndarray
    leaf_id: np.ndarray
    rank: np.ndarray
    species: np.ndarray
    stems: Stems = field(default_factory=Stems.empty)
    units: str | None = None

    def __post_init__(self):
        protos = list(self.prototypes)
        if not protos:
            raise ValueError("prototypes: expected at least one mesh")
        for i, p in enumerate(protos):
            if not isinstance(p, trimesh.Trimesh) or len(p.faces) == 0:
                raise ValueError(f"prototypes[{i}]: expected a non-empty trimesh.Trimesh")
        names = [str(s) for s in self.prototype_names]
        if len(names) != len(protos):
            raise ValueError(f"prototype_names: expected {len(protos)} names, got {len(names)}")
        idx = check_array(self.proto_index, "proto_index", (None,), dtype=np.int64)
        n = len(idx)
        if n and (idx.min() < 0 or idx.max() >= len(protos)):
            raise ValueError(f"proto_index: values must be in [0, {len(protos) - 1}]")
        setattr_ = object.__setattr__
        setattr_(self, "prototypes", protos)
        setattr_(self, "prototype_names", names)
        setattr_(self, "proto_index", idx)
        setattr_(self, "matrix", check_array(self.matrix, "matrix", (n, 4, 4)))
        for name in ("plant_id", "leaf_id", "rank"):
            setattr_(self, name, check_array(getattr(self, name), name, (n,), dtype=np.int64))
        species = np.asarray(self.species, dtype=str)
        if species.shape != (n,):
            raise ValueError(f"species: expected shape ({n},), got {species.shape}")
        setattr_(self, "species", species)
        stems = self.stems
        if not isinstance(stems, Stems):
            stems = Stems.from_segments(stems)
        setattr_(self, "stems", stems)
        from ..units import length_unit

        setattr_(self, "units", length_unit(self.units, "units"))

    def __repr__(self) -> str:
        units = f" {self.units}" if self.units else ""
        return (f"<Canopy {len(self.proto_index)} leaves of {len(self.prototypes)} shapes, "
                f"{len(np.unique(self.plant_id))} plant(s), {len(self.stems)} stem "
                f"segments{units and ','}{units}>")

    def __len__(self) -> int:
        """Number of leaf instances."""
        return len(self.proto_index)

    @property
    def n_triangles(self) -> int:
        """Leaf triangles in world space (all instances)."""
        counts = np.array([len(p.faces) for p in self.prototypes])
        return int(counts[self.proto_index].sum())

    def labels(self, instance: np.ndarray) -> TriangleLabels:
        """Labels of the given instance indices (``-1`` gives -1 / '' labels)."""
        instance = np.asarray(instance, dtype=np.int64)
        ok = instance >= 0
        safe = np.where(ok, instance, 0)

        def pick(a, fill):
            out = a[safe] if len(a) else np.full(len(instance), fill, dtype=a.dtype)
            return np.where(ok, out, fill)

        return TriangleLabels(instance, pick(self.plant_id, -1), pick(self.leaf_id, -1),
                              pick(self.rank, -1), pick(self.species, ""))

    def world_triangles(self) -> tuple[np.ndarray, TriangleLabels]:
        """Every leaf triangle in world coordinates, in instance order.

        Returns
        -------
        triangles : (m, 3, 3) float
            Corner coordinates, canopy units; instance 0's triangles first (in its
            prototype's face order), then instance 1's, ...
        labels : TriangleLabels
            Per triangle: instance, plant_id, leaf_id, rank, species.
        """
        counts = np.array([len(p.faces) for p in self.prototypes], dtype=np.int64)
        per = counts[self.proto_index]
        offsets = np.concatenate([[0], np.cumsum(per)[:-1]]).astype(np.int64)
        out = np.empty((int(per.sum()), 3, 3))
        for p, mesh in enumerate(self.prototypes):
            inst = np.flatnonzero(self.proto_index == p)
            if not len(inst):
                continue
            local = np.asarray(mesh.triangles, dtype=float)               # (f, 3, 3)
            m = self.matrix[inst]
            world = np.einsum("kij,fcj->kfci", m[:, :3, :3], local) + m[:, None, None, :3, 3]
            rows = offsets[inst, None] + np.arange(len(local))[None, :]
            out[rows.ravel()] = world.reshape(-1, 3, 3)
        instance = np.repeat(np.arange(len(self), dtype=np.int64), per)
        return out, self.labels(instance)

    def flatten(self) -> tuple[trimesh.Trimesh, np.ndarray]:
        """All leaves as one mesh (vertices shared within each leaf, not between leaves).

        Returns
        -------
        mesh : trimesh.Trimesh
            World coordinates, canopy units, faces in :meth:`world_triangles` order.
        face_instance : (f,) int
            Leaf instance of each face (index into the instance arrays).
        """
        n_verts = np.array([len(p.vertices) for p in self.prototypes], dtype=np.int64)
        vstart = np.concatenate([[0], np.cumsum(n_verts[self.proto_index])[:-1]])
        counts = np.array([len(p.faces) for p in self.prototypes], dtype=np.int64)
        fstart = np.concatenate([[0], np.cumsum(counts[self.proto_index])[:-1]])
        all_v = np.empty((int(n_verts[self.proto_index].sum()), 3))
        all_f = np.empty((int(counts[self.proto_index].sum()), 3), dtype=np.int64)
        for p, mesh in enumerate(self.prototypes):
            inst = np.flatnonzero(self.proto_index == p)
            if not len(inst):
                continue
            v = np.asarray(mesh.vertices, dtype=float)
            f = np.asarray(mesh.faces, dtype=np.int64)
            m = self.matrix[inst]
            world = np.einsum("kij,vj->kvi", m[:, :3, :3], v) + m[:, None, :3, 3]
            vrows = vstart[inst, None] + np.arange(len(v))[None, :]
            all_v[vrows.ravel()] = world.reshape(-1, 3)
            frows = fstart[inst, None] + np.arange(len(f))[None, :]
            all_f[frows.ravel()] = (f[None] + vstart[inst, None, None]).reshape(-1, 3)
        instance = np.repeat(np.arange(len(self), dtype=np.int64), counts[self.proto_index])
        return trimesh.Trimesh(all_v, all_f, process=False), instance

    def leaf_areas(self) -> np.ndarray:
        """(n,) one-sided area of each leaf instance in world space, canopy units²."""
        tris, labels = self.world_triangles()
        area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]),
                                    axis=1)
        return np.bincount(labels.instance, weights=area, minlength=len(self))

    def to_items(self, *, stems: bool = True, sections: int = 8) -> list:
        """One :class:`leafsurf.export.SceneItem` per leaf (world coordinates), named
        ``p<plant>_l<leaf>``, plus one ``stems`` item, for the mesh writers."""
        from ..export import SceneItem
        mesh, inst = self.flatten()
        items = []
        order = np.argsort(inst, kind="stable")
        bounds = np.searchsorted(inst[order], np.arange(len(self) + 1))
        for i in range(len(self)):
            faces = order[bounds[i]:bounds[i + 1]]
            sub = mesh.submesh([faces], append=True, repair=False)
            items.append(SceneItem(f"p{self.plant_id[i]}_l{self.leaf_id[i]}", sub, id=i))
        if stems and len(self.stems):
            smesh, _ = stem_mesh(self.stems, sections=sections)
            if len(smesh.faces):
                items.append(SceneItem("stems", smesh, (0.45, 0.35, 0.2)))
        return items


# --- layout and assembly -----------------------------------------------------------------------

def layout(n_plants: int, *, rows: int | None = None, spacing: float = 1.0,
           row_spacing: float | None = None, positions=None, rotate: bool = True,
           seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Plant positions on rows (or given) and random rotations about the vertical.

    Parameters
    ----------
    n_plants : int
    rows : int, optional
        Number of rows, at most ``n_plants``; the plants share them as evenly as possible
        (the first ``n_plants % rows`` rows one plant more), each row from the same first
        station of a grid of ``ceil(n_plants / rows)`` stations. Default: about square,
        ``ceil(sqrt(n_plants))`` rows.
    spacing : float
        Distance between plants along a row (x), canopy units.
    row_spacing : float, optional
        Distance between rows (y), canopy units; default ``spacing``.
    positions : (n_plants, 2) or (n_plants, 3) float, optional
        Plant positions instead of rows (z = 0 if 2 columns).
    rotate : bool
        Rotate each plant by a random angle, uniform in [0, 2 pi), about the vertical.
    seed : int
        Seed of :func:`numpy.random.default_rng` for the rotations.

    Returns
    -------
    positions : (n_plants, 3) float
        World coordinates, z up; row layouts are centred on the origin.
    rotations : (n_plants,) float
        Radians, counter-clockwise seen from above (zeros if ``rotate`` is False).
    """
    n = check_count(n_plants, "n_plants")
    if positions is not None:
        pos = np.asarray(positions, dtype=float)
        if pos.ndim == 2 and pos.shape[1] == 2:
            pos = np.column_stack([pos, np.zeros(len(pos))])
        pos = check_array(pos, "positions", (n, 3))
    else:
        spacing = check_positive(spacing, "spacing")
        if row_spacing is not None:
            row_spacing = check_positive(row_spacing, "row_spacing")
        dy = spacing if row_spacing is None else float(row_spacing)
        n_rows = int(np.ceil(np.sqrt(n))) if rows is None else check_count(rows, "rows")
        if not 1 <= n_rows <= n:
            raise ValueError(f"rows: expected 1 to {n} (the number of plants), got {rows}")
        per_row = int(np.ceil(n / n_rows))
        counts = np.full(n_rows, n // n_rows) + (np.arange(n_rows) < n % n_rows)
        row = np.repeat(np.arange(n_rows), counts)
        col = np.arange(n) - np.repeat(np.cumsum(counts) - counts, counts)
        x = (col - (per_row - 1) / 2) * spacing
        y = (row - (n_rows - 1) / 2) * dy
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            raise ValueError(f"spacing {spacing:g} x {per_row} plants or row_spacing {dy:g} "
                             f"x {n_rows} rows: the stand is too large for floating point")
        pos = np.column_stack([x, y, np.zeros(n)])
    rng = np.random.default_rng(seed)
    rot = rng.uniform(0.0, 2 * np.pi, n) if rotate else np.zeros(n)
    return pos, rot


def _per_placement(value, placement):
    return value(placement) if callable(value) else value


def from_interpretations(plants: Sequence[Sequence[Any]], prototypes: Sequence[trimesh.Trimesh],
                         *, positions, rotations=None,
                         prototype: int | Callable[[Any], int] = 0,
                         scale: float | Sequence[float] | Callable[[Any], Any] = 1.0,
                         rank: Callable[[Any], int] | None = None,
                         species: str | Sequence[str] = "",
                         stems: Sequence[Sequence[Any]] | None = None,
                         prototype_names: Sequence[str] | None = None,
                         units: str | None = None) -> Canopy:
    """Build a canopy from per-plant leaf placements and plant positions.

    Each leaf's matrix is ``plant_transform(position, rotation) @ frame @ diag(scale)``: the
    prototype is scaled in its own frame, placed at the turtle frame (plant coordinates), then
    the plant is rotated about the vertical and moved to its position.

    Parameters
    ----------
    plants : sequence of sequences
        Per plant, its leaf placements: (4, 4) matrices, objects with ``.matrix`` or with
        ``position/heading/left/up`` (see :func:`frame_matrix`), e.g. the ``leaves`` of a
        :class:`leafsurf.lsystem.Interpretation`.
    prototypes : sequence of trimesh.Trimesh
        Leaf shapes, local frames.
    positions : (n_plants, 3) float
        Plant positions, world coordinates (see :func:`layout`).
    rotations : (n_plants,) float, optional
        Radians about the vertical; default zeros.
    prototype : int or callable
        Prototype index of every leaf, or a function ``placement -> int``.
    scale : float, (3,) float or callable
        Uniform or per-axis (local x, y, z) scale of every leaf, or ``placement -> scale``.
    rank : callable, optional
        ``placement -> int``; default the leaf's position in its plant's list.
    species : str or sequence of str
        One species for all plants or one per plant.
    stems : sequence of sequences, optional
        Per plant, its stem segments in plant coordinates (``(start, end, radius)`` tuples or
        :class:`leafsurf.lsystem.StemSegment`).
    prototype_names : sequence of str, optional
        Default ``leaf_0``, ``leaf_1``, ...
    units : str, optional
        Length unit of the world coordinates.

    Returns
    -------
    Canopy
        Instances in plant order, then leaf order.
    """
    n_plants = len(plants)
    pos = check_array(positions, "positions", (n_plants, 3))
    rot = np.zeros(n_plants) if rotations is None else check_array(rotations, "rotations",
                                                                    (n_plants,))
    if isinstance(species, str):
        species_per_plant = [species] * n_plants
    else:
        species_per_plant = [str(s) for s in species]
        if len(species_per_plant) != n_plants:
            raise ValueError(f"species: expected {n_plants} names, got {len(species_per_plant)}")
    if stems is not None and len(stems) != n_plants:
        raise ValueError(f"stems: expected {n_plants} lists, got {len(stems)}")
    mats, protos, pids, lids, ranks, specs, stem_parts = [], [], [], [], [], [], []
    for i, leaves in enumerate(plants):
        plant_m = plant_transform(pos[i], float(rot[i]))
        for j, placement in enumerate(leaves):
            s = np.broadcast_to(np.asarray(_per_placement(scale, placement),
                                           dtype=float), (3,))
            mats.append(plant_m @ frame_matrix(placement) @ np.diag([*s, 1.0]))
            protos.append(int(_per_placement(prototype, placement)))
            pids.append(i)
            lids.append(j)
            ranks.append(j if rank is None else int(rank(placement)))
            specs.append(species_per_plant[i])
        if stems is not None:
            stem_parts.append(Stems.from_segments(stems[i], i).transformed(plant_m))
    names = ([f"leaf_{k}" for k in range(len(prototypes))] if prototype_names is None
             else list(prototype_names))
    return Canopy(list(prototypes), names, np.array(protos, dtype=np.int64),
                  np.array(mats).reshape(-1, 4, 4), np.array(pids, dtype=np.int64),
                  np.array(lids, dtype=np.int64), np.array(ranks, dtype=np.int64),
                  np.array(specs, dtype=str), Stems.concatenate(stem_parts), units)


# --- writing -----------------------------------------------------------------------------------

#: suffix -> (module, function, description): the canopy writers.
_CANOPY_WRITERS: dict[str, tuple[str, str, str]] = {
    ".usda": ("leafsurf.canopy.usd", "write_usd_canopy",
              "USD text, leaves as a PointInstancer"),
    ".usdc": ("leafsurf.canopy.usd", "write_usd_canopy",
              "USD crate, leaves as a PointInstancer"),
    ".usd": ("leafsurf.canopy.usd", "write_usd_canopy",
             "USD crate, leaves as a PointInstancer"),
    ".can": ("leafsurf.canopy.caribu", "write_can", "CARIBU/Canestra labelled triangles"),
    ".glb": ("leafsurf.export.mesh", "write_mesh", "glTF binary, one node per leaf + stems"),
    ".ply": ("leafsurf.export.mesh", "write_mesh", "PLY, all leaves and stems in one mesh"),
    ".obj": ("leafsurf.export.mesh", "write_mesh", "OBJ, all leaves and stems in one mesh"),
    ".stl": ("leafsurf.export.mesh", "write_mesh", "STL, all leaves and stems in one mesh"),
}


def canopy_writers() -> dict[str, str]:
    """Suffixes :func:`write_canopy` supports and a description of each."""
    return {s: w[2] for s, w in sorted(_CANOPY_WRITERS.items())}


def write_canopy(path: str | os.PathLike, canopy: Canopy, **kwargs) -> Path:
    """Write a canopy with the writer for the suffix of ``path`` (see :func:`canopy_writers`).

    Mesh formats (glb, ply, obj, stl) get world-space leaves (:meth:`Canopy.to_items`); their
    labels are lost except glb node names ``p<plant>_l<leaf>``. glb is written in metres
    (glTF's unit) from the canopy's ``units``; ply, obj and stl in the canopy's units or in
    ``output_units`` (see :func:`leafsurf.export.mesh.write_mesh`). ``flatten=True`` (one
    world-space leaf mesh instead of a PointInstancer) is for USD only: another suffix with
    it raises :class:`~leafsurf.export.UnsupportedFormatError`.
    """
    import importlib
    from ..export import UnsupportedFormatError
    suffix = Path(path).suffix.lower()
    if suffix not in _CANOPY_WRITERS:
        raise UnsupportedFormatError(
            f"cannot write a canopy as {suffix or 'a file without a suffix'!r}: supported "
            "suffixes are " + ", ".join(sorted(_CANOPY_WRITERS)))
    module, function, _ = _CANOPY_WRITERS[suffix]
    if kwargs.get("flatten") and not module.endswith(".usd"):
        raise UnsupportedFormatError(f"flatten: USD output only (.usda/.usdc/.usd), not "
                                     f"{suffix!r}")
    writer = getattr(importlib.import_module(module), function)
    if module.endswith(".mesh"):
        stems = kwargs.pop("stems", True)
        kwargs.setdefault("units", canopy.units)        # glb in metres, the others as asked
        return writer(path, canopy.to_items(stems=stems), **kwargs)
    return writer(path, canopy, **kwargs)
