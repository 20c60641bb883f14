"""``leafsurf library build``: species libraries from labelled whole-plant scans, fitted on a
local executor or a Dask cluster (:mod:`leafsurf.library.build`)."""

from __future__ import annotations

from ._common import _library, _library_path, add_template_fit_options, count, integer, numbers

#: most "skipped" lines the report prints, one per label (then one line for the rest)
MAX_SKIPPED_LINES = 20
#: why labels were skipped (:func:`leafsurf.library.build.skip_kinds`), in the report's words
_SKIP_WORDS = {"stem": "the stem", "skip-labels": "in --skip-labels",
               "too few points": "with too few points"}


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


#: off a terminal (a batch job's log), a build prints a progress line at most this often (s)
LOG_EVERY = 60.0


def _build_progress():
    """(on_plant, progress, close, counts): a tqdm bar over leaves on stderr; off a terminal
    (a batch job's log, a pipe) a line ``leafsurf: N leaves done of the M read so far (F
    failed), T min`` at most every :data:`LOG_EVERY` seconds (the plant files are read as
    the fits go on). ``counts``: the leaves read ('total'), done, failed and stored in this
    run (fitted or rewritten), as the build goes on."""
    import sys
    import time

    counts = {"total": 0, "done": 0, "failed": 0, "stored": 0}
    start = time.monotonic()
    last = [start]

    def on_plant(path, n):
        counts["total"] += n

    def count(entry):
        counts["done"] += 1
        counts["failed"] += entry["status"] == "failed"
        counts["stored"] += entry["status"] in ("done", "updated")

    if not sys.stderr.isatty():
        def log(entry):
            count(entry)
            now = time.monotonic()
            if now - last[0] >= LOG_EVERY:
                last[0] = now
                n = counts["done"]
                print(f"leafsurf: {n} lea{'f' if n == 1 else 'ves'} done of the "
                      f"{counts['total']} read so far ({counts['failed']} failed), "
                      f"{(now - start) / 60:.1f} min",
                      file=sys.stderr, flush=True)

        return on_plant, log, lambda: None, counts
    from tqdm import tqdm

    bar = tqdm(total=0, desc="leaves", unit="leaf")

    def on_bar_plant(path, n):
        on_plant(path, n)
        bar.total = counts["total"]
        bar.refresh()

    def progress(entry):
        count(entry)
        bar.update(1)
        bar.set_postfix_str(f"failed {counts['failed']}")

    return on_bar_plant, progress, bar.close, counts


def _cmd_library_build(args) -> int:
    import sys

    from ..library.build import build_library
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
    _check_scheduler(args.scheduler)
    lib = _library_path(args.library) if args.library is not None else _library(None).root
    from .fit import _check_accuracy

    _check_accuracy(args.accuracy)
    on_plant, progress, close, counts = _build_progress()
    if args.stem_label is None:
        on_plant = _noting_no_stem(on_plant)
    # the library checks everything (options, species, the library, every plant file) before
    # it starts the cluster or creates anything
    try:
        report = build_library(
            args.inputs, lib, workers=workers, scheduler=args.scheduler, progress=progress,
            on_plant=on_plant, species=args.species, retry_failed=args.retry_failed,
            label=_label_column(args.label_column), columns=_columns(args.columns),
            skip_labels=_labels(args.skip_labels, "--skip-labels"),
            stem_label=args.stem_label, min_points=args.min_points, up=args.up,
            metadata_pattern=args.metadata_pattern, method=args.method,
            accuracy=args.accuracy, rule=args.rule, frame=args.frame, units=args.units,
            **({"clean": False} if args.no_clean else {}))
    except KeyboardInterrupt as exc:
        from ._common import interrupted

        word, code = interrupted(exc)
        n = counts["stored"]
        if n:
            kept = ("the template stored in this run stays" if n == 1 else
                    f"the {n} templates stored in this run stay") + f" in {lib}"
        else:
            kept = "no template was stored in this run"
        print(f"leafsurf: {word}: {kept}; the same command again goes on from there",
              file=sys.stderr)
        return code
    finally:
        close()
    _print_report(args, report)
    return 3 if report.failed else 0


def _noting_no_stem(on_plant):
    """``on_plant`` that first prints, once (as the first plant file is read: after the
    build's checks passed), that without ``--stem-label`` no label is the stem."""
    import sys

    said = [False]

    def hook(path, n):
        if not said[0]:
            said[0] = True
            print("leafsurf: note: no --stem-label: every label is fitted as a leaf, none is "
                  "taken as the stem, and no ranks are derived (give --stem-label 0 if label "
                  "0 is the stem)", file=sys.stderr, flush=True)
        if on_plant is not None:
            on_plant(path, n)

    return hook


