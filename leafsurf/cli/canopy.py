"""``leafsurf canopy``, ``light``: canopies of plant models and the light they intercept."""

from __future__ import annotations

import contextlib
import os
import sys

from .._errors import LeafsurfError
from ._common import (_library, _out_path, count, counting_progress, integer, number,
                      numbers, positive, show_warnings)


def _sun_check(vals: list) -> str | None:
    """Why an ELEVATION,AZIMUTH pair is refused, or None."""
    if not 0.0 < vals[0] <= 90.0:
        return ("the elevation must be in (0, 90] degrees: a sun at or below the horizon "
                "sends no direct light (use --sky for diffuse light)")
    if not -360.0 <= vals[1] <= 360.0:
        return "the azimuth must be in [-360, 360] degrees (clockwise from north = +y)"
    return None


#: the suffixes of USD canopies (what --flatten applies to)
_USD_SUFFIXES = (".usda", ".usdc", ".usd")


def _cmd_canopy(args) -> int:
    """``leafsurf canopy``: with ``--max-modules`` as the module limit while it runs."""
    from .lsystem import _module_limit

    with _module_limit(args):
        return _canopy(args)


def _canopy(args) -> int:
    """Build the canopy of ``args.model`` and write it (warnings of leaves below the ground
    and of the turtle as one line each on stderr)."""
    import warnings

    from .._errors import option_hint
    from .._limits import check_limit
    from ..canopy.plants import BelowGroundWarning, build_canopy, load_model, plot_canopy
    from ..canopy.scene import write_canopy
    from ..lsystem.turtle import TurtleWarning
    from .library import _check_output_units

    check_limit("plants", args.plants, what=option_hint("plants", str(args.plants)))
    if args.flatten and os.path.splitext(args.output)[1].lower() not in _USD_SUFFIXES:
        raise LeafsurfError(f"--flatten: USD output only (.usda/.usdc/.usd), not "
                            f"{args.output}")
    _check_output_units(os.path.splitext(args.output)[1].lower(), args.output_units)
    if args.rows is not None and args.rows > args.plants:
        raise LeafsurfError(f"--rows {args.rows}: more rows than plants (--plants "
                            f"{args.plants}); give at most {args.plants} rows")
    is_can = os.path.splitext(args.output)[1].lower() == ".can"
    if is_can:
        from ..canopy.caribu import MAX_PLANTS
        if args.plants > MAX_PLANTS:
            raise LeafsurfError(f"-o {args.output}: CARIBU labels hold at most {MAX_PLANTS} "
                                f"plants (--plants {args.plants}); write fewer plants, or "
                                "another format (.usdc, .glb, .ply)")
    model = load_model(args.model)     # the model's own errors: one message, file and line
    age = model.age(args.age)          # --age, else the model's own default
    with counting_progress(args.plants, "building", "plants") as progress, \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BelowGroundWarning)
        warnings.simplefilter("always", TurtleWarning)
        canopy = build_canopy(model, plants=args.plants, rows=args.rows,
                              spacing=args.spacing, row_spacing=args.row_spacing, age=age,
                              seed=args.seed,
                              library=_library(args.library) if args.library else None,
                              progress=progress)
    show_warnings(caught)
    if is_can:                         # (the labels' sizes: before anything is written)
        from ..canopy.caribu import can_label_problem
        problem = can_label_problem(canopy)
        if problem:
            raise LeafsurfError(f"-o {args.output}: {problem}")
    kw = {"flatten": True} if args.flatten else {}
    out = _out_path(args.output)
    written_in = ""
    suffix = os.path.splitext(out)[1].lower()
    if suffix in (".glb", ".ply", ".obj", ".stl"):
        from ..export.mesh import mesh_units
        from .library import _units_note

        kw["output_units"] = args.output_units
        written_in = _units_note(mesh_units(suffix[1:], canopy.units, args.output_units)[1])
    write_canopy(out, canopy, **kw)
    if args.png:
        plot_canopy(_out_path(args.png), canopy)
    print(f"{model.name} at age {age}: {count(args.plants, 'copy', 'copies')} of the model, "
          f"{count(len(canopy), 'leaf', 'leaves')}, "
          f"{count(len(canopy.prototypes), 'distinct leaf shape')} -> {args.output}{written_in}"
          + (f", preview {args.png}" if args.png else ""))
    return 0


