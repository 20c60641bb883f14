"""Exporters: leaf meshes to PlantGL ``.geom``, USD, glTF, PLY, OBJ and STL.

Every writer takes a path and *items*: one :class:`trimesh.Trimesh`, a :class:`SceneItem`, or a
sequence of either. A mesh carries vertex normals and, optionally, UVs in ``mesh.visual.uv``
(normalized leaf coordinates). Coordinates are written as given, in the mesh's units and frame
(for L-Py surfaces: leaf base at the origin, midrib along +Z, width along ±Y, upper side +X).

There is one explicit registry of writers, suffix -> function; :func:`write` picks one by the
path's suffix and :func:`writers` lists them (for the CLI and the docs). Every writer writes to
a temporary file in the target's directory and moves it onto the target with :func:`os.replace`,
so a failed write leaves nothing half-written.

Examples
--------
>>> sorted(writers())[:3]
['.geom', '.glb', '.obj']
"""

from __future__ import annotations

import contextlib
import importlib
import os
import re
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator, NamedTuple, Sequence, Union

import numpy as np
import trimesh

from .._atomic import remove_stale_temporaries, temporary_prefix
from .._errors import LeafsurfError
from .._validate import check_array

__all__ = [
    "SceneItem",
    "MeshArrays",
    "UnsupportedFormatError",
    "DEFAULT_COLOR",
    "as_items",
    "mesh_arrays",
    "sanitize_name",
    "unique_names",
    "write",
    "items_units",
    "leaf_info",
    "writers",
    "get_writer",
]

#: default leaf colour, linear RGB in [0, 1]
DEFAULT_COLOR: tuple[float, float, float] = (0.2, 0.5, 0.1)


class UnsupportedFormatError(LeafsurfError, ValueError):
    """No writer is registered for a path's suffix; the message lists the supported ones."""


@dataclass(frozen=True)
class SceneItem:
    """One named leaf mesh of a scene.

    Parameters
    ----------
    name : str
        Any text; writers sanitize it to an identifier and keep names unique.
    mesh : trimesh.Trimesh
        Triangles in scene units, with vertex normals and optional UVs.
    color : (3,) float
        Linear RGB in [0, 1].
    id : int or None
        Shape id (PlantGL ``Shape.id``; L-Py uses the module index). ``None``: the item's
        position in the scene.
    """

    name: str
    mesh: trimesh.Trimesh
    color: tuple[float, float, float] = DEFAULT_COLOR
    id: int | None = None


Items = Union[trimesh.Trimesh, SceneItem, Sequence[Union[trimesh.Trimesh, SceneItem]]]


class MeshArrays(NamedTuple):
    """The arrays a writer needs from one mesh (all float64 / int64, C-contiguous).

    Attributes
    ----------
    points : (n, 3) float
        Vertex positions, mesh units.
    triangles : (m, 3) int
        Vertex indices, counter-clockwise seen from the side the normals point to.
    normals : (n, 3) float
        Unit vertex normals.
    uvs : (n, 2) float or None
        Texture coordinates (normalized leaf coordinates), if the mesh has them.
    """

    points: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray | None


def as_items(items: Items) -> list[SceneItem]:
    """Normalize a mesh, an item or a sequence of them to a list of :class:`SceneItem`.

    Bare meshes are named ``leaf`` (a single one) or ``leaf_<i>``; missing ids become the
    position ``i`` in the list. Colours are checked to be 3 floats in [0, 1].

    Raises
    ------
    TypeError
        For anything else than meshes and items.
    ValueError
        For an empty scene or a bad colour.
    """
    if isinstance(items, (trimesh.Trimesh, SceneItem)):
        items = [items]
    items = list(items)
    if not items:
        raise ValueError("items: expected at least one mesh, got an empty sequence")
    out = []
    for i, item in enumerate(items):
        if isinstance(item, trimesh.Trimesh):
            item = SceneItem("leaf" if len(items) == 1 else f"leaf_{i}", item)
        if not isinstance(item, SceneItem):
            raise TypeError(f"items[{i}]: expected trimesh.Trimesh or SceneItem, "
                            f"got {type(item).__name__}")
        if not isinstance(item.mesh, trimesh.Trimesh):
            raise TypeError(f"items[{i}].mesh: expected trimesh.Trimesh, "
                            f"got {type(item.mesh).__name__}")
        color = check_array(item.color, f"items[{i}].color", (3,))
        if np.any(color < 0) or np.any(color > 1):
            raise ValueError(f"items[{i}].color: expected values in [0, 1], got {tuple(color)}")
        out.append(SceneItem(str(item.name), item.mesh, tuple(float(c) for c in color),
                             i if item.id is None else int(item.id)))
    return out


