"""Leaf instances: a template scaled to a blade length and bent, twisted and curled.

Frames and units
----------------
Meshes come out in the **template frame** scaled by ``length``: base of the blade at the
origin, midrib along +x, +y lateral (the leaf's left seen from above, tip ahead), +z adaxial
(upper side), in the caller's units. :data:`TEMPLATE_TO_SURFACE` / :func:`to_turtle_frame`
turn this into the PlantGL / L-Py turtle-surface frame (local x = Up, y = -Left, z = Heading).

The deformation (a Cosserat-rod map)
------------------------------------
The template's **bending** is its measured midrib curve and twist (the axis, with frames
R(s)) *and* the arch of its midrib's relief height: a(s), the relief h0(s) = h(s, 0) on the
midrib smoothed (:attr:`~leafsurf.library.template.LeafTemplate.midrib_arch`: a running
median over 5 % and a Gaussian of 0.4 % of the length). A plane-frame fit (all the bundled
maize, soybean and sugar-beet templates but two) has a straight axis and its whole arch in
a(s); a midrib-frame fit has its arch in the axis and a small a(s). The rod runs along
``A(s) = axis(s) + a(s) nor(s)``; its tangent in the frame R is ``g(s) = |A'| P(s) e_x``,
P the pitch of the arch. Each cross-section ``s = const`` is carried rigidly by R: a material
point at spine position s with section offset ``b = (0, t, h - a(s))`` goes to
``M(sigma) + R(sigma) b``. R integrates a body angular velocity ``omega(s) = f * omega_ref(s)
+ (0, bend curvature, 0) + twist rate * g / |g|`` and the pitch becomes ``P^f``, where f
scales the measured bending (1 for ``'keep'``, 0 for ``'remove'``, else the factor); the
midrib M follows R with tangent g. So:

* ``'keep'`` (f = 1) with nothing else is the template as measured, exactly:
  ``axis + t lat + h nor``;
* ``'remove'`` (f = 0) is the **straightened leaf**: its midrib a straight line along +x of
  the arch's length, untwisted, its sections placed as they were about the arch (the rest
  of h0 - a, wiggles of the crease, stays as relief);
  ``bend``, ``twist`` and ``curl`` then act on that straight, untwisted leaf: a twist keeps
  its midrib on the line, a bend turns it in the leaf's own (x, z) plane;
* a factor scales the arch and the measured bending alike (0.5 halves the arch's height).

The midrib keeps its shape in the body frame up to the factor and **its length exactly**.
Curl maps each section's t onto a circular arc (arc length = t). A twist and a bend
together compose as the turtle's ``/`` and ``&`` do: the bend is about the twisting blade's
lateral axis, so the midrib leaves its plane (``bending='remove', bend=60, twist=45`` on
the maize templates: 13-14 % of the length sideways).

Measured (``python benchmarks/explore_pose.py``; asserted in ``tests/test_pose.py``): the
midrib points (s, 0, h0(s)) placed with the blade under ``'remove'`` lie within 0.19 % of the
midrib's length from a line on a synthetic arched, V-folded strap fitted from noisy points
(arch 4.9 % of the length from a line), within 0.53 and 0.40 % on the two bundled maize
templates (their squared bases included: the fill is linear) and within 0.56 % on the eight
soybean and sugar-beet templates (1.5-16 % with the arch kept); the same with a 45 degree twist; a 60 degree bend
stays in the (x, z) plane and turns the midrib by 51.6-53.1 degrees between its chords over
[0.05, 0.09] and [0.91, 0.95] (51.6 for a uniform bend); the sampled midrib polylines
(the crease's wiggles included; the arch itself keeps its length exactly) change length by
at most 2.1e-3, the blade areas by at most 0.15 %.

Bending a leaf with relief is not an isometry by itself (an exact one does not exist for a
cupped blade): fibres above the midrib are stretched by about ``1 + kappa (h - a)``, twisted
fibres by ``sqrt(1 + tau**2 r**2)`` (the helicoid) and curled sections by ``1 - kappa_c (h -
a)``. leafsurf compensates: (1) under curl each section is re-parametrized so that its arc
length is kept exactly (``t -> integral dt / (1 - kappa_c (h - a))``); (2) each section is
then scaled about the midrib by a factor c(s) that keeps its area to first order (c - 1 is
about ``-kappa`` times the section's mean relief over the midrib: strongly cupped leaves get
slightly narrower where they bend), and (3) c(s) is then corrected until each section's strip
of a fine material grid has its reference area (damped, smoothed along s, keeping the best
iterate): that removes the second-order stretch of cupped and twisted blades; (4) under a
bend, twist or curl a common factor on c(s) then brings the mesh's total area to the
reference mesh's (secant steps; the row correction stalls under a half-turn twist with a
curl, -2.5 % on soybean_ando_4, and flat triangles cut the chords of curled sections). The
midrib is not touched by any of these, so **its length and its bend angle are exact** (to the spine
discretization, ~1e-4). Measured area errors (``tests/test_instance.py``, 0.5 % asserted):
on the cupped soybean_ando_1 templates (margins ~0.2 L above the midrib) at most 0.2 % for
bends of -90 to 180 degrees, 90-degree twists and curls and their combinations; on the
sugarbeet_ando_4 template at most 0.25 % (templates fitted at 5 % from the shared scans).
A deformation whose curvature radius falls below the blade's relief raises
:class:`FoldError` instead of folding.

The area is kept relative to the template as measured, for every bending: with no extra
deformation ``'keep'`` is ``template.mesh()`` (to the spine discretization) and ``'remove'``
or a factor is ``template.mesh(bending=...)``, which places the relief through this map.

Caching
-------
:func:`instance` caches its meshes per template (by identity, weakly) and rounded parameters
(9 significant digits): a canopy of 10,000 leaves of a few shapes builds a few meshes. The
returned mesh is **shared**: a :class:`SharedLeafMesh` (a ``trimesh.Trimesh``) whose arrays
are read-only and whose setters and in-place transforms raise :class:`SharedMeshError`; use
``mesh.copy()`` (a plain, private Trimesh) or ``instance(..., copy=True)`` to modify one.
Copying costs ~0.3 ms a mesh, 100x more than a cache hit, which is why it is not the default.
"""