def _optics(args, species):
    """The optical properties the options give: ``--optics FILE`` (both bands, per species,
    checked against the canopy's ``species``) or the PAR values of ``--reflectance``,
    ``--transmittance``, ``--soil-reflectance`` (NIR then takes its defaults)."""
    from ..canopy.scatter import PAR, Optics, read_optics
    single = (args.reflectance, args.transmittance, args.soil_reflectance)
    if args.optics is not None:
        if any(v is not None for v in single):
            raise LeafsurfError("give --optics FILE or --reflectance/--transmittance/"
                                "--soil-reflectance, not both")
        return read_optics(args.optics, species=species)
    r, t, s = (PAR.reflectance if args.reflectance is None else args.reflectance,
               PAR.transmittance if args.transmittance is None else args.transmittance,
               PAR.soil if args.soil_reflectance is None else args.soil_reflectance)
    try:
        return Optics(r, t, s)
    except ValueError as exc:
        raise LeafsurfError(f"--reflectance/--transmittance/--soil-reflectance: {exc}") from None


def _species(scene) -> list[str]:
    """The species named in a scene read by :func:`_light_scene`."""
    import numpy as np
    if isinstance(scene, tuple) and len(scene) == 2 and hasattr(scene[1], "species"):
        values = scene[1].species
    elif hasattr(scene, "labels"):
        values = scene.labels["species"]
    else:                                   # one leaf per mesh: the species it records
        from ..export import leaf_info

        values = [leaf_info(m, "species") or "" for m in scene]
    return sorted(set(np.asarray(values, dtype=str).tolist()) - {""})


def _light_scene(path: str, engine: str):
    """The scene and metres per unit of the USD ``path`` (:func:`read_light_scene`), what
    the stage does not declare as one warning line each."""
    from ..canopy.light import read_light_scene

    scene, mpu, notes = read_light_scene(path, engine)
    for note in notes:
        print(f"leafsurf: warning: {note}", file=sys.stderr)
    return scene, mpu


def _cmd_light(args) -> int:
    from .._limits import check_limit

    site = None if args.site is None else tuple(args.site)
    n_dirs = args.sky_n if args.sky is not None and site is None else 1
    if args.sky is not None or site is not None:
        check_limit("sky_directions", args.sky_n, what=f"--sky-n {args.sky_n}")
    check_limit("rays", args.rays * n_dirs, what=f"--rays {args.rays}"
                + (f" x --sky-n {args.sky_n} directions" if n_dirs > 1 else ""))
    sun = None if args.sun is None else tuple(args.sun)
    if site is not None and sun is not None:
        raise LeafsurfError("give --site (a day's course) or --sun (one direction), not both")
    if site is None and (sun is None) == (args.sky is None):
        raise LeafsurfError("give one of --site LAT,LON (with --date), --sun "
                            "ELEVATION,AZIMUTH and --sky uoc|soc")
    if site is None and (args.date or args.weather or args.tz or args.plot_day):
        raise LeafsurfError("--date, --tz, --weather and --plot-day need --site LAT,LON")
    if site is not None:
        from ..canopy.sun import check_site
        site = check_site(*site)
    if site is not None and args.date is None and args.weather is None:
        raise LeafsurfError("--site: give --date YYYY-MM-DD (or --weather FILE of one day)")
    if args.write_usd is not None and args.write_usd != "" \
            and not args.write_usd.lower().endswith((".usda", ".usdc", ".usd")):
        raise LeafsurfError(f"--write-usd: {args.write_usd!r} is not a .usda/.usdc/.usd path")
    if args.optics is not None and not os.path.isfile(args.optics):
        raise LeafsurfError(f"--optics: {args.optics}: no such file")
    if args.bands != "par,nir" and site is None:
        raise LeafsurfError("--bands needs --site (one direction or sky reports PAR only)")
    if args.scatter and args.engine == "zbuffer":
        raise LeafsurfError("--scatter: --engine zbuffer casts parallel rays only "
                            "(use auto, embree, bvh, triangle or instanced)")
    if args.png and args.engine == "instanced":
        raise LeafsurfError("--png: not with --engine instanced (the picture draws every "
                            "world triangle); write --write-usd and view the USD instead")
    day = None if site is None else _day(args, site)     # (its rays checked: cheap first)
    scene, mpu = _light_scene(args.canopy, args.engine)
    optics = _optics(args, _species(scene))
    if site is not None:
        return _light_day(args, scene, mpu, site, optics, day)
    import warnings

    from ..canopy.light import (SamplingWarning, beyond_ground, intercept, plot_light,
                                write_light_csv)

    with (counting_progress(n_dirs, "light", "directions") if n_dirs > 1
          else contextlib.nullcontext()) as progress, \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SamplingWarning)
        res = intercept(scene, sun=sun, sky=args.sky, sky_n=args.sky_n, rays=args.rays,
                        seed=args.seed, jitter=args.jitter, scatter=args.scatter,
                        optics=optics, engine=args.engine, progress=progress)
    show_warnings(caught)
    if args.write_usd is not None:           # (first: the stage is what can be refused)
        _write_usd(args, res.relative_absorbed, "relative_absorbed",
                   "absorbed flux per leaf area / horizontal irradiance above the canopy")
    write_light_csv(_out_path(args.output), res, meters_per_unit=mpu)
    if args.png:
        plot_light(_out_path(args.png), scene, res)
    absorbed = res.absorbed.sum()
    n = len(res.fraction)
    verbs = ("intercepts", "absorbs") if n == 1 else ("intercept", "absorb")
    # (fractions of the light on the ground area: a low sun also lights an isolated
    # stand's sides, and the leaves can take more than the ground under them receives)
    sides = " (more than falls on the ground area: the sun lights the stand's sides)" \
        if beyond_ground(res) else ""
    print(f"{args.canopy}: {count(n, 'leaf', 'leaves')} {verbs[0]} {100 * res.total:.1f}% "
          f"and {verbs[1]} {100 * absorbed:.1f}% of the light on the ground area{sides}"
          f"{' (with scattering)' if args.scatter else ''} ({res.rays} rays, {res.engine}) "
          f"-> {args.output}")
    return 0


