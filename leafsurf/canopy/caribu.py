"""CARIBU / Canestra ``.can`` canopy files: labelled triangles, one per line.

The format, as OpenAlea CARIBU reads it (``openalea.caribu.file_adaptor.read_can``) and
writes it (``caribu.triangles_string``)::

    # comment lines start with '#'
    p <n> <label> [<more attributes> ...] 3 x1 y1 z1 x2 y2 z2 x3 y3 z3

``p`` is a polygon (always a triangle here), ``<n>`` the number of attributes that follow
(CARIBU writes ``1``, the label only; graphtal-generated files have ``2``), then the vertex
count ``3`` and the nine world coordinates. CARIBU's reader takes the label as the third field
and the coordinates as the last nine.

Labels (``openalea.caribu.label.Label``) are decimal digit strings read from the right::

    <optical id> <plant: 5 digits> <transparency: 3 digits> <element: 3 digits>

* optical id (any number of digits, >= 1): index of the optical species in the ``.opt``
  file (its ``e`` lines, 1-based) -- leafsurf writes the 1-based index of the leaf's species
  in sorted order, and records the names in ``# leafsurf species <id> <name>`` comments;
* plant (00000-99999): leafsurf writes ``plant_id + 1``;
* transparency (000-999): CARIBU's "leaf_id" field; non-zero means a translucent leaf, zero an
  opaque organ (stem) -- or the soil, when the optical id is 0 too. leafsurf writes ``001``
  for leaves and ``000`` for stems, as CARIBU's own ``encode_label`` does;
* element (000-999): the organ within the plant -- leafsurf writes ``leaf_id + 1`` for
  leaves and ``stem index within the plant + 1`` for stems.

So ``100001001002`` is optical species 1, plant 1, a leaf, element 2 (leafsurf: plant_id 0,
leaf_id 1). Ranks are not representable and are not written. Coordinates are written with 17
significant digits (CARIBU writes ``%.6f``; any float syntax reads back), in the canopy's
units.

Examples
--------
>>> import os, tempfile, trimesh
>>> from leafsurf.canopy.scene import from_interpretations
>>> canopy = from_interpretations([[np.eye(4)] * 2], [trimesh.creation.box()],
...                               positions=[[0, 0, 0]], species="maize")
>>> path = write_can(os.path.join(tempfile.mkdtemp(), "c.can"), canopy)
>>> can = read_can(path)
>>> str(can.labels[0]), can.leaf_id[[0, 12]].tolist(), str(can.species[0])
('100001001001', [0, 1], 'maize')
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .._atomic import atomic_write
from .._errors import FormatError

__all__ = ["write_can", "read_can", "CanTriangles", "encode_label", "decode_label",
           "can_label_problem", "MAX_PLANTS", "MAX_ELEMENTS"]

#: the label's plant field has 5 digits, the element field 3 (plant_id + 1, leaf_id + 1)
MAX_PLANTS = 99999
MAX_ELEMENTS = 999

_SPECIES_COMMENT = re.compile(r"#\s*leafsurf species (\d+) (.*)\Z")


def encode_label(optical_id, plant, transparency, element) -> np.ndarray:
    """CARIBU labels ``<optical><plant:05d><transparency:03d><element:03d>`` (array of str).

    Raises
    ------
    ValueError
        A field out of range (optical id < 0, plant > 99999, transparency or element > 999).
    """
    fields = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, dtype=np.int64))
                                   for a in (optical_id, plant, transparency, element)))
    for a, name, top in zip(fields, ("optical_id", "plant", "transparency", "element"),
                            (None, MAX_PLANTS, MAX_ELEMENTS, MAX_ELEMENTS)):
        if a.size and (a.min() < 0 or (top is not None and a.max() > top)):
            raise ValueError(f"{name}: CARIBU labels need values in [0, {top or 'inf'}], got "
                             f"[{a.min()}, {a.max()}]")
    return np.array([f"{o}{p:05d}{t:03d}{e:03d}" for o, p, t, e in zip(*fields)], dtype=str)


def decode_label(labels) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`encode_label`: (optical_id, plant, transparency, element) arrays."""
    labels = [str(s) for s in np.atleast_1d(labels)]
    bad = [s for s in labels if not s.isdigit() or len(s) < 12]
    if bad:
        raise ValueError(f"labels: expected digit strings of >= 12 characters, got {bad[0]!r}")
    return (np.array([int(s[:-11]) for s in labels], dtype=np.int64),
            np.array([int(s[-11:-6]) for s in labels], dtype=np.int64),
            np.array([int(s[-6:-3]) for s in labels], dtype=np.int64),
            np.array([int(s[-3:]) for s in labels], dtype=np.int64))


