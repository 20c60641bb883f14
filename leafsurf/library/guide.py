"""Where to digitise a leaf of a species: the seed's guidelines, from the greedy reduction.

The greedy reduction (:class:`leafsurf.fitting.reduce.Reducer`) run on the **species mean surface**
(:func:`leafsurf.library.store.species_mean`) picks, one at a time, the location where a LIN
surface through the points chosen so far is worst (its vertical error, weighted by its
distance to the points already chosen). Its first ``n`` points are therefore the
``n`` places that matter most for that species' shape, in order of importance: the guide for
someone digitising a leaf of that species by hand (a 3D digitiser, or a ruler and a height
gauge).

Coordinates: template coordinates (s, t) in units of the blade length (base at the origin,
midrib along +s to the tip at s = 1, +t to the leaf's left seen from above); with the blade
length ``length`` (in the template's units, :attr:`GuidePoint.units`) they become
(x_mm, y_mm) = (s, t) * length, written as the columns ``x_<units>, y_<units>`` (``x_mm``,
``x_in``; ``x, y`` without units).

:func:`holdout_errors` checks the guide: on a scan left out of the mean, a LIN fit through
the scan points nearest the guide's locations against fits through as many random or evenly
spaced points.
"""

from __future__ import annotations

import csv
import io
import os
from typing import NamedTuple, Sequence

import numpy as np

from .._atomic import atomic_write, save_png
from .._errors import FittingError, LeafsurfError
from .._validate import check_positive
from .store import Library, half_widths, relief_at, species_mean
from .template import LeafTemplate

__all__ = ["GuidePoint", "digitising_guide", "guide_from_template", "write_guide_csv",
           "plot_guide", "GUIDE_CLASSES", "points_in_template_frame", "nearest_unique",
           "lin_rms_through", "farthest_point_order", "holdout_errors", "relative_width",
           "lateral_from_u", "sample_mean_surface", "classify"]

GUIDE_CLASSES = ("outline", "midrib", "blade")
#: default sample spacing of the mean surface (units of the blade length)
SPACING = 0.01
#: default distance to the outline, and |t|, below which a point counts as on the outline,
#: and on the midrib (units of the blade length)
OUTLINE_TOL = 0.02
MIDRIB_TOL = 0.02
#: the guide stops when no sample's error x distance exceeds this fraction of the mean
#: relief's range times the sample spacing (the surface is reproduced)
_REPRODUCED = 1e-9


class GuidePoint(NamedTuple):
    """One place to digitise.

    Attributes
    ----------
    rank : int
        1 = most important.
    s, t : float
        Template coordinates, units of the blade length.
    u : float
        Relative width: t over the half-width of the (mean) outline at s on that side, in
        [-1, 1] (-1 right margin, 0 midrib, 1 left margin); place the point at u times the
        half-width of the leaf at hand to follow its own outline.
    x_mm, y_mm : float or None
        ``(s, t) * length`` when a blade length was given, in ``units`` (the attribute's
        names are historical: mm only when the template is in mm).
    kind : {'outline', 'midrib', 'blade'}
        (written as the ``class`` column.)
    h : float
        Height of the species mean surface there (units of the blade length).
    initial : bool
        One of the reduction's initial points (base, widest points, tip: ranks 1-4).
    units : str or None
        The unit of ``length`` and of (x_mm, y_mm): the template's.
    """

    rank: int
    s: float
    t: float
    u: float
    x_mm: float | None
    y_mm: float | None
    kind: str
    h: float
    initial: bool = False
    units: str | None = None


# ---------------------------------------------------------------------------- sampling
def _densify(ring: np.ndarray, spacing: float) -> np.ndarray:
    """Points along a closed polygon (b, 2), every ``spacing`` or closer, vertices kept."""
    out = []
    nxt = np.roll(ring, -1, axis=0)
    for a, b in zip(ring, nxt):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        out.append(a + (b - a) * (np.arange(k)[:, None] / k))
    return np.vstack(out)