def _write_usd(args, values, name: str, doc: str, more=()) -> None:
    """The per-leaf ``values`` as primvar ``name`` (and displayColor), then each
    ``(values, name, doc)`` of ``more`` as a primvar without colours."""
    from ..canopy.usd import write_leaf_primvar
    out = _out_path(args.write_usd or args.canopy)
    write_leaf_primvar(args.canopy, values, name=name, output=out, doc=doc)
    for v, n, d in more:
        write_leaf_primvar(out, v, name=n, output=out, doc=d, color=False)


def _day(args, site):
    """The day's irradiance at ``site`` (clear sky or ``--weather``), its rays checked
    against the limit: ``--rays`` x (``--sky-n`` + sunlit steps) x bands with
    ``--scatter`` (:func:`~leafsurf.canopy.daylight.check_day_rays`)."""
    from ..canopy.daylight import _dark_sky, check_day_rays
    from ..canopy.sun import clear_sky_day, weather_day

    lat, lon = site
    if args.weather:
        if os.path.isdir(args.weather):
            raise LeafsurfError(f"--weather: {args.weather}: is a directory, not a CSV file")
        day = weather_day(args.weather, lat, lon, args.date, tz=args.tz,
                          times_at=args.times_at)
    else:
        day = clear_sky_day(lat, lon, args.date, tz=args.tz)
    bands = tuple(args.bands.split(","))
    sky = "no sky (no diffuse light)" if _dark_sky(day, bands) else f"--sky-n {args.sky_n}"
    sunlit = int(day.sunlit.sum())
    per_band = len(bands) if args.scatter else 1
    check_day_rays(day, rays=args.rays, sky_n=args.sky_n, scatter=args.scatter, bands=bands,
                   what=f"--rays {args.rays} x ({sky} + {count(sunlit, 'sunlit step')}) "
                   "directions" + (f" x {per_band} bands (--scatter)" if per_band > 1 else ""))
    return day


