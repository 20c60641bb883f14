"""Whole plants and canopies from L-system models, with leafsurf leaves at the leaf symbols.

A *plant model* is an L-system that grows with age and names its leaves ``Leaf(length, bend)``
(length in the model's units, bend in degrees of droop). It is either

* a plain-Python file defining ``lsystem(age) -> leafsurf.lsystem.LSystem`` and the constants
  ``SPECIES`` (a species of the leaf library) and ``UNITS`` (e.g. ``'mm'``), as in
  ``lsystem_examples/*.py``, or
* an ``.lpy`` file with ``extern(AGE=...)`` and a ``SPECIES = '...'`` line: run by L-Py when it
  is installed (its string read with the module names the model declares), otherwise by
  :func:`leafsurf.lsystem.lpyfile.read_lpy` (L-Py's language; ``docs/lpy_support.md`` lists
  what it supports and refuses).

A model's own failure (a syntax error, an exception in a rule or in ``lsystem(age)``) is one
:class:`~leafsurf.lsystem.errors.ModelRunError` naming the model file and its line; a
derivation stops at the module limit (:func:`leafsurf.lsystem.errors.max_modules_limit`).

:func:`grow` derives the model at an age and interprets it with leafsurf's turtle (L-Py's
frames); :func:`build_canopy` places plants on a layout, each leaf an instance of a template of
the species (chosen per leaf, seeded), bent as the model asks, with every distinct leaf shape
once as a prototype (bends are rounded to ``bend_step`` degrees so a canopy has few shapes).
"""

from __future__ import annotations

import importlib.util
import os
import re
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .._errors import LeafsurfError
from ..units import UNITS, meters_per_unit

__all__ = ["PlantModel", "load_model", "grow", "build_canopy", "plant_groups", "plot_canopy",
           "cluster_triangles", "plot_mesh", "UNIT_METERS"]

#: metres per unit of the length units a model may declare (the table of leafsurf.units)
UNIT_METERS = UNITS


@dataclass(frozen=True)
class PlantModel:
    """An L-system plant model.

    Attributes
    ----------
    name : str
    lsystem : callable
        ``lsystem(age) -> LSystem``.
    species : str
        Species of its leaves in the leaf library.
    units : str
        Length unit of the model (``'mm'``, ``'cm'``, ``'m'``).
    leaf_params : tuple of str
        Names of the ``Leaf`` module's parameters.
    """

    name: str
    lsystem: Callable
    species: str
    units: str = "mm"
    leaf_params: tuple[str, ...] = ("length", "bend")
    #: maximum blade width over blade length of its leaves (``ASPECT`` in the model), None:
    #: the templates' own (a grass model sets it: the library's blades may be seedlings')
    aspect: float | None = None

    @property
    def path_is_lpy(self) -> bool:
        """Whether the model is an ``.lpy`` file (its lsystem is read from L-Py's text)."""
        return getattr(self.lsystem, "lpy", False)

    @property
    def meters_per_unit(self) -> float:
        return meters_per_unit(self.units, strict=True, what=f"model {self.name}: units")


def _aspect(value, path: str) -> float | None:
    """A model's ``ASPECT``: None, or a number in (0, 2]."""
    if value is None:
        return None
    try:
        a = float(value)
    except (TypeError, ValueError):
        a = float("nan")
    if not 0 < a <= 2:
        raise LeafsurfError(f"{path}: ASPECT (maximum blade width over length) must be a "
                            f"number in (0, 2], got {value!r}")
    return a


def _lpy_number(text: str, name: str) -> float | None:
    """A ``NAME = 0.1`` line of an .lpy file, or None."""
    m = re.search(rf"^{name}\s*=\s*([0-9.eE+-]+)\s*(#.*)?$", text, re.M)
    return float(m.group(1)) if m else None


def _lpy_constant(text: str, name: str, default: str) -> str:
    m = re.search(rf"^{name}\s*=\s*['\"]([^'\"]+)['\"]", text, re.M)
    return m.group(1) if m else default


