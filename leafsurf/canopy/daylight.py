"""A day's light per leaf: the hourly sun and the diffuse sky, integrated over the day.

For each step of a :class:`~leafsurf.canopy.sun.DayIrradiance` with the sun up, the direct
beam is cast from the sun's position; the diffuse part comes from one sky (standard overcast
'soc' or uniform 'uoc', :func:`~leafsurf.canopy.light.sky_directions`), cast once since its
angular distribution does not change over the day. A leaf's flux at a step is

``direct_par x A_sun(step) + diffuse_par x A_sky``     (µmol s-1)

where ``A`` is the leaf's intercepted (or absorbed) :attr:`LightResult.area` in m² (the
horizontal area whose light it takes) and the PAR terms are on the horizontal, µmol m-2 s-1;
the day's integral is the sum over steps times the step length. The scene's acceleration
structure is built once for all steps (:func:`~leafsurf.canopy.light.prepare`).

Examples
--------
>>> import trimesh
>>> from leafsurf.canopy.sun import clear_sky_day
>>> square = trimesh.Trimesh([[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], [[0, 1, 2], [0, 2, 3]])
>>> day = clear_sky_day(43.6, 3.9, "2026-06-21", tz="Europe/Paris")
>>> res = light_day(square, day, rays=2_000, meters_per_unit=1.0)
>>> bool(abs(res.intercepted[0] / day.daily_par() - 1) < 0.01)     # unshaded, flat
True
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._atomic import atomic_write
from .._validate import check_choice, check_positive
from .light import SKIES, intercept, prepare

__all__ = ["DayLight", "light_day", "write_day_csv", "plot_day"]

MAX_RAY_CASTS = 2_000_000_000        # rays x directions over the whole day


@dataclass(frozen=True, eq=False)
class DayLight:
    """PAR per leaf over one day.

    Attributes
    ----------
    absorbed, intercepted : (n,) float
        Per leaf, mol m-2 d-1 of PAR per unit (one-sided) leaf area.
    absorbed_total, intercepted_total : (n,) float
        Per leaf, mol d-1.
    leaf_area : (n,) float
        One-sided, m².
    hits : (n,) int
        Primary rays that hit the leaf over the day (sun steps and sky).
    times : pandas.DatetimeIndex
        Step midpoints.
    incoming, canopy_absorbed, canopy_intercepted : (k,) float
        Per step, µmol m-2 s-1 on the ground area: PAR above the canopy, and absorbed /
        intercepted by all leaves.
    ground_area : float
        m².
    labels : dict of (n,) arrays
        plant_id, leaf_id, rank, species.
    rays : int
        Primary rays cast in all.
    engine : str
    scattering : bool
    sky : str
    source : str
        Where the irradiance comes from (clear-sky model or weather file).
    """

    absorbed: np.ndarray
    intercepted: np.ndarray
    absorbed_total: np.ndarray
    intercepted_total: np.ndarray
    leaf_area: np.ndarray
    hits: np.ndarray
    times: object
    incoming: np.ndarray
    canopy_absorbed: np.ndarray
    canopy_intercepted: np.ndarray
    ground_area: float
    labels: dict
    rays: int
    engine: str
    scattering: bool
    sky: str
    source: str


def _mpu(canopy_or_meshes, meters_per_unit) -> float:
    if meters_per_unit is not None:
        return check_positive(meters_per_unit, "meters_per_unit")
    units = getattr(canopy_or_meshes, "units", None)
    if units is None:
        raise ValueError("meters_per_unit: give it (the canopy does not say its units)")
    from ..units import meters_per_unit as mpu
    return float(mpu(units))


def light_day(canopy_or_meshes, day, *, rays: int = 100_000, sky: str = "soc",
              sky_n: int = 46, scatter: bool = False, optics=None, engine: str = "auto",
              jitter: bool = True, seed: int = 0, domain=None, stems: bool = True,
              meters_per_unit: float | None = None, bounces: int = 30,
              progress=None) -> DayLight:
    """Integrate a day's direct and diffuse PAR per leaf.

    Parameters
    ----------
    canopy_or_meshes : Canopy, Trimesh, sequence of Trimesh, or (triangles, labels)
        As :func:`~leafsurf.canopy.light.intercept`.
    day : DayIrradiance
        From :func:`~leafsurf.canopy.sun.clear_sky_day` or
        :func:`~leafsurf.canopy.sun.weather_day`.
    rays : int
        Rays per direction (each sun step, each sky direction).
    sky : {'soc', 'uoc'}
        Angular distribution of the diffuse light.
    sky_n : int
        Directions of the sky.
    scatter : bool
        Follow reflected and transmitted light (:mod:`~leafsurf.canopy.scatter`).
    optics : Optics or dict of species -> Optics, optional
    engine, jitter, seed, domain, stems, bounces
        As :func:`~leafsurf.canopy.light.intercept`.
    meters_per_unit : float, optional
        Size of a scene unit, m; default from a Canopy's ``units``.
    progress : callable(done, total), optional
        Called after each direction set (the sky, then each sun step).

    Returns
    -------
    DayLight
    """
    check_choice(sky, "sky", SKIES)
    mpu = _mpu(canopy_or_meshes, meters_per_unit)
    steps = np.flatnonzero(day.sunlit)
    casts = rays * (sky_n + len(steps))
    if casts > MAX_RAY_CASTS:
        raise ValueError(f"rays: {rays} rays x {sky_n + len(steps)} directions = {casts} "
                         f"casts, above the limit {MAX_RAY_CASTS}")
    lit = prepare(canopy_or_meshes, domain=domain, stems=stems, engine=engine,
                  scatter=scatter)
    kw = dict(rays=rays, jitter=jitter, scatter=scatter, optics=optics, bounces=bounces)
    total = 1 + len(steps)
    res_sky = intercept(lit, sky=sky, sky_n=sky_n, seed=seed, **kw)
    if progress is not None:
        progress(1, total)
    g_m2 = lit.ground * mpu * mpu
    n = lit.n_leaves
    k = len(day.elevation)
    # µmol s-1 per leaf = PAR (µmol m-2 s-1, horizontal) x fraction x ground (m²)
    abs_rate = np.zeros((k, n))
    int_rate = np.zeros((k, n))
    abs_rate += day.diffuse_par[:, None] * res_sky.absorbed[None, :] * g_m2
    int_rate += day.diffuse_par[:, None] * res_sky.fraction[None, :] * g_m2
    hits = res_sky.hits.copy()
    n_rays = res_sky.rays
    for j, s in enumerate(steps):
        r = intercept(lit, sun=(day.elevation[s], day.azimuth[s]), seed=seed + 1 + j, **kw)
        abs_rate[s] += day.direct_par[s] * r.absorbed * g_m2
        int_rate[s] += day.direct_par[s] * r.fraction * g_m2
        hits += r.hits
        n_rays += r.rays
        if progress is not None:
            progress(2 + j, total)
    leaf_area = res_sky.leaf_area * mpu * mpu
    dt = day.step_seconds * 1e-6                                   # µmol -> mol over a step
    abs_total = abs_rate.sum(axis=0) * dt
    int_total = int_rate.sum(axis=0) * dt

    def per_area(v):
        return np.where(leaf_area > 0, v / np.where(leaf_area > 0, leaf_area, 1.0), 0.0)

    return DayLight(per_area(abs_total), per_area(int_total), abs_total, int_total,
                    leaf_area, hits, day.times, day.direct_par + day.diffuse_par,
                    abs_rate.sum(axis=1) / g_m2, int_rate.sum(axis=1) / g_m2, g_m2,
                    res_sky.labels, n_rays, lit.engine, bool(scatter), sky, day.source)


# --- output ------------------------------------------------------------------------------------

_DAY_COLUMNS = ("leaf", "plant_id", "leaf_id", "rank", "species", "leaf_area_m2",
                "par_absorbed_mol_m2_d", "par_intercepted_mol_m2_d", "par_absorbed_mol_d",
                "par_intercepted_mol_d", "rays_hit")


def write_day_csv(path: str | os.PathLike, result: DayLight) -> Path:
    """One row per leaf: leaf (instance index), plant_id, leaf_id, rank, species,
    leaf_area_m2, par_absorbed_mol_m2_d, par_intercepted_mol_m2_d (per unit leaf area),
    par_absorbed_mol_d, par_intercepted_mol_d (the leaf's total), rays_hit. Written
    atomically; floats with 17 significant digits."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_DAY_COLUMNS)
    lab = result.labels
    for i in range(len(result.absorbed)):
        w.writerow([i, int(lab["plant_id"][i]), int(lab["leaf_id"][i]), int(lab["rank"][i]),
                    str(lab["species"][i])]
                   + [repr(float(a[i])) for a in (result.leaf_area, result.absorbed,
                                                  result.intercepted, result.absorbed_total,
                                                  result.intercepted_total)]
                   + [int(result.hits[i])])
    with atomic_write(path) as fh:
        fh.write(buf.getvalue())
    return Path(path)


def plot_day(path_png: str | os.PathLike, result: DayLight, *, size=(800, 500),
             dpi: int = 100) -> Path:
    """Plot the day's course: PAR above the canopy and absorbed / intercepted by it, per m²
    of ground, against local time. Written atomically as a PNG."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.11, 0.12, 0.85, 0.78))
    t = result.times
    hours = np.asarray(t.hour + t.minute / 60.0, dtype=float)
    ax.plot(hours, result.incoming, "o-", color="goldenrod", label="above the canopy")
    ax.plot(hours, result.canopy_intercepted, "s-", color="tab:green", label="intercepted")
    ax.plot(hours, result.canopy_absorbed, "^-", color="darkgreen", label="absorbed")
    ax.set_xlim(0, 24)
    ax.set_xticks(range(0, 25, 3))
    ax.set_xlabel(f"local time, h ({t.tz})")
    ax.set_ylabel("PAR, µmol m$^{-2}$ s$^{-1}$ of ground")
    day = result.canopy_absorbed.sum() * (86400 / len(hours)) * 1e-6
    ax.set_title(f"{t[0].date()}: canopy absorbs {day:.1f} mol m$^{{-2}}$ d$^{{-1}}$ "
                 f"({result.source}, sky {result.sky}"
                 f"{', scattering' if result.scattering else ''})", fontsize=10)
    ax.legend(loc="upper left", fontsize=9)
    ax.grid(alpha=0.3)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    with atomic_write(path_png, "wb") as fh:
        fh.write(buf.getvalue())
    return Path(path_png)
