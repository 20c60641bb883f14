"""A day's light per leaf: the hourly sun and the diffuse sky, integrated over the day.

For each step of a :class:`~leafsurf.canopy.sun.DayIrradiance` with the sun up, the direct
beam is cast from the sun's position; the diffuse part comes from one sky (standard overcast
'soc' or uniform 'uoc', :func:`~leafsurf.canopy.light.sky_directions`), cast once since its
angular distribution does not change over the day. A leaf's flux at a step is

``direct_par x A_sun(step) + diffuse_par x A_sky``     (µmol s-1)

where ``A`` is the leaf's intercepted (or absorbed) :attr:`LightResult.area` in m² (the
horizontal area whose light it takes) and the PAR terms are on the horizontal, µmol m-2 s-1;
the day's integral is the sum over steps times the step length. The near infrared
(``bands=('par', 'nir')``, the default) is the same with the NIR irradiance
(:attr:`~leafsurf.canopy.sun.DayIrradiance.direct_nir`, W m-2) and the leaves' and soil's NIR
optical properties: without scattering the rays are cast once for both bands (interception
is geometry), with scattering each band has its own random walks. The scene's acceleration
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

from .._atomic import atomic_write, save_png
from .._validate import check_choice, check_count, check_positive
from .light import SKIES, SamplingWarning, intercept, prepare, read_light_scene, sampling_warning
from .scatter import BANDS, band_optics, leaf_optics

__all__ = ["DayLight", "light_day", "day_rays", "check_day_rays", "write_day_csv",
           "plot_day"]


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
    nir_absorbed : (n,) float or None
        Per leaf, MJ m-2 d-1 of NIR absorbed per unit leaf area (None without the 'nir'
        band).
    nir_absorbed_total : (n,) float or None
        Per leaf, MJ d-1 of NIR.
    incoming_nir, canopy_nir_absorbed : (k,) float or None
        Per step, W m-2 of ground: NIR above the canopy, and absorbed by all leaves.
    bands : tuple of str
        The bands computed.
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
    nir_absorbed: np.ndarray | None = None
    nir_absorbed_total: np.ndarray | None = None
    incoming_nir: np.ndarray | None = None
    canopy_nir_absorbed: np.ndarray | None = None
    bands: tuple = ("par",)


def _mpu(canopy_or_meshes, meters_per_unit) -> float:
    if meters_per_unit is not None:
        return check_positive(meters_per_unit, "meters_per_unit")
    units = getattr(canopy_or_meshes, "units", None)
    if units is None:
        raise ValueError("meters_per_unit: give it (the canopy does not say its units)")
    from ..units import meters_per_unit as mpu
    return float(mpu(units))


def _dark_sky(day, bands) -> bool:
    """No diffuse light in any band over the day (the polar night): no sky rays are cast."""
    return not any(np.any(d > 0) for d in
                   [day.diffuse_par] + ([day.diffuse_nir] if "nir" in bands else []))


def day_rays(day, *, rays: int, sky_n: int, scatter: bool = False,
             bands=("par", "nir")) -> tuple[int, str]:
    """The rays :func:`light_day` traces for ``day`` (cheap: the sun positions only), and
    how they are counted: ``rays`` x (``sky_n`` sky directions + one per sunlit step) x the
    bands (with scattering each band has its own rays)."""
    bands = _check_bands(bands)
    sunlit = int(np.count_nonzero(day.sunlit))
    dark = _dark_sky(day, bands)
    n_sky = 0 if dark else int(sky_n)
    per_band = len(bands) if scatter else 1
    # (no sun and no sky: one ray stands for the day's none)
    total = int(rays) * (n_sky + sunlit) * per_band if n_sky + sunlit else per_band
    how = (f"{rays} rays x ({n_sky} sky directions + {sunlit} sunlit steps)"
           + (f" x {per_band} bands" if per_band > 1 else ""))
    return total, how


def check_day_rays(day, *, rays: int, sky_n: int, scatter: bool = False,
                   bands=("par", "nir"), what: str | None = None) -> int:
    """Refuse, before any ray is cast, a day whose rays (:func:`day_rays`) are over the
    ``rays`` limit (:data:`leafsurf._limits.LIMITS`, ``LEAFSURF_LIMIT_RAYS``), or a sky of
    more directions than the ``sky_directions`` limit; return the rays."""
    from .._errors import option_hint
    from .._limits import check_limit

    check_count(rays, "rays")
    check_count(sky_n, "sky_n")
    check_limit("sky_directions", int(sky_n), what=option_hint("sky_n", str(int(sky_n))))
    total, how = day_rays(day, rays=rays, sky_n=sky_n, scatter=scatter, bands=bands)
    check_limit("rays", total, what=what or f"a day's course: {how}")
    return total


def light_day(canopy_or_meshes, day, *, rays: int = 100_000, sky: str = "soc",
              sky_n: int = 46, scatter: bool = False, optics=None, engine: str = "auto",
              jitter: bool = True, seed: int = 0, domain=None, stems: bool = True,
              meters_per_unit: float | None = None, bounces: int = 30,
              bands=("par", "nir"), progress=None) -> DayLight:
    """Integrate a day's direct and diffuse PAR per leaf.

    Parameters
    ----------
    canopy_or_meshes : Canopy, Trimesh, sequence of Trimesh, (triangles, labels) or path
        As :func:`~leafsurf.canopy.light.intercept` (a USD path's stage gives
        ``meters_per_unit``).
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
    optics : SpectralOptics, Optics or dict of species -> Optics, optional
        Both bands' (:class:`~leafsurf.canopy.scatter.SpectralOptics`, e.g. from
        :func:`~leafsurf.canopy.scatter.read_optics`), or PAR's (NIR then takes the
        literature defaults); default :data:`~leafsurf.canopy.scatter.PAR` and
        :data:`~leafsurf.canopy.scatter.NIR`.
    bands : sequence of {'par', 'nir'}
        Wavebands to compute; 'par' always is. With scattering each band costs its own
        random walks (NIR's, scattering 0.9 per leaf, about 6 bounces a ray).
    engine, jitter, seed, domain, stems, bounces
        As :func:`~leafsurf.canopy.light.intercept`.
    meters_per_unit : float, optional
        Size of a scene unit, m; default from a Canopy's ``units``.
    progress : callable(done, total), optional
        Called after each direction set (the sky, then each sun step).

    Returns
    -------
    DayLight

    Raises
    ------
    LimitError
        ``rays`` x (sky directions + sunlit steps) x bands (with scattering) over the
        ``rays`` limit (:func:`check_day_rays`), before any ray is cast.

    Warns
    -----
    SamplingWarning
        Fewer than :data:`~leafsurf.canopy.light.MIN_HITS_PER_LEAF` primary rays a leaf hit
        the leaves over the day.
    """
    import warnings

    check_choice(sky, "sky", SKIES)
    bands = _check_bands(bands)
    steps = np.flatnonzero(day.sunlit)
    check_day_rays(day, rays=rays, sky_n=sky_n, scatter=scatter, bands=bands)
    if isinstance(canopy_or_meshes, (str, os.PathLike)):     # read as 'leafsurf light' does
        canopy_or_meshes, stage_mpu, _ = read_light_scene(canopy_or_meshes, engine)
        meters_per_unit = stage_mpu if meters_per_unit is None else meters_per_unit
    mpu = _mpu(canopy_or_meshes, meters_per_unit)
    with warnings.catch_warnings():         # one warning for the day, not one a direction
        warnings.simplefilter("ignore", SamplingWarning)
        res = _light_day(canopy_or_meshes, day, steps, mpu, rays=rays, sky=sky, sky_n=sky_n,
                         scatter=scatter, optics=optics, engine=engine, jitter=jitter,
                         seed=seed, domain=domain, stems=stems, bounces=bounces, bands=bands,
                         progress=progress)
    if len(steps) or not _dark_sky(day, bands):     # (a day without light samples none)
        sampling_warning(int(res.hits.sum()), len(res.hits), rays)
    return res


def _light_day(canopy_or_meshes, day, steps, mpu, *, rays, sky, sky_n, scatter, optics,
               engine, jitter, seed, domain, stems, bounces, bands, progress) -> DayLight:
    lit = prepare(canopy_or_meshes, domain=domain, stems=stems, engine=engine,
                  scatter=scatter)
    kw = dict(rays=rays, jitter=jitter, scatter=scatter, optics=optics, bounces=bounces)
    total = 1 + len(steps)
    n, k = lit.n_leaves, len(day.elevation)
    g_m2 = lit.ground * mpu * mpu
    # per step and leaf, absorbed (per band) and intercepted flux, in units of the band's
    # irradiance (µmol s-1 or W) = irradiance on the horizontal x fraction x ground (m²)
    rate = {b: np.zeros((k, n)) for b in bands}
    int_rate = np.zeros((k, n))
    incoming = {"par": (day.direct_par, day.diffuse_par),
                "nir": (day.direct_nir, day.diffuse_nir)}
    hits = np.zeros(n, np.int64)
    n_rays = 0
    labels = leaf_area = None
    # a day without diffuse light (the polar night: none at all) casts no sky rays; with
    # no sun either, one ray (the leaves' labels and areas) stands for the day's none
    dark_sky = _dark_sky(day, bands)
    for j in range(total):                  # the sky (j = 0), then each sunlit step
        if j == 0 and dark_sky and len(steps):
            continue
        where = dict(sky=sky, sky_n=sky_n) if j == 0 else \
            dict(sun=(day.elevation[steps[j - 1]], day.azimuth[steps[j - 1]]))
        cast = {**kw, "rays": 1} if j == 0 and dark_sky else kw
        fraction, absorbed, res = _cast(lit, bands, seed=seed + j, **where, **cast)
        hits += res.hits
        n_rays += res.rays
        labels, leaf_area = res.labels, res.leaf_area
        if j == 0:
            int_rate += day.diffuse_par[:, None] * fraction[None, :] * g_m2
            for b in bands:
                rate[b] += incoming[b][1][:, None] * absorbed[b][None, :] * g_m2
        else:
            s = steps[j - 1]
            int_rate[s] += day.direct_par[s] * fraction * g_m2
            for b in bands:
                rate[b][s] += incoming[b][0][s] * absorbed[b] * g_m2
        if progress is not None:
            progress(j + 1, total)
    leaf_area = leaf_area * mpu * mpu
    dt = day.step_seconds * 1e-6          # µmol -> mol, J -> MJ over a step

    def per_area(v):
        return np.where(leaf_area > 0, v / np.where(leaf_area > 0, leaf_area, 1.0), 0.0)

    abs_total = rate["par"].sum(axis=0) * dt
    int_total = int_rate.sum(axis=0) * dt
    nir = {}
    if "nir" in bands:
        nir_total = rate["nir"].sum(axis=0) * dt
        nir = dict(nir_absorbed=per_area(nir_total), nir_absorbed_total=nir_total,
                   incoming_nir=day.direct_nir + day.diffuse_nir,
                   canopy_nir_absorbed=rate["nir"].sum(axis=1) / g_m2)
    return DayLight(per_area(abs_total), per_area(int_total), abs_total, int_total,
                    leaf_area, hits, day.times, day.direct_par + day.diffuse_par,
                    rate["par"].sum(axis=1) / g_m2, int_rate.sum(axis=1) / g_m2, g_m2,
                    labels, n_rays, lit.engine, bool(scatter), sky, day.source,
                    bands=bands, **nir)


def _check_bands(bands) -> tuple:
    if isinstance(bands, str):
        bands = (bands,)
    bands = tuple(bands)
    for b in bands:
        check_choice(b, "bands", tuple(BANDS))
    if "par" not in bands:
        raise ValueError(f"bands: {bands!r} must include 'par'")
    return tuple(b for b in BANDS if b in bands)             # par first, no repeats


def _cast(lit, bands, *, optics, scatter, seed, **kw):
    """One direction set: per-leaf intercepted fraction, absorbed fraction per band, and the
    PAR :class:`LightResult` (hits, rays, labels, leaf areas)."""
    res = intercept(lit, optics=optics, scatter=scatter, seed=seed, band="par", **kw)
    absorbed = {"par": res.absorbed}
    for b in bands[1:]:
        if scatter:                           # the band's own walks, and its primary rays
            rb = intercept(lit, optics=optics, scatter=True, seed=seed, band=b, **kw)
            absorbed[b] = rb.absorbed
        else:                                 # the same first hits, the band's absorptance
            r, t, _ = leaf_optics(band_optics(optics, b), res.labels["species"], BANDS[b])
            absorbed[b] = res.fraction * (1.0 - r - t)
    return res.fraction, absorbed, res


# --- output ------------------------------------------------------------------------------------

_DAY_COLUMNS = ("leaf", "plant_id", "leaf_id", "rank", "species", "leaf_area_m2",
                "par_absorbed_mol_m2_d", "par_intercepted_mol_m2_d", "par_absorbed_mol_d",
                "par_intercepted_mol_d", "rays_hit")


_NIR_COLUMNS = ("nir_absorbed_mj_m2_d", "nir_absorbed_mj_d")


def write_day_csv(path: str | os.PathLike, result: DayLight) -> Path:
    """One row per leaf: leaf (instance index), plant_id, leaf_id, rank, species,
    leaf_area_m2, par_absorbed_mol_m2_d, par_intercepted_mol_m2_d (per unit leaf area),
    par_absorbed_mol_d, par_intercepted_mol_d (the leaf's total), rays_hit, and with the
    NIR band nir_absorbed_mj_m2_d (per unit leaf area) and nir_absorbed_mj_d. Written
    atomically; floats with 17 significant digits."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    has_nir = result.nir_absorbed is not None
    w.writerow(_DAY_COLUMNS + (_NIR_COLUMNS if has_nir else ()))
    lab = result.labels
    cols = [result.leaf_area, result.absorbed, result.intercepted, result.absorbed_total,
            result.intercepted_total]
    nir_cols = [result.nir_absorbed, result.nir_absorbed_total] if has_nir else []
    for i in range(len(result.absorbed)):
        w.writerow([i, int(lab["plant_id"][i]), int(lab["leaf_id"][i]), int(lab["rank"][i]),
                    str(lab["species"][i])]
                   + [repr(float(a[i])) for a in cols]
                   + [int(result.hits[i])]
                   + [repr(float(a[i])) for a in nir_cols])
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
    step = (t[1] - t[0]).total_seconds() if len(t) > 1 else 86400.0   # (23 h DST days)
    day = result.canopy_absorbed.sum() * step * 1e-6
    ax.set_title(f"{t[0].date()}: canopy absorbs {day:.1f} mol m$^{{-2}}$ d$^{{-1}}$ "
                 f"({result.source}, sky {result.sky}"
                 f"{', scattering' if result.scattering else ''})", fontsize=10)
    ax.legend(loc="upper left", fontsize=9)
    ax.grid(alpha=0.3)
    save_png(fig, path_png, dpi=dpi)
    return Path(path_png)