def load_model(path: str | os.PathLike) -> PlantModel:
    """Read a plant model from a ``.py`` or ``.lpy`` file (see the module docstring).

    Raises
    ------
    leafsurf.lsystem.errors.ModelRunError
        The model's code fails (a syntax error, an exception): one message with the file, the
        line in it and the error.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise LeafsurfError(f"{path}: no such plant model")
    name = os.path.splitext(os.path.basename(path))[0]
    if path.endswith(".py"):
        from ..lsystem.errors import model_error

        spec = importlib.util.spec_from_file_location(f"leafsurf_model_{name}", path)
        mod = importlib.util.module_from_spec(spec)
        try:
            spec.loader.exec_module(mod)
        except LeafsurfError:
            raise
        except Exception as exc:  # noqa: BLE001 - the model's own error, with its line
            raise model_error(exc, path, "the model failed to load") from None
        for attr in ("lsystem", "SPECIES"):
            if not hasattr(mod, attr):
                raise LeafsurfError(f"{path}: a plant model defines lsystem(age) and SPECIES")
        return PlantModel(name, _guarded(mod.lsystem, path), mod.SPECIES,
                          getattr(mod, "UNITS", "mm"),
                          tuple(getattr(mod, "LEAF", ("length", "bend"))),
                          _aspect(getattr(mod, "ASPECT", None), path))
    if path.endswith(".lpy"):
        from ..lsystem.lpyfile import _read_text

        text = _read_text(path)

        def lsys(age: int, _path=path):
            return _lpy_lsystem(_path, age)

        lsys.lpy = True

        return PlantModel(name, lsys, _lpy_constant(text, "SPECIES", "soybean"),
                          _lpy_constant(text, "UNITS", "mm"),
                          aspect=_aspect(_lpy_number(text, "ASPECT"), path))
    raise LeafsurfError(f"{path}: a plant model is a .py or .lpy file")


class _GuardedLSystem:
    """A ``.py`` model's L-system whose ``derive`` reports the model's errors with its line."""

    def __init__(self, lsystem, path: str):
        self._lsystem, self._path = lsystem, path

    def derive(self, *args, **kwargs):
        from ..lsystem.errors import model_error

        from ..lsystem.errors import LSystemSizeError

        try:
            return self._lsystem.derive(*args, **kwargs)
        except LSystemSizeError as exc:
            raise LSystemSizeError(f"{self._path}: {exc}") from None
        except LeafsurfError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise model_error(exc, self._path, "deriving the model's L-system") from None

    def __getattr__(self, key):
        return getattr(self._lsystem, key)


def _guarded(lsystem_fn: Callable, path: str) -> Callable:
    """``lsystem(age)`` of a ``.py`` model with its errors reported as the model's."""
    def lsystem(age: int):
        from ..lsystem.errors import model_error

        try:
            result = lsystem_fn(age)
        except LeafsurfError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise model_error(exc, path, f"lsystem({age})") from None
        if not callable(getattr(result, "derive", None)):
            raise LeafsurfError(f"{path}: lsystem({age}) returned {type(result).__name__}, "
                                "not an L-system (an object with derive())")
        return _GuardedLSystem(result, path)

    lsystem.__wrapped__ = lsystem_fn
    return lsystem


class _LpyDerivation:
    """What :func:`grow` needs of an L-Py run: ``derive()`` giving the L-string, read with the
    module names the model declares (``module LeafR`` makes ``LeafR(80)`` one module)."""

    def __init__(self, path: str, age: int):
        self.path, self.age = path, age

    def derive(self):
        from openalea.lpy import Lsystem  # noqa: PLC0415 - optional, conda-only

        from ..lsystem.lpyfile import declared_module_names, parse_lpy_lstring

        from ..lsystem.errors import model_error

        names = declared_module_names(self.path)
        try:
            text = str(Lsystem(self.path, {"AGE": self.age}).derive())
        except LeafsurfError:
            raise
        except Exception as exc:  # noqa: BLE001 - L-Py's error in the model, one message
            raise model_error(exc, self.path, "deriving with L-Py") from None
        return parse_lpy_lstring(text, names)