def _check_scheduler(address: str | None) -> None:
    """``--scheduler`` before any work: ``[tcp://]host:port`` (or another Dask protocol)."""
    if address is None:
        return
    from .._errors import LeafsurfError

    rest = address.split("://", 1)[-1]
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit():
        raise LeafsurfError(f"--scheduler: expected a Dask scheduler address like "
                            f"tcp://host:8786, got {address!r}")
    if not 1 <= int(port) <= 65535:
        raise LeafsurfError(f"--scheduler: port {port} of {address!r} is not a port "
                            "(1 to 65535)")


def _print_report(args, report) -> None:
    """The build's outcome: notes (inputs dropped) on stderr; skipped labels (the first
    :data:`MAX_SKIPPED_LINES`, then their count), failed leaves (saying those not retried),
    counts."""
    import sys

    for note in report.notes:
        print(f"leafsurf: note: {note}", file=sys.stderr)
    _print_skipped(report.skipped)
    for e in report.failed:
        again = (" (failed in an earlier run, not retried: --retry-failed refits it)"
                 if e.get("note") else "")
        print(f"{e.get('input') or e['plant']} label {e['label']}: FAILED{again}: "
              f"{e.get('reason')}")
    c = report.counts
    updated = (f"{c['updated']} updated (stored before; plant, label, rank or metadata "
               "rewritten), ") if c.get("updated") else ""
    print(f"{args.species}: {count(c.get('done', 0), 'leaf', 'leaves')} fitted, "
          f"{c.get('stored', 0)} already stored, {updated}{c.get('failed', 0)} failed, "
          f"{count(len(report.skipped), 'label')} skipped, in "
          f"{report.seconds:.1f} s -> {report.library} (manifest build.json)")


def _print_skipped(skipped) -> None:
    """One line per skipped label, the first :data:`MAX_SKIPPED_LINES`; then one line for
    the rest, by why they were skipped."""
    from ..library.build import skip_kinds

    for s in skipped[:MAX_SKIPPED_LINES]:
        print(f"{s.get('input') or s['plant']} label {s['label']}: skipped ({s['reason']})")
    rest = skipped[MAX_SKIPPED_LINES:]
    if rest:
        why = ", ".join(f"{n} {_SKIP_WORDS[kind]}" for kind, n in skip_kinds(rest).items())
        print(f"... and {count(len(rest), 'more label')} skipped ({why})")


def register_build(lsub) -> None:
    """``leafsurf library build``: the parser, added to the ``library`` subparsers."""
    lbd = lsub.add_parser("build", help="fit every leaf of labelled whole-plant scans into a "
                          "species library (in parallel, on Dask)")
    lbd.add_argument("inputs", nargs="+", help="labelled plant scans (text x y z label, PLY, LAS)")
    lbd.add_argument("--species", required=True)
    lbd.add_argument("--library", default=None, help="library directory (created if missing; "
                     "default: the per-user library)")
    par = lbd.add_mutually_exclusive_group()
    par.add_argument("--workers", type=integer("worker processes", lo=0), default=None, help="Dask LocalCluster worker "
                     "processes (default: the cores); 0: in this process, without Dask")
    par.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler "
                     "(tcp://host:8786)")
    lbd.add_argument("--retry-failed", action="store_true",
                     help="refit the leaves that failed in an earlier run")
    lbd.add_argument("--label-column", default=None, help="text: 0-based column or header name "
                     "(default 'label', else 3); PLY: vertex property (default label/instance); "
                     "LAS: dimension (default classification)")
    lbd.add_argument("--columns", default=None, help="text: 0-based x,y,z columns (default 0,1,2)")
    lbd.add_argument("--stem-label", type=integer("the stem's label", lo=None), default=None,
                     help="the stem's label: skipped, and the leaves ranked by insertion height")
    lbd.add_argument("--up", type=numbers(3, "the plant's up direction, scan frame"),
                     default=(0.0, 0.0, 1.0),
                     metavar="X,Y,Z", help="which way the stems grow in the scans' frame "
                     "(default 0,0,1): the leaves are ranked from the stem's end on the other "
                     "side")
    lbd.add_argument("--skip-labels", default=None, help="labels that are not leaves, e.g. 0,3")
    lbd.add_argument("--min-points", type=integer("fewest points of a leaf label", lo=10),
                     default=None,
                     help="fewest points of a leaf label (default 200); fewer: skipped, reported")
    lbd.add_argument("--metadata-pattern", default=None, help="plant metadata from the file "
                     "name: '{genotype}_{treatment}_{day}' or a regex with (?P<name>...) groups")
    add_template_fit_options(lbd)
    lbd.set_defaults(func=_cmd_library_build)
