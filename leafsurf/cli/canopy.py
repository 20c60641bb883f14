"""``leafsurf canopy``, ``light``: canopies of plant models and the light they intercept."""

from __future__ import annotations

import os

from .._errors import LeafsurfError
from ._common import (_library, _out_path, _progress_bar)


def _cmd_canopy(args) -> int:
    from ..canopy.scene import write_canopy
    from ..canopy.plants import build_canopy, load_model, plot_canopy

    from .library import _check_output_units

    _check_output_units(os.path.splitext(args.output)[1].lower(), args.output_units)
    model = load_model(args.model)
    progress, bar = _progress_bar(args.plants, "plants")
    try:
        canopy = build_canopy(model, plants=args.plants, rows=args.rows, spacing=args.spacing,
                              row_spacing=args.row_spacing, age=args.age, seed=args.seed,
                              library=_library(args.library) if args.library else None,
                              progress=None if progress is None
                              else (lambda done, total: progress(done, 0.0)))
    finally:
        if bar is not None:
            bar.close()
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
    print(f"{model.name} at age {args.age}: {args.plants} cop{'y' if args.plants == 1 else 'ies'} "
          f"of the model, {len(canopy)} leaves, "
          f"{len(canopy.prototypes)} distinct leaf shapes -> {args.output}{written_in}"
          + (f", preview {args.png}" if args.png else ""))
    return 0


def _cmd_light(args) -> int:
    from ..export.usd import read_usd_trimeshes
    from ..canopy.usd import read_usd_canopy_triangles
    from ..canopy.light import intercept, plot_light, write_light_csv

    scene = read_usd_canopy_triangles(args.canopy)
    if len(scene[0]) == 0:
        # not a canopy: every Mesh of the stage is one leaf (a leaf from 'leafsurf place')
        scene = read_usd_trimeshes(args.canopy)
        if not scene:
            raise LeafsurfError(f"{args.canopy}: no leaves (no UsdGeom.PointInstancer and no "
                                "Mesh with triangles)")
    if (args.sun is None) == (args.sky is None):
        raise LeafsurfError("give one of --sun ELEVATION,AZIMUTH and --sky uoc|soc")
    sun = None
    if args.sun is not None:
        try:
            el, az = (float(v) for v in args.sun.split(","))
        except ValueError:
            raise LeafsurfError(f"--sun: expected ELEVATION,AZIMUTH in degrees, got "
                                f"{args.sun!r}") from None
        sun = (el, az)
    res = intercept(scene, sun=sun, sky=args.sky, rays=args.rays, seed=args.seed)
    write_light_csv(_out_path(args.output), res)
    if args.png:
        plot_light(_out_path(args.png), scene, res)
    print(f"{args.canopy}: {len(res.fraction)} leaves intercept {100 * res.total:.1f}% of the "
          f"incident light ({res.rays} rays, {res.engine}) -> {args.output}")
    return 0


def register(sub) -> None:
    """Add this module's commands to the ``leafsurf`` subparsers ``sub``."""
    cp = sub.add_parser("canopy", help="plants of an L-system model on rows, as one scene")
    cp.add_argument("model", help="plant model: .py (plain-Python L-system) or .lpy")
    cp.add_argument("--plants", type=int, default=1)
    cp.add_argument("--rows", type=int, default=None)
    cp.add_argument("--spacing", type=float, default=0.5, help="between plants in a row, m")
    cp.add_argument("--row-spacing", type=float, default=None, help="between rows, m")
    cp.add_argument("--age", type=int, default=10, help="derivation steps")
    cp.add_argument("--seed", type=int, default=0)
    cp.add_argument("--library", default=None)
    cp.add_argument("--flatten", action="store_true", help="USD: flattened meshes instead "
                    "of a PointInstancer")
    cp.add_argument("-o", "--output", required=True,
                    help="file; .usda/.usdc/.usd (instanced), .glb, .ply, .can (CARIBU)")
    cp.add_argument("--output-units", default=None,
                    help="units of a .ply/.obj/.stl (default: the canopy's); .glb is metres")
    cp.add_argument("--png", default=None, help="PNG preview")
    cp.set_defaults(func=_cmd_canopy)

    lt = sub.add_parser("light", help="light intercepted by each leaf of a USD canopy")
    lt.add_argument("canopy", help="a canopy written by 'leafsurf canopy' (.usd*), or any USD "
                    "stage whose meshes are leaves (one from 'leafsurf place')")
    lt.add_argument("--sun", default=None, help="ELEVATION,AZIMUTH in degrees "
                    "(azimuth clockwise from north = +y)")
    lt.add_argument("--sky", default=None, choices=("uoc", "soc"),
                    help="uniform or standard overcast sky instead of the sun")
    lt.add_argument("--rays", type=int, default=200_000)
    lt.add_argument("--seed", type=int, default=0)
    lt.add_argument("-o", "--output", required=True, help="CSV, one row per leaf")
    lt.add_argument("--png", default=None, help="PNG of the canopy coloured by interception")
    lt.set_defaults(func=_cmd_light)