def _lpy_lsystem(path: str, age: int):
    try:
        import openalea.lpy  # noqa: F401
    except ImportError:
        from ..lsystem.lpyfile import read_lpy

        return read_lpy(path, {"AGE": age})
    return _LpyDerivation(path, age)


def grow(model: PlantModel | str | os.PathLike, age: int):
    """Derive ``model`` at ``age`` and interpret it: a
    :class:`leafsurf.lsystem.Interpretation` (leaf placements with their ``length`` and
    ``bend`` parameters, and stem segments), model units."""
    return _grow(model, age)[0]


def _grow(model, age: int):
    """(interpretation, plant group of every module): see :func:`plant_groups`."""
    from ..lsystem import interpret

    if not isinstance(model, PlantModel):
        model = load_model(model)
    if int(age) < 0:
        raise ValueError(f"age: must be >= 0, got {age}")
    lsys = model.lsystem(int(age))
    modules = list(lsys.derive())
    drawn = modules
    if callable(getattr(lsys, "homomorphism", None)):   # an .lpy's interpretation rules
        drawn = lsys.homomorphism(modules, keep={"Leaf"})
    return (interpret(drawn, leaf_modules={"Leaf": model.leaf_params}),
            plant_groups(modules))


def plant_groups(modules) -> np.ndarray:
    """Which plant each module belongs to, for models that place several plants themselves:
    every top-level branch that starts by moving the turtle (``[ @M(x, y, z) ...]``) is one
    plant, numbered in order from 0; modules outside such branches make one more plant after
    them (or plant 0 when no branch places a plant). Returns (m,) int."""
    names = [m.name for m in modules]
    group = np.full(len(names), -1, np.int64)
    depth, current, count = 0, -1, 0
    for i, name in enumerate(names):
        if name == "[":
            if depth == 0 and i + 1 < len(names) and names[i + 1] == "@M":
                current, count = count, count + 1
            depth += 1
        group[i] = current
        if name == "]":
            depth -= 1
            if depth == 0:
                current = -1
    group[group < 0] = count
    return np.unique(group, return_inverse=True)[1].ravel()


#: bytes of memory a canopy takes per leaf, building and writing it (measured about 550
#: for the build of soybean_shoot canopies; the writers take as much again and more)
BYTES_PER_LEAF = 2048