def _fmt(tris: np.ndarray, labels: np.ndarray) -> str:
    flat = tris.reshape(-1, 9)
    return "".join(f"p 1 {lab} 3 " + " ".join(repr(float(v)) for v in row) + "\n"
                   for lab, row in zip(labels, flat))


def can_label_problem(canopy, *, stems: bool = True) -> str | None:
    """Why ``canopy`` cannot be written as CARIBU labels (more than :data:`MAX_PLANTS`
    plants, or more than :data:`MAX_ELEMENTS` leaves or stem segments in one plant), with
    what to do; None when it can. Cheap: the labels only, no triangles."""
    plant_id = np.asarray(canopy.plant_id, dtype=np.int64)
    pids = [plant_id]
    if stems and len(canopy.stems):
        pids.append(np.asarray(canopy.stems.plant_id, dtype=np.int64))
    top = max((int(p.max()) for p in pids if len(p)), default=-1)
    if top + 1 > MAX_PLANTS:
        return (f"CARIBU labels hold at most {MAX_PLANTS} plants (a 5-digit field), the "
                f"canopy has plant ids up to {top + 1}; write fewer plants, or another "
                "format (.usdc, .glb, .ply)")
    worst = []
    if len(plant_id):
        leaf_id = np.asarray(canopy.leaf_id, dtype=np.int64)
        k = int(np.argmax(leaf_id))
        worst.append((int(leaf_id[k]) + 1, "leaves", int(plant_id[k])))
    if stems and len(canopy.stems):
        ids, per = np.unique(pids[-1], return_counts=True)
        worst.append((int(per.max()), "stem segments", int(ids[np.argmax(per)])))
    for n, what, plant in worst:
        if n > MAX_ELEMENTS:
            return (f"CARIBU labels hold at most {MAX_ELEMENTS} {what} in one plant (a "
                    f"3-digit element field), plant {plant} has {n}; give fewer leaves per "
                    "plant (a younger --age, or a smaller model), or write another format "
                    "(.usdc, .glb, .ply)")
    return None