def mesh_arrays(mesh: trimesh.Trimesh, name: str = "mesh") -> MeshArrays:
    """The checked arrays of ``mesh``: points, triangles, unit vertex normals, UVs or None.

    Vertex normals are those stored on the mesh, or trimesh's area-weighted ones.

    Raises
    ------
    ValueError
        Empty mesh, non-finite values, indices out of range or UVs of the wrong shape.
    """
    points = check_array(mesh.vertices, f"{name}.vertices", (None, 3))
    triangles = check_array(mesh.faces, f"{name}.faces", (None, 3), dtype=np.int64)
    if len(points) == 0 or len(triangles) == 0:
        raise ValueError(f"{name}: expected a mesh with vertices and faces, got "
                         f"{len(points)} vertices and {len(triangles)} faces")
    if triangles.min() < 0 or triangles.max() >= len(points):
        raise ValueError(f"{name}.faces: indices must be in [0, {len(points) - 1}]")
    normals = check_array(mesh.vertex_normals, f"{name}.vertex_normals", (len(points), 3))
    uv = getattr(mesh.visual, "uv", None)
    uvs = None if uv is None else check_array(uv, f"{name}.visual.uv", (len(points), 2))
    return MeshArrays(np.ascontiguousarray(points), np.ascontiguousarray(triangles),
                      np.ascontiguousarray(normals), uvs)


# --- names -----------------------------------------------------------------------------------

_IDENTIFIER = re.compile(r"[a-zA-Z_][0-9a-zA-Z_]*\Z")


def sanitize_name(name: str, *, reserved: Iterable[str] = (), default: str = "leaf") -> str:
    """Turn ``name`` into an identifier ``[a-zA-Z_][0-9a-zA-Z_]*`` (PlantGL and USD names).

    Every other character becomes ``_``; a leading digit gets a ``_`` prefix; an empty name
    becomes ``default``; a name in ``reserved`` (keywords) gets a ``_`` suffix.

    Examples
    --------
    >>> sanitize_name("leaf-1 (left)")
    'leaf_1__left_'
    >>> sanitize_name("3rd"), sanitize_name(""), sanitize_name("Shape", reserved={"Shape"})
    ('_3rd', 'leaf', 'Shape_')
    """
    out = re.sub(r"[^0-9a-zA-Z_]", "_", str(name))
    if not out:
        out = default
    if out[0].isdigit():
        out = "_" + out
    reserved = set(reserved)
    while out in reserved:
        out += "_"
    assert _IDENTIFIER.match(out)
    return out


def unique_names(names: Iterable[str], *, reserved: Iterable[str] = (),
                 taken: set[str] | None = None) -> list[str]:
    """Sanitize ``names`` and make them unique by appending ``_2``, ``_3``, ...

    Parameters
    ----------
    names : iterable of str
    reserved : iterable of str
        Keywords a name may not equal.
    taken : set of str, optional
        Names already in use; updated in place with the new ones.

    Examples
    --------
    >>> unique_names(["a-b", "a_b", "a_b"])
    ['a_b', 'a_b_2', 'a_b_3']
    """
    reserved = set(reserved)
    taken = set() if taken is None else taken
    out = []
    for name in names:
        base = sanitize_name(name, reserved=reserved)
        new, k = base, 1
        while new in taken or new in reserved:
            k += 1
            new = f"{base}_{k}"
        taken.add(new)
        out.append(new)
    return out