def sample_mean_surface(template: LeafTemplate, *, spacing: float = SPACING
                        ) -> tuple[np.ndarray, np.ndarray, int]:
    """Dense samples of a template inside its outline.

    Returns
    -------
    st : (n, 2) float
        The outline densified to ``spacing`` (counter-clockwise, first), then a square grid
        of that spacing strictly inside (at least ``spacing / 2`` from the outline).
    h : (n,) float
        The relief there (:func:`leafsurf.library.store.relief_at`).
    n_outline : int
        Number of outline samples (``st[:n_outline]``).
    """
    import shapely

    edge = _densify(np.asarray(template.outline, float), spacing)
    poly = shapely.Polygon(template.outline)
    inner = poly.buffer(-0.5 * spacing)
    s0, t0, s1, t1 = poly.bounds
    gs, gt = np.meshgrid(np.arange(s0, s1 + spacing, spacing),
                         np.arange(t0, t1 + spacing, spacing), indexing="ij")
    grid = np.column_stack([gs.ravel(), gt.ravel()])
    grid = grid[shapely.contains_xy(inner, grid[:, 0], grid[:, 1])]
    st = np.vstack([edge, grid])
    return st, relief_at(template, st), len(edge)


def _ring_indices(edge: np.ndarray) -> np.ndarray:
    """Base, widest right, tip and widest left among counter-clockwise outline samples, in
    outline order (duplicates dropped)."""
    base = int(np.argmin(np.hypot(edge[:, 0], edge[:, 1])))
    tip = int(np.argmin(np.hypot(edge[:, 0] - 1.0, edge[:, 1])))
    right = int(np.argmin(edge[:, 1]))
    left = int(np.argmax(edge[:, 1]))
    picks = [base, right, tip, left]
    # order along the outline starting at the base
    order = sorted(dict.fromkeys(picks), key=lambda i: (i - base) % len(edge))
    if len(order) < 3:
        raise FittingError("the mean outline has no distinct base, tip and widest points")
    return np.asarray(order, np.int64)


def classify(st: np.ndarray, outline: np.ndarray, *, outline_tol: float = OUTLINE_TOL,
             midrib_tol: float = MIDRIB_TOL) -> list[str]:
    """'outline' within ``outline_tol`` of the outline, else 'midrib' where |t| <
    ``midrib_tol``, else 'blade' (all in units of the blade length)."""
    import shapely

    ring = shapely.LinearRing(outline)
    d = shapely.distance(ring, shapely.points(st))
    return ["outline" if di <= outline_tol else ("midrib" if abs(t) < midrib_tol else "blade")
            for di, t in zip(d, st[:, 1])]


def relative_width(outline: np.ndarray, st: np.ndarray) -> np.ndarray:
    """u = t / (half-width of ``outline`` at s on the side of t), clipped to [-1, 1]."""
    st = np.asarray(st, float).reshape(-1, 2)
    wl, wr = half_widths(outline, st[:, 0])
    w = np.where(st[:, 1] >= 0, wl, wr)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(w > 0, st[:, 1] / w, 0.0)
    return np.clip(u, -1.0, 1.0)


def lateral_from_u(outline: np.ndarray, s: np.ndarray, u: np.ndarray) -> np.ndarray:
    """t = u times the half-width of ``outline`` at s on the side of u (inverse of
    :func:`relative_width`)."""
    wl, wr = half_widths(outline, np.asarray(s, float))
    u = np.asarray(u, float)
    return np.where(u >= 0, u * wl, u * wr)