def _light_day(args, scene, mpu: float, site, optics, day) -> int:
    import warnings

    from ..canopy.daylight import light_day, plot_day, write_day_csv
    from ..canopy.light import SamplingWarning, plot_light

    lat, lon = site
    with counting_progress(1 + int(day.sunlit.sum()), "light", "directions") as progress, \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SamplingWarning)
        res = light_day(scene, day, rays=args.rays, sky=args.sky or "soc", sky_n=args.sky_n,
                        scatter=args.scatter, optics=optics, seed=args.seed,
                        engine=args.engine, bands=tuple(args.bands.split(",")),
                        meters_per_unit=mpu, progress=progress)
    show_warnings(caught)
    if args.write_usd is not None:           # (first: the stage is what can be refused)
        more = () if res.nir_absorbed is None else [
            (res.nir_absorbed, "nir_absorbed", "NIR absorbed over the day, MJ m-2 d-1 of leaf "
             "area")]
        _write_usd(args, res.absorbed, "par_absorbed",
                   "PAR absorbed over the day, mol m-2 d-1 of leaf area", more)
    write_day_csv(_out_path(args.output), res)
    if args.png:
        plot_light(_out_path(args.png), scene, values=res.absorbed,
                   label="PAR absorbed, mol m$^{-2}$ d$^{-1}$")
    if args.plot_day:
        plot_day(_out_path(args.plot_day), res)
    nir = "" if res.nir_absorbed is None else (
        f" and {res.nir_absorbed_total.sum():.3g} MJ of NIR "
        f"({res.canopy_nir_absorbed.sum() * day.step_seconds * 1e-6:.2f} MJ m-2 of ground, "
        f"of {day.daily_nir():.1f} above)")
    print(f"{args.canopy}: {day.times[0].date()} at {lat:g},{lon:g} ({day.source}): "
          f"{day.daily_par():.1f} mol m-2 d-1 of PAR above the canopy; "
          f"{count(len(res.absorbed), 'leaf absorbs', 'leaves absorb')} "
          f"{res.absorbed_total.sum():.3g} mol of PAR "
          f"({res.canopy_absorbed.sum() * day.step_seconds * 1e-6:.1f} mol m-2 of ground)"
          f"{nir}"
          f"{' with scattering' if args.scatter else ''} ({res.rays} rays, {res.engine}) "
          f"-> {args.output}")
    return 0