# --- atomic writes ---------------------------------------------------------------------------

@contextlib.contextmanager
def _atomic_path(path: str | os.PathLike) -> Iterator[str]:
    """Yield a temporary path next to ``path`` with the same suffix; on success move it onto
    ``path``, on failure remove it (``path`` is left untouched) and re-raise.

    For writers that need a *path* (usd-core picks the format from the suffix). Writers that
    can produce text or bytes use :func:`leafsurf._atomic.atomic_write` instead.
    """
    path = os.fspath(path)
    directory, base = os.path.split(os.path.abspath(path))
    if not os.path.isdir(directory):         # usd-core would silently create it
        raise FileNotFoundError(f"{path}: directory {directory} does not exist")
    suffix = Path(base).suffix
    remove_stale_temporaries(path)
    tmp = os.path.join(directory, f"{temporary_prefix(path)}{uuid.uuid4().hex}.tmp{suffix}")
    try:
        yield tmp
        if not os.path.exists(tmp):
            raise LeafsurfError(f"{path}: the writer produced no file")
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


# --- the writer registry ---------------------------------------------------------------------

class _Writer(NamedTuple):
    module: str          # submodule of leafsurf.export, imported on first use
    function: str
    description: str


#: suffix -> writer. The one list of what leafsurf can write; keep it in sync with the docs.
_WRITERS: dict[str, _Writer] = {
    ".geom": _Writer("geom", "write_geom", "PlantGL text scene (TriangleSet, Material, Shape)"),
    ".usda": _Writer("usd", "write_usd", "USD text layer (UsdGeom.Mesh per leaf)"),
    ".usdc": _Writer("usd", "write_usd", "USD binary crate layer (UsdGeom.Mesh per leaf)"),
    ".usd": _Writer("usd", "write_usd", "USD layer, binary crate (UsdGeom.Mesh per leaf)"),
    ".glb": _Writer("mesh", "write_mesh", "glTF 2.0 binary scene, one node per leaf"),
    ".ply": _Writer("mesh", "write_mesh", "PLY binary mesh, leaves concatenated"),
    ".obj": _Writer("mesh", "write_mesh", "Wavefront OBJ mesh, leaves concatenated, no .mtl"),
    ".stl": _Writer("mesh", "write_mesh", "binary STL triangles, leaves concatenated"),
}


def writers() -> dict[str, str]:
    """Supported suffixes and a one-line description of each, sorted by suffix."""
    return {s: w.description for s, w in sorted(_WRITERS.items())}


def get_writer(suffix: str) -> Callable[..., Path]:
    """The writer function for ``suffix`` (with the dot, any case).

    Raises
    ------
    UnsupportedFormatError
        If no writer is registered; the message lists the supported suffixes.
    """
    entry = _WRITERS.get(suffix.lower())
    if entry is None:
        raise UnsupportedFormatError(
            f"cannot write {suffix or 'files without a suffix'!r}: supported suffixes are "
            + ", ".join(sorted(_WRITERS)))
    module = importlib.import_module(f"{__name__}.{entry.module}")
    return getattr(module, entry.function)