def guide_from_template(template: LeafTemplate, n: int = 30, *, length: float | None = None,
                        spacing: float = SPACING, outline_tol: float = OUTLINE_TOL,
                        midrib_tol: float = MIDRIB_TOL) -> list[GuidePoint]:
    """The ``n`` most important points of a (mean) template, by the greedy reduction.

    The template is sampled every ``spacing`` inside its outline
    (:func:`sample_mean_surface`); the reduction starts from the base, the widest points and
    the tip on the outline and inserts, LIN, the sample of largest vertical error times its
    distance to the nearest chosen point, until there are ``n`` points (fewer once the
    surface is reproduced). The distance factor weighs a sample by the area its error
    stands for: the seed's pure maximum-error order clusters points where the mean is most
    curved, which the leaves of a species do not share (held-back soybean leaves, N = 30,
    templates made as the bundled library's: mean RMS 1.28 mm with the distance factor,
    1.60 mm without, 1.43 mm for random points, 1.11 mm for evenly spaced ones;
    ``tests/test_guide.py``).

    Parameters
    ----------
    template : LeafTemplate
        Usually a species mean.
    n : int
        Number of points (at least the 3-4 of the initial ring).
    length : float, optional
        Blade length (in the template's units): adds (x_mm, y_mm).
    spacing, outline_tol, midrib_tol : float
        Units of the blade length.
    """
    from ..fitting.reduce import Reducer

    if length is not None:
        length = check_positive(length, "length")
    st, h, n_edge = sample_mean_surface(template, spacing=spacing)
    ring = _ring_indices(st[:n_edge])
    if n < len(ring):
        raise ValueError(f"n: at least {len(ring)} (the initial points), got {n}")
    if n > len(st):
        raise ValueError(f"n: at most {len(st)} (the points the mean surface is sampled at, "
                         f"spacing {spacing:g} blade lengths), got {n}")
    red = Reducer(st, h, ring, method="lin", threshold=-1.0)
    dist = _nearest_distance(st, ring)
    tried = np.zeros(len(st), bool)
    while red.n_vertices < n:
        score = np.where(tried, 0.0, np.abs(red.errors) * dist)
        p = int(np.argmax(score))
        if not score[p] > _REPRODUCED * max(float(np.ptp(h)), 1e-300) * spacing:
            break                                   # the surface is reproduced
        tried[p] = True
        if red.insert(p):
            dist = _nearest_distance(st, [p], dist)
    ids = red.vertices
    pts = red.xy[ids]
    outline = np.asarray(template.outline, float)
    kinds = classify(pts, outline, outline_tol=outline_tol, midrib_tol=midrib_tol)
    us = relative_width(outline, pts)
    rows = []
    for r, (p, u, i, kind) in enumerate(zip(pts, us, ids, kinds), start=1):
        x = None if length is None else float(p[0] * length)
        y = None if length is None else float(p[1] * length)
        rows.append(GuidePoint(r, float(p[0]), float(p[1]), float(u), x, y, kind, float(h[i]),
                               r <= len(ring), template.units))
    return rows


def digitising_guide(library: "Library | Sequence[LeafTemplate]", species: str, n: int = 30,
                     *, length: float | None = None, **options) -> list[GuidePoint]:
    """Where to digitise a leaf of ``species``: the first ``n`` points of the greedy
    reduction of the species mean surface, by rank (see :func:`guide_from_template`).

    Parameters
    ----------
    library : Library or sequence of LeafTemplate
        Its templates of ``species`` make the mean (:func:`leafsurf.library.store.species_mean`).
    species : str
    n : int
    length : float, optional
        Blade length of the leaf to digitise (in the species' units): the rows then carry
        (x_mm, y_mm) from the leaf base along the midrib, in those units.
    **options
        ``spacing``, ``outline_tol``, ``midrib_tol`` (see :func:`guide_from_template`).
    """
    if isinstance(library, Library):
        templates = library.templates(species)
        library.check_units(species, templates)
    else:
        from .store import species_slug

        slug = species_slug(species)
        templates = [t for t in library if species_slug(t.species) == slug]
        if not templates:
            raise LeafsurfError(f"no templates of species {species!r}")
    mean = species_mean(templates).template
    return guide_from_template(mean, n, length=length, **options)


# ---------------------------------------------------------------------------- output
def write_guide_csv(path: str | os.PathLike, rows: Sequence[GuidePoint]) -> None:
    """Write the guide as CSV (atomically): ``rank,s,t,u[,x_<units>,y_<units>],class,h,
    initial``; x, y only when the rows have them, named by the rows' :attr:`GuidePoint.units`
    (``x_mm``, ``x_in``; ``x, y`` without a unit). s, t, h in units of the blade length, u
    the relative width; initial is 1 for the reduction's initial points."""
    from ..units import unit_key

    with_mm = any(r.x_mm is not None for r in rows)
    units = unit_key(rows[0].units) if rows else None
    suffix = f"_{units}" if units else ""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["rank", "s", "t", "u"] + ([f"x{suffix}", f"y{suffix}"] if with_mm else [])
               + ["class", "h", "initial"])
    for r in rows:
        mm = [f"{r.x_mm:.3f}", f"{r.y_mm:.3f}"] if with_mm else []
        w.writerow([r.rank, f"{r.s:.5f}", f"{r.t:.5f}", f"{r.u:.4f}"] + mm
                   + [r.kind, f"{r.h:.5f}", int(r.initial)])
    with atomic_write(path) as fh:
        fh.write(buf.getvalue())


