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

        try:
            return str(sample_scan(value[len("sample:"):]))
        except KeyError as exc:
            raise LeafsurfError(str(exc.args[0])) from None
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
                       progress=progress)
    finally:
        if bar is not None:
            bar.close()
    if args.output:
        fit.save(_out_path(args.output))
    if args.report:
        plot_fit(fit, _out_path(args.report))
    summary = {"scan": args.scan, "method": fit.method, "rule": fit.rule,
               "accuracy": fit.accuracy, "units": fit.units, **fit.stats,
               "output": args.output, "report": args.report}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        s = fit.stats
        u = f" {fit.units}" if fit.units else " (units unknown)"
        print(f"{args.scan}: {s['n_scan_points']} points -> {s['n_points']} significant points "
              f"({s['n_initial']} initial), {fit.method.upper()} at {100 * fit.accuracy:g}% "
              f"of the z-range ({s['z_range']:.4g}{u})")
        noise = fit.extra.get("noise", {})
        print(f"  frame: {fit.extra.get('frame_reason', '')}")
        print(f"  noise estimate {noise.get('sigma', float('nan')):.4g}{u} "
              f"({noise.get('sigma_percent', float('nan')):.2f}% of the z-range)")
        print(f"  vertical error over the raw points: max {s['max_error']:.4g}, RMS "
              f"{s['rms_error']:.4g}, 99th percentile {s['p99_error']:.4g}{u}"
              + (f"; max against the denoised surface {s['max_error_denoised']:.4g}"
                 if "max_error_denoised" in s else ""))
        print(f"  {s['n_outside']} points outside the initial outline, {s['n_blocked']} could "
              f"not be inserted; stop rule {'met' if s['converged'] else 'NOT met'}")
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
    return 0


def _library(path: str | None):
    from .library import Library

    return Library.default() if path is None else Library(path, create=True)


def _cmd_library_add(args) -> int:
    from .library import add_scans

    lib = _library(args.library)
    scans = [_scan_path(s) for s in args.scans]
    names = add_scans(lib, scans, args.species, method=args.method, accuracy=args.accuracy,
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
    g = f.add_mutually_exclusive_group()
    g.add_argument("--approximate", dest="approximate", action="store_true", default=None,
                   help="least-squares vertex heights over all points (default for every "
                   "rule but 'max')")
    g.add_argument("--interpolate", dest="approximate", action="store_false",
                   help="vertices keep their sample heights")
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
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (LeafsurfError, ValueError, OSError) as exc:
        print(f"leafsurf: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
