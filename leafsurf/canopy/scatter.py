"""Scattering in a canopy: leaves reflect and transmit, the soil reflects (Monte Carlo).

Every primary ray of :func:`leafsurf.canopy.light.intercept` (``scatter=True``) is followed
through the canopy. At a leaf it deposits the absorbed share ``w (1 - r - t)`` of its weight
``w`` (an expected-value estimator) and goes on, with the same weight, with probability
``r + t``: reflected (probability ``r``) into the hemisphere it came from, or transmitted
(``t``) into the other, both Lambertian (cosine-weighted about the leaf's normal). A ray that
leaves the canopy downwards meets the soil, a horizontal Lambertian plane at
``z = min(0, lowest point of the scene)`` that absorbs ``1 - soil`` and reflects upwards with
probability ``soil``; a ray leaving upwards escapes. Stems are black. After ``bounces``
scattering events the remaining weight is reported as ``residual``. The estimator is
unbiased; its noise falls as 1/sqrt(rays).

The canopy is isolated, as in :mod:`~leafsurf.canopy.light`: light scattered out of its
bounding box is lost, and the soil reflects only light that reached it through the ray grid.

Optical properties are per species (:class:`Optics`). The defaults :data:`PAR` and
:data:`NIR` are the values commonly used for green leaves and a moderately dark soil in
canopy radiation models: leaf scattering coefficient (r + t) 0.15 in PAR and 0.9 in NIR,
PAR soil reflectance 0.10 (de Pury & Farquhar 1997, Plant Cell Environ. 20:537, Table 3;
Goudriaan 1977, *Crop micrometeorology*, PUDOC, ch. 2), split into reflectance 0.10 and
transmittance 0.05 in PAR and 0.45 / 0.45 in NIR (Jacquemoud & Baret 1990's PROSPECT spectra
of green leaves average about these in 400-700 and 700-1300 nm); NIR soil reflectance 0.25.

Both bands at once, and per species, are a :class:`SpectralOptics`; :func:`read_optics` reads
one from a small CSV (``leafsurf light --optics FILE``)::

    species,band,reflectance,transmittance
    soybean,par,0.08,0.04
    soybean,nir,0.46,0.44
    *,par,0.10,0.05
    soil,par,0.12,

``*`` is every species the file does not name, ``soil`` the ground (its reflectance; the
transmittance is left empty); whatever the file leaves out keeps the defaults above.
"""

from __future__ import annotations

from dataclasses import dataclass

import math
import os

import numpy as np

from .._atomic import read_csv_rows
from .._errors import FormatError

__all__ = ["Optics", "PAR", "NIR", "BANDS", "SpectralOptics", "read_optics", "band_optics",
           "leaf_optics", "face_optics", "trace", "MAX_OPTICS_ROWS"]

_EPS = 1e-7                  # ray offset off a surface, times the scene's size


@dataclass(frozen=True)
class Optics:
    """Hemispherical reflectance and transmittance of a leaf, and the soil's reflectance.

    Parameters
    ----------
    reflectance, transmittance : float
        Leaf, Lambertian, the same on both sides; ``reflectance + transmittance < 1``.
    soil : float
        Soil reflectance, Lambertian, in [0, 1).
    """

    reflectance: float = 0.10
    transmittance: float = 0.05
    soil: float = 0.10

    def __post_init__(self):
        for name in ("reflectance", "transmittance", "soil"):
            v = float(getattr(self, name))
            if not (0.0 <= v < 1.0):
                raise ValueError(f"optics: {name} {v!r} is not in [0, 1)")
        if self.reflectance + self.transmittance >= 1.0:
            raise ValueError(f"optics: reflectance + transmittance = "
                             f"{self.reflectance + self.transmittance:g}, expected < 1")

    @property
    def absorptance(self) -> float:
        """``1 - reflectance - transmittance``."""
        return 1.0 - self.reflectance - self.transmittance


PAR = Optics(0.10, 0.05, 0.10)
NIR = Optics(0.45, 0.45, 0.25)
#: the wavebands, and the literature defaults of each
BANDS = {"par": PAR, "nir": NIR}
MAX_OPTICS_ROWS = 10_000          # rows of an optics file