def register(sub) -> None:
    """Add this module's commands to the ``leafsurf`` subparsers ``sub``."""
    cp = sub.add_parser("canopy", help="plants of an L-system model on rows, as one scene")
    cp.add_argument("model", help="plant model: .py (plain-Python L-system) or .lpy")
    cp.add_argument("--plants", type=integer("number of plants"), default=1,
                    help="number of plants (limit: env LEAFSURF_LIMIT_PLANTS)")
    cp.add_argument("--rows", type=integer("rows of plants"), default=None)
    cp.add_argument("--spacing", type=positive("metres between plants in a row"),
                    default=0.5, help="between plants in a row, m")
    cp.add_argument("--row-spacing", type=positive("metres between rows"), default=None,
                    help="between rows, m")
    cp.add_argument("--age", type=integer("derivation steps", lo=0), default=None,
                    help="the model's age: an .lpy's AGE extern (else its number of "
                    "derivation steps), a .py's lsystem(age) (default: the model's own: "
                    "extern(AGE=...), 'derivation length:' or lsystem(age=...); else 10)")
    cp.add_argument("--seed", type=integer("random seed", lo=0), default=0)
    cp.add_argument("--max-modules", type=integer("modules of the derived string"),
                    default=None, help="limit on the modules of the model's derived string "
                    "(default 1,000,000; env LEAFSURF_LIMIT_MODULES)")
    cp.add_argument("--library", default=None)
    cp.add_argument("--flatten", action="store_true", help="USD output only: flattened "
                    "meshes instead of a PointInstancer")
    cp.add_argument("-o", "--output", required=True,
                    help="file; .usda/.usdc/.usd (instanced), .glb, .ply, .can (CARIBU)")
    cp.add_argument("--output-units", default=None,
                    help="units of a .ply/.obj/.stl (default: the canopy's); .glb is metres")
    cp.add_argument("--png", default=None, help="PNG preview")
    cp.set_defaults(func=_cmd_canopy, outputs=(("output", "-o", "canopy"),
                                               ("png", "--png", (".png",))))

    lt = sub.add_parser("light", help="light intercepted and absorbed by each leaf of a USD "
                        "canopy: one direction, a sky, or a day's course at a site")
    lt.add_argument("canopy", help="a canopy written by 'leafsurf canopy' (.usd*), or any USD "
                    "stage whose meshes are leaves (one from 'leafsurf place')")
    lt.add_argument("--sun", default=None,
                    type=numbers(2, "ELEVATION,AZIMUTH of the sun in degrees",
                                 check=_sun_check),
                    help="ELEVATION,AZIMUTH in degrees: elevation in (0, 90], azimuth in "
                    "[-360, 360] clockwise from north = +y")
    lt.add_argument("--sky", default=None, choices=("uoc", "soc"),
                    help="uniform or standard overcast sky instead of the sun; with --site, "
                    "the diffuse light's sky (default soc)")
    lt.add_argument("--sky-n", type=integer("directions of the sky"), default=46,
                    help="directions of the sky (limit: env LEAFSURF_LIMIT_SKY_DIRECTIONS)")
    lt.add_argument("--site", default=None,
                    type=numbers(2, "LATITUDE,LONGITUDE of the site in degrees"), help="LATITUDE,LONGITUDE in degrees (north, east "
                    "positive): the day's course of the sun and sky (needs pvlib)")
    lt.add_argument("--date", default=None, help="with --site: local date YYYY-MM-DD")
    lt.add_argument("--tz", default=None, help="with --site: IANA time zone (default the "
                    "longitude's fixed offset)")
    lt.add_argument("--weather", default=None, help="with --site: hourly CSV of measured "
                    "radiation (columns time, global [, diffuse], W m-2) instead of clear sky")
    lt.add_argument("--times-at", default="middle", choices=("middle", "start", "end"),
                    help="--weather: what a row's time stamps (default middle)")
    lt.add_argument("--scatter", action="store_true", help="follow the light leaves reflect "
                    "and transmit and the soil reflects (Monte Carlo; Embree if installed, or the "
                    "instanced BVH)")
    lt.add_argument("--reflectance", type=number("leaf PAR reflectance", lo=0, hi=1),
                    default=None, help="leaf PAR reflectance (default 0.10)")
    lt.add_argument("--transmittance", type=number("leaf PAR transmittance", lo=0, hi=1),
                    default=None, help="leaf PAR transmittance (default 0.05)")
    lt.add_argument("--soil-reflectance", type=number("soil PAR reflectance", lo=0, hi=1),
                    default=None, help="soil PAR reflectance (default 0.10)")
    lt.add_argument("--optics", default=None, metavar="FILE",
                    help="CSV species,band,reflectance,transmittance: per-species PAR and "
                    "NIR optical properties ('*' other species, 'soil' the ground)")
    lt.add_argument("--bands", default="par,nir", choices=("par,nir", "par"),
                    metavar="{par,nir | par}",
                    help="with --site: wavebands absorbed per leaf, 'par,nir' (default; NIR "
                    "from 0.52 of the shortwave) or 'par'")
    lt.add_argument("--rays", type=integer("rays per direction"), default=200_000,
                    help="rays per direction (limit: env LEAFSURF_LIMIT_RAYS, on the rays of every "
                    "direction: a day's are --rays x (--sky-n + sunlit steps), x 2 bands "
                    "with --scatter)")
    lt.add_argument("--engine", default="auto",
                    choices=("auto", "embree", "zbuffer", "bvh", "triangle", "instanced"),
                    help="ray engine: auto = Embree if installed, else the numba z-buffer "
                    "(with --scatter the numba bvh); triangle = trimesh's pure-Python "
                    "intersector (slow; a check); "
                    "instanced = the PointInstancer's prototypes, never expanded (large "
                    "canopies; z-buffer, and a two-level BVH for --scatter)")
    lt.add_argument("--seed", type=integer("random seed", lo=0), default=0, help="of the ray jitter and the "
                    "scattering")
    lt.add_argument("--jitter", action="store_true", help="--sun/--sky: jitter each ray in "
                    "its grid cell (seeded; a day's course always jitters)")
    lt.add_argument("-o", "--output", required=True, help="CSV, one row per leaf")
    lt.add_argument("--write-usd", nargs="?", const="", default=None, metavar="PATH",
                    help="write per-leaf absorbed light as primvars (PAR, and NIR for a "
                    "day; displayColor by the PAR) onto the canopy's USD, in place or to PATH")
    lt.add_argument("--png", default=None, help="PNG of the canopy coloured by the light")
    lt.add_argument("--plot-day", default=None, help="with --site: PNG of the day's course")
    lt.set_defaults(func=_cmd_light, outputs=(("output", "-o", (".csv",)),
                                              ("png", "--png", (".png",)),
                                              ("plot_day", "--plot-day", (".png",))))
