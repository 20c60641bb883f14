"""``leafsurf canopy``, ``light``: canopies of plant models and the light they intercept."""

from __future__ import annotations

from .._errors import LeafsurfError
from ._common import (_library, _out_path, _progress_bar, integer, numbers, positive)


def _sun_check(vals: list) -> str | None:
    """Why an ELEVATION,AZIMUTH pair is refused, or None."""
    if 0.0 < vals[0] <= 90.0:
        return None
    return ("the elevation must be in (0, 90] degrees: a sun at or below the horizon sends "
            "no direct light (use --sky for diffuse light)")


def _cmd_canopy(args) -> int:
    from .._errors import option_hint
    from .._limits import check_limit
    from ..canopy.plants import build_canopy, load_model, plot_canopy
    from ..canopy.scene import write_canopy
    from .lsystem import _limit_env

    check_limit("plants", args.plants, what=option_hint("plants", str(args.plants)))
    _limit_env(args)
    model = load_model(args.model)     # the model's own errors: one message, file and line
    progress, bar = _progress_bar(args.plants, "building", unit="plants")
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
    write_canopy(_out_path(args.output), canopy, **kw)
    if args.png:
        plot_canopy(_out_path(args.png), canopy)
    print(f"{model.name} at age {args.age}: {args.plants} cop{'y' if args.plants == 1 else 'ies'} "
          f"of the model, {len(canopy)} leaves, "
          f"{len(canopy.prototypes)} distinct leaf shapes -> {args.output}"
          + (f", preview {args.png}" if args.png else ""))
    return 0


def _cmd_light(args) -> int:
    from .._limits import check_limit
    from ..canopy.light import intercept, plot_light, write_light_csv
    from ..canopy.usd import read_usd_canopy_triangles
    from ..export.usd import read_usd_trimeshes

    check_limit("rays", args.rays, what=f"--rays {args.rays}")
    if (args.sun is None) == (args.sky is None):
        raise LeafsurfError("give one of --sun ELEVATION,AZIMUTH and --sky uoc|soc")
    scene = read_usd_canopy_triangles(args.canopy)
    if len(scene[0]) == 0:
        # not a canopy: every Mesh of the stage is one leaf (a leaf from 'leafsurf place')
        scene = read_usd_trimeshes(args.canopy)
        if not scene:
            raise LeafsurfError(f"{args.canopy}: no leaves (no UsdGeom.PointInstancer and no "
                                "Mesh with triangles)")
    sun = None if args.sun is None else tuple(args.sun)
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
    cp.add_argument("--plants", type=integer("number of plants"), default=1,
                    help="number of plants (limit: env LEAFSURF_LIMIT_PLANTS)")
    cp.add_argument("--rows", type=integer("rows of plants"), default=None)
    cp.add_argument("--spacing", type=positive("metres between plants in a row"),
                    default=0.5, help="between plants in a row, m")
    cp.add_argument("--row-spacing", type=positive("metres between rows"), default=None,
                    help="between rows, m")
    cp.add_argument("--age", type=integer("derivation steps", lo=0), default=10,
                    help="derivation steps")
    cp.add_argument("--seed", type=integer("random seed", lo=0), default=0)
    cp.add_argument("--max-modules", type=integer("modules of the derived string"),
                    default=None, help="limit on the modules of the model's derived string "
                    "(default 1,000,000; env LEAFSURF_LIMIT_MODULES)")
    cp.add_argument("--library", default=None)
    cp.add_argument("--flatten", action="store_true", help="USD: flattened meshes instead "
                    "of a PointInstancer")
    cp.add_argument("-o", "--output", required=True,
                    help="file; .usda/.usdc/.usd (instanced), .glb, .ply, .can (CARIBU)")
    cp.add_argument("--png", default=None, help="PNG preview")
    cp.set_defaults(func=_cmd_canopy, outputs=(("output", "-o", "canopy"),
                                               ("png", "--png", (".png",))))

    lt = sub.add_parser("light", help="light intercepted by each leaf of a USD canopy")
    lt.add_argument("canopy", help="a canopy written by 'leafsurf canopy' (.usd*), or any USD "
                    "stage whose meshes are leaves (one from 'leafsurf place')")
    lt.add_argument("--sun", default=None,
                    type=numbers(2, "ELEVATION,AZIMUTH of the sun in degrees",
                                 check=_sun_check),
                    help="ELEVATION,AZIMUTH in degrees (azimuth clockwise from north = +y)")
    lt.add_argument("--sky", default=None, choices=("uoc", "soc"),
                    help="uniform or standard overcast sky instead of the sun")
    lt.add_argument("--rays", type=integer("rays traced"), default=200_000,
                    help="rays traced (limit: env LEAFSURF_LIMIT_RAYS)")
    lt.add_argument("--seed", type=integer("random seed", lo=0), default=0)
    lt.add_argument("-o", "--output", required=True, help="CSV, one row per leaf")
    lt.add_argument("--png", default=None, help="PNG of the canopy coloured by interception")
    lt.set_defaults(func=_cmd_light, outputs=(("output", "-o", (".csv",)),
                                              ("png", "--png", (".png",))))