@dataclass(frozen=True)
class SpectralOptics:
    """Leaf and soil optical properties in both bands, per species.

    Parameters
    ----------
    par, nir : Optics or dict of species name -> Optics
        Each band as :func:`face_optics` takes it: one :class:`Optics` for all leaves, or one
        per species with an optional ``''`` entry for the others (whose ``soil`` is the
        band's soil reflectance). Default :data:`PAR` and :data:`NIR`.

    Examples
    --------
    >>> o = SpectralOptics(nir={"maize": Optics(0.42, 0.40, 0.30)})
    >>> o.band("par").reflectance, o.band("nir")["maize"].transmittance
    (0.1, 0.4)
    """

    par: Optics | dict = PAR
    nir: Optics | dict = NIR

    def band(self, name: str):
        """The optics of band ``name`` ('par' or 'nir')."""
        if name not in BANDS:
            raise ValueError(f"band: expected one of {', '.join(BANDS)}, got {name!r}")
        return getattr(self, name)


def band_optics(optics, band: str):
    """The optics of one band from what the API accepts: ``None`` (the band's defaults), a
    :class:`SpectralOptics`, or an :class:`Optics` / dict of them, which is PAR (NIR then
    takes its defaults)."""
    if band not in BANDS:
        raise ValueError(f"band: expected one of {', '.join(BANDS)}, got {band!r}")
    if isinstance(optics, SpectralOptics):
        return optics.band(band)
    if band == "par":
        return optics
    return None


def _optics_number(cell: str, what: str, where: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        v = float("nan")
    if not math.isfinite(v) or not (0.0 <= v < 1.0):
        raise FormatError(f"{where}: {what} {cell!r} is not a number in [0, 1)")
    return v


def read_optics(path: str | os.PathLike, *, species=None) -> SpectralOptics:
    """Read per-species, per-band optical properties from a CSV (see the module docstring).

    Parameters
    ----------
    path : str or path-like
        Header ``species,band,reflectance,transmittance`` (any order, case-free); one row per
        species and band; band ``par`` or ``nir``; species ``*`` for the species the file does
        not name and ``soil`` for the ground (transmittance empty or 0).
    species : iterable of str, optional
        The canopy's species: a row naming another one is refused (a misspelt name would
        otherwise be silently ignored).

    Returns
    -------
    SpectralOptics
        What the file leaves out keeps :data:`PAR` / :data:`NIR`.

    Raises
    ------
    FormatError
        Naming the file and line: a missing column, an unknown band or species, a value
        outside [0, 1), reflectance + transmittance >= 1, a species and band given twice,
        more than :data:`MAX_OPTICS_ROWS` rows.
    """
    path = str(path)
    rows = read_csv_rows(path, "optics file")
    if not rows:
        raise FormatError(f"{path}, line 1: empty file, expected the header "
                          "species,band,reflectance,transmittance")
    if len(rows) > MAX_OPTICS_ROWS + 1:
        raise FormatError(f"{path}: {len(rows) - 1} rows, more than the limit "
                          f"{MAX_OPTICS_ROWS}")
    header = [h.strip().lower() for h in rows[0]]
    cols = {}
    for name in ("species", "band", "reflectance", "transmittance"):
        if name not in header:
            raise FormatError(f"{path}, line 1: no column {name!r} (header is "
                              f"{', '.join(rows[0])}; expected "
                              "species,band,reflectance,transmittance)")
        cols[name] = header.index(name)
    known = None if species is None else {str(s) for s in species}
    leaves: dict = {b: {} for b in BANDS}
    soil: dict = {}
    seen: dict = {}
    for line, row in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in row):
            continue
        where = f"{path}, line {line}"
        if len(row) > len(header) and any(c.strip() for c in row[len(header):]):
            raise FormatError(f"{where}: {len(row)} fields, the header has {len(header)} "
                              f"({', '.join(header)})")
        if len(row) < len(header):
            row = row + [""] * (len(header) - len(row))
        sp, band = row[cols["species"]].strip(), row[cols["band"]].strip().lower()
        if not sp:
            raise FormatError(f"{where}: empty species (a name, '*' or 'soil')")
        if band not in BANDS:
            raise FormatError(f"{where}: band {row[cols['band']]!r}, expected one of "
                              f"{', '.join(BANDS)}")
        if (sp, band) in seen:
            raise FormatError(f"{where}: {sp} {band} is already given on line "
                              f"{seen[sp, band]}")
        seen[sp, band] = line
        r = _optics_number(row[cols["reflectance"]].strip(), "reflectance", where)
        t_cell = row[cols["transmittance"]].strip()
        if sp == "soil":
            if t_cell and _optics_number(t_cell, "transmittance", where) != 0.0:
                raise FormatError(f"{where}: the soil transmits nothing: leave its "
                                  f"transmittance empty, got {t_cell!r}")
            soil[band] = r
            continue
        t = _optics_number(t_cell, "transmittance", where)
        if r + t >= 1.0:
            raise FormatError(f"{where}: reflectance + transmittance = {r + t:g}, expected "
                              "< 1 (the leaf must absorb something)")
        if known is not None and sp != "*" and sp not in known:
            raise FormatError(f"{where}: species {sp!r} is not in the canopy (its species: "
                              f"{', '.join(sorted(known)) or 'none named'})")
        leaves[band]["" if sp == "*" else sp] = (r, t)
    out = {}
    for band, default in BANDS.items():
        r0, t0 = leaves[band].pop("", (default.reflectance, default.transmittance))
        s0 = soil.get(band, default.soil)
        table = {"": Optics(r0, t0, s0)}
        table.update({sp: Optics(r, t, s0) for sp, (r, t) in leaves[band].items()})
        out[band] = table
    return SpectralOptics(**out)