from __future__ import annotations

import math
import weakref
from collections import OrderedDict
from typing import Callable, NamedTuple, Sequence, Union

import numpy as np
import trimesh

from .._errors import LeafsurfError
from .._validate import check_choice, check_number, check_positive, check_resolution
from ..units import length_unit

__all__ = ["instance", "to_turtle_frame", "TEMPLATE_TO_SURFACE", "SharedLeafMesh",
           "SharedMeshError", "FoldError", "clear_cache", "cache_info", "BEND_PROFILES",
           "check_leaf_size", "check_triangles", "MAX_BEND", "MAX_CURL",
           "measured_turning", "curvature_profile"]

#: (3, 3) rotation taking template coordinates (x midrib, y lateral, z adaxial) to the L-Py /
#: PlantGL turtle-surface local frame (x -> Up, y -> -Left, z -> Heading): local = (z, -y, x).
TEMPLATE_TO_SURFACE: np.ndarray = np.array([[0.0, 0.0, 1.0],
                                            [0.0, -1.0, 0.0],
                                            [1.0, 0.0, 0.0]])
TEMPLATE_TO_SURFACE.flags.writeable = False

BEND_PROFILES = ("uniform", "tip")
def check_leaf_size(value: float, *, what: str) -> float:
    """Return ``value`` if it is within the ``leaf_size`` limit of :mod:`leafsurf._limits`
    (a blade length or width, template units; ``$LEAFSURF_LIMIT_LEAF_SIZE`` raises it),
    else raise :class:`leafsurf.LimitError` saying ``what`` asked for it."""
    from .._limits import check_limit

    return check_limit("leaf_size", value, what=what)


def check_triangles(template, resolution: int | None) -> int:
    """The number of triangles a placed leaf of ``template`` will have at ``resolution``
    (its triangles times ``resolution**2``; CUB default 4, LIN without one its own
    triangles), checked against the ``triangles`` limit of :mod:`leafsurf._limits` before
    any meshing (``$LEAFSURF_LIMIT_TRIANGLES`` raises it); raises
    :class:`leafsurf.LimitError` with the count, as ``leafsurf place`` does."""
    from .._limits import check_limit

    r = (1 if template.method == "lin" else 4) if resolution is None else int(resolution)
    n = len(template.triangles)
    what = f"resolution {resolution}" if resolution is not None else "the default resolution"
    return int(check_limit("triangles", n * r * r,
                           what=f"{what} of {template.source or 'the template'} "
                           f"({n} triangles x {r}^2)"))


_BENDINGS = ("keep", "remove")
#: largest total bend, degrees either way: a full turn (beyond it the blade lies over itself)
MAX_BEND = 360.0
#: largest curl, degrees either way: the margins of the widest section rolled by a half turn
#: meet (the section a closed circle); beyond it they wind over each other
MAX_CURL = 180.0

#: spine samples (rotation field integration), material grid for the length compensation
_SPINE_SAMPLES = 2049
_GRID_S, _GRID_T = 241, 97
_COMPENSATION_ITERATIONS = 4
_EXACT_AREA_ITERATIONS = 8
_AREA_SMOOTHING = 3.0       # grid rows, standard deviation of the smoothing of c(s)
_AREA_TOTAL_ITERATIONS = 4  # secant steps on a common factor of c(s), for the total area
_AREA_TOTAL_TOLERANCE = 2e-4  # relative, of the blade's total area on the material grid
#: per-template cache size (LRU)
CACHE_SIZE = 256

BendProfile = Union[str, Callable[[np.ndarray], np.ndarray], Sequence[float], np.ndarray]


class SharedMeshError(LeafsurfError, AttributeError):
    """A cached, shared instance mesh was about to be modified; ``copy()`` it first."""


class FoldError(LeafsurfError, ValueError):
    """The asked bend, twist or curl would fold the blade onto itself (a curvature radius
    smaller than the blade's relief)."""


# ---------------------------------------------------------------------------- shared meshes
def _frozen_setter(name: str):
    base = getattr(trimesh.Trimesh, name)

    def fset(self, value):
        if self.__dict__.get("_leafsurf_frozen", False):
            raise SharedMeshError(
                f"this mesh is shared by leafsurf's instance cache: setting .{name} would "
                f"change every leaf using it; call .copy() first (or instance(..., copy=True))")
        base.fset(self, value)

    return property(base.fget, fset, doc=base.__doc__)


def _frozen_method(name: str):
    base = getattr(trimesh.Trimesh, name)

    def method(self, *args, **kwargs):
        if self.__dict__.get("_leafsurf_frozen", False):
            raise SharedMeshError(
                f"this mesh is shared by leafsurf's instance cache: .{name}() would change "
                f"every leaf using it; call .copy() first (or instance(..., copy=True))")
        return base(self, *args, **kwargs)

    method.__name__ = name
    method.__doc__ = base.__doc__
    return method


class _SharedDict(dict):
    """A shared mesh's ``metadata`` (and its ``'leafsurf'`` entry): read as a dict, any change
    refused with :class:`SharedMeshError`; copied (``copy.deepcopy``, pickling) as a plain
    dict, so that ``mesh.copy()`` has metadata of its own."""

    def _refuse(self, *args, **kwargs):
        raise SharedMeshError("this mesh is shared by leafsurf's instance cache: changing its "
                              "metadata would change every leaf using it; call .copy() first "
                              "(or instance(..., copy=True))")

    __setitem__ = __delitem__ = __ior__ = _refuse
    update = pop = popitem = clear = setdefault = _refuse

    def __deepcopy__(self, memo) -> dict:
        import copy

        return {k: copy.deepcopy(v, memo) for k, v in self.items()}

    def __reduce__(self):
        return dict, (dict(self),)