def write(path: str | os.PathLike, items: Items, *, units: str | None = None,
          **kwargs) -> Path:
    """Write ``items`` to ``path`` with the writer registered for its suffix.

    Parameters
    ----------
    path : str or path-like
        Target file; its suffix picks the format (see :func:`writers`).
    items : trimesh.Trimesh, SceneItem or sequence of them
    units : str, optional
        Units of the items' coordinates ('mm', 'cm', 'm', ...; :mod:`leafsurf.units`), the
        same keyword for every format: USD's ``metersPerUnit``, glTF's conversion to metres,
        the units PLY, OBJ and STL are written in (or converted from, with
        ``output_units``); PlantGL's ``.geom`` has no units and ignores it. Default: the
        units the meshes carry (``mesh.metadata['leafsurf']['units']``, which
        :meth:`leafsurf.LeafTemplate.instance` and :meth:`leafsurf.LeafFit.mesh` set).
        Meshes in different units (a leaf in mm and one in inches) are converted to the
        first one's units, so that every leaf keeps its size; meshes that carry units
        mixed with meshes that carry none are refused (their size is unknown): give
        ``units`` to take every coordinate as it is.
    **kwargs
        The writer's own options (e.g. ``precision`` for ``.geom``, ``output_units`` for the
        mesh formats, ``up_axis`` for USD); an option the writer does not have is refused
        with the ones it has.

    Returns
    -------
    pathlib.Path
        The written file.

    Raises
    ------
    OptionError
        An option the format's writer does not take, or ``units`` and USD's
        ``meters_per_unit`` both given.
    LeafsurfError
        Without ``units``: some meshes carry units and others none.
    """
    import inspect

    from .._errors import OptionError

    suffix = Path(path).suffix
    writer = get_writer(suffix)
    options = [name for name in inspect.signature(writer).parameters
               if name not in ("path", "items")]
    unknown = sorted(set(kwargs) - set(options))
    if unknown:
        others = [name for name in options if name != "units"]
        raise OptionError(f"{', '.join(unknown)}: not an option of the {suffix} writer "
                          f"(it takes units{''.join(', ' + name for name in others)})")
    if "meters_per_unit" in kwargs:                      # (USD's own spelling of units)
        if units is not None:
            raise OptionError("units and meters_per_unit: give one of them (both say the "
                              "size of the items' unit)")
    else:
        if units is None:
            items, units = _in_common_units(items)
        if units is not None and "meters_per_unit" in options:
            kwargs["meters_per_unit"] = units
        elif units is not None and "units" in options:
            kwargs["units"] = units
    return writer(path, items, **kwargs)


def leaf_info(mesh, key: str):
    """What a leaf mesh records about itself, ``mesh.metadata['leafsurf'][key]`` (units,
    species, ...: :func:`leafsurf.instance` and ``LeafFit.mesh`` set them), or None."""
    info = (getattr(mesh, "metadata", None) or {}).get("leafsurf")
    return info.get(key) if isinstance(info, dict) else None


def items_units(items: Items) -> str | None:
    """The units the meshes of ``items`` carry (``mesh.metadata['leafsurf']['units']``),
    when every mesh says the same; else None."""
    meshes = [it.mesh if isinstance(it, SceneItem) else it
              for it in ([items] if isinstance(items, (trimesh.Trimesh, SceneItem)) else items)]
    found = {leaf_info(m, "units") for m in meshes}
    return found.pop() if len(found) == 1 else None


def _in_common_units(items: Items) -> tuple[Items, str | None]:
    """``items`` with every mesh in one unit, and that unit: as given when the meshes carry
    the same units (or none), else each mesh scaled to the first mesh's units (a copy, its
    metadata saying the new units). Raises :class:`LeafsurfError` naming the units found
    when some meshes carry units and others none."""
    import dataclasses

    from ..units import meters_per_unit, unit_key

    single = isinstance(items, (trimesh.Trimesh, SceneItem))
    seq = [items] if single else list(items)
    meshes = [it.mesh if isinstance(it, SceneItem) else it for it in seq]
    declared = [leaf_info(m, "units") for m in meshes]
    keys = [unit_key(u) if isinstance(u, str) else None for u in declared]
    if len(set(keys)) <= 1:
        return items, declared[0] if declared else None
    if None in keys:
        found = ", ".join(sorted({k or "none" for k in keys}))
        raise LeafsurfError(f"items: the meshes carry different units ({found}) and some "
                            f"carry none, so their sizes cannot be matched; give units= to "
                            f"write every coordinate as it is")
    target = declared[0]
    mpu = meters_per_unit(target, strict=True)
    out = []
    for it, m, u in zip(seq, meshes, declared):
        factor = meters_per_unit(u, strict=True) / mpu
        if factor != 1.0:
            m = m.copy()
            m.apply_scale(factor)
            m.metadata["leafsurf"] = {**m.metadata["leafsurf"], "units": target}
            it = dataclasses.replace(it, mesh=m) if isinstance(it, SceneItem) else m
        out.append(it)
    return (out[0] if single else out), target
