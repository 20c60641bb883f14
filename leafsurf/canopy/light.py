"""Light interception by a canopy: parallel-ray casting from the sun or a discretized sky.

For each light direction, parallel rays are cast on a regular (or jittered) grid of the plane
perpendicular to the direction, covering the canopy's bounding box projected along it; the
first triangle a ray hits intercepts the ray's flux. Each ray stands for the flux through its
grid cell, so a leaf's intercepted flux is (cells hit) x (cell area) x (irradiance normal to
the beam).

Conventions (world frame, z up):

* **elevation** from the horizontal, degrees (90 = zenith);
* **azimuth** clockwise from north seen from above, degrees, north = +y and east = +x
  (0 = light from +y, 90 = light from +x); the unit vector *towards* the light is
  ``(sin az cos el, cos az cos el, sin el)``;
* results are **fractions of the flux incident on the ground area** (a horizontal rectangle,
  by default the canopy's xy bounding box): a leaf's ``fraction`` is its intercepted flux
  divided by the flux that reaches that ground area without a canopy, i.e. by the horizontal
  irradiance x ground area. ``area = fraction x ground_area`` is the horizontal area whose
  light the leaf intercepts (units²): for one direction, the leaf's shadow on the ground.

The canopy is isolated (not replicated periodically), and rays cover the whole projected
bounding box: at low elevations a tall canopy can intercept light that would have reached the
ground outside its footprint, so the total can exceed 1.

Ray casting uses Embree through ``embreex`` when installed (``pip install embreex``), else a
numba z-buffer that tests every ray sample against each triangle's projection (exact for
parallel rays, same results). ``engine='bvh'`` casts rays in any direction through the
numba bounding volume hierarchy of :mod:`~leafsurf.canopy._bvh` (the world triangles as one
prototype): the scattered rays of ``scatter=True`` without Embree. ``engine='triangle'`` uses
trimesh's own pure-Python intersector (needs ``rtree``; slow, kept as an independent check).
``engine='instanced'`` never makes world triangles: the z-buffer transforms each prototype
triangle as it rasterizes it, and scattered rays go through the two-level BVH.

Examples
--------
>>> import trimesh
>>> square = trimesh.Trimesh([[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], [[0, 1, 2], [0, 2, 3]])
>>> r = intercept(square, sun=(90, 0), rays=10_000)
>>> round(float(r.area[0]), 6), round(r.total, 6)
(1.0, 1.0)
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from .._atomic import atomic_write, save_png
from .._validate import check_array, check_choice, check_count
from ..export import leaf_info

__all__ = [
    "LightResult",
    "LitScene",
    "prepare",
    "intercept",
    "sun_direction",
    "sky_directions",
    "write_light_csv",
    "plot_light",
    "read_light_scene",
    "SamplingWarning",
    "MIN_HITS_PER_LEAF",
    "SKIES",
    "ENGINES",
]

SKIES = ("uoc", "soc")
ENGINES = ("auto", "embree", "zbuffer", "bvh", "triangle", "instanced")

#: fewer primary rays than this per leaf hitting the leaves (over all directions), and the
#: per-leaf results are noise: :class:`SamplingWarning`
MIN_HITS_PER_LEAF = 10


class SamplingWarning(UserWarning):
    """Too few rays hit the leaves for their per-leaf light to mean anything
    (fewer than :data:`MIN_HITS_PER_LEAF` a leaf): the message says how many and what to
    raise."""


def sampling_warning(hits: int, n_leaves: int, rays: int) -> None:
    """Warn (:class:`SamplingWarning`) when ``hits`` primary rays on ``n_leaves`` leaves
    are fewer than :data:`MIN_HITS_PER_LEAF` a leaf."""
    import warnings

    from .._errors import option_hint
    if n_leaves and hits < MIN_HITS_PER_LEAF * n_leaves:
        warnings.warn(f"only {hits} ray(s) hit the {n_leaves} leaves, fewer than "
                      f"{MIN_HITS_PER_LEAF} a leaf: the per-leaf light (and its total) is "
                      f"sampling noise; raise {option_hint('rays', str(rays))} (about "
                      f"{MIN_HITS_PER_LEAF * n_leaves} rays should hit them)",
                      SamplingWarning, stacklevel=3)


def beyond_ground(result: "LightResult") -> bool:
    """The leaves take more than the light on the ground area (a low sun lighting an
    isolated stand's sides), beyond the sampling error of ``result``'s total:
    ``total > 1 + 3 / sqrt(rays hitting the leaves) + 1e-6``."""
    hits = int(np.sum(result.hits)) if result.hits is not None else 0
    return result.total > 1.0 + 3.0 / np.sqrt(max(hits, 1)) + 1e-6


_VIEWS = ("top", "oblique")


# --- directions --------------------------------------------------------------------------------

def sun_direction(elevation: float | np.ndarray, azimuth: float | np.ndarray) -> np.ndarray:
    """Unit vector(s) towards the light, (3,) or (k, 3), from elevation and azimuth in degrees
    (see the module docstring for the convention).

    Examples
    --------
    >>> sun_direction(90, 0).round(12).tolist(), sun_direction(0, 90).round(12).tolist()
    ([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    """
    el, az = np.radians(elevation), np.radians(azimuth)
    return np.stack([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el),
                     np.sin(el) * np.ones_like(az)], axis=-1)


def sky_directions(sky: str = "uoc", n: int = 46) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A sky discretized into ``n`` directions of equal solid angle, and their weights.

    Directions lie on a golden spiral over the upper hemisphere: ``sin(elevation)`` is
    ``(k + 1/2) / n`` (equal solid angle ``2 pi / n`` each) and the azimuth turns by the golden
    angle. Radiance: ``'uoc'`` uniform overcast, L constant; ``'soc'`` standard overcast
    (Moon & Spencer 1942), ``L ∝ (1 + 2 sin el) / 3``. Weights are each direction's share of
    the horizontal irradiance, ``∝ L sin(el)``, and sum to 1.

    Returns
    -------
    elevation, azimuth : (n,) float
        Degrees, convention of the module docstring.
    weights : (n,) float
    """
    check_choice(sky, "sky", SKIES)
    if n < 1:
        raise ValueError(f"n: expected >= 1, got {n}")
    k = np.arange(n)
    s = (k + 0.5) / n                                         # sin(elevation)
    elevation = np.degrees(np.arcsin(s))
    azimuth = np.degrees(k * np.pi * (3 - np.sqrt(5))) % 360
    radiance = np.ones(n) if sky == "uoc" else (1 + 2 * s) / 3
    w = radiance * s
    return elevation, azimuth, w / w.sum()


# --- scenes ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Scene:
    triangles: np.ndarray        # (m, 3, 3)
    leaf: np.ndarray             # (m,) leaf index, -1 for stems
    n_leaves: int
    labels: dict                 # name -> (n_leaves,) array


def _scene(obj, *, stems: bool = True) -> _Scene:
    from .scene import Canopy, TriangleLabels, stem_mesh
    if isinstance(obj, tuple) and len(obj) == 2 and isinstance(obj[1], TriangleLabels):
        # world triangles and their labels, as read back from a canopy file
        tris, lab = obj
        inst = np.asarray(lab.instance)
        keep = inst >= 0 if not stems else np.ones(len(inst), bool)
        ids, first, leaf = np.unique(inst, return_index=True, return_inverse=True)
        leaf = leaf.ravel()
        if len(ids) and ids[0] < 0:                        # stems: leaf -1
            leaf, ids, first = leaf - 1, ids[1:], first[1:]
        labels = {"plant_id": lab.plant_id[first], "leaf_id": lab.leaf_id[first],
                  "rank": lab.rank[first], "species": lab.species[first]}
        return _Scene(np.asarray(tris, float)[keep], leaf[keep], len(ids), labels)
    if isinstance(obj, Canopy):
        tris, lab = obj.world_triangles()
        leaf = lab.instance
        if stems and len(obj.stems):
            smesh, _ = stem_mesh(obj.stems)
            tris = np.concatenate([tris, np.asarray(smesh.triangles)])
            leaf = np.concatenate([leaf, np.full(len(smesh.faces), -1, dtype=np.int64)])
        labels = {"plant_id": obj.plant_id, "leaf_id": obj.leaf_id, "rank": obj.rank,
                  "species": obj.species}
        return _Scene(tris, leaf, len(obj), labels)
    meshes = [obj] if isinstance(obj, trimesh.Trimesh) else list(obj)
    if not meshes:
        raise ValueError("canopy_or_meshes: expected a Canopy or at least one mesh")
    for i, m in enumerate(meshes):
        if not isinstance(m, trimesh.Trimesh):
            raise TypeError(f"canopy_or_meshes[{i}]: expected trimesh.Trimesh, got "
                            f"{type(m).__name__}")
    tris = np.concatenate([np.asarray(m.triangles, dtype=float) for m in meshes])
    leaf = np.repeat(np.arange(len(meshes)), [len(m.faces) for m in meshes])
    n = len(meshes)
    species = [leaf_info(m, "species") or "" for m in meshes]
    labels = {"plant_id": np.zeros(n, np.int64), "leaf_id": np.arange(n), "rank": np.arange(n),
              "species": np.asarray(species, dtype=str)}
    return _Scene(tris, leaf, n, labels)


def _triangle_areas(tris: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]),
                                axis=1)


class _ZBuffer:
    """First hits of parallel rays by rasterizing the triangles onto the rays' grid.

    Duck-types the ``intersects_first(origins, directions)`` of trimesh's intersectors for
    the grids :func:`_grid` makes (all directions equal).
    """

    def __init__(self, tris: np.ndarray):
        self.tris = np.ascontiguousarray(tris, dtype=np.float64)
        self.grid = None                                      # set by _grid: (u, v, shape)

    def intersects_first(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        from ._zbuffer import first_hits
        u, v, nu, nv, u0, v0, hu, hv = self.grid
        travel = directions[0]                                # depth grows along the rays
        su, sv = origins @ u, origins @ v
        tu, tv, td = self.tris @ u, self.tris @ v, self.tris @ travel
        return first_hits(np.ascontiguousarray(tu), np.ascontiguousarray(tv),
                          np.ascontiguousarray(td), su.reshape(nu, nv), sv.reshape(nu, nv),
                          u0, v0, hu, hv).ravel()


def _intersector(tris: np.ndarray, engine: str):
    if engine in ("auto", "embree"):
        try:
            from trimesh.ray.ray_pyembree import RayMeshIntersector
            mesh = trimesh.Trimesh(tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3),
                                   process=False, validate=False)
            return RayMeshIntersector(mesh), "embree"
        except (ImportError, ValueError):
            if engine == "embree":
                from .._errors import MissingDependencyError
                raise MissingDependencyError(
                    "engine='embree' needs embreex: pip install embreex "
                    "(or pip install 'leafsurf[ray]')") from None
    if engine == "bvh":
        return _WorldBVH(tris), "bvh"
    if engine == "triangle":
        from trimesh.ray.ray_triangle import RayMeshIntersector
        mesh = trimesh.Trimesh(tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3),
                               process=False, validate=False)
        return _Batched(RayMeshIntersector(mesh), len(tris)), "triangle"
    return _ZBuffer(tris), "zbuffer"


