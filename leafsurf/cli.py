"""The ``leafsurf`` command line: a thin layer over the library API.

Library code raises :class:`leafsurf.LeafsurfError`; here it is printed (``leafsurf: error:
...``) and the exit code is 1 (2 for usage errors, as argparse does). Output files are written
atomically, so a failed command leaves nothing half-written.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from . import __version__
from ._errors import LeafsurfError

__all__ = ["main"]


def _progress_bar(total: int, desc: str):
    """A tqdm progress callback ``(n_points, max_error)`` on stderr, or None if not a tty."""
    if not sys.stderr.isatty():
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit="pt", leave=False)

    def update(n_points: int, max_error: float) -> None:
        bar.update(n_points - bar.n)
        bar.set_postfix_str(f"max error {max_error:.4g}")

    return update, bar


def _scan_path(value: str) -> str:
    """A scan argument: a path, or ``sample:NAME`` for a bundled scan."""
    if value.startswith("sample:"):
        from .data import sample_scan

        return str(sample_scan(value[len("sample:"):]))
    return value


def _out_path(value: str | None) -> str | None:
    """An output path; its directory is created (the file itself is written atomically)."""
    if value:
        from pathlib import Path

        Path(value).expanduser().resolve().parent.mkdir(parents=True, exist_ok=True)
    return value


def _cmd_fit(args) -> int:
    from .fit import fit_leaf
    from .report import plot_fit

    args.scan = _scan_path(args.scan)

    progress, bar = _progress_bar(0, "fitting")
    try:
        fit = fit_leaf(args.scan, method=args.method, accuracy=args.accuracy, rule=args.rule,
                       frame=args.frame, initial=_initial(args.initial), k=args.k,
                       max_points=args.max_points, clean=not args.no_clean, units=args.units,
                       columns=_columns(args.columns), approximate=args.approximate,
                       base=_point(args.base, "--base"), blade_only=args.blade_only,
                       triangles=args.triangles, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    if args.output:
        fit.save(_out_path(args.output))
    if args.report:
        plot_fit(fit, _out_path(args.report))
    summary = {"scan": args.scan, "method": fit.method, "rule": fit.rule,
               "accuracy": fit.accuracy, "units": fit.units,
               "triangles": fit.extra.get("triangles"), **fit.stats,
               "output": args.output, "report": args.report}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        s = fit.stats
        u = f" {fit.units}" if fit.units else ""
        units_note = "" if fit.units else " (scan units unknown: give --units)"
        print(f"{args.scan}: {s['n_scan_points']} points -> {s['n_points']} significant points "
              f"({s['n_initial']} initial), {fit.method.upper()} at {100 * fit.accuracy:g}% "
              f"of the z-range {s['z_range']:.4g}{u}{units_note}")
        if "height_range" in s and hasattr(fit.frame, "midrib"):
            print(f"  (z-range over the leaf's plane; the midrib frame's heights span "
                  f"{s['height_range']:.4g}{u})")
        noise = fit.extra.get("noise", {})
        print(f"  frame: {fit.extra.get('frame_reason', '')}")
        if fit.extra.get("triangles") == "metric":
            print("  triangles: Delaunay under the surface's Hessian metric (anisotropic)")
        print(f"  noise estimate: RMS {noise.get('rms', float('nan')):.4g}{u} "
              f"({noise.get('rms_percent', float('nan')):.2f}% of the z-range), robust sigma "
              f"{noise.get('sigma', float('nan')):.4g}{u} "
              f"({noise.get('sigma_percent', float('nan')):.2f}%)"
              + (f"; fit RMS / noise RMS {s['rms_over_noise']:.2f}"
                 if "rms_over_noise" in s else ""))
        if noise.get("noisier_share"):
            print(f"  locally noisier on {100 * noise['noisier_share']:.1f}% of the points "
                  "(smoothed more there)")
        print(f"  vertical error over the raw points: max {s['max_error']:.4g}, RMS "
              f"{s['rms_error']:.4g}, 99th percentile {s['p99_error']:.4g}{u}"
              + (f"; max against the denoised surface {s['max_error_denoised']:.4g}"
                 if "max_error_denoised" in s else ""))
        print(f"  3D distance to the surface: RMS {s['rms_3d']:.4g}{u} "
              f"({s['rms_3d_over_spacing']:.2f} x the median point spacing)")
        print(f"  {s['n_outside']} points outside the initial outline, {s['n_blocked']} could "
              f"not be inserted")
        left_out = fit.extra.get("n_outside_outline", 0)
        if left_out:
            share = 100 * left_out / (left_out + s["n_scan_points"])
            print(f"  {left_out} points ({share:.1f}%) lie beyond the leaf's outline and were not "
                  "fitted (sparse strips or patches the alpha shape left out)")
        rule = f"stop rule '{fit.rule}' ({s['rule_error']:.4g} vs {s['threshold']:.4g})"
        if fit.extra.get("approximate"):
            print(f"  greedy {'met' if s['greedy_converged'] else 'did NOT meet'} the stop rule; "
                  f"after the least-squares refit: {rule} {'met' if s['converged'] else 'not met'}")
        else:
            print(f"  {rule} {'met' if s['converged'] else 'NOT met'}")
        if fit.cleaning:
            print("  cleaning: " + "; ".join(f"{st['name']} -{st['removed']}"
                                             for st in fit.cleaning["steps"]))
        for what, path in (("fit", args.output), ("report", args.report)):
            if path:
                print(f"  {what}: {path}")
    return 0


def _cmd_table(args) -> int:
    from .table import leaf_table, format_table

    rows = leaf_table([_scan_path(s) for s in args.scans], accuracies=args.accuracies,
                      methods=args.methods, clean=not args.no_clean, rules=args.rules,
                      frame=args.frame)
    print(json.dumps(rows, indent=2) if args.json else format_table(rows))
    # a scan that cannot be read is bad input (exit 1); one that cannot be fitted as asked
    # (a folded leaf in the seed's plane frame) is a result, shown in its row
    unread = [r["scan"] for r in rows if r.get("error_type") == "ScanReadError"]
    if unread:
        print(f"leafsurf: error: could not read: {', '.join(unread)}", file=sys.stderr)
        return 1
    return 0


def _library(path: str | None):
    """The existing library at ``path`` (default the bundled one)."""
    from .library import Library

    return Library.default() if path is None else Library(path, create=False)


def _cmd_library_add(args) -> int:
    from .library import add_scans

    scans = [_scan_path(s) for s in args.scans]
    lib, names = add_scans(_library(None) if args.library is None else args.library,
                           scans, args.species, method=args.method, accuracy=args.accuracy,
                           rule=args.rule, frame=args.frame, units=args.units)
    for scan, name in zip(scans, names):
        print(f"{scan} -> {lib.root}/{name} ({args.species})")
    return 0


def _cmd_library_list(args) -> int:
    from .library import library_rows

    lib = _library(args.library)
    rows = library_rows(lib, args.species)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'species':12s} {'name':28s} {'method':6s} {'verts':>5s} {'length':>7s} "
          f"{'width':>6s} {'area':>6s}  source")
    for r in rows:
        u = r["units"] or ""
        print(f"{r['species']:12s} {r['name']:28s} {r['method']:6s} {r['n_vertices']:5d} "
              f"{r['length']:7.2f} {r['width']:6.2f} {r['area']:6.3f}  {r['source']} {u}")
    return 0


def _cmd_library_show(args) -> int:
    from .library import plot_mean

    lib = _library(args.library)
    mean = plot_mean(lib, args.species, _out_path(args.output))
    n = len(lib[args.species])
    print(f"{args.species}: mean of {n} templates -> {args.output}")
    del mean
    return 0


def _cmd_guide(args) -> int:
    from .guide import digitising_guide, plot_guide, write_guide_csv
    from .library import species_mean

    lib = _library(args.library)
    rows = digitising_guide(lib, args.species, args.n, length=args.length)
    write_guide_csv(_out_path(args.output), rows)
    if args.figure:
        plot_guide(_out_path(args.figure), species_mean(lib[args.species]).template, rows)
    print(f"{args.species}: {len(rows)} digitising locations -> {args.output}"
          + (f", figure {args.figure}" if args.figure else ""))
    return 0


def _template_of(lib, species: str, which: str | None):
    """A species' template by name, 'mean' for the species mean, default the first."""
    if which == "mean":
        return lib.mean(species)
    if which is None:
        return lib[species][0]
    return lib.load(species, which)