def leaf_optics(optics, species, default: Optics = PAR) -> tuple[np.ndarray, np.ndarray, float]:
    """Per-leaf reflectance and transmittance from the leaves' species, and the soil's
    reflectance (``optics`` as in :func:`face_optics`; ``default`` for the leaves and soil
    it leaves out)."""
    if optics is None:
        optics = default
    per_species: dict = {}
    if isinstance(optics, Optics):
        default = optics
    elif isinstance(optics, dict):
        for k, v in optics.items():
            if not isinstance(v, Optics):
                raise TypeError(f"optics[{k!r}]: expected Optics, got {type(v).__name__}")
        per_species = dict(optics)
        default = per_species.pop("", default)
    elif optics is not None:
        raise TypeError(f"optics: expected Optics or a dict of them, got "
                        f"{type(optics).__name__}")
    species = np.asarray(species, dtype=str)
    r_leaf = np.full(len(species), default.reflectance)
    t_leaf = np.full(len(species), default.transmittance)
    for name, o in per_species.items():
        sel = species == name
        r_leaf[sel], t_leaf[sel] = o.reflectance, o.transmittance
    return r_leaf, t_leaf, float(default.soil)


def face_optics(optics, scene, default: Optics = PAR) -> tuple[np.ndarray, np.ndarray, float]:
    """Per-triangle reflectance and transmittance (stems 0, 0), and the soil reflectance.

    Parameters
    ----------
    optics : Optics, dict of species name -> Optics, or None
        A dict may hold a ``''`` entry for the leaves of species it does not name; otherwise
        those take ``default``. The soil reflectance is the default entry's (or
        ``default``'s).
    scene : light._Scene
    default : Optics
        The band's defaults (:data:`PAR` or :data:`NIR`).
    """
    r_leaf, t_leaf, soil = leaf_optics(optics, scene.labels["species"], default)
    is_leaf = scene.leaf >= 0
    r = np.where(is_leaf, r_leaf[np.where(is_leaf, scene.leaf, 0)], 0.0)
    t = np.where(is_leaf, t_leaf[np.where(is_leaf, scene.leaf, 0)], 0.0)
    return r, t, soil