class _WorldBVH:
    """Nearest hits of rays in any direction on world triangles, through the numba BVH of
    :mod:`._bvh` (the triangles as one prototype, placed by the identity).

    Duck-types trimesh's ``intersects_first`` and ``intersects_id``: triangles are hit from
    both sides at ``t > 0`` (Moller-Trumbore), as Embree hits them.
    """

    def __init__(self, tris: np.ndarray):
        from ._bvh import build
        from ._instanced import _build
        self.bvh = build(_build([tris], [0], np.eye(4)[None], {}, None))

    def _cast(self, origins, directions):
        from ._bvh import cast
        inst, loc, _, tri = cast(self.bvh, origins, directions)
        return np.where(inst >= 0, tri, -1), loc

    def intersects_first(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        return self._cast(origins, directions)[0]

    def intersects_id(self, origins: np.ndarray, directions: np.ndarray, *,
                      multiple_hits: bool = False, return_locations: bool = False):
        if multiple_hits:
            raise ValueError("multiple_hits: the BVH engine finds the nearest hit only")
        tri, loc = self._cast(origins, directions)
        ray = np.flatnonzero(tri >= 0)
        return (tri[ray], ray, loc[ray]) if return_locations else (tri[ray], ray)


#: bytes trimesh's pure-Python intersector holds per (ray, candidate triangle) pair, and the
#: memory one batch of rays may take with it. Its candidates are the triangles whose boxes
#: meet the ray's box, so a low sun's rays (boxes across the scene) have nearly all of them:
#: 3.2 MB a ray, 87 bytes a pair, on the 36,558 triangles of a 30-leaf soybean canopy at
#: 5 degrees (2.8 GB for 800 rays; 20,000 rays ran a 24 GB machine out of memory).
TRIANGLE_PAIR_BYTES = 100
TRIANGLE_BATCH_BYTES = 256 * 2 ** 20


class _Batched:
    """trimesh's ``ray_triangle`` intersector, given the rays in batches small enough that
    every triangle being a candidate of every ray stays within ``TRIANGLE_BATCH_BYTES``
    (the same hits: the rays are independent)."""

    def __init__(self, intersector, n_triangles: int):
        self.intersector = intersector
        self.batch = max(1, int(TRIANGLE_BATCH_BYTES // (TRIANGLE_PAIR_BYTES * n_triangles)))

    def _batches(self, n: int):
        return (slice(a, min(n, a + self.batch)) for a in range(0, n, self.batch))

    def intersects_first(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        out = np.empty(len(origins), np.int64)
        for b in self._batches(len(origins)):
            out[b] = self.intersector.intersects_first(origins[b], directions[b])
        return out

    def intersects_id(self, origins: np.ndarray, directions: np.ndarray, **kwargs):
        parts = []
        for b in self._batches(len(origins)):
            part = self.intersector.intersects_id(origins[b], directions[b], **kwargs)
            # (a batch of misses gives its locations as shape (0,), not (0, 3))
            parts.append((np.asarray(part[0], np.int64), np.asarray(part[1], np.int64) + b.start,
                          *(np.asarray(x, float).reshape(-1, 3) for x in part[2:])))
        if not parts:
            return self.intersector.intersects_id(origins, directions, **kwargs)
        return tuple(np.concatenate(column) for column in zip(*parts))


# --- results -----------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class LightResult:
    """Interception (and absorption) by each leaf, as fractions of the flux incident on the
    ground area.

    Attributes
    ----------
    fraction : (n,) float
        Per leaf, intercepted flux of the incoming (unscattered) light / flux incident on the
        ground area.
    area : (n,) float
        ``fraction * ground_area``, units²: the horizontal area whose light the leaf
        intercepts.
    leaf_area : (n,) float
        One-sided leaf area, units².
    total : float
        Canopy (leaves) total fraction, ``fraction.sum()``.
    stem_fraction : float
        Fraction intercepted by stems.
    ground_area : float
        Area of ``domain``, units².
    domain : (4,) float
        Ground rectangle ``(xmin, ymin, xmax, ymax)``.
    directions : (k, 3) float
        Unit vectors towards the light sources.
    weights : (k,) float
        Share of the horizontal irradiance from each direction (sum 1).
    rays : int
        Rays cast in all (primary rays; scattered rays in ``scatter``).
    engine : str
        'embree', 'zbuffer', 'bvh', 'triangle' or 'instanced'.
    labels : dict of (n,) arrays
        plant_id, leaf_id, rank, species of each leaf.
    absorbed : (n,) float
        Per leaf, absorbed flux / flux incident on the ground area: with scattering, of the
        incoming and of the scattered light; without, ``fraction x (1 - r - t)`` (the leaf's
        own scattering lost).
    incident : (n,) float
        Per leaf, all flux reaching the leaf (both sides, incoming and scattered) / flux on
        the ground area; ``fraction`` without scattering.
    hits : (n,) int
        Primary rays that hit each leaf (its sampling: the per-leaf error falls as about
        ``hits ** -0.75`` on a regular grid).
    scatter : dict or None
        With scattering, the fate of the incoming flux (fractions of the ground's):
        'soil_absorbed', 'stem_absorbed', 'escaped', 'residual' (left after the last bounce),
        'scattered_rays'.
    """

    fraction: np.ndarray
    area: np.ndarray
    leaf_area: np.ndarray
    total: float
    stem_fraction: float
    ground_area: float
    domain: np.ndarray
    directions: np.ndarray
    weights: np.ndarray
    rays: int
    engine: str
    labels: dict
    absorbed: np.ndarray | None = None
    incident: np.ndarray | None = None
    hits: np.ndarray | None = None
    scatter: dict | None = None

    def __repr__(self) -> str:
        absorbed = "" if self.absorbed is None else \
            f", absorb {float(np.sum(self.absorbed)):.4g}"
        return (f"<LightResult {len(self.fraction)} leaves intercept {self.total:.4g}"
                f"{absorbed} of the ground area's light ({len(self.directions)} "
                f"direction(s), {self.rays} rays, {self.engine})>")

    @property
    def relative_irradiance(self) -> np.ndarray:
        """(n,) intercepted flux per unit leaf area over the horizontal irradiance: 1 for an
        unshaded horizontal leaf (0 for leaves of zero area)."""
        return _per_area(self.area, self.leaf_area)

    @property
    def relative_absorbed(self) -> np.ndarray:
        """(n,) absorbed flux per unit leaf area over the horizontal irradiance."""
        return _per_area(self.absorbed * self.ground_area, self.leaf_area)


def _per_area(value: np.ndarray, leaf_area: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(leaf_area > 0, value / np.where(leaf_area > 0, leaf_area, 1.0), 0.0)


def _grid(direction: np.ndarray, lo: np.ndarray, hi: np.ndarray, rays: int, jitter: bool,
          rng: np.random.Generator, intersector=None) -> tuple[np.ndarray, float]:
    """Ray origins (r, 3) over the bounding box [lo, hi] projected along ``direction``, and
    the area of one cell of the grid (in the plane perpendicular to the direction)."""
    d = direction
    helper = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(d, helper)
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    centre = 0.5 * (lo + hi)
    cu, cv = (corners - centre) @ u, (corners - centre) @ v
    pad = 1e-9 * max(np.ptp(cu), np.ptp(cv), 1e-300)
    u0, u1, v0, v1 = cu.min() - pad, cu.max() + pad, cv.min() - pad, cv.max() + pad
    wu, wv = u1 - u0, v1 - v0
    if wu <= 0 or wv <= 0:
        raise ValueError("the canopy's projection along the light has zero area")
    # about square cells; a canopy much longer than wide gets one row of ``rays`` cells
    # (not round(sqrt(rays * wu / wv)) > rays of them)
    nu = min(rays, max(1, int(round(np.sqrt(rays * wu / wv)))))
    nv = max(1, int(np.ceil(rays / nu)))
    hu, hv = wu / nu, wv / nv
    gu, gv = np.meshgrid(u0 + (np.arange(nu) + 0.5) * hu, v0 + (np.arange(nv) + 0.5) * hv,
                         indexing="ij")
    su, sv = gu.ravel(), gv.ravel()
    if jitter:
        su = su + rng.uniform(-0.5, 0.5, su.shape) * hu
        sv = sv + rng.uniform(-0.5, 0.5, sv.shape) * hv
    far = np.linalg.norm(hi - lo) + 1.0
    if isinstance(intersector, _ZBuffer):
        intersector.grid = (u, v, nu, nv, u0 + centre @ u, v0 + centre @ v, hu, hv)
    origins = centre + su[:, None] * u + sv[:, None] * v + far * d
    return origins, hu * hv


@dataclass(eq=False)
class LitScene:
    """A canopy made ready for many light directions: triangles, leaf of each, ground
    rectangle, and the ray engine (its acceleration structure built once).

    Make one with :func:`prepare`; :func:`intercept` and
    :func:`leafsurf.canopy.daylight.light_day` accept it in place of a canopy.
    """

    scene: _Scene
    lo: np.ndarray
    hi: np.ndarray
    domain: np.ndarray
    ground: float
    intersector: object
    engine: str
    stems: bool

    @property
    def n_leaves(self) -> int:
        return self.scene.n_leaves


def read_light_scene(path: str | os.PathLike, engine: str = "auto"):
    """Read a USD file for :func:`intercept` as ``leafsurf light`` does: a canopy's
    PointInstancer (its world triangles and labels, stems included; an
    :class:`~leafsurf.canopy._instanced.InstancedScene` for ``engine='instanced'``), or
    else one leaf per Mesh of the stage.

    Returns
    -------
    scene
        What :func:`intercept` and :func:`prepare` take.
    meters_per_unit : float
        The stage's (USD's fallback, 0.01, when it declares none).
    notes : list of str
        What the stage does not declare (metersPerUnit, upAxis) and the fallback taken.

    Raises
    ------
    LeafsurfError
        ``path`` is a directory, or the stage has no leaves.
    """
    from pxr import UsdGeom

    from .._errors import LeafsurfError
    from ..export.usd import open_stage, read_usd_trimeshes
    from .usd import read_usd_canopy_triangles

    check_choice(engine, "engine", ENGINES)
    path = os.fspath(path)
    if os.path.isdir(path):
        raise LeafsurfError(f"{path}: is a directory, not a USD file (.usda/.usdc/.usd)")
    stage = open_stage(path)
    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))
    if engine == "instanced":
        from ._instanced import read_usd_instanced
        scene = read_usd_instanced(path)
    else:
        scene = read_usd_canopy_triangles(path, stems=True)   # stems block light too
        if not np.any(scene[1].instance >= 0):
            # not a canopy: every Mesh of the stage is one leaf (a leaf from 'leafsurf place')
            scene = read_usd_trimeshes(path)
            if not scene:
                raise LeafsurfError(f"{path}: no leaves (no UsdGeom.PointInstancer and no "
                                    "Mesh with triangles)")
    notes = []
    # (once the stage is read: what a stage does not declare, USD's fallback stands for)
    if not UsdGeom.StageHasAuthoredMetersPerUnit(stage):
        notes.append(f"{path} declares no metersPerUnit: USD's fallback, {mpu:g} m "
                     "(centimetres), is its unit")
    if not stage.HasAuthoredMetadata(UsdGeom.Tokens.upAxis):
        notes.append(f"{path} declares no upAxis: USD's fallback, "
                     f"{UsdGeom.GetStageUpAxis(stage)}, is its up")
    return scene, mpu, notes


def _ground_area(dom: np.ndarray, *, given: bool) -> float:
    """The area of the domain rectangle ``(x0, y0, x1, y1)``, or ValueError if it has none
    (``given``: the user's ``domain``, else the leaves' extent)."""
    ground = float((dom[2] - dom[0]) * (dom[3] - dom[1]))
    if not (dom[2] > dom[0] and dom[3] > dom[1]):           # (two negative sides too)
        raise ValueError("domain: expected a rectangle of positive area, got x "
                         f"{dom[0]:g} to {dom[2]:g}, y {dom[1]:g} to {dom[3]:g}"
                         + ("" if given else " (the leaves' extent: do they stand edge-on "
                            "to the ground, a Y-up scene read as Z-up?)"))
    return ground


def prepare(canopy_or_meshes, *, domain=None, stems: bool = True, engine: str = "auto",
            scatter: bool = False) -> LitScene:
    """Build the :class:`LitScene` of a canopy (see :func:`intercept` for the parameters).

    ``scatter=True`` needs an engine that traces rays in any direction: 'auto' then picks
    Embree, else the numba 'bvh'; 'zbuffer' is refused; 'instanced' traces the scattered
    rays through a two-level BVH of the prototypes (:mod:`._bvh`).
    """
    check_choice(engine, "engine", ENGINES)
    if isinstance(canopy_or_meshes, LitScene):
        if scatter and canopy_or_meshes.engine == "zbuffer":
            raise ValueError(f"scatter: the scene was prepared for engine "
                             f"'{canopy_or_meshes.engine}', which casts parallel rays only")
        return canopy_or_meshes
    if isinstance(canopy_or_meshes, (str, os.PathLike)):
        canopy_or_meshes = read_light_scene(canopy_or_meshes, engine)[0]
    if scatter and engine == "zbuffer":
        raise ValueError(f"engine: '{engine}' casts parallel rays only; scattering needs "
                         "'embree' (pip install embreex), 'bvh', 'triangle', 'instanced' or 'auto'")
    if engine == "instanced":
        return _prepare_instanced(canopy_or_meshes, domain, stems)
    scene = _scene(canopy_or_meshes, stems=stems)
    tris = scene.triangles
    if len(tris) == 0:
        raise ValueError("canopy_or_meshes: no triangles to intercept light")
    lo, hi = tris.reshape(-1, 3).min(axis=0), tris.reshape(-1, 3).max(axis=0)
    if domain is None:
        dom = np.array([lo[0], lo[1], hi[0], hi[1]])
    else:
        dom = check_array(domain, "domain", (4,))
    ground = _ground_area(dom, given=domain is not None)
    intersector, used = _intersector(tris, engine)
    if scatter and used == "zbuffer":
        intersector, used = _intersector(tris, "bvh")
    return LitScene(scene, lo, hi, dom, ground, intersector, used, stems)


def _prepare_instanced(obj, domain, stems: bool) -> LitScene:
    from ._instanced import InstancedScene, from_canopy
    from .scene import Canopy
    if isinstance(obj, Canopy):
        obj = from_canopy(obj, stems=stems)
    elif not isinstance(obj, InstancedScene):
        raise TypeError("engine='instanced': expected a Canopy or an InstancedScene "
                        f"(leafsurf.canopy._instanced.read_usd_instanced), got "
                        f"{type(obj).__name__}")
    lo, hi = obj.lo, obj.hi
    dom = np.array([lo[0], lo[1], hi[0], hi[1]]) if domain is None else \
        check_array(domain, "domain", (4,))
    ground = _ground_area(dom, given=domain is not None)
    return LitScene(obj, lo, hi, dom, ground, None, "instanced", stems)


def _lit_directions(dirs, weights, progress):
    """The ``(direction, weight)`` pairs of weight > 0, calling ``progress(done, total)``
    (if given) after each direction, those of weight 0 included."""
    for j, (d, w) in enumerate(zip(dirs, weights)):
        if w != 0:
            yield d, w
        if progress is not None:
            progress(j + 1, len(dirs))


def _intercept_instanced(lit: LitScene, dirs, weights, rays, jitter, rng, optics, band,
                         scatter=False, bounces=30, progress=None) -> LightResult:
    from ._instanced import first_hits
    from .scatter import BANDS, band_optics, leaf_optics
    sc = lit.scene
    r_leaf, t_leaf, soil = leaf_optics(band_optics(optics, band), sc.labels["species"],
                                       BANDS[band])
    if scatter:
        return _scatter_instanced(lit, dirs, weights, rays, jitter, rng, r_leaf, t_leaf, soil,
                                  bounces, progress)
    per_inst = np.zeros(len(sc.inst_proto))
    hits_inst = np.zeros(len(sc.inst_proto), dtype=np.int64)
    n_rays = 0
    for d, w in _lit_directions(dirs, weights, progress):
        zb = _ZBuffer(np.zeros((0, 3, 3)))
        origins, cell = _grid(d, lit.lo, lit.hi, rays, jitter, rng, zb)
        u, v, nu, nv, u0, v0, hu, hv = zb.grid
        travel = -d
        su, sv = (origins @ u).reshape(nu, nv), (origins @ v).reshape(nu, nv)
        hit = first_hits(sc.proto_tris, sc.proto_start, sc.inst_proto, sc.inst_m, u, v,
                         travel, su, sv, u0, v0, hu, hv).ravel()
        n_rays += len(origins)
        count = np.bincount(hit[hit >= 0], minlength=len(sc.inst_proto))
        hits_inst += count
        per_inst += count * (w * cell / (lit.ground * d[2]))
    n = sc.n_leaves
    fraction = per_inst[:n]
    absorbed = fraction * (1.0 - r_leaf - t_leaf)
    return LightResult(fraction, fraction * lit.ground, sc.leaf_area, float(fraction.sum()),
                       float(per_inst[n:].sum()), lit.ground, lit.domain, dirs, weights,
                       n_rays, "instanced", sc.labels, absorbed, fraction, hits_inst[:n], None)


def _scatter_instanced(lit: LitScene, dirs, weights, rays, jitter, rng, r_leaf, t_leaf,
                       soil, bounces, progress=None) -> LightResult:
    """Monte Carlo scattering on an instanced scene: elements are instances (leaves, then
    the stems), traced through the two-level BVH."""
    from .scatter import trace
    sc = lit.scene
    k, n = len(sc.inst_proto), sc.n_leaves
    r_inst, t_inst = np.zeros(k), np.zeros(k)
    r_inst[:n], t_inst[:n] = r_leaf, t_leaf
    walk: dict = {}
    n_rays = 0
    for d, w in _lit_directions(dirs, weights, progress):
        origins, cell = _grid(d, lit.lo, lit.hi, rays, jitter, rng, None)
        n_rays += len(origins)
        w_ray = w * cell / (lit.ground * d[2])
        part = trace(lit, origins, np.broadcast_to(-d, origins.shape).copy(),
                     np.full(len(origins), w_ray), r_face=r_inst, t_face=t_inst, soil=soil,
                     bounces=bounces, rng=rng)
        for key, v in part.items():
            walk[key] = walk.get(key, 0) + v
    fraction = walk["first"][:n]
    info = {key: walk[key] for key in ("soil_absorbed", "stem_absorbed", "escaped",
                                       "residual", "scattered_rays")}
    return LightResult(fraction, fraction * lit.ground, sc.leaf_area, float(fraction.sum()),
                       float(walk["first"][n:].sum()), lit.ground, lit.domain, dirs, weights,
                       n_rays, "instanced", sc.labels, walk["absorbed"][:n],
                       walk["incident"][:n], walk["first_hits"][:n], info)


def _check_rays(rays, sun, sky, sky_n) -> None:
    """Refuse, before any work, ``rays`` per direction that are not a count >= 1 or that
    make with the directions more rays than the ``rays`` limit
    (:data:`leafsurf._limits.LIMITS`; a sky of ``sky_n`` directions casts ``rays`` each)."""
    from .._limits import check_limit

    from .._errors import option_hint

    check_count(rays, "rays")
    check_count(sky_n, "sky_n")
    if (sun is None) == (sky is None):
        return                                 # (refused by _directions, which says why)
    if sun is not None:
        n_dirs = 1
    elif isinstance(sky, str):
        n_dirs = int(sky_n)
    else:
        n_dirs = len(np.atleast_1d(np.asarray(sky[0], dtype=float)))
    check_limit("rays", int(rays) * n_dirs,
                what=f"rays: {rays} per direction x {n_dirs} direction(s)")
    if sun is None:
        check_limit("sky_directions", n_dirs, what=option_hint("sky_n", str(n_dirs))
                    if isinstance(sky, str) else f"sky: {n_dirs} directions")


def _directions(sun, sky, sky_n) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if (sun is None) == (sky is None):
        raise ValueError("give exactly one of sun=(elevation, azimuth) and sky=...")
    if sun is not None:
        el, az = check_array(sun, "sun (elevation, azimuth)", (2,))
        if not -360.0 <= az <= 360.0:
            raise ValueError(f"sun: azimuth {az:g} is out of range [-360, 360] degrees "
                             "(clockwise from north)")
        elev, azim, weights = np.array([el]), np.array([az]), np.array([1.0])
    elif isinstance(sky, str):
        elev, azim, weights = sky_directions(sky, sky_n)
    else:
        elev, azim, weights = (np.atleast_1d(np.asarray(a, dtype=float)) for a in sky)
        if not (elev.shape == azim.shape == weights.shape) or np.any(weights < 0) \
                or weights.sum() <= 0:
            raise ValueError("sky: expected (elevation, azimuth, weights) arrays of one "
                             "length, weights >= 0 and not all zero")
        weights = weights / weights.sum()
    if np.any(~np.isfinite(elev)) or np.any(elev <= 0) or np.any(elev > 90):
        raise ValueError(f"elevation: expected in (0, 90] degrees, got {elev.min()}")
    return elev, azim, weights


def intercept(canopy_or_meshes, *, sun: tuple[float, float] | None = None,
              sky: str | tuple | None = None, sky_n: int = 46, rays: int = 100_000,
              jitter: bool = False, seed: int = 0, domain=None, stems: bool = True,
              engine: str = "auto", scatter: bool = False, optics=None,
              band: str = "par", bounces: int = 30, progress=None) -> LightResult:
    """Light intercepted and absorbed by each leaf of a canopy, by ray casting.

    Parameters
    ----------
    canopy_or_meshes : Canopy, trimesh.Trimesh, sequence of Trimesh, LitScene or path
        A :class:`~leafsurf.canopy.scene.Canopy` (leaves = instances, stems block light),
        world-space meshes, one per leaf, a :func:`prepare` d scene (then ``domain``,
        ``stems`` and ``engine`` are its own), or a USD file's path, read as ``leafsurf
        light`` reads it (:func:`read_light_scene`).
    sun : (elevation_deg, azimuth_deg), optional
        One parallel beam (see the module docstring for angles): elevation in (0, 90],
        azimuth in [-360, 360] degrees.
    sky : {'uoc', 'soc'} or (elevation, azimuth, weights) arrays, optional
        A sky of :func:`sky_directions` with ``sky_n`` directions, or given directions and
        weights (normalized to sum 1). Exactly one of ``sun`` and ``sky``.
    rays : int
        Rays per direction, over the projected bounding box (at most the ``rays`` limit,
        :data:`leafsurf._limits.LIMITS`, over all directions together).
    jitter : bool
        Jitter each ray uniformly in its grid cell (stratified sampling; seeded) instead of
        casting through cell centres.
    seed : int
        Seed of the jitter and of the scattering's random walks.
    domain : (xmin, ymin, xmax, ymax), optional
        Ground rectangle the fractions refer to; default the xy bounding box of the canopy.
    stems : bool
        Include a Canopy's stems as occluders (black: they absorb what they intercept).
    engine : {'auto', 'embree', 'zbuffer', 'bvh', 'triangle', 'instanced'}
        Ray engine; 'auto' uses Embree when embreex is installed, else 'zbuffer' (numba;
        'bvh', numba too, for ``scatter=True``). 'triangle' is trimesh's pure-Python
        intersector (slow; an independent check). 'instanced' keeps a Canopy's prototypes and transforms, never expanded to world
        triangles (large canopies): the z-buffer for the direct light, a two-level BVH
        (:mod:`~leafsurf.canopy._bvh`) for the rays of ``scatter=True``.
    scatter : bool
        Trace the light the leaves reflect and transmit and the soil reflects (Monte Carlo,
        :mod:`~leafsurf.canopy.scatter`), so ``absorbed`` counts scattered light too.
    optics : Optics, dict of species -> Optics, or SpectralOptics, optional
        Leaf and soil optical properties: a :class:`~leafsurf.canopy.scatter.SpectralOptics`
        (both bands, e.g. from :func:`~leafsurf.canopy.scatter.read_optics`), or one band's
        (the ``band`` being computed); default the literature values
        :data:`~leafsurf.canopy.scatter.PAR` / :data:`~leafsurf.canopy.scatter.NIR`.
    band : {'par', 'nir'}
        The waveband whose optical properties are used (an Optics or dict ``optics`` is
        taken as PAR's; for 'nir' it then falls back to the NIR defaults).
    bounces : int
        Scattering events followed per ray at most.
    progress : callable(done, total), optional
        Called after each light direction with the directions done and their number.

    Returns
    -------
    LightResult

    Warns
    -----
    SamplingWarning
        Fewer than :data:`MIN_HITS_PER_LEAF` primary rays a leaf hit the leaves.
    """
    res = _intercept(canopy_or_meshes, sun=sun, sky=sky, sky_n=sky_n, rays=rays,
                     jitter=jitter, seed=seed, domain=domain, stems=stems, engine=engine,
                     scatter=scatter, optics=optics, band=band, bounces=bounces,
                     progress=progress)
    sampling_warning(int(np.sum(res.hits)), len(res.fraction), rays)
    return res


def _intercept(canopy_or_meshes, *, sun, sky, sky_n, rays, jitter, seed, domain, stems,
               engine, scatter, optics, band, bounces, progress) -> LightResult:
    """:func:`intercept` without its :class:`SamplingWarning`."""
    from .scatter import BANDS, band_optics, face_optics, trace
    check_choice(band, "band", tuple(BANDS))
    _check_rays(rays, sun, sky, sky_n)
    elev, azim, weights = _directions(sun, sky, sky_n)
    lit = prepare(canopy_or_meshes, domain=domain, stems=stems, engine=engine,
                  scatter=scatter)
    rng = np.random.default_rng(seed)
    dirs = sun_direction(elev, azim).reshape(-1, 3)
    if lit.engine == "instanced":
        return _intercept_instanced(lit, dirs, weights, rays, jitter, rng, optics, band,
                                    scatter, bounces, progress)
    scene, tris = lit.scene, lit.scene.triangles
    r_face, t_face, soil = face_optics(band_optics(optics, band), scene, BANDS[band])
    per_face = np.zeros(len(tris))
    hits_face = np.zeros(len(tris), dtype=np.int64)
    walk: dict = {}
    n_rays = 0
    for d, w in _lit_directions(dirs, weights, progress):
        origins, cell = _grid(d, lit.lo, lit.hi, rays, jitter, rng,
                              None if scatter else lit.intersector)
        n_rays += len(origins)
        # flux fraction of one ray: cell area (normal to the beam) / (ground area * sin el)
        w_ray = w * cell / (lit.ground * d[2])
        if scatter:
            part = trace(lit, origins, np.broadcast_to(-d, origins.shape),
                         np.full(len(origins), w_ray), r_face=r_face, t_face=t_face,
                         soil=soil, bounces=bounces, rng=rng)
            for k, v in part.items():
                walk[k] = walk.get(k, 0) + v
            continue
        hit = np.asarray(lit.intersector.intersects_first(
            origins, np.broadcast_to(-d, origins.shape).copy()), dtype=np.int64)
        hit = hit[hit >= 0]
        count = np.bincount(hit, minlength=len(tris))
        hits_face += count
        per_face += count * w_ray
    leaf_mask = scene.leaf >= 0
    info = None
    if scatter:
        per_face, hits_face = walk["first"], walk["first_hits"]
        absorbed_face, incident_face = walk["absorbed"], walk["incident"]
        info = {k: walk[k] for k in ("soil_absorbed", "stem_absorbed", "escaped", "residual",
                                     "scattered_rays")}
    else:
        absorbed_face = per_face * (1.0 - r_face - t_face)
        incident_face = per_face

    def per_leaf(values):
        return np.bincount(scene.leaf[leaf_mask], weights=values[leaf_mask],
                           minlength=scene.n_leaves)

    fraction = per_leaf(per_face)
    leaf_area = per_leaf(_triangle_areas(tris))
    hits = np.rint(per_leaf(hits_face.astype(float))).astype(np.int64)
    return LightResult(fraction, fraction * lit.ground, leaf_area, float(fraction.sum()),
                       float(per_face[~leaf_mask].sum()), lit.ground, lit.domain, dirs,
                       weights, n_rays, lit.engine, scene.labels, per_leaf(absorbed_face),
                       per_leaf(incident_face), hits, info)


# --- output ------------------------------------------------------------------------------------

_CSV_COLUMNS = ("leaf", "plant_id", "leaf_id", "rank", "species", "leaf_area",
                "intercepted_area", "fraction", "relative_irradiance", "absorbed_area",
                "relative_absorbed", "rays_hit")


def write_light_csv(path: str | os.PathLike, result: LightResult, *,
                    meters_per_unit: float | None = None) -> Path:
    """One row per leaf: leaf (instance index), plant_id, leaf_id, rank, species, leaf_area,
    intercepted_area (the scene's units²), fraction (of the flux on the ground area),
    relative_irradiance, absorbed_area (units², ``absorbed x ground_area``),
    relative_absorbed (absorbed flux per leaf area over the horizontal irradiance), rays_hit.

    With ``meters_per_unit`` (the size of a scene unit, m; ``leafsurf light`` gives the
    stage's) the three areas are in m², as columns leaf_area_m2, intercepted_area_m2 and
    absorbed_area_m2.

    Floats are written with 17 significant digits (``repr``); written atomically.
    """
    columns, scale = _CSV_COLUMNS, 1.0
    if meters_per_unit is not None:
        from .._validate import check_positive
        scale = check_positive(meters_per_unit, "meters_per_unit") ** 2
        columns = tuple(c + "_m2" if c.endswith("_area") else c for c in _CSV_COLUMNS)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    lab = result.labels
    rel, rel_abs = result.relative_irradiance, result.relative_absorbed
    for i in range(len(result.fraction)):
        writer.writerow([i, int(lab["plant_id"][i]), int(lab["leaf_id"][i]), int(lab["rank"][i]),
                         str(lab["species"][i]), repr(float(result.leaf_area[i] * scale)),
                         repr(float(result.area[i] * scale)), repr(float(result.fraction[i])),
                         repr(float(rel[i])),
                         repr(float(result.absorbed[i] * result.ground_area * scale)),
                         repr(float(rel_abs[i])), int(result.hits[i])])
    with atomic_write(path) as fh:
        fh.write(buf.getvalue())
    return Path(path)


def _view_basis(view: str, elevation: float, azimuth: float):
    if view == "top":
        return np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])
    toward = sun_direction(elevation, azimuth)                 # from the scene to the camera
    right = np.cross(-toward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return right, np.cross(right, -toward), toward


def plot_light(path_png: str | os.PathLike, canopy_or_meshes, result: LightResult | None = None,
               *, values=None, label: str = "relative irradiance", view: str = "top", elevation: float = 35.0, azimuth: float = 200.0,
               size: tuple[int, int] = (800, 800), dpi: int = 100, cmap: str = "viridis",
               stems: bool = True) -> Path:
    """Render the canopy's triangles coloured by each leaf's relative irradiance, as a PNG.

    Parameters
    ----------
    path_png : str or path-like
        Written atomically.
    canopy_or_meshes : Canopy, Trimesh or sequence of Trimesh
        What ``result`` was computed for.
    result : LightResult, optional
        Colours by its relative irradiance; or give ``values``.
    values : (n,) float, optional
        One value per leaf to colour by instead (e.g. :attr:`DayLight.absorbed`), named
        ``label`` on the colour bar.
    label : str
        Colour bar label.
    view : {'top', 'oblique'}
        Orthographic view from above (x right, y up), or from ``elevation`` / ``azimuth``
        degrees (module convention), drawn back to front.
    size : (int, int)
        Image width and height, pixels.
    dpi : int
    cmap : str
        Matplotlib colormap of :attr:`LightResult.relative_irradiance`; stems are grey.

    Returns
    -------
    pathlib.Path
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    import matplotlib as mpl

    check_choice(view, "view", _VIEWS)
    scene = _scene(canopy_or_meshes, stems=stems)
    if (result is None) == (values is None):
        raise ValueError("give one of result and values")
    rel = result.relative_irradiance if values is None else np.asarray(values, dtype=float)
    if scene.n_leaves != len(rel):
        raise ValueError(f"{'result' if values is None else 'values'}: has {len(rel)} "
                         f"leaves, the canopy {scene.n_leaves}")
    right, up, toward = _view_basis(view, elevation, azimuth)
    tris = scene.triangles
    xy = np.stack([tris @ right, tris @ up], axis=-1)             # (m, 3, 2)
    order = np.argsort((tris @ toward).mean(axis=1), kind="stable")   # far to near
    vmax = max(float(rel.max()) if len(rel) else 1.0, 1e-12)
    norm = Normalize(0.0, vmax)
    colors = np.empty((len(tris), 4))
    is_leaf = scene.leaf >= 0
    colors[is_leaf] = mpl.colormaps[cmap](norm(rel[scene.leaf[is_leaf]]))
    colors[~is_leaf] = (0.5, 0.5, 0.5, 1.0)
    fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.08, 0.06, 0.74, 0.88))
    ax.add_collection(PolyCollection(xy[order], facecolors=colors[order],
                                     edgecolors=colors[order], linewidths=0.2))   # no seams
    ax.set_xlim(xy[..., 0].min(), xy[..., 0].max())
    ax.set_ylim(xy[..., 1].min(), xy[..., 1].max())
    ax.set_aspect("equal", adjustable="box")
    ax.set_title(f"{view} view, total intercepted fraction {result.total:.3f}"
                 if values is None else f"{view} view, {label}")
    cax = fig.add_axes((0.85, 0.15, 0.03, 0.7))
    fig.colorbar(mpl.cm.ScalarMappable(norm=norm, cmap=cmap), cax=cax,
                 label=label)
    save_png(fig, path_png, dpi=dpi)
    return Path(path_png)