def write_can(path: str | os.PathLike, canopy, *, stems: bool = True,
              stem_sections: int = 6) -> Path:
    """Write a canopy's world triangles as a CARIBU ``.can`` file (see the module docstring).

    Parameters
    ----------
    path : str or path-like
        Written atomically.
    canopy : Canopy
    stems : bool
        Also write the stems (frusta of ``stem_sections`` sides, transparency 0).

    Returns
    -------
    pathlib.Path

    Raises
    ------
    ValueError
        More than 99999 plants or 999 leaves (or stem segments) in a plant
        (:func:`can_label_problem`), naming ``path``, before anything is made or written.
    """
    from .scene import stem_mesh
    problem = can_label_problem(canopy, stems=stems)
    if problem:                                  # (before the triangles are made)
        raise ValueError(f"{os.fspath(path)}: {problem}")
    tris, lab = canopy.world_triangles()
    names = sorted(set(canopy.species.tolist()))
    optical = {name: k + 1 for k, name in enumerate(names)}
    opt = np.array([optical[s] for s in lab.species], dtype=np.int64)
    labels = encode_label(opt, lab.plant_id + 1, 1, lab.leaf_id + 1)
    header = ["# CARIBU canopy written by leafsurf: label = <optical species><plant+1:05d>"
              "<transparency:03d><element:03d>",
              f"# units {canopy.units or 'unitless'}"]
    header += [f"# leafsurf species {optical[n]} {n}" for n in names]
    body = _fmt(tris, labels)
    if stems and len(canopy.stems):
        mesh, seg = stem_mesh(canopy.stems, sections=stem_sections)
        pid = canopy.stems.plant_id
        # element = index of the segment within its plant, 1-based
        order = np.argsort(pid, kind="stable")
        first = np.searchsorted(pid[order], pid[order])
        elem = np.empty(len(pid), dtype=np.int64)
        elem[order] = np.arange(len(pid)) - first + 1
        # a stem takes the optical species of its plant's leaves (1 if it has none)
        plant_opt = dict(zip(canopy.plant_id.tolist(), (optical[s] for s in canopy.species)))
        stem_opt = np.array([plant_opt.get(int(p), 1) for p in pid], dtype=np.int64)
        body += _fmt(np.asarray(mesh.triangles), encode_label(
            stem_opt[seg], pid[seg] + 1, 0, elem[seg]))
    with atomic_write(path) as fh:
        fh.write("\n".join(header) + "\n" + body)
    return Path(path)


class CanTriangles(NamedTuple):
    """The triangles of a ``.can`` file and their decoded labels (all (m,) arrays).

    Attributes
    ----------
    triangles : (m, 3, 3) float
    labels : (m,) str
        As in the file.
    optical_id, plant, transparency, element : (m,) int
        CARIBU's label fields.
    is_leaf : (m,) bool
        ``transparency != 0``.
    plant_id, leaf_id : (m,) int
        leafsurf's ids (``plant - 1``, ``element - 1``).
    species : (m,) str
        From the ``# leafsurf species`` comments, else the optical id as text.
    """

    triangles: np.ndarray
    labels: np.ndarray
    optical_id: np.ndarray
    plant: np.ndarray
    transparency: np.ndarray
    element: np.ndarray
    is_leaf: np.ndarray
    plant_id: np.ndarray
    leaf_id: np.ndarray
    species: np.ndarray


def read_can(path: str | os.PathLike) -> CanTriangles:
    """Read a ``.can`` file (CARIBU's or leafsurf's).

    Raises
    ------
    FormatError
        A line that is not ``p <n> <label> ... 3 <9 numbers>``, naming file and line.
    """
    species_names: dict[int, str] = {}
    labels, coords = [], []
    with open(path, encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, 1):
            line = line.strip()
            if not line:
                continue
            if line.startswith("#"):
                m = _SPECIES_COMMENT.match(line)
                if m:
                    species_names[int(m.group(1))] = m.group(2)
                continue
            fields = line.split()
            try:
                if len(fields) < 13 or fields[0] != "p" or int(fields[-10]) != 3:
                    raise ValueError
                n_attr = int(fields[1])
                if n_attr < 1 or 2 + n_attr != len(fields) - 10:
                    raise ValueError
                xyz = [float(v) for v in fields[-9:]]
            except (ValueError, IndexError):
                raise FormatError(f"{path}, line {lineno}: expected 'p <n> <label> ... 3 "
                                  f"x1 y1 z1 x2 y2 z2 x3 y3 z3', got {line[:80]!r}") from None
            labels.append(fields[2])
            coords.append(xyz)
    tris = np.array(coords, dtype=float).reshape(-1, 3, 3)
    labels_arr = np.array(labels, dtype=str)
    try:
        opt, plant, transp, elem = decode_label(labels_arr) if labels else (
            np.zeros(0, np.int64),) * 4
    except ValueError as exc:
        raise FormatError(f"{path}: {exc}") from None
    species = np.array([species_names.get(int(o), str(int(o))) for o in opt], dtype=str)
    return CanTriangles(tris, labels_arr, opt, plant, transp, elem, transp != 0, plant - 1,
                        elem - 1, species)