_COLOURS = {"outline": "tab:red", "midrib": "tab:blue", "blade": "white"}


def plot_guide(path_png: str | os.PathLike, mean_template: LeafTemplate,
               rows: Sequence[GuidePoint], *, dpi: int = 120) -> None:
    """Figure of the guide over the mean leaf (relief as colour, outline, midrib), each
    point numbered by rank and coloured by class. Written atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    t = mean_template
    fig = Figure(figsize=(8, 6))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    v = t.vertices
    pc = ax.tripcolor(v[:, 0], v[:, 1], t.triangles, v[:, 2], shading="gouraud",
                      cmap="Greens_r")
    fig.colorbar(pc, ax=ax, shrink=0.8, label="mean relief h (blade lengths)")
    o = np.vstack([t.outline, t.outline[:1]])
    ax.plot(o[:, 0], o[:, 1], color="k", lw=1)
    ax.plot([0, 1], [0, 0], color="0.3", lw=0.6, ls="--")
    for kind in GUIDE_CLASSES:
        sel = [r for r in rows if r.kind == kind]
        if sel:
            ax.scatter([r.s for r in sel], [r.t for r in sel], s=36, c=_COLOURS[kind],
                       edgecolors="k", linewidths=0.7, zorder=3, label=f"{kind} ({len(sel)})")
    for r in rows:
        ax.annotate(str(r.rank), (r.s, r.t), xytext=(3, 3), textcoords="offset points",
                    fontsize=7, zorder=4)
    ax.set_aspect("equal")
    ax.set_xlabel("s (blade lengths, base to tip)")
    ax.set_ylabel("t (blade lengths, + = left)")
    ax.set_title(f"{t.species}: where to digitise ({len(rows)} points, by rank)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    save_png(fig, path_png, dpi=dpi)


# ---------------------------------------------------------------------------- checking
def points_in_template_frame(fit, template: LeafTemplate) -> np.ndarray:
    """The fitted points of a fresh fit (``fit.data``) in its template's frame.

    The map from the fitting frame to the template's (s, t, h) * L (scan units) is the
    orthogonal transform of (x, y) plus a height offset that carries the fit's vertices onto
    the template's (least squares over the vertices; exact up to rounding).

    Returns
    -------
    (n, 3) float
        (s, t, h) * ``template.length``, scan units.
    """
    if fit.data is None:
        raise FittingError("points_in_template_frame needs a freshly computed fit (.data)")
    a = np.asarray(fit.vertices, float)
    b = np.asarray(template.vertices, float) * template.length
    if a.shape != b.shape:
        raise FittingError("the template was not made from this fit (vertex counts differ)")
    ca, cb = a[:, :2].mean(axis=0), b[:, :2].mean(axis=0)
    u, _, vt = np.linalg.svd((a[:, :2] - ca).T @ (b[:, :2] - cb))
    R = u @ vt                                        # (x, y) @ R ~ (s, t)
    dz = float(np.mean(b[:, 2] - a[:, 2]))
    res = np.abs((a[:, :2] - ca) @ R + cb - b[:, :2]).max()
    if res > 1e-6 * template.length:
        raise FittingError(f"the fit and the template do not match (residual {res:g})")
    d = np.asarray(fit.data, float)
    return np.column_stack([(d[:, :2] - ca) @ R + cb, d[:, 2] + dz])


def nearest_unique(points: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """For each target (in order) the nearest point not yet taken: (k,) int into points."""
    from scipy.spatial import cKDTree

    tree = cKDTree(points)
    taken: set[int] = set()
    out = []
    for q in np.asarray(targets, float):
        k = 8
        while True:
            _, idx = tree.query(q, k=min(k, len(points)))
            free = [int(i) for i in np.atleast_1d(idx) if int(i) not in taken]
            if free or k >= len(points):
                break
            k *= 4
        if not free:
            raise FittingError("more targets than points")
        taken.add(free[0])
        out.append(free[0])
    return np.asarray(out, np.int64)


def lin_rms_through(xy: np.ndarray, z: np.ndarray, ring: np.ndarray,
                    others: np.ndarray) -> float:
    """RMS vertical error over all points of the LIN surface through ``ring`` (a simple
    polygon of point ids, either orientation) and ``others``; points outside the resulting
    outline are measured at their projection onto it, as the greedy reduction measures them.
    """
    from ..fitting.fit import _orient_ring
    from ..fitting.reduce import Reducer

    ring = _orient_ring(np.asarray(ring, np.int64), xy)
    red = Reducer(xy, z, ring, method="lin", threshold=-1.0)
    for p in others:
        red.insert(int(p))
    return red.rms_error


def _nearest_distance(xy: np.ndarray, ids, d: np.ndarray | None = None) -> np.ndarray:
    """Distance (in the plane) from every point of ``xy`` to the nearest of the points
    ``ids``, or to the nearest already counted in ``d``."""
    d = np.full(len(xy), np.inf) if d is None else d
    for i in ids:
        d = np.minimum(d, np.hypot(*(xy - xy[i]).T))
    return d


def farthest_point_order(xy: np.ndarray, start: np.ndarray, k: int) -> np.ndarray:
    """``k`` more point ids, each the farthest (in the plane) from all chosen so far,
    starting from ``start``: evenly spread points."""
    d = _nearest_distance(xy, start)
    out = []
    for _ in range(k):
        i = int(np.argmax(d))
        out.append(i)
        d = _nearest_distance(xy, [i], d)
    return np.asarray(out, np.int64)


def holdout_errors(train: Sequence[LeafTemplate], fit, template: LeafTemplate, n: int = 30,
                   *, mapping: str = "u", seeds: Sequence[int] = (0, 1, 2, 3, 4),
                   **options) -> dict:
    """The guide from ``train`` tried on a held-back leaf (its fresh ``fit`` and its
    ``template``), against random and evenly spaced points.

    The guide's locations go onto the held-back leaf, ``mapping='t'``: at (s, t) * L;
    ``mapping='u'``: at (s, u * w(s)) * L with w the held-back leaf's own half-width (the
    guide followed relative to the leaf's margin). Each takes the nearest unused data point.
    The LIN fit through them (the guide's initial points as outline, the others inserted)
    is measured over all the leaf's points (:func:`lin_rms_through`). The baselines keep the
    same initial points and choose the other ``n - n_ring``: at random among the leaf's data
    points (one fit per seed), evenly spaced (farthest-point sampling of the leaf's data),
    and, as the oracle, by the greedy reduction of the held-back leaf's own fitted surface.

    Returns
    -------
    dict
        RMS errors in scan units: ``guide``, ``even``, ``random`` (list, one per seed),
        ``random_mean``, ``oracle``, ``ring_only`` (the initial points alone); also
        ``z_range`` of the held-back points, ``n``, ``n_ring``.
    """
    from ..fitting.fit import _orient_ring, merge_duplicates
    from ..fitting.reduce import Reducer
    from .._validate import check_choice

    check_choice(mapping, "mapping", ("u", "t"))
    mean = species_mean(train).template
    rows = guide_from_template(mean, n, **options)
    pts = points_in_template_frame(fit, template)
    xy, z, _ = merge_duplicates(pts[:, :2], pts[:, 2])
    L = template.length
    s = np.array([r.s for r in rows])
    t = (np.array([r.t for r in rows]) if mapping == "t"
         else lateral_from_u(template.outline, s, np.array([r.u for r in rows])))
    ids = nearest_unique(xy, np.column_stack([s, t]) * L)
    n_ring = int(sum(r.initial for r in rows))
    ring, rest = ids[:n_ring], ids[n_ring:]
    out = {"n": int(len(ids)), "n_ring": n_ring, "z_range": float(np.ptp(z)),
           "ring_only": lin_rms_through(xy, z, ring, []),
           "guide": lin_rms_through(xy, z, ring, rest)}
    out["even"] = lin_rms_through(xy, z, ring, farthest_point_order(xy, ring, len(rest)))
    pool = np.setdiff1d(np.arange(len(xy)), ring)
    out["random"] = [lin_rms_through(xy, z, ring,
                                     np.random.default_rng(k).choice(pool, len(rest), False))
                     for k in seeds]
    out["random_mean"] = float(np.mean(out["random"]))
    own = relief_at(template, xy / L) * L
    red = Reducer(xy, own, _orient_ring(ring, xy), method="lin", threshold=0.0,
                  max_points=len(ids)).run()
    out["oracle"] = lin_rms_through(xy, z, ring, red.inserted)
    return out
