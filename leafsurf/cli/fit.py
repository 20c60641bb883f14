"""``leafsurf fit``, ``table``, ``formats``, ``samples``: fitting scans."""

from __future__ import annotations

import json
import sys

from .._atomic import finite_json
from ._common import (_columns, _initial, _out_path, _progress_bar, _scan_path, integer,
                      numbers, show_warnings)


def _check_accuracy(value: str, option: str = "--accuracy") -> float:
    """An accuracy option parsed and checked against its floor, before any work; the
    errors name ``option`` (``--accuracies``: not the library's ``accuracy:``)."""
    from .._errors import OptionError
    from .._limits import check_floor, limit
    from ..fitting.fit import parse_accuracy

    try:
        acc = parse_accuracy(value)
    except OptionError as exc:
        message = str(exc)
        if message.startswith("accuracy:"):
            message = option + message[len("accuracy"):]
        raise OptionError(message) from None
    return check_floor("min_accuracy", acc, what=f"{option} {value}",
                       shown=f"{100 * limit('min_accuracy'):g}%")


def _check_fit_sizes(args) -> None:
    """The limits of a fit, before any work: the accuracy's floor, the points budget and the
    points inserted per step (at most as many as a fit may select)."""
    from .._limits import check_limit

    _check_accuracy(args.accuracy)
    if args.max_points is not None:
        check_limit("fit_points", args.max_points, what=f"--max-points {args.max_points}")
    check_limit("fit_points", args.k, what=f"-k {args.k}")


def _fit_summary(args, fit) -> dict:
    """The ``--json`` summary of a fit: options, stats, the frame (name and reason), the
    noise estimate, the petiole and whether the blade's base was ambiguous."""
    from .._errors import cli_wording

    reason = cli_wording(fit.extra.get("frame_reason", ""))
    return {"scan": args.scan, "method": fit.method, "rule": fit.rule,
            "accuracy": fit.accuracy, "units": fit.units,
            "triangles": fit.extra.get("triangles"), "n_flips": fit.extra.get("n_flips"),
            **fit.stats,
            "frame": {"name": "midrib" if hasattr(fit.frame, "midrib") else "plane",
                      "reason": reason},
            "noise": fit.extra.get("noise"), "petiole": fit.extra.get("petiole"),
            "crease_points": fit.extra.get("n_crease_points", 0),
            "crease_rounds": fit.extra.get("crease_rounds", 0),
            "base_ambiguous": "AMBIGUOUS" in reason,
            "output": args.output, "report": args.report}


def _not_converged_warning(fit, max_points: int | None = None) -> str | None:
    """The stderr warning of a fit whose stop rule was not met, else None."""
    s = fit.stats
    if s.get("converged", True):
        return None
    if max_points is not None and fit.n_points >= max_points:
        advice = f"the --max-points {max_points} budget stopped it"
    else:
        advice = "try --rule denoised, or a larger --accuracy"
    return (f"leafsurf: warning: {fit.source or 'the scan'}: the stop rule '{fit.rule}' was "
            f"not met ({s['rule_error']:.4g} vs {s['threshold']:.4g}): the fit is less "
            f"accurate than --accuracy {100 * fit.accuracy:g}% asks ({advice})")


def _percent(value, of: str = "") -> str:
    """A percentage of the z-range as printed after a value (``' (5.38% of the z-range)'``);
    for a flat leaf (z-range 0: the percentage is NaN or None) ``' (the z-range is 0: a
    flat leaf)'`` with ``of``, else nothing (it printed 'nan%')."""
    import math

    if value is None or not math.isfinite(value):
        return " (the z-range is 0: a flat leaf)" if of else ""
    return f" ({value:.2f}%{of})"


