"""Normalized leaf templates: a fitted leaf as a reusable shape.

Template coordinates
--------------------
The base of the blade (petiole attachment) is at the origin, the midrib runs along +x from
0 to 1 (unit blade length), +y is lateral (the leaf's left when seen from above with the tip
ahead), +z the adaxial normal (the scanned side: scanners view the upper side). Lengths are in
units of the blade length L.

A template keeps its **relief** apart from its **bending**:

* relief: the reduced triangulation in the straightened leaf, vertices (s, t, h) with s the
  arc length along the midrib, t the lateral offset, h the offset along the normal, the
  triangles, the method and (CUB) the vertex gradients (dh/ds, dh/dt);
* bending: the midrib as a curve ``midrib (k, 3)`` sampled at ``bend_s (k,)`` (starting at the
  origin along +x) and the twist of the blade about it ``twist (k,)`` (radians).

Placing a leaf maps (s, t, h) to ``C(s) + t lat(s) + h nor(s)`` along a midrib C with frame
(tangent, lat, nor): the template's own bending (:meth:`LeafTemplate.mesh`), or any other (see
:mod:`leafsurf.library.instance`). A plane-frame template's bending is a straight line and
its midrib's arch is in the relief, h0(s) = h(s, 0); placing counts the smoothed arch
(:attr:`LeafTemplate.midrib_arch`) as bending too, so ``bending='remove'`` is a straight,
untwisted leaf whatever the frame.

File format (JSON, readable without leafsurf)
---------------------------------------------
``{"format": "leafsurf-template", "version": 1, "species", "method", "relief": {"vertices",
"triangles", "gradients"}, "bending": {"s", "midrib", "twist"}, "outline", "width_profile",
"area", "length", "width", "petiole_length", "units", "source", "accuracy", "rule", "frame",
"license", "attribution", "stats"}``, each required, and the optional ``"plant", "label",
"rank", "metadata"`` (where the leaf came from a labelled whole plant: see
:mod:`leafsurf.scans.labelled`; files without them load with None and ``{}``). A file of
another version is refused with :class:`leafsurf.FormatError`.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from .._atomic import (FieldError, atomic_write, check_document, field_integer, field_number,
                       field_object, field_rows, field_text, finite_json, json_excerpt,
                       read_json)
from .._errors import FittingError, FormatError
from .._validate import FrozenArrays, check_resolution, freeze_arrays
from ..scans.cloud import MAX_COORDINATE

__all__ = ["LeafTemplate", "template_from_fit", "load_template", "TEMPLATE_FORMAT",
           "TEMPLATE_VERSION", "transport_frames", "planar_bending", "POSES", "midrib_arch"]

TEMPLATE_FORMAT = "leafsurf-template"
#: refinement of CUB triangles at which the stored blade area is measured
AREA_RESOLUTION = 4
TEMPLATE_VERSION = 1

ANDO_LICENSE = ("MIT License, Copyright (c) 2020 oceam (scan data from "
                "oceam/LeafSurfaceReconstruction)")
ANDO_ATTRIBUTION = ("Ando, R., Ozasa, Y. & Guo, W. (2021). Robust Surface Reconstruction of "
                    "Plant Leaves from 3D Point Clouds. Plant Phenomics, 2021, 3184185. "
                    "doi:10.34133/2021/3184185")

PRBONN_LICENSE = ("MIT License, Copyright (c) 2020 Nived Chebrolu, Federico Magistri, Thomas "
                  "Läbe, and Cyrill Stachniss, University of Bonn (scan data from "
                  "PRBonn/4d_plant_registration)")
PRBONN_ATTRIBUTION = ("Chebrolu, N., Magistri, F., Läbe, T. & Stachniss, C. (2021). "
                      "Registration of spatio-temporal point clouds of plants for "
                      "phenotyping. PLoS ONE 16(2): e0247243")
#: scan file name part -> (license, attribution) of the shared scans' sources
_KNOWN_SOURCES = {"_ando_": (ANDO_LICENSE, ANDO_ATTRIBUTION),
                  "_4dplantreg_": (PRBONN_LICENSE, PRBONN_ATTRIBUTION)}


def transport_frames(curve: np.ndarray, twist: np.ndarray | None = None,
                     n0=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, ...]:
    """Frames along a polyline: tangent, lateral and normal (each (k, 3)), rotation-minimizing
    (double reflection, Wang et al. 2008) from the normal ``n0`` (made perpendicular to the
    first tangent) at the first sample, then rotated about the tangent by ``twist``
    (radians, (k,))."""
    from ..fitting.midrib import _transport

    c = np.asarray(curve, float)
    d = np.gradient(c, axis=0)
    tan = d / np.linalg.norm(d, axis=1, keepdims=True)
    n = np.asarray(n0, float)
    n = n - (n @ tan[0]) * tan[0]
    nor = _transport(tan, c, n / np.linalg.norm(n))
    lat = np.cross(nor, tan)
    if twist is not None:
        a = np.asarray(twist, float)[:, None]
        lat, nor = np.cos(a) * lat + np.sin(a) * nor, -np.sin(a) * lat + np.cos(a) * nor
    return tan, lat, nor


@dataclass(frozen=True, eq=False)
class LeafTemplate(FrozenArrays):
    """A normalized leaf shape (see the module docstring for the coordinates).

    Its arrays are read-only copies of those it was made with (its surface and instances
    are cached from them): make a changed template with :func:`dataclasses.replace`.

    Attributes
    ----------
    species : str
    method : {'lin', 'cub'}
    vertices : (v, 3) float
        Relief vertices (s, t, h), units of the blade length.
    triangles : (m, 3) int
        Counter-clockwise in (s, t).
    gradients : (v, 2) float or None
        CUB vertex gradients (dh/ds, dh/dt).
    bend_s : (k,) float
        Arc length of the midrib samples, 0 to 1.
    midrib : (k, 3) float
        The measured midrib, template coordinates (starts at the origin along +x).
    twist : (k,) float
        Twist of the blade about the midrib, radians.
    outline : (b, 2) float
        Blade outline in (s, t), counter-clockwise.
    width_profile : (j, 2) float
        Columns (s, width): the blade's width across t at s, units of the blade length.
    area : float
        Blade area of the fitted surface with its measured bending (the leaf as scanned), in
        units of the blade length squared: ``mesh(resolution=AREA_RESOLUTION).area`` for
        CUB, the reduced triangulation's area for LIN.
    length, width : float
        The original blade length and maximum width, in ``units``.
    petiole_length : float
        Petiole length in units of the blade length (0 when none was scanned).
    plant : str or None
        File name of the whole-plant scan the leaf was cut from (None for a single-leaf scan).
    label : int or None
        The leaf's organ label in that scan.
    rank : int or None
        Rank of the leaf on its plant, 1 the lowest insertion along the stem (None if unknown).
    metadata : dict
        Free-form plant metadata (``genotype``, ``treatment``, ``day``, ...: str values, or
        numbers in a file written by hand), e.g. from the plant file's name.
    """

    species: str
    method: str
    vertices: np.ndarray
    triangles: np.ndarray
    gradients: np.ndarray | None
    bend_s: np.ndarray
    midrib: np.ndarray
    twist: np.ndarray
    outline: np.ndarray
    width_profile: np.ndarray
    area: float
    length: float
    width: float
    petiole_length: float = 0.0
    units: str | None = None
    source: str | None = None
    accuracy: float | None = None
    rule: str | None = None
    frame: str = "plane"
    license: str = ""
    attribution: str = ""
    stats: dict = field(default_factory=dict)
    plant: str | None = None
    label: int | None = None
    rank: int | None = None
    metadata: dict = field(default_factory=dict)

    #: the array attributes, read-only copies (the surface and instances are cached from them)
    _ARRAYS = ("vertices", "triangles", "gradients", "bend_s", "midrib", "twist", "outline",
               "width_profile")

    def __post_init__(self) -> None:
        freeze_arrays(self, self._ARRAYS, {name: np.int64 if name == "triangles" else float
                                           for name in self._ARRAYS})


    def __repr__(self) -> str:
        units = f" {self.units}" if self.units else ""
        where = "".join(f", {k} {v}" for k, v in (("plant", self.plant), ("label", self.label),
                                                   ("rank", self.rank)) if v is not None)
        return (f"<LeafTemplate {self.species!r} {self.method.upper()}, {self.frame} frame: "
                f"{len(self.vertices)} vertices, {len(self.triangles)} triangles, length "
                f"{self.length:.4g}{units} x width {self.width:.4g}{units}{where}>")

    # ------------------------------------------------------------------ evaluation
    @cached_property
    def surface(self):
        """h = f(s, t), a scipy-style callable (NaN outside the outline) with ``gradient``:
        LIN, or CUB (Clough-Tocher) linear over the triangles a fill added
        (``stats['filled']['first_triangle']`` on, :mod:`leafsurf.library.fill`)."""
        from ..fitting.interpolate import CloughTocherInterpolant, LinearInterpolant

        st = self.vertices[:, :2]
        h = self.vertices[:, 2]
        if self.method == "lin":
            return LinearInterpolant(st, h, self.triangles)
        f = CloughTocherInterpolant(st, h, self.triangles, self.gradients, edge_rule="mean")
        first = (self.stats.get("filled") or {}).get("first_triangle")
        if first is not None:
            # the gaps filled in the template (:mod:`leafsurf.library.fill`) are linear: no
            # cubic overshoot of far-apart data gradients across them
            f.control[int(first):] = _linear_control(h[self.triangles[int(first):]])
        return f

    def __call__(self, s, t=None):
        """The relief height h(s, t) (units of the blade length)."""
        return self.surface(s, t) if t is not None else self.surface(s)

    @property
    def aspect(self) -> float:
        """Maximum width over length."""
        return float(self.width / self.length) if self.length else float("nan")

    @cached_property
    def midrib_arch(self) -> tuple[np.ndarray, np.ndarray]:
        """The arch of the midrib's relief height: samples ``(s (k,), a (k,))``.

        h0(s) = h(s, 0), the relief on the midrib, smoothed (:func:`midrib_arch`): the
        large-scale rise and fall of the midrib that a plane-frame fit keeps in the relief.
        Placing a leaf counts it as bending (removed by ``bending='remove'``, scaled by a
        factor); the rest of h0, and every section's relief relative to it, is shape.
        """
        lo = min(float(self.vertices[:, 0].min()), 0.0) - 1e-3
        hi = max(float(self.vertices[:, 0].max()), 1.0) + 1e-3
        s = np.linspace(lo, hi, ARCH_SAMPLES)
        h0 = np.asarray(self(s, np.zeros_like(s)), float)
        return s, midrib_arch(s, h0)

    @cached_property
    def midrib_length(self) -> float:
        """Arc length of the placed midrib, units of the blade length :attr:`length`.

        The midrib as :func:`leafsurf.library.instance.instance` carries it, the arch of its
        relief included (the points ``(s, 0, a(s))``, s from 0 to 1, with the measured
        bending); every bending, bend, twist and curl keeps this length. ``length`` (and the
        ``length`` of an instance) is the chord from base to tip for a plane-frame template
        and the measured midrib's arc for a midrib-frame one, so an instance of ``length`` L
        has a midrib ``midrib_length * L`` long: 0.9996-1.126 on the bundled templates.
        """
        s, a = self.midrib_arch
        k = (s >= 0.0) & (s <= 1.0)
        s = np.concatenate([[0.0], s[k], [1.0]])
        a = np.interp(s, *self.midrib_arch)
        pts = self.bend_points(np.column_stack([s, np.zeros_like(s), a]))
        return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())

    @cached_property
    def frames(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tangent, lateral, normal) of the measured bending at ``bend_s``, each (k, 3)."""
        return transport_frames(self.midrib, self.twist)

    # ------------------------------------------------------------------ meshing
    def flat_mesh(self, *, resolution: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The relief as (points (p, 3) of (s, t, h), faces (f, 3)), before any bending.

        LIN: the reduced triangulation itself (``resolution`` ignored unless given). CUB: every
        triangle split into ``resolution**2`` (default 4) and the cubic evaluated there, so
        the mesh is smooth. Shared vertices are merged.
        """
        resolution = check_resolution(resolution)
        if self.method == "lin" and resolution is None:
            return self.vertices.copy(), self.triangles.copy()
        from ..fitting.triangulation import subdivide

        r = 4 if resolution is None else resolution
        pts, faces, tri_of = subdivide(self.vertices[:, :2], self.triangles, r)
        h = self.surface._eval(tri_of, pts[:, 0].copy(), pts[:, 1].copy())
        key = np.round(pts / 1e-12).astype(np.int64)
        _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
        return np.column_stack([pts[first], h[first]]), inv.ravel()[faces]

    def bend_points(self, sth: np.ndarray, *, bending: str | float = "keep") -> np.ndarray:
        """Map relief points (s, t, h) to template coordinates with the measured bending
        (``'keep'``: the leaf as scanned), none (``'remove'``: the straightened leaf, its
        midrib a straight line along +x of the measured midrib's length, the arch of the
        midrib's relief height included, see :mod:`leafsurf.library.instance`) or the
        bending scaled by a factor (0 = remove, 1 = keep)."""
        sth = np.asarray(sth, float)
        if isinstance(bending, str) and bending not in ("keep", "remove"):
            raise ValueError(f"bending: {bending!r} is not one of 'keep', 'remove' or a factor")
        if bending != "keep":
            from .instance import _deform

            flat, _ = self.flat_mesh(resolution=2 if self.method == "cub" else None)
            xyz, _ = _deform(self, np.vstack([flat, sth]), width_scale=1.0, bend=0.0,
                             profile="uniform", bending=bending, twist=0.0, curl=0.0)
            return xyz[len(flat):]
        tan, lat, nor = self.frames
        s = np.clip(sth[:, 0], self.bend_s[0], self.bend_s[-1])
        c = np.column_stack([np.interp(s, self.bend_s, self.midrib[:, j]) for j in range(3)])
        # beyond the ends the midrib continues straight along its end tangents
        over = sth[:, 0] - s
        c += over[:, None] * np.where((over > 0)[:, None], tan[-1], tan[0])
        ln = np.column_stack([np.interp(s, self.bend_s, lat[:, j]) for j in range(3)])
        nn = np.column_stack([np.interp(s, self.bend_s, nor[:, j]) for j in range(3)])
        return c + sth[:, 1:2] * ln + sth[:, 2:3] * nn

    def mesh(self, *, resolution: int | None = None, bending: str | float = "keep"):
        """The template as a :class:`trimesh.Trimesh` in template coordinates (unit length),
        with vertex normals and UVs (:meth:`uv`: u = s, the midrib at v = 0.5); ``bending`` as in
        :meth:`bend_points` (anything but ``'keep'`` is
        :func:`leafsurf.library.instance.instance` at unit length with no extra
        deformation)."""
        import trimesh

        pts, faces = self.flat_mesh(resolution=resolution)
        if bending == "keep":
            xyz = self.bend_points(pts)
        else:
            if isinstance(bending, str) and bending != "remove":
                raise ValueError(f"bending: {bending!r} is not one of 'keep', 'remove' or a "
                                 f"factor")
            from .instance import _deform

            xyz, _ = _deform(self, pts, width_scale=1.0, bend=0.0, profile="uniform",
                             bending=bending, twist=0.0, curl=0.0)
        m = trimesh.Trimesh(xyz, faces, process=False)
        m.visual = trimesh.visual.TextureVisuals(uv=self.uv(pts))
        return m

    @cached_property
    def _half_span(self) -> float:
        """The largest ``|t|`` of the relief and the outline (units of the blade length)."""
        return max(float(np.abs(self.vertices[:, 1]).max()),
                   float(np.abs(self.outline[:, 1]).max()), 1e-12)

    def uv(self, sth: np.ndarray) -> np.ndarray:
        """Texture coordinates (p, 2) in [0, 1] of relief points ``sth`` (p, >= 2):
        u = s (clipped to [0, 1]: the relief reaches a little beyond the blade's ends), v =
        ``0.5 + t / (2 max |t|)``, the midrib at v = 0.5 and the farther margin at 0 or 1."""
        sth = np.asarray(sth, float)
        return np.column_stack([np.clip(sth[:, 0], 0.0, 1.0),
                                np.clip(0.5 + sth[:, 1] / (2.0 * self._half_span), 0.0, 1.0)])

    def instance(self, length: float = 1.0, **options):
        """This leaf scaled to ``length`` and bent, twisted, curled: see
        :func:`leafsurf.library.instance.instance` (cached; the mesh returned is shared and
        read-only unless ``copy=True``)."""
        from .instance import instance

        return instance(self, length, **options)

    # ------------------------------------------------------------------ file
    def to_dict(self) -> dict:
        """The JSON document; the whole-plant fields only where set (so single-leaf templates
        are written as before)."""
        d = {
            "format": TEMPLATE_FORMAT, "version": TEMPLATE_VERSION,
            "species": self.species, "method": self.method,
            "relief": {"vertices": self.vertices.tolist(), "triangles": self.triangles.tolist(),
                       "gradients": None if self.gradients is None else self.gradients.tolist()},
            "bending": {"s": self.bend_s.tolist(), "midrib": self.midrib.tolist(),
                        "twist": self.twist.tolist()},
            "outline": self.outline.tolist(), "width_profile": self.width_profile.tolist(),
            "area": self.area, "length": self.length, "width": self.width,
            "petiole_length": self.petiole_length, "units": self.units, "source": self.source,
            "accuracy": self.accuracy, "rule": self.rule, "frame": self.frame,
            "license": self.license, "attribution": self.attribution, "stats": self.stats,
        }
        if (self.plant, self.label, self.rank) != (None, None, None) or self.metadata:
            d.update(plant=self.plant, label=self.label, rank=self.rank,
                     metadata=dict(self.metadata))
        return d

    @classmethod
    def from_dict(cls, d: dict, *, path: str | None = None) -> "LeafTemplate":
        where = check_document(
            d, format=TEMPLATE_FORMAT, version=TEMPLATE_VERSION, path=path, what="template",
            fields=("species", "method", "relief", "bending", "outline", "width_profile",
                    "area", "length", "width", "petiole_length", "units", "source", "accuracy",
                    "rule", "frame", "license", "attribution", "stats"))
        for part in ("relief", "bending"):
            if not isinstance(d.get(part), dict):
                raise FormatError(f"{where}malformed template: {part!r} must be an object "
                                  f"(JSON {{...}}), got {json.dumps(d.get(part))[:40]}")
        missing = [f"relief.{k}" for k in ("vertices", "triangles", "gradients")
                   if k not in d["relief"]]
        missing += [f"bending.{k}" for k in ("s", "midrib", "twist")
                    if k not in d["bending"]]
        if missing:
            raise FormatError(f"{where}missing field(s) {', '.join(missing)}")
        try:
            r, b = d["relief"], d["bending"]
            tmpl = cls(
                species=field_text(d["species"], "species"), method=d["method"],
                vertices=field_rows(r["vertices"], "relief.vertices", 3),
                triangles=field_rows(r["triangles"], "relief.triangles", 3, integer=True),
                gradients=None if r["gradients"] is None
                else field_rows(r["gradients"], "relief.gradients", 2),
                bend_s=field_rows(b["s"], "bending.s", None),
                midrib=field_rows(b["midrib"], "bending.midrib", 3),
                twist=field_rows(b["twist"], "bending.twist", None),
                outline=field_rows(d["outline"], "outline", 2),
                width_profile=field_rows(d["width_profile"], "width_profile", 2),
                area=field_number(d["area"], "area"),
                length=field_number(d["length"], "length"),
                width=field_number(d["width"], "width"),
                petiole_length=field_number(d["petiole_length"], "petiole_length"),
                units=_units(d["units"]), source=field_text(d["source"], "source", none=True),
                accuracy=None if d["accuracy"] is None
                else field_number(d["accuracy"], "accuracy"),
                rule=field_text(d["rule"], "rule", none=True), frame=d["frame"],
                license=field_text(d["license"], "license", empty=True),
                attribution=field_text(d["attribution"], "attribution", empty=True),
                stats=field_object(d["stats"], "stats"),
                plant=field_text(d.get("plant"), "plant", none=True),
                label=field_integer(d.get("label"), "label"),
                rank=field_integer(d.get("rank"), "rank", minimum=1),
                metadata=_metadata(d.get("metadata")))
        except (TypeError, ValueError, KeyError, OverflowError) as exc:   # FieldError too
            raise FormatError(f"{where}malformed template: {exc}") from None
        problem = _template_problem(tmpl)
        if problem:
            raise FormatError(f"{where}malformed template: {problem}")
        return tmpl

    def save(self, path: str | os.PathLike) -> None:
        """Write the template file (JSON), atomically."""
        with atomic_write(path, "w") as fh:
            json.dump(finite_json(self.to_dict()), fh, allow_nan=False)    # NaN -> null


def _units(value) -> str | None:
    """The template's length unit: None or a name :func:`leafsurf.units.length_unit` knows
    (kept as written)."""
    from .._errors import OptionError
    from ..units import length_unit

    if value is not None and not isinstance(value, str):
        raise FieldError(f"units: expected a unit name or null, got {json_excerpt(value)}")
    try:
        length_unit(value)
    except OptionError as exc:
        raise FieldError(str(exc)) from None
    return value


def _metadata(value) -> dict:
    """Plant metadata: an object of names to strings or numbers (None: ``{}``)."""
    if value is None:
        return {}
    value = field_object(value, "metadata")
    for k, v in value.items():
        if isinstance(v, bool) or not isinstance(v, (str, int, float)):
            raise FieldError(f"metadata: {k!r} must be a string or a number, got "
                             f"{json_excerpt(v)}")
    return value


def _linear_control(z: np.ndarray) -> np.ndarray:
    """Clough-Tocher Bezier ordinates (m, 19) of the plane through each triangle's vertex
    heights ``z (m, 3)`` (layout of :mod:`leafsurf.fitting._ct_kernels`): a linear function's
    ordinates are its values at the domain points, barycentric combinations of z."""
    z = np.asarray(z, float)
    c = z.mean(axis=1)                                   # the centroid's value
    nxt, prv = np.roll(z, -1, axis=1), np.roll(z, 1, axis=1)
    a, b = np.roll(z, -1, axis=1), np.roll(z, -2, axis=1)  # micro-triangle k: V(k+1), V(k+2), C
    return np.column_stack([z, (2 * z + nxt) / 3, (2 * z + prv) / 3, (2 * z + c[:, None]) / 3,
                            (a + b + c[:, None]) / 3, (z + 2 * c[:, None]) / 3, c])


#: the frames a template is fitted in
FRAMES = ("plane", "midrib")
#: the largest coordinate, twist (radians) or area a template file may give, in units of the
#: blade length (its own are about 1)
MAX_RELATIVE = 1e6


def _template_problem(t: LeafTemplate) -> str | None:
    """What makes a template unusable (non-finite values, triangle indices out of range,
    degenerate triangles, a midrib that does not start at the origin, sizes that are not
    positive, an unknown frame), or None."""
    if t.method not in ("lin", "cub"):
        return f"method {t.method!r} is not 'lin' or 'cub'"
    arrays = {"relief.vertices": t.vertices, "bending.s": t.bend_s, "bending.midrib": t.midrib,
              "bending.twist": t.twist, "outline": t.outline, "width_profile": t.width_profile}
    if t.gradients is not None:
        arrays["relief.gradients"] = t.gradients
    for name, a in arrays.items():
        bad = int(np.count_nonzero(~np.isfinite(a)))
        if bad:
            return f"{name}: {bad} non-finite value(s) (NaN or inf)"
        if name != "relief.gradients" and a.size and np.abs(a).max() > MAX_RELATIVE:
            what = ("a twist is in radians" if name == "bending.twist" else
                    "template coordinates are in units of the blade length")
            return (f"{name}: values up to {np.abs(a).max():.3g}; {what} (at most "
                    f"{MAX_RELATIVE:g})")
    if not t.area <= MAX_RELATIVE:
        return (f"area: {t.area!r} is over {MAX_RELATIVE:g} (units of the blade length "
                "squared)")
    for name in ("area", "length", "width", "petiole_length"):
        v = getattr(t, name)
        if not np.isfinite(v) or v < 0:
            return f"{name}: {v!r} is not a finite number >= 0"
    for name in ("length", "width"):
        v = getattr(t, name)
        if not 0 < v <= MAX_COORDINATE:            # (a scan's limit: they came from one)
            return f"{name}: {v!r} is not in (0, {MAX_COORDINATE:g}] (template units)"
    if t.frame not in FRAMES:
        return f"frame {t.frame!r} is not one of {', '.join(map(repr, FRAMES))}"
    if t.accuracy is not None and not 0 < t.accuracy <= 1:
        return f"accuracy: {t.accuracy!r} is not a fraction of the z-range in (0, 1]"
    n = len(t.vertices)
    if len(t.triangles) == 0:
        return "relief.triangles: no triangles"
    if n < 3 or t.triangles.min() < 0 or t.triangles.max() >= n:
        return (f"relief.triangles: vertex indices must be in [0, {n - 1}], found "
                f"{int(t.triangles.min())}..{int(t.triangles.max())}")
    if t.gradients is not None and len(t.gradients) != n:
        return f"relief.gradients: {len(t.gradients)} rows for {n} vertices"
    if t.method == "cub" and t.gradients is None:
        return "relief.gradients: a CUB template needs them"
    if not (len(t.bend_s) == len(t.midrib) == len(t.twist)) or len(t.bend_s) < 2:
        return (f"bending: s, midrib and twist have {len(t.bend_s)}, {len(t.midrib)}, "
                f"{len(t.twist)} rows (need the same number, at least 2)")
    if np.any(np.diff(t.bend_s) <= 0):
        return "bending.s: the midrib's arc lengths must increase"
    seg = np.linalg.norm(np.diff(t.midrib, axis=0), axis=1)
    if np.any(seg <= 1e-12 * max(float(seg.max()), 1.0)):
        k = int(np.argmax(seg <= 1e-12 * max(float(seg.max()), 1.0)))
        return (f"bending.midrib: samples {k} and {k + 1} coincide (a midrib needs distinct "
                "points: its direction is undefined)")
    if abs(t.bend_s[0]) > 1e-9 or np.abs(t.midrib[0]).max() > 1e-9:
        return ("bending: the midrib must start at the origin (s = 0, midrib (0, 0, 0)), got "
                f"s {t.bend_s[0]:g} at {np.round(t.midrib[0], 6).tolist()}")
    if len(t.outline) < 3:
        return f"outline: {len(t.outline)} points (need at least 3)"
    if len(t.width_profile) < 2 or np.any(np.diff(t.width_profile[:, 0]) <= 0) \
            or np.any(t.width_profile[:, 1] < 0):
        return ("width_profile: need at least 2 rows (s, width) with s increasing and "
                "widths >= 0")
    from ..fitting.interpolate import _check_nondegenerate

    try:
        _check_nondegenerate(t.vertices[:, :2], t.triangles)
    except ValueError as exc:
        return f"relief.{exc}"
    return None


def load_template(path: str | os.PathLike) -> LeafTemplate:
    """Read a template file."""
    path = os.fspath(path)
    return LeafTemplate.from_dict(read_json(path), path=path)


# ---------------------------------------------------------------------------- from a fit
def _width_profile(outline: np.ndarray, n: int = 41) -> np.ndarray:
    """Width across t of the outline polygon at n stations along s."""
    import shapely

    poly = shapely.Polygon(outline)
    s0, _, s1, _ = poly.bounds
    s = np.linspace(max(s0, 0.0), min(s1, 1.0), n)
    lo, hi = outline[:, 1].min() - 1, outline[:, 1].max() + 1
    w = []
    for si in s:
        cut = poly.intersection(shapely.LineString([(si, lo), (si, hi)]))
        w.append(cut.length)
    return np.column_stack([s, w])


def _centred_base(outline: np.ndarray, base: np.ndarray, tip: np.ndarray, *,
                  strap: bool | None) -> np.ndarray:
    """A strap blade's base point for the plane-frame chord: the outline's extreme point
    ``base`` moved across the chord to the middle of the blade's section at 5 % of the
    length, so the chord (the template's midrib) runs down the middle of the blade and not
    from a corner of an oblique cut. Unchanged for other blades (``strap=None``: decided by
    :func:`leafsurf.library.fill.is_strap`; ``True``: always)."""
    import shapely

    from .fill import is_strap

    ax = tip - base
    L = float(np.linalg.norm(ax))
    if L == 0:
        return base
    ex = ax / L
    ey = np.array([-ex[1], ex[0]])
    st = ((outline - base) @ np.vstack([ex, ey]).T) / L
    if strap is None and not is_strap(_width_profile(st)):
        return base
    cut = shapely.Polygon(st).buffer(0).intersection(
        shapely.LineString([(0.05, st[:, 1].min() - 1), (0.05, st[:, 1].max() + 1)]))
    if cut.is_empty:
        return base
    _, t0, _, t1 = cut.bounds
    return base + 0.5 * (t0 + t1) * L * ey


#: samples of :attr:`LeafTemplate.midrib_arch` over the template's s range
ARCH_SAMPLES = 2049
#: the arch's smoothing, units of the blade length: a running median over ARCH_MEDIAN (it
#: takes out spikes shorter than half of it, e.g. a CUB overshoot at a squared base), then a
#: Gaussian of standard deviation ARCH_SIGMA (the relief's wiggles along the crease)
ARCH_MEDIAN = 0.05
ARCH_SIGMA = 0.004


def midrib_arch(s: np.ndarray, h0: np.ndarray) -> np.ndarray:
    """The arch of a midrib height profile: ``h0`` between its first and last finite values
    (inner NaNs filled by linear interpolation), smoothed by a running median over
    :data:`ARCH_MEDIAN` and a Gaussian of :data:`ARCH_SIGMA` (both in units of s, the blade
    length; mirrored at the ends), held constant beyond them.

    Parameters
    ----------
    s : (k,) float
        Equally spaced midrib positions, units of the blade length.
    h0 : (k,) float
        Relief height on the midrib at ``s`` (NaN where it is outside the outline).

    Returns
    -------
    (k,) float
        The arch a(s), units of the blade length (zeros if h0 has no finite value).
    """
    from scipy.ndimage import gaussian_filter1d, median_filter

    s = np.asarray(s, float)
    h0 = np.asarray(h0, float)
    ok = np.isfinite(h0)
    if not ok.any() or len(s) < 3:
        return np.zeros_like(s)
    # smoothed over the midrib's part inside the outline only, mirrored at its ends (a
    # spike at an end then counts twice, not as the value held beyond it), then held
    # constant beyond
    i0, i1 = np.flatnonzero(ok)[[0, -1]]
    h = np.interp(s[i0:i1 + 1], s[ok], h0[ok])
    ds = (s[-1] - s[0]) / (len(s) - 1)
    size = max(int(round(ARCH_MEDIAN / ds)) | 1, 1)
    a = gaussian_filter1d(median_filter(h, size=size, mode="reflect"), ARCH_SIGMA / ds,
                          mode="reflect")
    return np.interp(s, s[i0:i1 + 1], a)


#: what :func:`template_from_fit` does with the scan's pose (see :func:`planar_bending`)
POSES = ("remove", "keep")


def planar_bending(bend_s: np.ndarray, curve: np.ndarray,
                   twist: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
    """The leaf's own arch, apart from its pose in the scanner.

    A midrib measured in a scan turns three ways: about the blade's lateral axis (the arch:
    the blade bending toward its upper or lower side, its shape), about its normal (a
    sideways swing) and about its tangent (a twist); the last two come mostly from how the
    leaf hung. This keeps the first alone: the body angular velocity of the measured frames
    (:func:`transport_frames` with ``twist``) about the lateral axis, integrated into a
    planar midrib in the template's (x, z) plane with the same arc length, and no twist.

    Parameters
    ----------
    bend_s : (k,) float
        Arc length of the samples, units of the blade length (0 to 1).
    curve : (k, 3) float
        The measured midrib, template coordinates (starting at the origin along +x).
    twist : (k,) float
        The measured twist, radians.

    Returns
    -------
    curve : (k, 3) float
        The planar midrib (y = 0), template coordinates.
    twist : (k,) float
        Zeros.
    pose : dict
        What was taken out: ``sideways`` the measured midrib's largest lateral deviation
        from its arch plane and ``twist_degrees`` the largest |twist|, both in units of the
        blade length / degrees.
    """
    from .instance import _log, _orthonormal

    bs = np.asarray(bend_s, float)
    c = np.asarray(curve, float)
    tan, lat, nor = transport_frames(c, twist)
    fr = _orthonormal(np.stack([tan, lat, nor], axis=2))
    ds = np.diff(bs)
    w = _log(np.einsum("kji,kjl->kil", fr[:-1], fr[1:]))     # rotation vector per interval
    theta = np.concatenate([[0.0], np.cumsum(w[:, 1])])        # pitch about the lateral axis
    mid = 0.5 * (theta[1:] + theta[:-1])
    step = np.column_stack([np.cos(mid), np.zeros_like(mid), -np.sin(mid)]) * ds[:, None]
    planar = np.vstack([np.zeros(3), np.cumsum(step, axis=0)])
    # the measured curve's deviation from the plane through its start spanned by +x and the
    # direction of its largest extent normal to x
    q = c - c[0]
    _, _, vt = np.linalg.svd(q[:, 1:] - q[:, 1:].mean(axis=0), full_matrices=False)
    off = q[:, 1:] @ np.array([-vt[0, 1], vt[0, 0]])
    pose = {"sideways": float(np.ptp(off)),
            "twist_degrees": float(np.degrees(np.abs(np.asarray(twist, float)).max()))}
    return planar, np.zeros(len(bs)), pose


def species_slug(species: str) -> str:
    """Directory name of a species: lower case, runs of other characters than a-z, 0-9 -> '-'.

    >>> species_slug("Sugar beet")
    'sugar-beet'
    """
    slug = re.sub(r"[^a-z0-9]+", "-", str(species).lower()).strip("-")
    if not slug:
        raise ValueError(f"species: {species!r} has no letters or digits")
    return slug


def template_from_fit(fit, *, species: str, license: str | None = None,
                      attribution: str | None = None, base=None,
                      pose: str = "remove", fill: bool | None = None) -> LeafTemplate:
    """Normalize a :class:`leafsurf.fitting.fit.LeafFit` into a template.

    Midrib-frame fits are already in (s, t, h): divided by the blade length L (the midrib's
    arc length up to the outline's tip), with the midrib curve and twist carried into
    template coordinates. Plane-frame fits are
    straightened about the chord between the outline's two extremes along the frame's main
    axis (the base is the one nearer the base :func:`leafsurf.fitting.midrib.find_midrib` detects,
    or the attachment of a petiole the fit left out; ``base`` names it when the ends are
    ambiguous); L is that chord, the projected length;
    the relief is the height field over the plane turned so the chord runs along +x,
    shifted so the base is at the origin; their bending is a straight midrib (the arch stays
    in the relief).

    ``pose='remove'`` (the default) keeps of a midrib-frame fit's bending only the arch in
    the leaf's own plane (:func:`planar_bending`): the sideways swing and the twist it had
    in the scanner are its pose, not its shape, and are recorded in ``stats['scan_pose']``;
    ``pose='keep'`` keeps the measured midrib and twist as they were.

    ``fill`` closes the gaps of the scan in the template (:func:`leafsurf.library.fill.fill_gaps`):
    notches of the margin and a ragged or oblique base, in the relief, and the outline is
    then the filled relief's boundary;
    None (the default) does it for strap blades (:func:`leafsurf.library.fill.is_strap`: no
    petiole, wide at the base, as grass leaves), where the margin is convex at the scale of
    the width and the base as wide as the blade above it. What was filled is recorded in
    ``stats['filled']``.

    Raises
    ------
    FittingError
        A plane-frame fit without its fitted points: one read from a fit file
        (:func:`leafsurf.fitting.fit.load_fit`), which stores the surface but not the
        points the midrib is found from (a midrib-frame fit carries its midrib and is
        normalized from the file alone).
    OptionError
        A species name without letters or digits, an unknown ``pose``.
    """
    from .._errors import OptionError
    from .._validate import check_choice
    from ..fitting.fit import LeafFit

    if not isinstance(fit, LeafFit):
        raise TypeError(f"fit: expected a LeafFit (from fit_leaf), got {type(fit).__name__}")
    if not isinstance(species, str):
        raise OptionError(f"species: expected the species' name (a str), got {species!r}")
    try:
        species_slug(species)
    except ValueError as exc:
        raise OptionError(str(exc)) from None
    check_choice(pose, "pose", POSES)
    scan_pose = None
    from ..fitting.midrib import MidribFrame, find_midrib

    fr = fit.frame
    if isinstance(fr, MidribFrame):
        m = fr.midrib
        # the blade ends where its outline does: a midrib that runs on past the last blade
        # points (over a sparse or folded tip) does not lengthen the leaf
        L = float(min(m.length, fit.outline[:, 0].max()))
        sth = fit.vertices.copy()
        R = np.vstack([m.tangent[0], m.lateral[0], m.normal[0]])
        keep = m.arclength <= L
        s_k = np.append(m.arclength[keep], L) if m.arclength[keep][-1] < L else m.arclength[keep]
        c_k = np.column_stack([np.interp(s_k, m.arclength, m.curve[:, j]) for j in range(3)])
        curve = (c_k - m.curve[0]) @ R.T / L
        bend_s = s_k / L
        twist = np.interp(s_k, m.arclength, np.asarray(m.twist, float))
        if pose == "remove":
            curve, twist, scan_pose = planar_bending(bend_s, curve, twist)
        outline_st = fit.outline / L
        vertices = sth / L
        petiole = float(m.petiole_length) / L
        frame_kind = "midrib"
        grads = fit.gradients
    else:
        if fit.data is None:
            raise FittingError(
                "template_from_fit: a plane-frame fit needs its fitted points (.data) to find "
                "the midrib, and a fit read from a fit file (load_fit) has none; fit the scan "
                f"({fit.source or 'its file'}) again with fit_leaf, or add it with 'leafsurf "
                "library add'")
        local = fit.data
        pet = (fit.extra or {}).get("petiole")
        if base is None and pet and pet["length"] > 0 and "attachment" in pet:
            base = pet["attachment"]               # where the left-out petiole was attached
        mid = find_midrib(fr.to_scan(local), **({} if base is None else {"base": base}))
        # the midrib runs along the frame's main axis, between the outline's extremes along
        # it (robust on roundish blades, where a fitted centre line can wander); the end
        # nearer the detected base is the base
        o = fit.outline
        lo, hi = o[np.argmin(o[:, 0])], o[np.argmax(o[:, 0])]
        bl = fr.to_local(mid.base[None])[0, :2]
        b2, t2 = (lo, hi) if np.linalg.norm(bl - lo) <= np.linalg.norm(bl - hi) else (hi, lo)
        has_petiole = (pet["length"] if pet else float(mid.petiole_length)) > 0
        if fill is not False and not has_petiole:
            b2 = _centred_base(o, b2, t2, strap=fill)
        ax = t2 - b2
        L = float(np.linalg.norm(ax))
        if L == 0:
            raise FittingError("base and tip coincide: no midrib")
        ex = ax / L
        ey = np.array([-ex[1], ex[0]])
        rot = np.vstack([ex, ey])
        h0 = float(fit(b2[0], b2[1])) if np.isfinite(fit(b2[0], b2[1])) else float(
            fit.vertices[np.argmin(np.linalg.norm(fit.vertices[:, :2] - b2, axis=1)), 2])
        st = (fit.vertices[:, :2] - b2) @ rot.T
        vertices = np.column_stack([st, fit.vertices[:, 2] - h0]) / L
        outline_st = ((fit.outline - b2) @ rot.T) / L
        # gradients turn with the (s, t) axes: (dh/ds, dh/dt) = R (dz/dx, dz/dy)
        grads = None if fit.gradients is None else fit.gradients @ rot.T
        bend_s = np.linspace(0.0, 1.0, 21)
        curve = np.column_stack([bend_s, np.zeros_like(bend_s), np.zeros_like(bend_s)])
        twist = np.zeros_like(bend_s)
        petiole = (pet["length"] if pet else float(mid.petiole_length)) / L
        frame_kind = "plane"
    # the relief must be counter-clockwise in (s, t) (a mirrored frame would flip it)
    p = vertices[fit.triangles, :2]
    cross = ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
             - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0]))
    tris = fit.triangles if np.sum(cross) > 0 else fit.triangles[:, [0, 2, 1]]
    from shapely import Polygon

    if not Polygon(outline_st).exterior.is_ccw:
        outline_st = outline_st[::-1].copy()
    wp = _width_profile(outline_st)
    from .fill import boundary_ring, fill_gaps, is_strap

    filled = None
    if fill is None:
        fill = is_strap(wp, petiole)
    if fill:
        vertices, tris, grads, _, filled = fill_gaps(vertices, tris, grads,
                                                     width=float(wp[:, 1].max()))
        # the outline is the filled relief's boundary: the scan's outline has the gaps'
        # notches too, narrower ones than the relief's (its vertices are all the boundary
        # points, the relief's the outline simplified to a point spacing)
        outline_st = vertices[boundary_ring(tris, vertices[:, :2]), :2]
        wp = _width_profile(outline_st)
    src = fit.source
    known = next((v for k, v in _KNOWN_SOURCES.items()
                  if src and k in os.path.basename(src)), ("", ""))
    tmpl = LeafTemplate(
        species=species, method=fit.method, vertices=vertices, triangles=tris, gradients=grads,
        bend_s=bend_s, midrib=curve, twist=twist, outline=outline_st, width_profile=wp,
        area=0.0, length=L, width=float(wp[:, 1].max() * L),
        petiole_length=petiole, units=fit.units, source=os.path.basename(src) if src else None,
        accuracy=fit.accuracy, rule=fit.rule, frame=frame_kind,
        license=license if license is not None else known[0],
        attribution=attribution if attribution is not None else known[1],
        stats={k: fit.stats[k] for k in ("n_points", "n_scan_points", "max_error", "rms_error")
               if k in fit.stats})
    if scan_pose is not None:
        tmpl.stats["scan_pose"] = scan_pose
    if filled is not None:
        tmpl.stats["filled"] = filled
    return replace(tmpl, area=float(tmpl.mesh(resolution=AREA_RESOLUTION if fit.method == "cub"
                                              else None).area))