def build_canopy(model: PlantModel | str | os.PathLike, *, plants: int = 1,
                 rows: int | None = None, spacing: float = 0.5,
                 row_spacing: float | None = None, age: int = 10, seed: int = 0,
                 library=None, resolution: int | None = 3, bend_step: float = 5.0,
                 progress: Callable[[int, int], None] | None = None):
    """A canopy of ``plants`` plants of ``model`` at ``age`` on rows.

    Parameters
    ----------
    spacing, row_spacing : float
        Distance between plants in a row and between rows, **metres** (converted to the
        model's units).
    library : Library, optional
        Where the species' templates come from (default: the bundled library).
    resolution : int
        Refinement of CUB templates' triangles in the leaf meshes.
    bend_step : float
        Bends are rounded to this many degrees, so leaves share prototypes.
    progress : callable, optional
        ``progress(done, total)`` per plant.

    Raises
    ------
    LimitError
        More plants, or plants x leaves, than the limits of :mod:`leafsurf._limits`
        (``LEAFSURF_LIMIT_PLANTS``, ``LEAFSURF_LIMIT_LEAVES``), or more memory than the
        machine has available; checked before the plants are laid out and built.

    Returns
    -------
    leafsurf.canopy.scene.Canopy
        World coordinates in the model's units (z up); leaves carry plant id, leaf id, rank
        (order of the leaf on its plant) and species. A model that places several plants
        itself (:func:`plant_groups`) gives each of them its own plant id.
    """
    from .scene import from_interpretations, layout
    from ..library.instance import instance, to_turtle_frame
    from ..library.store import Library

    from .._errors import option_hint
    from .._limits import check_limit, check_memory

    asked = option_hint("plants", str(plants))
    check_limit("plants", plants, what=asked)
    if not isinstance(model, PlantModel):
        model = load_model(model)
    lib = Library.default() if library is None else library
    templates = lib[model.species]
    per_m = 1.0 / model.meters_per_unit
    pos, rot = layout(plants, rows=rows, spacing=spacing * per_m,
                      row_spacing=None if row_spacing is None else row_spacing * per_m,
                      seed=seed)
    interp, group = _grow(model, age)
    if not interp.leaves:
        raise LeafsurfError(f"{model.name} at age {age}: the L-string has no Leaf modules, "
                            "so there is no leaf to place (grow it longer"
                            + ("; or declare 'module Leaf': as in L-Py, an undeclared name "
                               "is read one letter a module" if model.path_is_lpy else "")
                            + ")")
    n_leaves = plants * len(interp.leaves)
    what = f"{asked} of {model.name} at age {age} ({len(interp.leaves)} leaves each)"
    check_limit("leaves", n_leaves, what=what)
    check_memory(n_leaves * BYTES_PER_LEAF, what=f"{what}: {n_leaves} leaves")
    n_sub = int(group.max()) + 1 if len(group) else 1
    rng = np.random.default_rng(seed)
    protos: dict[tuple[int, float], int] = {}
    meshes, names = [], []
    plant_leaves = []          # one list per plant: layout copy x plant of the model
    for i in range(plants):
        leaves = [[] for _ in range(n_sub)]
        for leaf in interp.leaves:
            k = int(rng.integers(len(templates)))
            params = leaf.params or {}
            key = (k, round(float(params.get("bend", 0.0)) / bend_step) * bend_step)
            if key not in protos:
                m = instance(templates[k], 1.0, width=model.aspect, bend=key[1],
                             resolution=resolution)
                meshes.append(to_turtle_frame(m))
                names.append(f"{model.species.replace(' ', '_')}_{k}_bend{key[1]:g}")
                protos[key] = len(meshes) - 1
            leaves[group[leaf.index]].append(
                _PlacedLeaf(leaf.matrix, protos[key], float(params.get("length", 1.0))))
        plant_leaves.extend(leaves)
        if progress is not None:
            progress(i + 1, plants)
    stems = [[st for st in interp.stems if group[st.index] == g] for g in range(n_sub)]
    return from_interpretations(
        plant_leaves, meshes, positions=np.repeat(pos, n_sub, axis=0),
        rotations=np.repeat(rot, n_sub), prototype=lambda p: p.prototype,
        scale=lambda p: p.length, species=model.species, prototype_names=names,
        stems=stems * plants, units=model.units)


@dataclass(frozen=True)
class _PlacedLeaf:
    """A leaf placement with its prototype and blade length (model units)."""

    matrix: np.ndarray
    prototype: int
    length: float