def _cmd_place(args) -> int:
    from .export import SceneItem, write
    from .export.usd import meters_per_unit
    from .instance import instance

    lib = _library(args.library)
    tmpl = _template_of(lib, args.species, args.template)
    mesh = instance(tmpl, args.length, width=args.width, bend=args.bend,
                    bend_profile=args.bend_profile, twist=args.twist, curl=args.curl,
                    bending=args.bending if args.bending in ("keep", "remove")
                    else float(args.bending), resolution=args.resolution, copy=True)
    out = _out_path(args.output)
    kw = {}
    if out.lower().endswith((".usd", ".usda", ".usdc")):
        kw["meters_per_unit"] = meters_per_unit(tmpl.units)
    write(out, [SceneItem(args.species.replace(" ", "_"), mesh)], **kw)
    if args.png:
        from .plants import plot_mesh

        plot_mesh(_out_path(args.png), mesh, title=f"{args.species} ({tmpl.source}), length "
                  f"{args.length:g} {tmpl.units or ''}, bend {args.bend:g} deg")
    print(f"{args.species} leaf ({tmpl.source or 'mean'}): {len(mesh.faces)} triangles, "
          f"area {mesh.area:.4g} {tmpl.units or 'units'}^2 -> {args.output}")
    return 0


def _cmd_canopy(args) -> int:
    from .canopy import write_canopy
    from .plants import build_canopy, load_model, plot_canopy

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
    write_canopy(_out_path(args.output), canopy, **kw)
    if args.png:
        plot_canopy(_out_path(args.png), canopy)
    print(f"{model.name} at age {args.age}: {args.plants} cop{'y' if args.plants == 1 else 'ies'} "
          f"of the model, {len(canopy)} leaves, "
          f"{len(canopy.prototypes)} distinct leaf shapes -> {args.output}"
          + (f", preview {args.png}" if args.png else ""))
    return 0


