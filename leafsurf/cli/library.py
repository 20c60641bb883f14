"""``leafsurf library add|list|show``, ``guide``, ``place``: the species library and placed leaves."""

from __future__ import annotations

import json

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
    if getattr(args, "by_rank", False):
        return _show_by_rank(lib, args)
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
        from ..canopy.plants import plot_mesh

        plot_mesh(_out_path(args.png), mesh, title=f"{args.species} ({tmpl.source}), length "
                  f"{args.length:g} {tmpl.units or ''}, bend {args.bend:g} deg")
    print(f"{args.species} leaf ({tmpl.source or 'mean'}): {len(mesh.faces)} triangles, "
          f"area {mesh.area:.4g} {tmpl.units or 'units'}^2 -> {args.output}")
    return 0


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
    ls_.add_argument("--by-rank", action="store_true", help="the mean shape of each leaf rank "
                     "on the plant (libraries built from whole plants)")
    ls_.set_defaults(func=_cmd_library_show)
    register_build(lsub)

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


# ---------------------------------------------------------------- library build (issue #21)
def _labels(value: str | None, option: str) -> tuple[int, ...]:
    if not value:
        return ()
    try:
        return tuple(int(v) for v in value.split(","))
    except ValueError:
        from .._errors import LeafsurfError

        raise LeafsurfError(f"{option}: expected comma-separated integer labels like 0,3, got "
                            f"{value!r}") from None


def _label_column(value: str | None):
    if value is None:
        return None
    return int(value) if value.lstrip("-").isdigit() else value


def _build_progress():
    """(on_plant, progress, close) for a tqdm bar over leaves on stderr (None off a tty)."""
    import sys

    if not sys.stderr.isatty():
        return None, None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=0, desc="leaves", unit="leaf")
    failed = [0]

    def on_plant(path, n):
        bar.total += n
        bar.refresh()

    def progress(entry):
        failed[0] += entry["status"] == "failed"
        bar.update(1)
        bar.set_postfix_str(f"failed {failed[0]}")

    return on_plant, progress, bar.close


def _cmd_library_build(args) -> int:
    import sys

    from ..library.build import build_library, dask_client, local_executor
    from ._common import _columns

    if args.workers is None and args.scheduler is None:
        try:
            import distributed  # noqa: F401
            workers = None
        except ImportError:
            print("leafsurf: dask.distributed is not installed (pip install 'leafsurf[dask]'): "
                  "fitting in this process", file=sys.stderr)
            workers = 0
    else:
        workers = args.workers
    lib = args.library if args.library is not None else _library(None).root
    opts = dict(species=args.species, retry_failed=args.retry_failed,
                label=_label_column(args.label_column), columns=_columns(args.columns),
                skip_labels=_labels(args.skip_labels, "--skip-labels"),
                stem_label=args.stem_label, min_points=args.min_points,
                metadata_pattern=args.metadata_pattern, method=args.method,
                accuracy=args.accuracy, rule=args.rule, frame=args.frame, units=args.units)
    # fail on bad options before a cluster is started
    from ..library.build import MAX_WORKERS

    if workers is not None and not 0 <= workers <= MAX_WORKERS:
        raise ValueError(f"--workers: must be 0 (in-process) to {MAX_WORKERS}, got {workers}")
    if args.min_points is not None and args.min_points < 10:
        raise ValueError(f"--min-points: must be at least 10, got {args.min_points}")
    import os

    for p in args.inputs:
        if not os.path.isfile(p):
            from .._errors import LeafsurfError

            raise LeafsurfError(f"{p}: no such plant file")
    executor = (local_executor() if workers == 0 and args.scheduler is None
                else dask_client(workers=workers, scheduler=args.scheduler))
    on_plant, progress, close = _build_progress()
    try:
        report = build_library(args.inputs, lib, executor=executor, progress=progress,
                               on_plant=on_plant, **opts)
    except KeyboardInterrupt:
        print(f"leafsurf: interrupted: the templates stored so far stay in {lib}; the same "
              "command again goes on from there", file=sys.stderr)
        return 130
    finally:
        close()
        from ..library.build import _close

        _close(executor)
    for s in report.skipped:
        print(f"{s['plant']} label {s['label']}: skipped ({s['reason']})")
    for e in report.failed:
        print(f"{e['plant']} label {e['label']}: FAILED: {e.get('reason')}")
    c = report.counts
    print(f"{args.species}: {c.get('done', 0)} leaves fitted, {c.get('stored', 0)} already "
          f"stored, {c.get('failed', 0)} failed, {len(report.skipped)} labels skipped, in "
          f"{report.seconds:.1f} s -> {report.library} (manifest build.json)")
    return 3 if report.failed else 0


def _show_by_rank(lib, args) -> int:
    from ..library.store import plot_ranks

    means = plot_ranks(lib, args.species, _out_path(args.output))
    for r, m in means.items():
        print(f"{args.species} rank {r}: mean of {len(m.sources)} templates, length "
              f"{m.length:.4g} +- {m.length_std:.2g} {m.template.units or ''}")
    print(f"-> {args.output}")
    return 0


def register_build(lsub) -> None:
    """``leafsurf library build``: the parser, added to the ``library`` subparsers."""
    lbd = lsub.add_parser("build", help="fit every leaf of labelled whole-plant scans into a "
                          "species library (in parallel, on Dask)")
    lbd.add_argument("inputs", nargs="+", help="labelled plant scans (text x y z label, PLY, LAS)")
    lbd.add_argument("--species", required=True)
    lbd.add_argument("--library", default=None, help="library directory (created if missing; "
                     "default: the bundled one)")
    par = lbd.add_mutually_exclusive_group()
    par.add_argument("--workers", type=int, default=None, help="Dask LocalCluster worker "
                     "processes (default: the cores); 0: in this process, without Dask")
    par.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler "
                     "(tcp://host:8786)")
    lbd.add_argument("--retry-failed", action="store_true",
                     help="refit the leaves that failed in an earlier run")
    lbd.add_argument("--label-column", default=None, help="text: 0-based column or header name "
                     "(default 'label', else 3); PLY: vertex property (default label/instance); "
                     "LAS: dimension (default classification)")
    lbd.add_argument("--columns", default=None, help="text: 0-based x,y,z columns (default 0,1,2)")
    lbd.add_argument("--stem-label", type=int, default=None,
                     help="the stem's label: skipped, and the leaves ranked by insertion height")
    lbd.add_argument("--skip-labels", default=None, help="labels that are not leaves, e.g. 0,3")
    lbd.add_argument("--min-points", type=int, default=None,
                     help="fewest points of a leaf label (default 200); fewer: skipped, reported")
    lbd.add_argument("--metadata-pattern", default=None, help="plant metadata from the file "
                     "name: '{genotype}_{treatment}_{day}' or a regex with (?P<name>...) groups")
    lbd.add_argument("--method", choices=("lin", "cub"), default="cub")
    lbd.add_argument("--accuracy", default="1%")
    lbd.add_argument("--rule", choices=("denoised", "max", "rms", "p99"), default="denoised")
    lbd.add_argument("--frame", choices=("auto", "plane", "midrib"), default="auto")
    lbd.add_argument("--units", default=None)
    lbd.set_defaults(func=_cmd_library_build)