class SharedLeafMesh(trimesh.Trimesh):
    """A read-only ``trimesh.Trimesh`` shared through the instance cache.

    Reading works as on any Trimesh (``vertices``, ``faces``, ``vertex_normals``,
    ``visual.uv``, ``area``, exporters). Arrays are not writeable, and setting ``vertices``,
    ``faces``, normals or ``visual``, or calling an in-place transform, raises
    :class:`SharedMeshError`. ``copy()`` returns a plain, mutable ``trimesh.Trimesh``.
    """

    vertices = _frozen_setter("vertices")
    faces = _frozen_setter("faces")
    # (metadata: a _SharedDict once frozen, and not to be replaced)
    vertex_normals = _frozen_setter("vertex_normals")
    face_normals = _frozen_setter("face_normals")
    visual = _frozen_setter("visual")
    for _m in ("apply_transform", "apply_translation", "apply_scale", "invert", "fix_normals",
               "update_faces", "update_vertices", "merge_vertices", "remove_unreferenced_vertices",
               "process", "subdivide_to_size", "rezero"):
        if hasattr(trimesh.Trimesh, _m):
            locals()[_m] = _frozen_method(_m)
    del _m

    def _freeze(self) -> "SharedLeafMesh":
        for arr in (self.vertices, self.faces, self.vertex_normals, self.face_normals,
                    self.visual.uv):
            arr.flags.writeable = False
        self.metadata = _SharedDict({k: _SharedDict(v) if isinstance(v, dict) else v
                                     for k, v in self.metadata.items()})
        self.__dict__["_leafsurf_frozen"] = True
        return self

    def __setstate__(self, state: dict) -> None:
        # (unpickled arrays are writeable again: freeze them as the cache froze the original)
        self.__dict__.update(state)
        if self.__dict__.pop("_leafsurf_frozen", False):
            self.metadata = {k: dict(v) if isinstance(v, dict) else v
                             for k, v in self.metadata.items()}
            self._freeze()

    def __setattr__(self, name: str, value) -> None:
        if name == "metadata" and self.__dict__.get("_leafsurf_frozen", False):
            _SharedDict._refuse(None)
        super().__setattr__(name, value)


# ---------------------------------------------------------------------------- small helpers
def _hat(w: np.ndarray) -> np.ndarray:
    """(k, 3) vectors -> (k, 3, 3) cross-product matrices."""
    z = np.zeros(len(w))
    return np.stack([np.stack([z, -w[:, 2], w[:, 1]], -1),
                     np.stack([w[:, 2], z, -w[:, 0]], -1),
                     np.stack([-w[:, 1], w[:, 0], z], -1)], 1)