def _cmd_light(args) -> int:
    from .export.usd import read_usd_trimeshes
    from .export.usd_canopy import read_usd_canopy_triangles
    from .light import intercept, plot_light, write_light_csv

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


def _cmd_formats(args) -> int:
    from .scan import formats

    for name, exts in formats().items():
        print(f"{name:6s} {' '.join(exts)}")
    return 0


def _cmd_samples(args) -> int:
    from .data import sample_scans

    for name, path in sample_scans().items():
        print(f"sample:{name:18s} {path}")
    return 0


def _point(value: str | None, option: str):
    if value is None:
        return None
    try:
        p = [float(v) for v in value.split(",")]
    except ValueError:
        p = []
    if len(p) != 3:
        raise LeafsurfError(f"{option}: expected X,Y,Z in scan coordinates, got {value!r}")
    return p


def _initial(value: str | None):
    if value is None or value == "auto" or value.startswith("tol:") or value.isdigit():
        return value
    from pathlib import Path

    text = Path(value).read_text() if Path(value).exists() else value
    try:
        return [int(t) for t in text.replace(",", " ").split()]
    except ValueError:
        raise LeafsurfError(f"--initial: {value!r} is not 'auto', 'tol:T', a count, a list of "
                            "point indices or a file of them") from None


def _columns(value: str | None):
    if value is None:
        return None
    try:
        cols = tuple(int(c) for c in value.split(","))
    except ValueError:
        raise LeafsurfError(f"--columns: expected three 0-based column numbers like 0,1,2, "
                            f"got {value!r}") from None
    return cols


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="leafsurf", description=(
        "Accurate, compact leaf surfaces from 3D leaf scans (after Loch, Belward & Hanan)."))
    p.add_argument("--version", action="version", version=f"leafsurf {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    f = sub.add_parser("fit", help="fit one scan: LIN or CUB surface with greedy reduction")
    f.add_argument("scan", help="scan file (.xyz .txt .csv .ply .pcd .npy .las), or "
                   "sample:NAME for a bundled scan (see 'leafsurf samples')")
    f.add_argument("--method", choices=("lin", "cub"), default="lin")
    f.add_argument("--accuracy", default="1%", help="target as %% of the z-range (default 1%%)")
    f.add_argument("--rule", choices=("denoised", "max", "rms", "p99"), default="denoised",
                   help="error measure that must reach the accuracy: 'denoised' (default: max "
                   "against a denoised surface), 'max' (the seed's: max over the raw points), "
                   "'rms', 'p99' (over the raw points)")
    f.add_argument("--frame", choices=("auto", "plane", "midrib"), default="auto",
                   help="fitting frame: least-squares plane, or curvilinear along the midrib "
                   "for leaves that bend over their plane (default: auto)")
    f.add_argument("--base", default=None, help="X,Y,Z (scan coordinates) near the blade's "
                   "base, when its ends are ambiguous (midrib frame)")
    f.add_argument("--blade-only", action="store_true",
                   help="leave a scanned petiole out of a plane-frame fit too")
    g = f.add_mutually_exclusive_group()
    g.add_argument("--approximate", dest="approximate", action="store_true", default=None,
                   help="least-squares vertex heights over all points (default for every "
                   "rule but 'max')")
    g.add_argument("--interpolate", dest="approximate", action="store_false",
                   help="vertices keep their sample heights")
    f.add_argument("--triangles", choices=("auto", "delaunay", "metric"), default="auto",
                   help="Delaunay, or Delaunay under the surface's Hessian metric (anisotropic "
                        "triangles; default for LIN with the 'denoised' rule)")
    f.add_argument("--initial", default=None, help=(
        "initial points: 'auto' (outline simplified to one point spacing), 'tol:T' "
        "(simplification tolerance, scan units), N (a count), or point indices / a file"))
    f.add_argument("-k", type=int, default=1, help="points inserted per greedy step")
    f.add_argument("--max-points", type=int, default=None, help="budget of selected points")
    f.add_argument("--units", default=None, help="units of the scan coordinates (e.g. mm)")
    f.add_argument("--columns", default=None, help="x,y,z columns of a text scan, e.g. 0,1,2")
    f.add_argument("--no-clean", action="store_true", help="skip duplicate/fragment/outlier removal")
    f.add_argument("-o", "--output", default=None, help="write the fit file (JSON)")
    f.add_argument("--report", default=None, help="write the report figure (PNG)")
    f.add_argument("--json", action="store_true", help="print a machine-readable summary")
    f.set_defaults(func=_cmd_fit)

    t = sub.add_parser("table", help="the seed's Table 1 for the given scans")
    t.add_argument("scans", nargs="+")
    t.add_argument("--accuracies", nargs="+", default=["5%", "1%"])
    t.add_argument("--methods", nargs="+", default=["lin", "cub"], choices=("lin", "cub"))
    t.add_argument("--rules", nargs="+", default=["max", "denoised"],
                   choices=("max", "denoised", "rms", "p99"),
                   help="stop rules, the seed's 'max' first (default: max denoised)")
    t.add_argument("--frame", choices=("auto", "plane", "midrib"), default="auto")
    t.add_argument("--no-clean", action="store_true")
    t.add_argument("--json", action="store_true")
    t.set_defaults(func=_cmd_table)

    fm = sub.add_parser("formats", help="list the scan formats leafsurf reads")
    fm.set_defaults(func=_cmd_formats)
    sm = sub.add_parser("samples", help="list the bundled real leaf scans")
    sm.set_defaults(func=_cmd_samples)

    lb = sub.add_parser("library", help="the species leaf library")
    lsub = lb.add_subparsers(dest="library_command", required=True)
    la = lsub.add_parser("add", help="fit scans and add them as templates of a species")
    la.add_argument("scans", nargs="+")
    la.add_argument("--species", required=True)
    la.add_argument("--library", default=None, help="library directory (default: the bundled one)")
    la.add_argument("--method", choices=("lin", "cub"), default="cub")
    la.add_argument("--accuracy", default="1%")
    la.add_argument("--rule", choices=("denoised", "max", "rms", "p99"), default="denoised")
    la.add_argument("--frame", choices=("auto", "plane", "midrib"), default="auto")
    la.add_argument("--units", default=None)
    la.set_defaults(func=_cmd_library_add)
    ll = lsub.add_parser("list", help="list the templates")
    ll.add_argument("--library", default=None)
    ll.add_argument("--species", default=None)
    ll.add_argument("--json", action="store_true")
    ll.set_defaults(func=_cmd_library_list)
    ls_ = lsub.add_parser("show", help="figure of a species mean and its spread")
    ls_.add_argument("species")
    ls_.add_argument("--library", default=None)
    ls_.add_argument("-o", "--output", required=True, help="PNG")
    ls_.set_defaults(func=_cmd_library_show)

    gd = sub.add_parser("guide", help="where to digitise a leaf of a species (CSV + figure)")
    gd.add_argument("species")
    gd.add_argument("-n", type=int, default=30, help="number of locations")
    gd.add_argument("--length", type=float, default=None,
                    help="blade length of the leaf to digitise (scales the locations)")
    gd.add_argument("--library", default=None)
    gd.add_argument("-o", "--output", required=True, help="CSV")
    gd.add_argument("--figure", default=None, help="PNG of the locations over the mean leaf")
    gd.set_defaults(func=_cmd_guide)

    pl = sub.add_parser("place", help="one leaf of a species, scaled and bent, as USD/PlantGL/mesh")
    pl.add_argument("species")
    pl.add_argument("--length", type=float, required=True, help="blade length (template units)")
    pl.add_argument("--width", type=float, default=None, help="max blade width (default: "
                    "the template's aspect)")
    pl.add_argument("--bend", type=float, default=0.0, help="droop of the midrib, degrees")
    pl.add_argument("--bend-profile", default="uniform", choices=("uniform", "tip"))
    pl.add_argument("--twist", type=float, default=0.0, help="twist about the midrib, degrees")
    pl.add_argument("--curl", type=float, default=0.0, help="roll across the midrib, degrees")
    pl.add_argument("--bending", default="keep",
                    help="the template's measured bending: keep, remove or a factor")
    pl.add_argument("--template", default=None, help="template name, or 'mean' (default: "
                    "the species' first)")
    pl.add_argument("--resolution", type=int, default=None, help="CUB refinement")
    pl.add_argument("--library", default=None)
    pl.add_argument("-o", "--output", required=True,
                    help="file; format from the suffix (.usda .usdc .usd .geom .glb .ply .obj .stl)")
    pl.add_argument("--png", default=None, help="PNG preview")
    pl.set_defaults(func=_cmd_place)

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
    return p


#: options that name a PNG figure to write (``library show -o`` too)
_PNG_OPTIONS = ("report", "png", "figure")


def _check_outputs_and_units(args: argparse.Namespace) -> None:
    """Refuse, before any work, a figure path that is not .png (the figures are PNG: a
    'report.pdf' would get PNG bytes) and a ``--units`` that is not a length unit leafsurf
    knows (it would be stored, then read as metres by the USD export)."""
    from pathlib import Path

    from .units import meters_per_unit

    names = list(_PNG_OPTIONS)
    if getattr(args, "library_command", None) == "show":
        names.append("output")
    for name in names:
        value = getattr(args, name, None)
        if value is not None and Path(value).suffix.lower() != ".png":
            flag = "-o" if name == "output" else f"--{name}"
            raise LeafsurfError(f"{flag}: the figure is a PNG: expected a .png path, got "
                                f"{value!r}")
    if getattr(args, "units", None) is not None:
        meters_per_unit(args.units, strict=True, what="--units")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        _check_outputs_and_units(args)
        code = int(args.func(args) or 0)
        sys.stdout.flush()                      # a closed pipe shows here, not at exit
        return code
    except BrokenPipeError:
        # the reader of our stdout left (``leafsurf ... | head``): no traceback, no message;
        # stdout goes to devnull so that the interpreter's final flush does not fail again
        # (the Python docs' recipe, "Note on SIGPIPE")
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except (LeafsurfError, ValueError, OSError) as exc:
        print(f"leafsurf: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
