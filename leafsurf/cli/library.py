"""``leafsurf library add|list|show``, ``guide``, ``place``: the species library and placed leaves."""

from __future__ import annotations

import json
import os
import sys

from .._errors import LeafsurfError
from ._common import (_library, _library_path, _out_path, _scan_path, add_template_fit_options,
                      factor_or, integer, number, positive)
from .build import register_build


def _cmd_library_add(args) -> int:
    import warnings

    from .._errors import SkippedScanWarning, cli_wording
    from ..library.store import AlreadyStoredWarning, Library, add_scans

    from ..units import length_unit
    from .fit import _check_accuracy

    _check_accuracy(args.accuracy)                # once, before any scan is read
    length_unit(args.units, "--units")
    scans = [_scan_path(s) for s in args.scans]
    target = Library.default() if args.library is None else _library_path(args.library)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SkippedScanWarning)
        warnings.simplefilter("always", AlreadyStoredWarning)
        lib, names = add_scans(target, scans, args.species, errors="skip",
                               method=args.method, accuracy=args.accuracy, rule=args.rule,
                               frame=args.frame, units=args.units,
                               **({"clean": False} if args.no_clean else {}))
    known = {w.message.path for w in caught
             if isinstance(w.message, AlreadyStoredWarning) and w.message.name is not None}
    for scan, name in dict.fromkeys(zip(scans, names)):
        if name is not None and scan not in known:
            # the species as the library spells it ('soy-BEAN' into 'Soy bean': that)
            print(f"{scan} -> {lib.path(args.species, name)} "
                  f"({lib.species_named(args.species)})")
    failed = [w.message for w in caught if isinstance(w.message, SkippedScanWarning)]
    for w in caught:
        if isinstance(w.message, AlreadyStoredWarning):
            print(f"leafsurf: note: {w.message}", file=sys.stderr)
        elif not isinstance(w.message, SkippedScanWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    for msg in failed:
        print(f"leafsurf: error: {cli_wording(str(msg))}", file=sys.stderr)
    if failed and len(failed) < len(scans):
        print(f"leafsurf: {len(scans) - len(failed)} of {len(scans)} scans added, "
              f"{len(failed)} not", file=sys.stderr)
    return 1 if failed else 0


def _report_temporaries(lib) -> None:
    """Say on stderr which leftovers of interrupted writes a library holds (readers skip
    them; the next write removes them)."""
    tmps = lib.temporaries()
    if tmps:
        print(f"leafsurf: note: {lib.root} holds {len(tmps)} leftover temporar"
              f"{'y' if len(tmps) == 1 else 'ies'} of interrupted writes (ignored; the next "
              f"'library add' removes them): " + ", ".join(str(t) for t in tmps),
              file=sys.stderr)


def _cmd_library_list(args) -> int:
    from ..library.store import library_rows

    lib = _library(args.library)
    errors: list[str] = []
    rows = library_rows(lib, args.species, errors=errors)
    _report_temporaries(lib)
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(f"{'species':12s} {'name':28s} {'method':6s} {'verts':>5s} {'length':>7s} "
              f"{'width':>6s} {'area':>6s} {'library':7s}  source")
        for r in rows:
            u = r["units"] or ""
            where = "bundled" if r["bundled"] else "own"
            print(f"{r['species']:12s} {r['name']:28s} {r['method']:6s} {r['n_vertices']:5d} "
                  f"{r['length']:7.2f} {r['width']:6.2f} {r['area']:6.3f} {where:7s}  "
                  f"{r['source']} {u}")
        own = sorted({r["library"] for r in rows if not r["bundled"]})
        if own:
            print(f"(own: {', '.join(own)})")
    for msg in errors:
        print(f"leafsurf: error: {msg}", file=sys.stderr)
    return 1 if errors else 0


def _cmd_library_show(args) -> int:
    from ..library.store import plot_mean

    lib = _library(args.library)
    if getattr(args, "by_rank", False):
        return _show_by_rank(lib, args)
    from ..library.store import species_mean

    templates = lib.templates(args.species)        # (a species without any: said before)
    lib.check_units(args.species, templates)
    mean = species_mean(templates)                 # before the output's folder is made
    plot_mean(templates, args.species, _out_path(args.output), mean=mean)
    print(f"{args.species}: mean of {len(mean.sources)} templates, length {mean.length:.4g} "
          f"{mean.template.units or ''} -> {args.output}")
    return 0


def _cmd_guide(args) -> int:
    from ..library.guide import digitising_guide, plot_guide, write_guide_csv
    from ..library.store import species_mean

    lib = _library(args.library)
    rows = digitising_guide(lib, args.species, args.n, length=args.length)
    write_guide_csv(_out_path(args.output), rows)
    if args.figure:
        plot_guide(_out_path(args.figure), species_mean(lib.templates(args.species)).template,
                   rows)
    fewer = (f" (fewer than the {args.n} asked: these reproduce the mean surface)"
             if len(rows) < args.n else "")
    print(f"{args.species}: {len(rows)} digitising locations{fewer} -> {args.output}"
          + (f", figure {args.figure}" if args.figure else ""))
    return 0


def _template_of(lib, species: str, which: str | None):
    """A species' template by name, 'mean' for the species mean, default the first."""
    if which == "mean":
        return lib.mean(species)
    if which is None:
        return lib.templates(species)[0]
    return lib.load(species, which)


def _check_triangles(tmpl, resolution: int | None) -> None:
    """The triangle budget of a placed leaf, before meshing: a template's triangles times
    ``resolution**2`` (CUB default 4; LIN without one: its own triangles)."""
    from .._limits import check_limit

    if resolution is None:
        r = 1 if tmpl.method == "lin" else 4
    else:
        r = resolution
    what = f"--resolution {resolution}" if resolution is not None else "the default resolution"
    check_limit("triangles", len(tmpl.triangles) * r * r,
                what=f"{what} of {tmpl.source or 'the template'} "
                f"({len(tmpl.triangles)} triangles x {r}^2)")


def _cmd_place(args) -> int:
    from ..export import SceneItem, write
    from ..library.instance import check_leaf_size, instance

    check_leaf_size(args.length, what="--length")
    if args.width is not None:
        check_leaf_size(args.width, what="--width")
    _check_output_units(os.path.splitext(args.output)[1].lower(), args.output_units)
    lib = _library(args.library)
    tmpl = _template_of(lib, args.species, args.template)
    _check_triangles(tmpl, args.resolution)
    mesh = instance(tmpl, args.length, width=args.width, bend=args.bend,
                    bend_profile=args.bend_profile, twist=args.twist, curl=args.curl,
                    bending=args.bending, resolution=args.resolution, copy=True)
    out = _out_path(args.output)
    kw = {}
    written_in = ""
    suffix = os.path.splitext(out)[1].lower()
    if suffix in (".usd", ".usda", ".usdc"):
        from ..export.usd import meters_per_unit        # (pxr: only for a USD file)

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
    la.add_argument("--library", default=None, help="library directory (default: the per-user "
                    "library, $LEAFSURF_LIBRARY or the user data dir; the bundled one is "
                    "always read too)")
    add_template_fit_options(la)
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
    ls_.add_argument("--by-rank", action="store_true", help="the mean shape of each leaf rank "
                     "on the plant (libraries built from whole plants)")
    ls_.set_defaults(func=_cmd_library_show, outputs=(("output", "-o", (".png",)),))
    register_build(lsub)

    gd = sub.add_parser("guide", help="where to digitise a leaf of a species (CSV + figure)")
    gd.add_argument("species")
    gd.add_argument("-n", type=integer("number of locations"), default=30,
                    help="number of locations")
    gd.add_argument("--length", type=positive("blade length"), default=None,
                    help="blade length of the leaf to digitise, in the species' units "
                    "(scales the locations: columns x_<units>, y_<units>)")
    gd.add_argument("--library", default=None)
    gd.add_argument("-o", "--output", required=True, help="CSV")
    gd.add_argument("--figure", default=None, help="PNG of the locations over the mean leaf")
    gd.set_defaults(func=_cmd_guide, outputs=(("output", "-o", (".csv",)),
                                              ("figure", "--figure", (".png",))))

    pl = sub.add_parser("place", help="one leaf of a species, scaled and bent, as USD/PlantGL/mesh")
    pl.add_argument("species")
    pl.add_argument("--length", type=positive("blade length, template units"), required=True,
                    help="blade length (template units)")
    pl.add_argument("--width", type=positive("maximum blade width, template units"),
                    default=None, help="max blade width (default: the template's aspect)")
    pl.add_argument("--bend", type=number("droop of the midrib, degrees"), default=0.0,
                    help="droop of the midrib, degrees")
    pl.add_argument("--bend-profile", default="uniform", choices=("uniform", "tip"))
    pl.add_argument("--twist", type=number("twist about the midrib, degrees"), default=0.0,
                    help="twist about the midrib, degrees")
    pl.add_argument("--curl", type=number("roll across the midrib, degrees"), default=0.0,
                    help="roll across the midrib, degrees")
    pl.add_argument("--bending", default="keep",
                    type=factor_or(("keep", "remove"), "the template's measured bending"),
                    help="the template's measured bending: keep, remove or a factor")
    pl.add_argument("--template", default=None, help="template name, or 'mean' (default: "
                    "the species' first)")
    pl.add_argument("--resolution", type=integer("CUB refinement: each triangle split in "
                    "resolution^2"), default=None,
                    help="CUB refinement (limit: env LEAFSURF_LIMIT_TRIANGLES)")
    pl.add_argument("--library", default=None)
    pl.add_argument("-o", "--output", required=True,
                    help="file; format from the suffix (.usda .usdc .usd .geom .glb .ply .obj .stl)")
    pl.add_argument("--output-units", default=None,
                    help="units of a .ply/.obj/.stl (default: the template's); .glb is metres")
    pl.add_argument("--png", default=None, help="PNG preview")
    pl.set_defaults(func=_cmd_place, outputs=(("output", "-o", "mesh"),
                                              ("png", "--png", (".png",))))


def _show_by_rank(lib, args) -> int:
    from ..library.store import plot_ranks, template_ranks

    templates = lib.templates(args.species)
    lib.check_units(args.species, templates)          # (before the output's folder is made)
    if not template_ranks(templates):
        raise LeafsurfError(f"{args.species}: no template has a rank (build the library from "
                            "whole plants with --stem-label)")
    means = plot_ranks(templates, args.species, _out_path(args.output))
    for r, m in means.items():
        print(f"{args.species} rank {r}: mean of {len(m.sources)} templates, length "
              f"{m.length:.4g} +- {m.length_std:.2g} {m.template.units or ''}")
    print(f"-> {args.output}")
    return 0