def cluster_triangles(tris: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Coarsen a triangle soup by vertex clustering (Rossignac & Borrel 1993).

    Every vertex moves to the mean of the vertices in its cube of side ``cell``; triangles
    whose corners fall into fewer than three distinct cubes vanish and repeated ones are
    kept once. Unlike dropping triangles at random this leaves no holes: each leaf stays a
    closed sheet, only coarser.

    Parameters
    ----------
    tris : (n, 3, 3) float array
        Triangles, in any length unit.
    cell : float
        Side of the clustering cubes, in the unit of ``tris`` (> 0).

    Returns
    -------
    coarse : (m, 3, 3) float array
        The kept triangles at their clustered corners.
    index : (m,) int array
        For each kept triangle, the index in ``tris`` of one triangle it stands for (to carry
        per-triangle labels such as the plant).
    """
    if not cell > 0:
        raise ValueError(f"cell: expected a positive size, got {cell!r}")
    v = tris.reshape(-1, 3)
    key = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
    _, vid, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    vid = vid.ravel()
    centre = np.zeros((len(counts), 3))
    np.add.at(centre, vid, v)
    centre /= counts[:, None]
    corners = vid.reshape(-1, 3)
    ok = ((corners[:, 0] != corners[:, 1]) & (corners[:, 1] != corners[:, 2])
          & (corners[:, 0] != corners[:, 2]))
    idx = np.flatnonzero(ok)
    _, first = np.unique(np.sort(corners[idx], axis=1), axis=0, return_index=True)
    idx = idx[np.sort(first)]
    return centre[corners[idx]], idx


def _preview_triangles(tris: np.ndarray, max_triangles: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ``max_triangles`` triangles standing for ``tris``: clustered ever coarser."""
    if len(tris) <= max_triangles:
        return tris, np.arange(len(tris))
    extent = float(np.ptp(tris.reshape(-1, 3), axis=0).max())
    cell = extent / 2000.0
    while True:
        coarse, idx = cluster_triangles(tris, cell)
        if len(coarse) <= max_triangles:
            return coarse, idx
        cell *= 1.4


def plot_canopy(path_png: str | os.PathLike, canopy, *, max_triangles: int = 60_000,
                dpi: int = 100) -> None:
    """A PNG preview of a canopy: leaves seen obliquely, coloured by plant (atomic write).

    Canopies of more than ``max_triangles`` triangles are drawn coarsened by
    :func:`cluster_triangles` (matplotlib's painter's algorithm slows down beyond that).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from .._atomic import atomic_write

    tris, lab = canopy.world_triangles()
    tris, keep = _preview_triangles(tris, max_triangles)
    plant = lab.plant_id[keep]
    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    nrm = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    shade = 0.35 + 0.65 * np.abs(nrm[:, 2]) / np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)
    base = np.array([0.13, 0.55, 0.13]) * (0.85 + 0.3 * ((plant % 5) / 5.0))[:, None]
    col = np.clip(base * shade[:, None], 0, 1)
    ax.add_collection3d(Poly3DCollection(tris, facecolors=col, edgecolors="none"))
    lo, hi = tris.reshape(-1, 3).min(axis=0), tris.reshape(-1, 3).max(axis=0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(max(0.0, c[2] - r), c[2] + r)
    ax.view_init(elev=25, azim=-60)
    u = f" ({canopy.units})" if canopy.units else ""
    ax.set_xlabel(f"x{u}")
    ax.set_ylabel(f"y{u}")
    ax.set_zlabel(f"z{u}")
    n_pl = len(np.unique(canopy.plant_id))
    ax.set_title(f"{n_pl} cop{'y' if n_pl == 1 else 'ies'} of the model, {len(canopy)} leaves, "
                 f"{len(canopy.prototypes)} leaf shapes")
    with atomic_write(path_png, "wb") as fh:
        fig.savefig(fh, format="png", dpi=dpi)
    plt.close(fig)


def _cube_limits(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis limits (lo (3,), hi (3,)) of an equal-scaled 3D view holding every point: a cube
    of the points' largest extent centred on their bounding box (not on their mean, which a
    mesh denser at one end pulls off centre, leaving the other end outside the axes).

    Parameters
    ----------
    points : (n, 3) float
        Any units; the limits are in the same.
    """
    p = np.asarray(points, float).reshape(-1, 3)
    lo, hi = p.min(axis=0), p.max(axis=0)
    c, r = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-12)
    return c - r, c + r


def plot_mesh(path_png: str | os.PathLike, mesh, *, title: str = "", dpi: int = 100) -> None:
    """A PNG preview of one leaf mesh (atomic write)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from .._atomic import atomic_write

    p = mesh.vertices
    fig = plt.figure(figsize=(8, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot_trisurf(p[:, 0], p[:, 1], p[:, 2], triangles=mesh.faces, color="tab:green",
                    linewidth=0.05, edgecolor="0.3", shade=True)
    lo, hi = _cube_limits(p)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_title(title)
    with atomic_write(path_png, "wb") as fh:
        fig.savefig(fh, format="png", dpi=dpi)
    plt.close(fig)