def _cmd_fit(args) -> int:
    from ..fitting.fit import BEYOND_OUTLINE, beyond_outline, fit_leaf

    args.scan = _scan_path(args.scan)
    _check_fit_sizes(args)

    import warnings

    from .._errors import DetachedPieceWarning, NotOneLeafWarning

    progress, bar = _progress_bar(0, "fitting")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", DetachedPieceWarning)
            warnings.simplefilter("always", NotOneLeafWarning)
            fit = fit_leaf(args.scan, method=args.method, accuracy=args.accuracy,
                           rule=args.rule, frame=args.frame, initial=_initial(args.initial),
                           k=args.k, max_points=args.max_points, clean=not args.no_clean,
                           units=args.units, columns=_columns(args.columns),
                           approximate=args.approximate, base=args.base,
                           blade_only=args.blade_only, triangles=args.triangles,
                           creases=not args.no_creases, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    show_warnings(caught)                            # (after the progress bar)
    if args.output:
        fit.save(_out_path(args.output))
    if args.report:
        from ..fitting.report import plot_fit

        plot_fit(fit, _out_path(args.report))
    warning = _not_converged_warning(fit, args.max_points)
    if warning:
        print(warning, file=sys.stderr)
    summary = _fit_summary(args, fit)
    if args.json:
        print(json.dumps(finite_json(summary), indent=2))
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
        reason = summary['frame']['reason']
        print("  " + (reason if reason.startswith(("plane frame", "midrib frame"))
                     else f"frame: {reason}"))
        if fit.extra.get("triangles") == "metric":
            print("  triangles: Delaunay under the surface's Hessian metric (anisotropic)")
        elif fit.extra.get("triangles") == "data":
            print("  triangles: Delaunay under the surface's Hessian metric, then "
                  f"{fit.extra.get('n_flips', 0)} data-dependent edge flips")
        if fit.extra.get("crease_rounds"):
            print(f"  creases: the greedy went on {fit.extra['crease_rounds']} round(s) past "
                  "the accuracy, for an RMS error against the denoised surface within half "
                  "the noise sigma")
        print(f"  noise estimate: RMS {noise.get('rms', float('nan')):.4g}{u}"
              f"{_percent(noise.get('rms_percent'), ' of the z-range')}, robust sigma "
              f"{noise.get('sigma', float('nan')):.4g}{u}"
              f"{_percent(noise.get('sigma_percent'))}"
              + (f"; fit RMS / noise RMS {s['rms_over_noise']:.2f}"
                 if "rms_over_noise" in s else ""))
        if fit.extra.get("n_crease_points"):
            print(f"  creases kept: {fit.extra['n_crease_points']} points on lined-up sharp "
                  "features (a fold, a narrow valley) not smoothed (--no-creases smooths them)")
        if noise.get("noisier_share"):
            print(f"  locally noisier on {100 * noise['noisier_share']:.1f}% of the points "
                  "(smoothed more there)")
        print(f"  vertical error over the raw points: max {s['max_error']:.4g}, RMS "
              f"{s['rms_error']:.4g}, 99th percentile {s['p99_error']:.4g}{u}"
              + (f"; max against the denoised surface {s['max_error_denoised']:.4g}{u}"
                 if "max_error_denoised" in s else ""))
        print(f"  3D distance to the surface: RMS {s['rms_3d']:.4g}{u} "
              f"({s['rms_3d_over_spacing']:.2f} x the median point spacing)")
        print(f"  {s['n_outside']} points outside the initial outline, {s['n_blocked']} could "
              f"not be inserted")
        left_out, share = beyond_outline(fit)
        if left_out:
            why = ("see the warning" if share > BEYOND_OUTLINE else
                   "sparse strips or patches the alpha shape left out")
            print(f"  {left_out} points ({100 * share:.1f}%) lie beyond the leaf's outline and "
                  f"were not fitted ({why})")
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


def _check_scans(paths: list[str]) -> None:
    """Read every scan of a table and check its size before any fit, so that a missing or
    too small scan fails at once (not after minutes of fitting the others): one
    :class:`LeafsurfError` naming each bad scan and why."""
    from .._errors import LeafsurfError
    from ..fitting.fit import _MIN_FIT_POINTS
    from ..scans.cloud import read_scan

    bad = []
    for p in paths:
        try:
            n = len(read_scan(p))
        except LeafsurfError as exc:
            bad.append(str(exc))
            continue
        if n < _MIN_FIT_POINTS:
            bad.append(f"{p}: only {n} points; a fit needs at least {_MIN_FIT_POINTS}")
    if bad:
        raise LeafsurfError(f"{len(bad)} of {len(paths)} scan(s) cannot be used, nothing was "
                            "fitted: " + "; ".join(bad))


def _cmd_table(args) -> int:
    from ..fitting.table import leaf_table, format_table

    scans = [_scan_path(s) for s in args.scans]
    for acc in args.accuracies:
        _check_accuracy(acc, "--accuracies")
    _check_scans(scans)
    from .._errors import cli_wording

    rows = leaf_table(scans, accuracies=args.accuracies,
                      methods=args.methods, clean=not args.no_clean, rules=args.rules,
                      frame=args.frame)
    for r in rows:                       # (the rows' reasons in the options' CLI words)
        if "error" in r:
            r["error"] = cli_wording(r["error"])
    print(json.dumps(finite_json(rows), indent=2) if args.json else format_table(rows))
    # a scan that cannot be fitted as asked (a folded leaf in the seed's plane frame) is a
    # result, shown in its row; one that cannot be read was refused above
    unread = [f"{r['scan']} ({r['error']})" for r in rows
              if r.get("error_type") == "ScanReadError"]
    if unread:
        print(f"leafsurf: error: could not read: {'; '.join(unread)}", file=sys.stderr)
        return 1
    return 0


def _cmd_formats(args) -> int:
    from ..scans.cloud import formats

    for name, exts in formats().items():
        print(f"{name:6s} {' '.join(exts)}")
    return 0


def _cmd_samples(args) -> int:
    from ..data import sample_scans

    for name, path in sample_scans().items():
        print(f"sample:{name:18s} {path}")
    return 0


def register(sub) -> None:
    """Add this module's commands to the ``leafsurf`` subparsers ``sub``."""
    f = sub.add_parser("fit", help="fit one scan: LIN or CUB surface with greedy reduction")
    f.add_argument("scan", help="scan file (.xyz .txt .csv .asc .ply .pcd .npy .las .laz), or "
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
    f.add_argument("--base", default=None, type=numbers(3, "X,Y,Z of a point near the "
                   "blade's base, scan coordinates"),
                   help="X,Y,Z (scan coordinates) near the blade's base, when its ends are "
                   "ambiguous (midrib frame)")
    f.add_argument("--blade-only", action="store_true",
                   help="leave a scanned petiole out of a plane-frame fit too")
    f.add_argument("--no-creases", action="store_true",
                   help="with the 'denoised' rule: smooth over creases and narrow valleys "
                   "too (default: keep the ones the data resolves, e.g. a V-folded midrib)")
    g = f.add_mutually_exclusive_group()
    g.add_argument("--approximate", dest="approximate", action="store_true", default=None,
                   help="least-squares vertex heights over all points (default for every "
                   "rule but 'max')")
    g.add_argument("--interpolate", dest="approximate", action="store_false",
                   help="vertices keep their sample heights")
    f.add_argument("--triangles", choices=("auto", "delaunay", "metric", "data"), default="auto",
                   help="Delaunay; Delaunay under the surface's Hessian metric (anisotropic "
                        "triangles); or 'data': that metric, then edge flips that lower the "
                        "error against the denoised surface within the accuracy (default for "
                        "LIN with the 'denoised' rule)")
    f.add_argument("--initial", default=None, help=(
        "initial points: 'auto' (outline simplified to one point spacing), 'tol:T' "
        "(simplification tolerance, scan units), N (a count), or point indices / a file"))
    f.add_argument("-k", type=integer("points inserted per greedy step"), default=1,
                   help="points inserted per greedy step")
    f.add_argument("--max-points", type=integer("budget of selected points", lo=3),
                   default=None, help="budget of selected points")
    f.add_argument("--units", default=None, help="units of the scan coordinates (e.g. mm)")
    f.add_argument("--columns", default=None, help="0-based x,y,z columns of a text scan, "
                   "e.g. 1,2,3 (default: those its header names x, y, z, else 0,1,2)")
    f.add_argument("--no-clean", action="store_true", help="skip duplicate/fragment/outlier removal")
    f.add_argument("-o", "--output", default=None, help="write the fit file (JSON)")
    f.add_argument("--report", default=None, help="write the report figure (PNG)")
    f.add_argument("--json", action="store_true", help="print a machine-readable summary")
    f.set_defaults(func=_cmd_fit, outputs=(("output", "-o", (".json",)),
                                           ("report", "--report", (".png",))))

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
