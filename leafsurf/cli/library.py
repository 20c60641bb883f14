"""``leafsurf library add|list|show``, ``guide``, ``place``: the species library and placed leaves."""

from __future__ import annotations

import json
import os

from .._errors import LeafsurfError
from ._common import (_library, _out_path, _scan_path)


def _cmd_library_add(args) -> int:
    from ..library.store import add_scans

    scans = [_scan_path(s) for s in args.scans]
    lib, names = add_scans(_library(None) if args.library is None else args.library,
                           scans, args.species, method=args.method, accuracy=args.accuracy,
                           rule=args.rule, frame=args.frame, units=args.units)
    for scan, name in zip(scans, names):
        print(f"{scan} -> {lib.root}/{name} ({args.species})")
    return 0


def _cmd_library_list(args) -> int:
    from ..library.store import library_rows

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
    from ..library.store import plot_mean

    lib = _library(args.library)
    mean = plot_mean(lib, args.species, _out_path(args.output))
    n = len(lib[args.species])
    print(f"{args.species}: mean of {n} templates -> {args.output}")
    del mean
    return 0


def _cmd_guide(args) -> int:
    from ..library.guide import digitising_guide, plot_guide, write_guide_csv
    from ..library.store import species_mean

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
    from ..export import SceneItem, write
    from ..export.usd import meters_per_unit
    from ..library.instance import instance

    _check_output_units(os.path.splitext(args.output)[1].lower(), args.output_units)
    lib = _library(args.library)
    tmpl = _template_of(lib, args.species, args.template)
    mesh = instance(tmpl, args.length, width=args.width, bend=args.bend,
                    bend_profile=args.bend_profile, twist=args.twist, curl=args.curl,
                    bending=args.bending if args.bending in ("keep", "remove")
                    else float(args.bending), resolution=args.resolution, copy=True)
    out = _out_path(args.output)
    kw = {}
    written_in = ""
    suffix = os.path.splitext(out)[1].lower()
    if suffix in (".usd", ".usda", ".usdc"):
        kw["meters_per_unit"] = meters_per_unit(tmpl.units)
    if suffix in (".glb", ".ply", ".obj", ".stl"):
        from ..export.mesh import mesh_units

        kw.update(units=tmpl.units, output_units=args.output_units)
        written_in = _units_note(mesh_units(suffix[1:], tmpl.units, args.output_units)[1])
    write(out, [SceneItem(args.species.replace(" ", "_"), mesh)], **kw)
    if args.png:
        from ..canopy.plants import plot_mesh

        plot_mesh(_out_path(args.png), mesh, title=f"{args.species} ({tmpl.source}), length "
                  f"{args.length:g} {tmpl.units or ''}, bend {args.bend:g} deg")
    print(f"{args.species} leaf ({tmpl.source or 'mean'}): {len(mesh.faces)} triangles, "
          f"area {mesh.area:.4g} {tmpl.units or 'units'}^2 -> {args.output}{written_in}")
    return 0


def _check_output_units(suffix: str, value: str | None) -> None:
    """``--output-units`` before the work: a known unit, for a mesh file, metres for .glb."""
    if value is None:
        return
    from ..units import meters_per_unit, unit_key

    if suffix not in (".glb", ".ply", ".obj", ".stl"):
        raise LeafsurfError(f"--output-units: only for .glb .ply .obj .stl, not {suffix!r}")
    meters_per_unit(value, strict=True, what="--output-units")
    if suffix == ".glb" and unit_key(value) != "m":
        raise LeafsurfError(f"--output-units: glTF is in metres by its specification; got "
                            f"{value!r} for a .glb")


def _units_note(units: str | None) -> str:
    """What the CLI says after a mesh file's name about the units it is written in."""
    return f" (in {units})" if units else " (units unknown: coordinates as they are)"


def register(sub) -> None:
    """Add this module's commands to the ``leafsurf`` subparsers ``sub``."""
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
    pl.add_argument("--output-units", default=None,
                    help="units of a .ply/.obj/.stl (default: the template's); .glb is metres")
    pl.add_argument("--png", default=None, help="PNG preview")
    pl.set_defaults(func=_cmd_place)