def _exp(rv: np.ndarray) -> np.ndarray:
    """Rotation matrices (k, 3, 3) of rotation vectors (k, 3) (Rodrigues)."""
    th = np.linalg.norm(rv, axis=1)
    k = _hat(rv / np.where(th > 0, th, 1.0)[:, None])
    s, c = np.sin(th)[:, None, None], np.cos(th)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def _log(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (k, 3) of rotation matrices (k, 3, 3) (angles below pi)."""
    c = np.clip((np.trace(r, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    th = np.arccos(c)
    v = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], 1)
    f = np.where(th > 1e-8, th / np.where(th > 1e-8, 2 * np.sin(th), 1.0), 0.5)
    return v * f[:, None]


def _orthonormal(frames: np.ndarray) -> np.ndarray:
    """Nearest rotations (k, 3, 3) to matrices (k, 3, 3)."""
    u, _, vt = np.linalg.svd(frames)
    return u @ vt


def _interp_rows(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """np.interp of every column of ``fp (k, ...)`` at ``x``: result (len(x), ...)."""
    flat = fp.reshape(len(fp), -1)
    out = np.column_stack([np.interp(x, xp, flat[:, j]) for j in range(flat.shape[1])])
    return out.reshape((len(x),) + fp.shape[1:])


def curvature_profile(bend_profile: BendProfile, s: np.ndarray) -> np.ndarray:
    """The bend distribution at midrib positions ``s`` (units of the blade length), scaled so
    that its integral over [0, 1] is 1 (0 outside [0, 1]).

    Parameters
    ----------
    bend_profile : {'uniform', 'tip'}, callable or (j,) array
        ``'uniform'``: constant curvature (a circular arc); ``'tip'``: curvature proportional
        to s (the droop grows toward the tip); a callable ``kappa(s)`` on arrays of s in
        [0, 1]; or curvature samples at ``j >= 2`` equally spaced s from 0 to 1.
    s : (k,) float

    Raises
    ------
    ValueError
        An unknown name, a profile of fewer than two samples, non-finite values, or one that
        integrates to zero.
    """
    s = np.asarray(s, float)
    inside = (s >= 0) & (s <= 1)
    u = np.linspace(0.0, 1.0, 1001)
    if isinstance(bend_profile, str):
        check_choice(bend_profile, "bend_profile", BEND_PROFILES)
        f = (lambda x: np.ones_like(x)) if bend_profile == "uniform" else (lambda x: 2.0 * x)
    elif callable(bend_profile):
        def f(x):
            return np.broadcast_to(np.asarray(bend_profile(x), float), x.shape)
    else:
        samples = np.asarray(bend_profile, float)
        if samples.ndim != 1 or len(samples) < 2:
            raise ValueError(f"bend_profile: expected a name, a callable or a (j,) array with "
                             f"j >= 2, got shape {samples.shape}")
        grid = np.linspace(0.0, 1.0, len(samples))

        def f(x):
            return np.interp(x, grid, samples)
    fu = f(u)
    if not np.all(np.isfinite(fu)):
        raise ValueError("bend_profile: non-finite curvature values")
    total = float(np.sum((fu[1:] + fu[:-1]) / 2) * (u[1] - u[0]))
    if abs(total) < 1e-12:
        raise ValueError("bend_profile: the profile integrates to 0 over [0, 1]; it cannot "
                         "carry a total bend angle")
    return np.where(inside, f(np.clip(s, 0, 1)) / total, 0.0)


# ---------------------------------------------------------------------------- the rod map
class _Spine(NamedTuple):
    s: np.ndarray          # (K,) spine samples
    rot: np.ndarray        # (K, 3, 3) body frame, columns (tangent, lateral, normal)
    mid: np.ndarray        # (K, 3) the midrib curve (t = 0, h = h0)


def _integrate(s: np.ndarray, omega: np.ndarray, i0: int, r0: np.ndarray) -> np.ndarray:
    """Frames (K, 3, 3) with R' = R hat(omega) (body angular velocity on intervals (K-1, 3)),
    R[i0] = r0."""
    steps = _exp(omega * np.diff(s)[:, None])
    rot = np.empty((len(s), 3, 3))
    rot[i0] = r0
    for k in range(i0, len(s) - 1):
        rot[k + 1] = rot[k] @ steps[k]
    for k in range(i0 - 1, -1, -1):
        rot[k] = rot[k + 1] @ steps[k].T
    return rot


def measured_turning(template) -> float:
    """The angle (degrees) through which the template's measured bending turns its midrib,
    base to tip: the total turning of the measured midrib frame (bend and twist together; 0
    for a plane-frame template, whose axis is straight) plus the range of the direction of
    the arch of its midrib's relief (:attr:`~leafsurf.library.template.LeafTemplate.
    midrib_arch`, the whole bending of a plane-frame template). A bending factor f scales
    both, so ``|f|`` times this is the turning a factor produces (an upper bound when frame
    and arch turn about different axes)."""
    s_v = np.asarray(template.vertices, float)[:, 0]
    s_sp, i0 = _with_node(min(s_v.min(), 0.0) - 1e-3, max(s_v.max(), 1.0) + 1e-3,
                          _SPINE_SAMPLES)
    omega_ref, r0_ref = _reference_omega(template, s_sp)
    frame = float(np.sum(np.linalg.norm(omega_ref, axis=1) * np.diff(s_sp)))
    _, _, g_ref, _ = _reference_spines(template, s_sp, i0, omega_ref, r0_ref)
    # the arch's pitch: a turn about the section's lateral axis (y) by the angle theta(s)
    theta = _log(_align_x(g_ref))[:, 1]
    return float(np.degrees(frame + np.ptp(theta)))


def _reference_spines(template, s_sp, i0, omega_ref, r0_ref):
    """(axis, ref, g_ref, a_sp): the measured axis spine, the rod along its arch
    ``A = axis + a(s) nor``, A's tangent in the axis frame and the arch a at ``s_sp``."""
    a_sp = np.interp(s_sp, *template.midrib_arch)
    axis = _build_spine(s_sp, omega_ref, i0, r0_ref, np.tile([1.0, 0.0, 0.0], (len(s_sp), 1)),
                        np.zeros(3))
    ref = _Spine(s_sp, axis.rot, axis.mid + a_sp[:, None] * axis.rot[:, :, 2])
    g_ref = np.einsum("kji,kj->ki", axis.rot, np.gradient(ref.mid, s_sp, axis=0))
    return axis, ref, g_ref, a_sp


def _reference_omega(template, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The template's measured bending as body angular velocity on the intervals of ``s``
    (zero outside the measured midrib) and its frame at s = 0."""
    tan, lat, nor = template.frames
    fr = _orthonormal(np.stack([tan, lat, nor], axis=2))
    bs = np.asarray(template.bend_s, float)
    w = _log(np.einsum("kji,kjl->kil", fr[:-1], fr[1:])) / np.diff(bs)[:, None]
    mid = (s[1:] + s[:-1]) / 2
    j = np.searchsorted(bs, mid) - 1
    ok = (j >= 0) & (j < len(w))
    omega = np.zeros((len(mid), 3))
    omega[ok] = w[j[ok]]
    r0 = _orthonormal(_interp_rows(np.array([0.0]), bs, fr))[0]
    return omega, r0


def _midrib_height(template, s: np.ndarray) -> np.ndarray:
    """h0(s): the relief height on the midrib t = 0, NaNs (midrib outside the outline)
    filled by linear interpolation, constant beyond the ends."""
    h = np.asarray(template(s, np.zeros_like(s)), float)
    ok = np.isfinite(h)
    if not ok.any():
        return np.zeros_like(s)
    return np.interp(s, s[ok], h[ok])


def _build_spine(s: np.ndarray, omega: np.ndarray, i0: int, r0: np.ndarray,
                 mid_tangent_body: np.ndarray, mid0: np.ndarray) -> _Spine:
    rot = _integrate(s, omega, i0, r0)
    d = np.einsum("kij,kj->ki", rot, mid_tangent_body)
    seg = (d[1:] + d[:-1]) / 2 * np.diff(s)[:, None]
    mid = np.vstack([np.zeros(3), np.cumsum(seg, axis=0)])
    mid += mid0 - mid[i0]
    return _Spine(s, rot, mid)


def _place(spine: _Spine, sigma: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Points M(sigma) + R(sigma) b, for sigma (n,) and body offsets b (n, 3)."""
    m = _interp_rows(sigma, spine.s, spine.mid)
    r = _interp_rows(sigma, spine.s, spine.rot)
    return m + np.einsum("nij,nj->ni", r, b)


def _curl(t: np.ndarray, dh: np.ndarray, kc) -> np.ndarray:
    """Section offsets (n, 3) = (0, y, z) of (t, h - h0) with t on an arc of curvature kc
    (a float or one per point)."""
    a = kc * t
    y_arc = t * np.sinc(a / np.pi)
    z_arc = t * (a / 2) * np.sinc(a / (2 * np.pi)) ** 2
    return np.column_stack([np.zeros_like(t), y_arc - dh * np.sin(a), z_arc + dh * np.cos(a)])


def _cumulative_from(d: np.ndarray, j0: int, axis: int) -> np.ndarray:
    """Cumulative sums of increments ``d`` (one fewer than nodes along ``axis``) with the
    value 0 at node ``j0``."""
    c = np.cumsum(d, axis=axis)
    shape = list(d.shape)
    shape[axis] = 1
    c = np.concatenate([np.zeros(shape), c], axis=axis)
    return c - np.take(c, [j0], axis=axis)


def _grid_interp(gs, gt, values, s, t):
    from scipy.interpolate import RegularGridInterpolator

    f = RegularGridInterpolator((gs, gt), values, bounds_error=False, fill_value=None)
    return f(np.column_stack([s, t]))


def _with_node(lo: float, hi: float, n: int, node: float = 0.0) -> tuple[np.ndarray, int]:
    """About n samples from lo to hi with ``node`` one of them; (samples, index of node)."""
    lo, hi = min(lo, node), max(hi, node)
    span = hi - lo
    k0 = int(round((node - lo) / span * (n - 1))) if span > 0 else 0
    a = np.linspace(lo, node, k0 + 1) if k0 > 0 else np.array([node])
    b = np.linspace(node, hi, max(n - k0, 2))[1:] if hi > node else np.array([])
    return np.concatenate([a, b]), k0


def _deform(template, pts: np.ndarray, *, width_scale: float, bend: float, profile,
            bending, twist: float, curl: float,
            faces: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Template-frame positions (unit blade length) of relief points ``pts (n, 3)``, and the
    curl angle of each point (radians); see the module docstring for the construction.
    ``faces``: the triangles over ``pts`` whose total area is kept (else the material
    grid's)."""
    s_v, t_v, h_v = pts[:, 0], pts[:, 1] * width_scale, pts[:, 2]
    # spine samples covering the blade and [0, 1]
    s_sp, i0 = _with_node(min(s_v.min(), 0.0) - 1e-3, max(s_v.max(), 1.0) + 1e-3,
                          _SPINE_SAMPLES)
    # the reference: the leaf as measured. The rod runs along the arch of the midrib,
    # A = axis + a(s) nor (the template's bending, the axis, then the arch a(s) of the
    # midrib's relief height lifted along the normal), carrying the axis frame R (sections
    # offset b = (0, t, h - a(s)) from A, exactly the template's axis + t lat + h nor); A's
    # tangent in that frame is g = (|A'|, 0, 0) turned by its pitch P (P e_x = g / |g|).
    # The factor f scales R's angular velocity and P's angle alike, so 'remove' (0)
    # straightens the arch too (g = |A'| e_x: the midrib keeps its length), and a section
    # keeps its relief relative to the arch; the rest of h0 - a stays as relief.
    omega_ref, r0_ref = _reference_omega(template, s_sp)
    axis, ref, g_ref, a_sp = _reference_spines(template, s_sp, i0, omega_ref, r0_ref)
    factor = {"keep": 1.0, "remove": 0.0}[bending] if isinstance(bending, str) else float(bending)
    same = factor == 1.0 and bend == 0 and twist == 0
    if same and curl == 0:
        # the template as measured, exactly
        b = np.column_stack([np.zeros_like(t_v), t_v, h_v])
        return _place(axis, s_v, b), np.zeros_like(s_v)
    if factor == 1.0:
        g_def, r0 = g_ref, r0_ref
    else:
        pitch = _exp(factor * _log(_align_x(g_ref)))
        g_def = pitch[:, :, 0] * np.linalg.norm(g_ref, axis=1)[:, None]
        r0 = _exp(factor * _log(r0_ref[None]))[0]
    mid_sp = (s_sp[1:] + s_sp[:-1]) / 2
    u = g_def[1:] + g_def[:-1]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    omega = factor * omega_ref
    omega[:, 1] += bend * curvature_profile(profile, mid_sp)
    omega += (twist * ((mid_sp >= 0) & (mid_sp <= 1)))[:, None] * u     # about the midrib
    dfm = ref if same else _build_spine(s_sp, omega, i0, r0, g_def, ref.mid[i0])
    dh_v = h_v - np.interp(s_v, s_sp, a_sp)
    # curl: each side on an arc of its own curvature, curl over that side's half width at
    # the widest section (so both margins there roll by the angle asked; one curvature,
    # 2 curl / width, for a symmetric blade)
    half_l, half_r = (width_scale * h for h in _widest_half_widths(template))
    kc_l, kc_r = curl / half_l, curl / half_r

    # material grid: relief heights (filled outside the outline by the nearest value)
    gs, is0 = _with_node(s_v.min(), s_v.max(), _GRID_S)
    gt, jt0 = _with_node(t_v.min(), t_v.max(), _GRID_T)
    S, T = np.meshgrid(gs, gt, indexing="ij")
    H = np.asarray(template(S.ravel(), T.ravel() / width_scale), float).reshape(S.shape)
    ok = np.isfinite(H)
    if not ok.all():
        from scipy.interpolate import NearestNDInterpolator

        near = NearestNDInterpolator(np.column_stack([S[ok], T[ok]]), H[ok])
        H[~ok] = near(S[~ok], T[~ok])
    DH = H - np.interp(gs, s_sp, a_sp)[:, None]

    # 1. every section keeps its length under curl: the offset h - h0 along the arc's normal
    #    shortens the arc by (1 - kc (h - h0)), so t -> tc = integral of dt / (1 - kc (h - h0))
    #    from the midrib (exact in the section plane)
    KC = np.where(T >= 0, kc_l, kc_r)
    if curl != 0:
        lam = 1.0 - KC * DH
        if np.any(lam[ok] <= 0):
            raise FoldError(f"curl: the curled sections fold (curvature radius "
                            f"{1 / max(abs(kc_l), abs(kc_r)):.3g} below the relief "
                            f"{np.abs(DH[ok]).max():.3g}, "
                            f"units of the blade length); curl it less")
        lam = np.maximum(lam, 0.05)
        mid_l = (lam[:, 1:] + lam[:, :-1]) / 2
        TC = _cumulative_from(np.diff(T, axis=1) / mid_l, jt0, axis=1)
    else:
        TC = T
    B = _curl(TC.ravel(), DH.ravel(), KC.ravel())
    # 2. the blade area: along the spine the map stretches by lam = |g + omega x b| (g the
    #    midrib's body-frame tangent, b the section offset) where the reference stretches by
    #    lam_ref; each section is scaled about the midrib by c(s) so that its area, to first
    #    order c * sum(w lam / lam_ref), stays sum(w) (w: the reference area density).
    #    c = 1 on the midrib's own length; c - 1 is about -kappa * (mean relief over the midrib)
    Bref = np.column_stack([np.zeros(S.size), T.ravel(), DH.ravel()])
    lam_ref = _stretch(s_sp, g_ref, omega_ref, S.ravel(), Bref)
    X = _place(ref, S.ravel(), Bref).reshape(S.shape + (3,))
    w = np.linalg.norm(np.cross(np.gradient(X, gs, axis=0), np.gradient(X, gt, axis=1)), axis=2)
    w = np.where(ok, w, 0.0)
    g = _interp_rows(S.ravel(), s_sp, g_def)
    c = np.ones(len(gs))
    for _ in range(_COMPENSATION_ITERATIONS):
        v = _stretch(s_sp, g_def, omega, S.ravel(), B * np.repeat(c, S.shape[1])[:, None],
                     along=True)
        if np.any((np.einsum("ij,ij->i", v, g) <= 0) & ok.ravel()):
            raise FoldError("bend/twist: the blade folds (the midrib's curvature radius is "
                            "below the blade's relief); bend or twist it less")
        ratio = (np.linalg.norm(v, axis=1) / lam_ref).reshape(S.shape)
        tot = np.sum(w * ratio, axis=1)
        c = np.where(tot > 0, np.sum(w, axis=1) / np.where(tot > 0, tot, 1.0), 1.0)
    # 3. then the sections' areas exactly (to the grid): the first-order c above leaves the
    #    second-order stretch of strongly cupped or twisted blades; a section's area grows
    #    about as c, so c is corrected by the ratio of the reference to the deformed area of
    #    its strip of the material grid, a few times
    a_ref = _row_area(X, gs, gt, ok)
    best_c, best_err = c.copy(), np.inf
    for _ in range(_EXACT_AREA_ITERATIONS):
        xd = _place(dfm, S.ravel(), B * np.repeat(c, S.shape[1])[:, None]).reshape(X.shape)
        a_def = _row_area(xd, gs, gt, ok)
        err = float(np.sum(np.abs(a_def - a_ref)))
        if err < best_err:
            best_c, best_err = c.copy(), err
        # damped and smoothed along s: a strip's area is not exactly proportional to its c
        # (its stretch along the spine depends on c and on its neighbours' through dc/ds)
        r = np.where((a_def > 0) & (a_ref > 0), a_ref / np.where(a_def > 0, a_def, 1.0), 1.0)
        c = _smooth(c * np.sqrt(r), _AREA_SMOOTHING)
    c = best_c
    # 4. the row iteration can stall or overshoot where the stretch along the spine grows
    #    faster than c (a half-turn twist with a curl: -2 % of the area), and a mesh's flat
    #    triangles cut the chords of a curled section: a common factor k on c then brings
    #    the blade's total area (the mesh's, given its faces, else the grid's) to the
    #    reference's (secant steps on k); only under a bend, twist or curl (a bending
    #    alone is template.mesh(bending=...), which has no faces to give)
    tc_v = t_v + (_grid_interp(gs, gt, TC - T, s_v, t_v) if curl != 0 else 0.0)
    kc_v = np.where(t_v >= 0, kc_l, kc_r)
    b_v = _curl(tc_v, dh_v, kc_v) * np.interp(s_v, gs, c)[:, None]
    if faces is not None:
        bref_v = np.column_stack([np.zeros_like(t_v), t_v, dh_v])
        total_ref = _mesh_area(_place(ref, s_v, bref_v), faces)

        def total(k: float) -> float:
            return _mesh_area(_place(dfm, s_v, k * b_v), faces) - total_ref
    else:
        total_ref = float(np.sum(a_ref))

        def total(k: float) -> float:
            xk = _place(dfm, S.ravel(), B * np.repeat(k * c, S.shape[1])[:, None])
            return float(np.sum(_row_area(xk.reshape(X.shape), gs, gt, ok))) - total_ref

    k0, f0 = 1.0, (total(1.0) if bend or twist or curl else 0.0)
    if total_ref > 0 and abs(f0) > _AREA_TOTAL_TOLERANCE * total_ref:
        k1 = 1.0 - f0 / total_ref
        f1 = total(k1)
        for _ in range(_AREA_TOTAL_ITERATIONS):
            if abs(f1) <= _AREA_TOTAL_TOLERANCE * total_ref or f1 == f0:
                break
            k0, f0, k1 = k1, f1, k1 - f1 * (k1 - k0) / (f1 - f0)
            f1 = total(k1)
        if abs(f1) < abs(f0) and 0.5 < k1 < 2.0:
            b_v = k1 * b_v
    return _place(dfm, s_v, b_v), kc_v * tc_v


def _mesh_area(xyz: np.ndarray, faces: np.ndarray) -> float:
    """Total area of the triangles ``faces`` over vertices ``xyz``."""
    v = xyz[faces]
    return float(np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1).sum()
                 / 2)



def _widest_half_widths(template) -> tuple[float, float]:
    """Half widths (left t >= 0, right t < 0; units of the blade length) of the template's
    widest section (the maximum of its width profile); a side the section misses counts
    half the width."""
    import shapely

    wp = np.asarray(template.width_profile, float)
    s0 = float(wp[np.argmax(wp[:, 1]), 0])
    outline = np.asarray(template.outline, float)
    poly = shapely.Polygon(outline)
    if not poly.is_valid:
        poly = shapely.make_valid(poly)
    lo, hi = outline[:, 1].min() - 1.0, outline[:, 1].max() + 1.0
    cut = poly.intersection(shapely.LineString([(s0, lo), (s0, hi)]))
    half = max(float(template.aspect), 1e-12) / 2
    if cut.is_empty:
        return half, half
    t = shapely.get_coordinates(cut)[:, 1]
    left, right = float(t.max()), float(-t.min())
    return (left if left > 1e-9 else half), (right if right > 1e-9 else half)


def _align_x(g: np.ndarray) -> np.ndarray:
    """Rotations (k, 3, 3) taking +x onto the directions of ``g (k, 3)`` by the smallest turn
    (about +x cross g)."""
    u = g / np.linalg.norm(g, axis=1, keepdims=True)
    axis = np.cross(np.array([1.0, 0.0, 0.0]), u)
    ang = np.arctan2(np.linalg.norm(axis, axis=1), u[:, 0])
    n = np.linalg.norm(axis, axis=1, keepdims=True)
    return _exp(axis / np.where(n > 0, n, 1.0) * ang[:, None])


def _smooth(c: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing of a profile along its samples (edges held by reflection)."""
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(c, sigma, mode="nearest")


def _row_area(X: np.ndarray, gs: np.ndarray, gt: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Area of each grid row (section) of the grid surface ``X (ns, nt, 3)``, inside ``ok``."""
    w = np.linalg.norm(np.cross(np.gradient(X, gs, axis=0), np.gradient(X, gt, axis=1)), axis=2)
    dt = np.gradient(gt)
    return np.sum(np.where(ok, w, 0.0) * dt, axis=1)


def _stretch(s_sp, tangent_body, omega, sigma, b, *, along=False):
    """``g(sigma) + omega(sigma) x b`` (body frame; ``along``) or its norm: the map's
    stretch along the spine at section offsets ``b (n, 3)``."""
    j = np.clip(np.searchsorted(s_sp, sigma) - 1, 0, len(omega) - 1)
    v = _interp_rows(sigma, s_sp, tangent_body) + np.cross(omega[j], b)
    return v if along else np.linalg.norm(v, axis=1)


# ---------------------------------------------------------------------------- the cache
_CACHE: "weakref.WeakKeyDictionary[object, OrderedDict]" = weakref.WeakKeyDictionary()
_STATS = {"hits": 0, "misses": 0}


def _r(x) -> float:
    return float(f"{float(x):.9g}")


def _profile_key(p):
    if isinstance(p, str):
        return p
    if callable(p):
        return ("callable", id(p), p)
    a = np.asarray(p, float)
    return ("array", a.shape, a.tobytes())


def clear_cache() -> None:
    """Forget every cached instance mesh."""
    _CACHE.clear()
    _STATS["hits"] = _STATS["misses"] = 0


def cache_info() -> dict:
    """``{'hits', 'misses', 'templates', 'meshes'}`` of the instance cache."""
    return dict(_STATS, templates=len(_CACHE), meshes=sum(len(v) for v in _CACHE.values()))


# ---------------------------------------------------------------------------- public API
def instance(template, length: float = 1.0, *, width: float | None = None,
             bend: float = 0.0, bend_profile: BendProfile = "uniform",
             bending: str | float = "keep", twist: float = 0.0, curl: float = 0.0,
             resolution: int | None = None, units: str | None = None,
             copy: bool = False) -> trimesh.Trimesh:
    """A leaf mesh: ``template`` scaled to ``length`` and bent, twisted and curled.

    Parameters
    ----------
    template : leafsurf.library.template.LeafTemplate
    length : float
        Blade length in ``units``: the template's blade length scaled, the chord from
        base to tip for a plane-frame template (the midrib itself, its relief's arch
        included, is :attr:`~leafsurf.library.template.LeafTemplate.midrib_length` times
        it, 0.9996-1.126 on the bundled templates, under every bending), the midrib's arc for
        a midrib-frame one.
    width : float, optional
        Maximum blade width in ``units``: scales the lateral coordinate t only. Default:
        the template's own aspect (``length * template.aspect``).
    bend : float
        Total bend angle along the midrib, degrees, at most a full turn either way;
        positive droops the blade toward its abaxial side (-z), the usual drooping leaf.
    bend_profile : {'uniform', 'tip'}, callable or (j,) array
        How the bend is distributed over s in [0, 1] (see :func:`curvature_profile`):
        ``'uniform'`` constant curvature, ``'tip'`` curvature proportional to s, a callable
        ``kappa(s)`` or curvature samples at equally spaced s; scaled to integrate to 1.
    bending : {'keep', 'remove'} or float
        The template's measured bending (midrib curve, twist and the arch of the midrib's
        relief height): kept (the leaf as scanned), removed (the straightened leaf: a
        straight, untwisted midrib of the same length), or scaled by a factor (0 = remove,
        1 = keep), at most a full turn of the midrib: ``|factor| *``
        :func:`measured_turning` (frame and arch) up to 360 degrees.
    twist : float
        Extra twist about the midrib, degrees, growing linearly from the base to the tip
        (right-handed about the midrib: +y turns toward +z).
    curl : float
        Roll of the blade across the midrib, degrees: the angle by which the margins of the
        widest section roll up (toward +z), at most a half turn (:data:`MAX_CURL`, 180)
        either way, both margins by the same angle when the widest section is off-centre:
        each side (t >= 0, t < 0) of every section lies on an arc of curvature ``curl /``
        (that side's half width at the widest section), ``2 curl / width`` for a symmetric
        blade, isometric in t.
    resolution : int, optional
        CUB: each triangle split into ``resolution**2`` (default 4) and the cubic evaluated
        there. LIN: its own facets unless given (then split the same way). Strong bends of
        LIN leaves need a resolution: the bend is applied at the vertices only.
    units : str, optional
        The length unit of ``length`` and ``width`` (``'m'``, ``'mm'``, ...; see
        :mod:`leafsurf.units`), recorded in the mesh's ``metadata['leafsurf']['units']``,
        which :func:`leafsurf.export.write` converts from. Default: the template's units
        (``template.units``), so ``length`` is in the units it was scanned in.
    copy : bool
        Return a private, mutable ``trimesh.Trimesh`` instead of the shared cached one.

    Returns
    -------
    trimesh.Trimesh
        Template frame scaled by ``length`` (base at the origin, midrib +x, lateral +y,
        adaxial +z), in ``units``, with vertex normals (upper side) and UVs
        (``visual.uv`` in [0, 1]: :meth:`~leafsurf.library.template.LeafTemplate.uv`,
        u = s, the midrib at v = 0.5). A
        :class:`SharedLeafMesh` (read-only, shared by the cache) unless ``copy``.

    Raises
    ------
    ValueError
        A non-positive length or width, non-finite angles, an unknown option.
    FoldError
        The deformation would fold the blade (curvature radius below its relief).

    Examples
    --------
    >>> m = instance(template, 12.0, bend=60, bend_profile='tip')   # doctest: +SKIP
    >>> from leafsurf.library.instance import to_turtle_frame
    >>> local = to_turtle_frame(m)                                  # doctest: +SKIP
    """
    # (checked before the cache key: a value the cache would round to a cached one, 2.7
    # for a cached resolution 2, must be refused as the build refuses it)
    resolution = check_resolution(resolution)
    length, bend, twist, curl = (check_number(v, name) for v, name in (
        (length, "length"), (bend, "bend"), (twist, "twist"), (curl, "curl")))
    width = None if width is None else check_number(width, "width")
    if not isinstance(bending, str):
        bending = check_number(bending, "bending")
    units = (getattr(template, "units", None) if units is None
             else length_unit(units, "units"))
    key = (units, _r(length), None if width is None else _r(width), _r(bend),
           _profile_key(bend_profile),
           bending if isinstance(bending, str) else ("factor", _r(bending)),
           _r(twist), _r(curl), None if resolution is None else int(resolution))
    try:
        per = _CACHE[template]
    except KeyError:
        per = _CACHE.setdefault(template, OrderedDict())
    except TypeError:
        raise TypeError(f"template: expected a LeafTemplate, got {type(template).__name__}") \
            from None
    mesh = per.get(key)
    if mesh is not None:
        _STATS["hits"] += 1
        per.move_to_end(key)
        return mesh.copy() if copy else mesh
    _STATS["misses"] += 1
    mesh = _build(template, length, width=width, bend=bend, bend_profile=bend_profile,
                  bending=bending, twist=twist, curl=curl, resolution=resolution, units=units)
    per[key] = mesh
    if len(per) > CACHE_SIZE:
        per.popitem(last=False)
    return mesh.copy() if copy else mesh


def _build(template, length, *, width, bend, bend_profile, bending, twist, curl,
           resolution, units) -> SharedLeafMesh:
    """The uncached instance (validation, meshing, deformation)."""
    length = check_positive(length, "length")
    check_leaf_size(length, what="length")
    if width is not None:
        check_leaf_size(check_positive(width, "width"), what="width")
    if isinstance(bend_profile, str):           # checked whatever the bend (also 0)
        check_choice(bend_profile, "bend_profile", BEND_PROFILES)
    for name, v in (("bend", bend), ("twist", twist), ("curl", curl)):
        if not math.isfinite(float(v)):
            raise ValueError(f"{name}: expected a finite angle in degrees, got {v!r}")
    if abs(float(bend)) > MAX_BEND:
        raise ValueError(f"bend: at most {MAX_BEND:g} degrees either way (a full turn: beyond "
                         f"it the blade lies over itself), got {bend!r}")
    if abs(float(curl)) > MAX_CURL:
        raise ValueError(f"curl: at most {MAX_CURL:g} degrees either way (a half turn of each "
                         f"margin: beyond it the margins wind over each other), got {curl!r}")
    if isinstance(bending, str):
        check_choice(bending, "bending", _BENDINGS)
    elif not math.isfinite(float(bending)):
        raise ValueError(f"bending: expected 'keep', 'remove' or a finite factor, got "
                         f"{bending!r}")
    else:
        turning = measured_turning(template)
        if abs(float(bending)) * turning > MAX_BEND:
            raise ValueError(
                f"bending: a factor of {float(bending):g} turns the template's measured "
                f"midrib and its arch ({turning:.3g} degrees) through "
                f"{abs(float(bending)) * turning:.4g} "
                f"degrees, more than a full turn ({MAX_BEND:g}); at most "
                f"{MAX_BEND / turning:.3g} either way for this template")
    aspect = template.aspect
    width_scale = 1.0
    if width is not None:
        width = check_positive(width, "width")
        width_scale = width / (length * aspect)
    resolution = check_resolution(resolution)
    check_triangles(template, resolution)
    if template.method == "lin" and resolution is None:
        pts, faces = template.flat_mesh()
    else:
        pts, faces = template.flat_mesh(resolution=4 if resolution is None else int(resolution))
    pts = np.asarray(pts, float)
    faces = np.asarray(faces, np.int64)
    kw = dict(width_scale=width_scale, profile=bend_profile, bending=bending)
    xyz, _ = _deform(template, pts, bend=math.radians(float(bend)),
                     twist=math.radians(float(twist)), curl=math.radians(float(curl)),
                     faces=faces, **kw)
    with np.errstate(over="ignore", invalid="ignore"):
        xyz = xyz * length
        big = float(np.max(np.abs(xyz))) if xyz.size else 0.0
    # the normals and the area take products of two coordinates: those must be finite too
    if not (np.all(np.isfinite(xyz)) and math.isfinite(16.0 * big * big)):
        raise ValueError(f"length {length!r}"
                         + ("" if width is None else f", width {width!r}")
                         + ": the leaf's coordinates, normals or area overflow (not finite); "
                         "give a smaller length or width")
    mesh = SharedLeafMesh(xyz, faces, process=False, validate=False)
    trimesh.Trimesh.visual.fset(mesh, trimesh.visual.TextureVisuals(uv=template.uv(pts)))
    mesh.vertex_normals  # computed now, then frozen with the rest
    mesh.metadata["leafsurf"] = {"species": template.species, "length": length,
                                 "width": width, "bend": float(bend), "twist": float(twist),
                                 "curl": float(curl), "frame": "template",
                                 "units": units}
    return mesh._freeze()


def to_turtle_frame(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A copy of a template-frame ``mesh`` in the L-Py / PlantGL turtle-surface frame.

    Template (x midrib, y lateral, z adaxial) -> surface local (x = Up, y = -Left,
    z = Heading): ``local = (z, -y, x)`` (:data:`TEMPLATE_TO_SURFACE`, a proper rotation,
    so winding and normals stay consistent). Drawn by the turtle (``~``, ``@g``, ``PglShape``)
    the leaf then extends from the turtle position along Heading, its upper side facing Up and
    its +y side toward Left.
    """
    out = mesh.copy()
    m = np.eye(4)
    m[:3, :3] = TEMPLATE_TO_SURFACE
    out.apply_transform(m)
    info = out.metadata.get("leafsurf")
    if isinstance(info, dict):
        out.metadata["leafsurf"] = {**info, "frame": "turtle"}
    return out