def _cosine_directions(normals: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(k, 3) unit vectors, cosine-weighted about each unit normal."""
    k = len(normals)
    u1, u2 = rng.random(k), rng.random(k)
    rad, phi = np.sqrt(u1), 2 * np.pi * u2
    x, y, z = rad * np.cos(phi), rad * np.sin(phi), np.sqrt(np.maximum(1.0 - u1, 0.0))
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    a = np.cross(normals, helper)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(normals, a)
    return x[:, None] * a + y[:, None] * b + z[:, None] * normals


def _unit_normals(tris: np.ndarray) -> np.ndarray:
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(norm > 0, norm, 1.0)


def _flat_caster(lit):
    """Hits on world triangles (Embree or trimesh): element = triangle."""
    tris = lit.scene.triangles
    normals = _unit_normals(tris)

    def cast(o, d):
        tri, ray, loc = lit.intersector.intersects_id(o, d, multiple_hits=False,
                                                      return_locations=True)
        tri, ray = np.asarray(tri, np.int64), np.asarray(ray, np.int64)
        return tri, ray, np.asarray(loc, float), normals[tri]
    return cast, len(tris), lit.scene.leaf < 0


def _instanced_caster(lit):
    """Hits on an instanced scene (the two-level BVH of :mod:`._bvh`): element = instance."""
    from ._bvh import build, cast as bvh_cast
    sc = lit.scene
    bvh = getattr(sc, "_bvh", None)
    if bvh is None:
        bvh = sc._bvh = build(sc)

    def cast(o, d):
        inst, loc, normal, _ = bvh_cast(bvh, o, d)
        ray = np.flatnonzero(inst >= 0)
        return inst[ray], ray, loc[ray], normal[ray]
    return cast, len(sc.inst_proto), sc.inst_leaf < 0


def trace(lit, origins: np.ndarray, directions: np.ndarray, weights: np.ndarray, *,
          r_face: np.ndarray, t_face: np.ndarray, soil: float, bounces: int = 30,
          rng: np.random.Generator) -> dict:
    """Follow rays through the scene with scattering.

    Parameters
    ----------
    lit : light.LitScene
        Its intersector must answer ``intersects_id`` (Embree or trimesh's), or it is an
        'instanced' scene (traced through :mod:`._bvh`; elements are then instances).
    origins, directions : (k, 3) float
        Primary rays, scene units; directions unit vectors.
    weights : (k,) float
        Flux each ray carries (any unit; results are in the same).
    r_face, t_face : (m,) float
        Reflectance and transmittance of each element (triangle, or instance).
    soil : float
        Soil reflectance.
    bounces : int
        Scattering events followed at most.
    rng : numpy.random.Generator

    Returns
    -------
    dict
        Per element (m,): 'first' (flux of the primary rays), 'first_hits' (their count),
        'incident' (all flux reaching it), 'absorbed'; totals 'soil_absorbed',
        'stem_absorbed', 'escaped', 'residual'; 'scattered_rays' traced after the primary.
    """
    if not (0 <= bounces <= 1000):
        raise ValueError(f"bounces: expected 0 to 1000, got {bounces}")
    cast, m, stem = (_instanced_caster if lit.engine == "instanced" else _flat_caster)(lit)
    soil_z = min(0.0, float(lit.lo[2]))
    eps = _EPS * (float(np.linalg.norm(lit.hi - lit.lo)) + 1.0)
    absorptance = 1.0 - r_face - t_face
    out = {"first": np.zeros(m), "first_hits": np.zeros(m, np.int64), "incident": np.zeros(m),
           "absorbed": np.zeros(m), "soil_absorbed": 0.0, "escaped": 0.0, "residual": 0.0,
           "scattered_rays": 0}
    o = np.asarray(origins, dtype=float)
    d = np.asarray(directions, dtype=float)
    w = np.asarray(weights, dtype=float)
    for bounce in range(bounces + 1):
        if len(o) == 0:
            break
        if bounce:
            out["scattered_rays"] += len(o)
        tri, ray, loc, nrm = cast(o, d)
        wl = w[ray]
        if bounce == 0:
            out["first"] += np.bincount(tri, weights=wl, minlength=m)
            out["first_hits"] += np.bincount(tri, minlength=m)
        out["incident"] += np.bincount(tri, weights=wl, minlength=m)
        out["absorbed"] += np.bincount(tri, weights=wl * absorptance[tri], minlength=m)
        # leaves: reflected or transmitted, or absorbed
        u = rng.random(len(tri))
        r, t = r_face[tri], t_face[tri]
        go = u < r + t
        n_in = nrm * -np.sign(np.einsum("ij,ij->i", d[ray], nrm))[:, None]
        side = np.where(u < r, 1.0, -1.0)[go, None] * n_in[go]
        new_d = [_cosine_directions(side, rng)]
        new_o = [loc[go] + eps * side]
        new_w = [wl[go]]
        # misses: the soil below, or the sky
        missed = np.ones(len(o), bool)
        missed[ray] = False
        down = missed & (d[:, 2] < 0)
        out["escaped"] += float(w[missed & ~down].sum())
        wd = w[down]
        out["soil_absorbed"] += float(wd.sum() * (1.0 - soil))
        back = rng.random(len(wd)) < soil
        od, dd = o[down][back], d[down][back]
        s = (soil_z - od[:, 2]) / dd[:, 2]
        up = np.broadcast_to([0.0, 0.0, 1.0], od.shape)
        new_d.append(_cosine_directions(np.ascontiguousarray(up), rng))
        new_o.append(od + s[:, None] * dd + eps * up)
        new_w.append(wd[back])
        o, d, w = np.concatenate(new_o), np.concatenate(new_d), np.concatenate(new_w)
    out["residual"] = float(w.sum())
    out["stem_absorbed"] = float(out["absorbed"][stem].sum())
    return out
