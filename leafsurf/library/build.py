"""Species libraries built from whole labelled plants, leaf by leaf, on an executor.

:func:`build_library` reads each labelled plant (:func:`leafsurf.scans.labelled.read_labelled`),
cuts it into leaves (:func:`~leafsurf.scans.labelled.split_organs`), fits every leaf on an
executor and stores the templates as they come back. The executor is anything with the
:mod:`concurrent.futures` interface (``submit`` returning futures): a
:class:`distributed.Client` (a ``LocalCluster`` of worker processes, or an existing cluster by
its scheduler address), or, in-process, a one-thread :class:`~concurrent.futures.ThreadPoolExecutor`:
the same code either way.

Guarantees
----------
* Workers only compute: each returns its template as a JSON document (or the reason it
  failed); this process is the one writer, and stores each template atomically as it arrives
  (:meth:`leafsurf.library.store.Library.add`), so stopping the run at any moment loses nothing
  stored.
* A leaf's template is named ``<prefix>-L<label>``, the prefix chosen once per plant file
  (:func:`plant_prefix`): the file's stem (``plant``), or, when templates of that prefix in
  the species come from another plant file, the stem with its folder (``day2-plant``), else
  with a hash of the file's path (``plant-1a2b3c4d``). So plant files of the same name in
  different folders never overwrite each other's templates, and a rerun of the same file
  maps to the same names. Each template records its build key in ``stats['build_key']``
  (the SHA-256 of its points as float64 bytes, the species and the fit options, normalized:
  ``accuracy`` as a fraction, ``units`` as :func:`leafsurf.units.unit_key`) and its plant
  file's real path in ``stats['build_input']``. A rerun skips every leaf whose stored
  template has the same key (so the same options), refits those whose options changed, and
  refits the leaves that failed last time only with ``retry_failed=True``.
* Everything that can be checked is checked before anything is created or fitted: the
  options, the species name, that the library can be written, and every plant file (read,
  its labels split, its name matched against ``metadata_pattern``); so a bad option or
  input leaves no library directory and no manifest behind, and an existing manifest as it
  was.
* A leaf that cannot be fitted, or whose worker died more often than the scheduler allows, is
  recorded as failed with its reason; the batch goes on.
* The run manifest ``<library>/build.json`` (written atomically, at least every
  :data:`MANIFEST_EVERY` seconds and at the end, also after an interruption once a leaf is
  done) lists the inputs, the options, and per leaf: plant, input (the path as given), path
  (real), label, rank, name, status (``done``, ``stored`` before, ``updated``: stored before
  with other plant fields, rewritten, ``failed``), reason, fit seconds, points, and when the task
  started and ended on its worker. It is merged with the manifest on disk under the
  library's lock at every write, so builds into one library at the same time keep each
  other's entries (the top-level ``inputs`` are all the runs' plant files, the ``options``
  and ``counts`` the last run's).

Examples
--------
>>> import os, tempfile
>>> import numpy as np
>>> from leafsurf.scans.synthetic import synthetic_leaf
>>> leaf = synthetic_leaf(n=400, seed=1).points
>>> rows = np.column_stack([leaf, np.ones(len(leaf))])
>>> d = tempfile.mkdtemp()
>>> np.savetxt(os.path.join(d, "plant1.txt"), rows, header="x y z label")
>>> report = build_library([os.path.join(d, "plant1.txt")], os.path.join(d, "lib"),
...                        species="synthetic", method="lin", accuracy="5%", rule="max",
...                        min_points=100)
>>> report.counts, report.names
({'done': 1}, ['plant1-L1'])
>>> build_library([os.path.join(d, "plant1.txt")], os.path.join(d, "lib"), species="synthetic",
...               method="lin", accuracy="5%", rule="max", min_points=100).counts
{'stored': 1}
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import hashlib
import json
import logging
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .._atomic import atomic_write, check_document, read_json
from .._errors import LeafsurfError, MissingDependencyError, option_hint
from .store import Library, _clean_name, normal_options

__all__ = ["LeafJob", "BuildReport", "build_library", "plant_jobs", "fit_job", "local_executor",
           "dask_client", "plant_prefix", "prefix_candidates", "normal_options", "check_plants",
           "merge_manifest", "unique_inputs", "skip_kinds", "BUILD_FORMAT", "BUILD_VERSION",
           "MANIFEST", "MAX_WORKERS", "FIT_OPTIONS"]

BUILD_FORMAT = "leafsurf-build"
BUILD_VERSION = 1
#: the run manifest, in the library root
MANIFEST = "build.json"
#: seconds between manifest writes during a run
MANIFEST_EVERY = 2.0
#: most worker processes a local cluster may be asked for
MAX_WORKERS = 512
#: fit options a build passes to :func:`leafsurf.fitting.fit.fit_leaf` (and into the key)
FIT_OPTIONS = ("method", "accuracy", "rule", "frame", "blade_only", "max_points", "clean",
               "approximate", "compact", "units")


@dataclass(frozen=True, eq=False)
class LeafJob:
    """One leaf to fit: its points and where it came from.

    Attributes
    ----------
    key : str
        Build key (hex SHA-256 of the points, species and options).
    name : str
        Template name in the library.
    plant : str
        The plant file's base name.
    path : str
        The plant file.
    label, rank : int, int or None
    points : (m, 3) float
        Scan units.
    metadata : dict of str
    input_id : str
        The plant file's real path (``os.path.realpath``), recorded in the template.
    """

    key: str
    name: str
    plant: str
    path: str
    label: int
    rank: int | None
    points: np.ndarray
    metadata: dict = field(default_factory=dict)
    input_id: str = ""


@dataclass
class BuildReport:
    """What a build did.

    Attributes
    ----------
    library : Path
    leaves : list of dict
        One manifest entry per leaf of this run, in input order.
    skipped : list of dict
        Labels not fitted (stem, ``skip_labels``, too few points): plant, label, reason.
    seconds : float
        Wall time of the run.
    notes : list of str
        What the build dropped: a plant file given again (the same real path), a plant
        file whose leaves are those of another (the same points: fitted once).
    """

    library: Path
    leaves: list
    skipped: list
    seconds: float
    notes: list = field(default_factory=list)

    @property
    def counts(self) -> dict[str, int]:
        """status -> number of leaves (``done`` fitted now, ``stored`` before, ``updated``:
        stored before, its plant fields rewritten, ``failed``)."""
        out: dict[str, int] = {}
        for e in self.leaves:
            out[e["status"]] = out.get(e["status"], 0) + 1
        return out

    @property
    def failed(self) -> list[dict]:
        return [e for e in self.leaves if e["status"] == "failed"]

    @property
    def names(self) -> list[str]:
        """Names of the templates now in the library (done, stored or updated)."""
        return [e["name"] for e in self.leaves if e["status"] in ("done", "stored", "updated")]


# ============================================================================ jobs
def _options_key(species: str, options: dict) -> str:
    return json.dumps({"species": species, **options}, sort_keys=True, default=str)


def leaf_key(points: np.ndarray, species: str, options: dict) -> str:
    """The build key of a leaf: SHA-256 of its points (C-order float64) and the options."""
    h = hashlib.sha256(np.ascontiguousarray(points, np.float64).tobytes())
    h.update(_options_key(species, options).encode())
    return h.hexdigest()


def plant_jobs(path: str | os.PathLike, *, species: str, options: dict,
               label: int | str | None = None, columns: Sequence[int] | None = None,
               skip_labels: Sequence[int] = (), stem_label: int | None = None,
               min_points: int | None = None, metadata_pattern: str | None = None,
               up: Sequence[float] = (0.0, 0.0, 1.0),
               prefix: str | None = None) -> tuple[list[LeafJob], list[dict]]:
    """The leaves of one labelled plant file as jobs, and the labels skipped.

    See :func:`build_library` for the parameters; ``prefix`` starts the templates' names
    (default the file's stem; :func:`plant_prefix` chooses one that is not another plant's).
    """
    from ..scans.labelled import (MIN_ORGAN_POINTS, filename_metadata, read_labelled,
                                  split_organs)

    path = os.fspath(path)
    meta = filename_metadata(path, metadata_pattern)
    cloud = read_labelled(path, label=label, columns=columns, units=options.get("units"))
    organs, skipped = split_organs(
        cloud, skip_labels=skip_labels, stem_label=stem_label,
        min_points=MIN_ORGAN_POINTS if min_points is None else min_points, up=up)
    plant = os.path.basename(path)
    stem = prefix or _clean_name(os.path.splitext(plant)[0])
    jobs = [LeafJob(key=leaf_key(o.points, species, options), name=f"{stem}-L{o.label}",
                    plant=plant, path=path, label=o.label, rank=o.rank, points=o.points,
                    metadata=dict(meta), input_id=os.path.realpath(path)) for o in organs]
    return jobs, [{"plant": plant, "input": path, "label": lab, "reason": why}
                  for lab, why in skipped]


def fit_job(job: LeafJob, species: str, options: dict) -> dict:
    """Fit one leaf (runs on a worker): ``{"key", "status": "done", "template": <JSON dict>,
    "seconds", "cpu_seconds", "maxrss_kb", "pid", "started", "ended"}`` (wall and CPU time of
    the fit, peak resident memory of the worker process, KiB, and when the task started and
    ended on the worker, seconds since the epoch) or
    ``{"key", "status": "failed", "reason", ...}``.

    Never raises for a leaf that cannot be fitted: the reason is returned.
    """
    import resource

    started = time.time()
    from ..fitting.fit import fit_leaf
    from .template import template_from_fit

    t0 = time.perf_counter()
    c0 = time.thread_time()
    out = {"key": job.key}
    opts = dict(options)
    units = opts.pop("units", None)
    opts["accuracy"] = _fit_accuracy(opts.get("accuracy"))
    try:
        fit = fit_leaf(job.points, units=units, **opts)
        tmpl = template_from_fit(fit, species=species)
        tmpl = replace(tmpl, **_plant_fields(job),
                       stats={**tmpl.stats, "build_key": job.key,
                              "build_input": job.input_id or os.path.realpath(job.path)})
        out.update(status="done", template=tmpl.to_dict())
    except (LeafsurfError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        out.update(status="failed", reason=f"{type(exc).__name__}: {exc}")
    except Exception as exc:        # a bug on one leaf must not abort the batch: report it
        out.update(status="failed", reason=f"unexpected {type(exc).__name__}: {exc}")
    out["seconds"] = time.perf_counter() - t0
    out["cpu_seconds"] = time.thread_time() - c0
    out["maxrss_kb"] = int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    out["pid"] = os.getpid()
    out["started"], out["ended"] = started, time.time()
    return out


def _fit_accuracy(acc):
    """The normalized accuracy (a fraction, :func:`normal_options`) as :func:`fit_leaf` takes
    it: a fraction above :data:`~leafsurf.fitting.fit.MAX_BARE_ACCURACY` (25 %, which
    ``fit_leaf`` reads as a percentage typed without its sign) as a percentage string
    (``0.3`` -> ``'30%'``); the key keeps the fraction."""
    from ..fitting.fit import MAX_BARE_ACCURACY

    if not isinstance(acc, float) or acc <= MAX_BARE_ACCURACY:
        return acc
    for text in (f"{100 * acc:.15g}", repr(100 * acc)):
        if float(text) / 100.0 == acc:
            return f"{text}%"
    return f"{100 * acc!r}%"


# ============================================================================ executors
def local_executor() -> cf.Executor:
    """The in-process executor: one worker thread (the fits run one at a time, beside the
    writer)."""
    return cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="leafsurf-fit")


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise MissingDependencyError(
            "building on a Dask cluster needs dask.distributed: pip install 'leafsurf[dask]' "
            "(or build in-process with --workers 0)") from None
    return distributed


#: Dask settings of the LocalCluster :func:`dask_client` makes (a cluster given by its address
#: keeps its own): no statistical profiler on the workers (it samples the running fit's stack
#: every 10 ms, for the dashboard's profile page); the periodic checks at intervals fit for
#: tasks of seconds (Dask's defaults in brackets): the system monitor 2 s (0.5 s), the
#: nanny's memory monitor 1 s (0.1 s), work stealing 1 s (0.1 s), the event loop's tick 0.2 s
#: (0.02 s). An idle LocalCluster of 2 workers for 20 s: the workers 1.95 -> 0.26 s of CPU,
#: the main process 0.97 -> 0.34 s (the first two alone: 1.06 and 1.04 s); on 2 cores the
#: fits compete with that work.
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.scheduler.work-stealing-interval": "1s",
    "distributed.admin.tick.interval": "200ms",
}


def dask_client(*, workers: int | None = None, scheduler: str | None = None):
    """A :class:`distributed.Client`: to the scheduler at ``scheduler`` (``tcp://host:8786``),
    or to a new ``LocalCluster`` of ``workers`` processes of one thread each (default: the
    machine's cores). The caller closes it (and its cluster: ``client.cluster``)."""
    distributed = _import_distributed()
    if scheduler is not None:
        try:
            client = distributed.Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise LeafsurfError(f"--scheduler: cannot connect to {scheduler!r} ({exc})"
                                ) from None
        except Exception as exc:  # noqa: BLE001 - a peer that speaks another protocol: a
            # garbage frame length read as a huge allocation (MemoryError), ValueError, ...
            raise LeafsurfError(f"{scheduler}: not a Dask scheduler ({type(exc).__name__}: "
                                f"{str(exc)[:200]})") from None
        if not _n_connected(client):
            import sys

            print(f"leafsurf: note: {scheduler}: the scheduler has no workers (0 connected): "
                  "waiting for workers", file=sys.stderr, flush=True)
        return client
    cores = os.cpu_count() or 1
    n = cores if workers is None else int(workers)
    # the fit's numba kernels run in parallel threads: with one thread per core in all (not
    # cores x workers) the workers do not take cores from each other (Dask's nanny already
    # sets the BLAS/OpenMP variables to one thread)
    env = {"NUMBA_NUM_THREADS": os.environ.get("NUMBA_NUM_THREADS", str(max(1, cores // n)))}
    # each worker imports the fitting code as it starts (leafsurf.library._worker), so that the
    # first leaf it is given does not pay for it
    import dask

    with dask.config.set(LOCAL_CLUSTER_CONFIG):         # (the workers inherit it)
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=":0", silence_logs=logging.ERROR,
                                           env=env, preload=["leafsurf.library._worker"])
    return distributed.Client(cluster)


_DASK_LOGGERS = ("distributed", "tornado", "asyncio")


def _quiet_logs() -> dict[str, int]:
    """Dask's logs off in this process (the scheduler's, run here by a ``LocalCluster``; also
    run on each worker) before the cluster closes: {logger name: its level before}. The
    loggers below them that have a level of their own are set too (Dask's configuration
    gives ``tornado.application`` and ``distributed.client`` theirs, which a parent's level
    does not override)."""
    names = [name for name, lg in logging.root.manager.loggerDict.items()
             if isinstance(lg, logging.Logger) and lg.level != logging.NOTSET
             and name.startswith(tuple(f"{d}." for d in _DASK_LOGGERS))]
    levels = {name: logging.getLogger(name).level for name in (*_DASK_LOGGERS, *names)}
    for name in levels:
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)
    return levels


class _InterruptedSyncFilter:
    """A logging filter that drops the one error dask.distributed (2026.11) logs when the
    main thread is interrupted (Ctrl-C, SIGTERM) inside one of the client's blocking calls
    before that call has started on the event loop: its ``utils.sync`` then schedules a
    ``cancel`` that reads the call's future before it exists, and tornado logs the
    NameError with its traceback, though the interrupt goes on as it should. Every other
    record passes. On ``tornado.application`` while leafsurf's own client is open."""

    LOGGER = "tornado.application"

    def install(self) -> None:
        logging.getLogger(self.LOGGER).addFilter(self)

    def remove(self) -> None:
        logging.getLogger(self.LOGGER).removeFilter(self)

    @staticmethod
    def filter(record) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if not isinstance(exc, NameError):
            return True
        tb = exc.__traceback__
        while tb is not None and tb.tb_next is not None:
            tb = tb.tb_next
        code = None if tb is None else tb.tb_frame.f_code
        return not (code is not None and code.co_name == "cancel"
                    and os.path.basename(os.path.dirname(code.co_filename)) == "distributed"
                    and os.path.basename(code.co_filename) == "utils.py")


_SYNC_FILTER = _InterruptedSyncFilter()


def _restore_logs(levels: dict[str, int]) -> None:
    for name, level in levels.items():
        logging.getLogger(name).setLevel(level)


def _n_connected(client) -> int:
    """Workers connected to a Dask client's scheduler (1 when it does not answer)."""
    try:
        return len(client.scheduler_info().get("workers", {}))
    except Exception:       # noqa: BLE001 - (then the build says what goes wrong)
        return 1


def _is_dask(executor) -> bool:
    mod = type(executor).__module__ or ""
    return mod.startswith("distributed")


def _wait_first(executor, futures) -> set:
    """The futures done, waiting for one in short steps (so that Ctrl-C is seen at once)."""
    futures = list(futures)
    while True:
        if _is_dask(executor):
            import asyncio

            import distributed

            try:
                done = distributed.wait(futures, timeout=0.5, return_when="FIRST_COMPLETED").done
            except (TimeoutError, asyncio.TimeoutError):
                done = ()
        else:
            done = cf.wait(futures, timeout=0.5, return_when=cf.FIRST_COMPLETED).done
        if done:
            return set(done)


def _submit(executor, job: LeafJob, species: str, options: dict):
    if _is_dask(executor):
        return executor.submit(fit_job, job, species, options, pure=False)
    return executor.submit(fit_job, job, species, options)


# ============================================================================ manifest
def _read_manifest(path: Path) -> dict:
    """The build manifest at ``path`` ({} when there is none yet); :class:`FormatError`
    naming the file when it is not one this leafsurf reads (also when its ``leaves`` is not
    a list of entries with a ``key``, or ``inputs`` not a list)."""
    from .._errors import FormatError

    if not path.is_file():
        return {}
    try:
        d = read_json(path)
    except FormatError as exc:          # (not JSON, not UTF-8: a truncated write, ...)
        raise FormatError(f"{exc}; fix or remove the file") from None
    where = check_document(d, format=BUILD_FORMAT, version=BUILD_VERSION, fields=(),
                           path=str(path), what="build manifest")
    leaves = d.get("leaves", [])
    if not isinstance(leaves, list) or not all(isinstance(e, dict) and isinstance(
            e.get("key"), str) for e in leaves):
        raise FormatError(f"{where}'leaves' must be a list of leaf entries each with a "
                          f"'key' (got {_short(leaves)}); fix or remove the file")
    if not isinstance(d.get("inputs", []), list):
        raise FormatError(f"{where}'inputs' must be a list of plant files (got "
                          f"{_short(d.get('inputs'))}); fix or remove the file")
    return d


def _short(value) -> str:
    text = json.dumps(value, default=str)
    return text if len(text) <= 60 else text[:57] + "..."


def _write_manifest(path: Path, doc: dict) -> None:
    with atomic_write(path, "w") as fh:
        json.dump(doc, fh, indent=1)


def merge_manifest(on_disk: dict, run: dict, names: set[str]) -> dict:
    """``run`` (this run's manifest) with the leaves of ``on_disk`` (the manifest as it is
    now: earlier or concurrent runs) that this run did not redo: those of another key and
    of a template name not in ``names`` (this run's). The inputs are the union, in order,
    each file once by its real path (as :func:`unique_inputs`: the first spelling kept)."""
    keys = {e["key"] for e in run["leaves"]}
    kept = [e for e in on_disk.get("leaves", [])
            if e["key"] not in keys and e.get("name") not in names]
    inputs, _ = unique_inputs([*on_disk.get("inputs", []), *run["inputs"]])
    return {**run, "inputs": inputs, "leaves": run["leaves"] + kept}


def _stored_doc(lib: Library, species: str, name: str) -> dict | None:
    """The stored template's ``stats`` (None if there is none of that name)."""
    if not lib.root.is_dir():
        return None
    p = lib.path(species, name)
    if not p.is_file():
        return None
    try:
        stats = json.loads(p.read_text(encoding="utf-8")).get("stats", {})
    except (OSError, ValueError, AttributeError):
        return {}
    return stats if isinstance(stats, dict) else {}


def _stale_notes(lib: Library, species: str, path: str, prefix: str,
                 skipped: Sequence[dict]) -> list[str]:
    """A note for each label of the plant file ``path`` that this run skips but whose template
    an earlier build stored (``--stem-label`` or ``--skip-labels`` given only now, a larger
    ``--min-points``): a build never deletes templates, so the note says which file to
    delete."""
    out = []
    for s in skipped:
        name = f"{prefix}-L{s['label']}"
        stats = _stored_doc(lib, species, name)
        if stats and stats.get("build_key"):
            out.append(f"{path}: label {s['label']} is skipped in this run ({s['reason']}), "
                       f"but its template {name}, stored by an earlier build, stays in the "
                       f"library: delete {lib.path(species, name)} to drop it")
    return out


def _plant_fields(job: LeafJob) -> dict:
    """The template fields a build takes from the plant file and this run's options (not from
    the fit): what :func:`fit_job` sets."""
    return {"source": f"{job.plant}:{job.label}", "plant": job.plant, "label": int(job.label),
            "rank": job.rank, "metadata": dict(job.metadata)}


def _refreshed(lib: Library, species: str, job: LeafJob):
    """The stored template ``job.name`` (of ``job``'s build key) with this run's plant fields
    (:func:`_plant_fields`), or None when it has them already (or cannot be read: left as
    is)."""
    try:
        t = lib.load(species, job.name)
    except LeafsurfError:
        return None
    want = _plant_fields(job)
    if all(getattr(t, k) == v for k, v in want.items()):
        return None
    return replace(t, **want)


def _stored_key(lib: Library, species: str, name: str) -> str | None:
    stats = _stored_doc(lib, species, name)
    return None if stats is None else stats.get("build_key")


# ============================================================================ names
def prefix_candidates(path: str | os.PathLike) -> list[str]:
    """The name prefixes a plant file's templates may take, in order of preference: its stem
    (``plant``), its folder and stem (``day2-plant``), its stem and a hash of its real path
    (``plant-1a2b3c4d``)."""
    real = os.path.realpath(os.fspath(path))
    stem = _clean_name(os.path.splitext(os.path.basename(real))[0])
    parent = os.path.basename(os.path.dirname(real))
    digest = hashlib.sha256(real.encode()).hexdigest()[:8]
    out = [stem]
    if parent:
        out.append(_clean_name(f"{parent}-{stem}"))
    out.append(f"{stem}-{digest}")
    return list(dict.fromkeys(out))


def _owners(lib: Library, species: str, prefix: str, input_id: str, keys: set[str],
            claimed: dict[str, str]) -> set[str]:
    """Who holds the template names ``<prefix>-L<label>`` of the species: 'ours' (a stored
    template of one of ``keys``, of this plant file, or built before plant files were
    recorded) and/or 'other' (another plant file's, stored or claimed in this run)."""
    import re

    out: set[str] = set()
    if prefix in claimed:
        out.add("ours" if claimed[prefix] == input_id else "other")
    if not lib.root.is_dir() or species not in lib:
        return out
    pattern = re.compile(re.escape(prefix) + r"-L-?\d+")
    for name in lib.names(species):
        if not pattern.fullmatch(name):
            continue
        stats = _stored_doc(lib, species, name) or {}
        mine = (stats.get("build_key") in keys or stats.get("build_input") in (None, input_id))
        out.add("ours" if mine else "other")
    return out


def plant_prefix(lib: Library, species: str, path: str | os.PathLike, keys: Iterable[str],
                 claimed: dict[str, str]) -> str:
    """The name prefix of a plant file's templates (:func:`prefix_candidates`): the first
    that already holds this file's templates and no other file's; else the first that holds
    no other file's. ``keys``: the build keys of its leaves; ``claimed``: prefix -> real
    path of the plant files of this run so far (updated)."""
    input_id = os.path.realpath(os.fspath(path))
    keys = set(keys)
    cands = prefix_candidates(path)
    owners = {c: _owners(lib, species, c, input_id, keys, claimed) for c in cands}
    free = [c for c in cands if "other" not in owners[c]]
    chosen = next((c for c in free if "ours" in owners[c]), free[0] if free else None)
    k = 2
    while chosen is None:           # (a hash collision of real paths)
        c = f"{cands[-1]}-{k}"
        if "other" not in _owners(lib, species, c, input_id, keys, claimed):
            chosen = c
        k += 1
    claimed[chosen] = input_id
    return chosen


# ============================================================================ the build
def build_library(inputs: Iterable[str | os.PathLike], library: str | os.PathLike | Library,
                  *, species: str, executor=None, workers: int | None = 0,
                  scheduler: str | None = None, retry_failed: bool = False,
                  label: int | str | None = None, columns: Sequence[int] | None = None,
                  skip_labels: Sequence[int] = (), stem_label: int | None = None,
                  min_points: int | None = None, metadata_pattern: str | None = None,
                  up: Sequence[float] = (0.0, 0.0, 1.0), max_pending: int | None = None,
                  progress: Callable[[dict], None] | None = None,
                  on_plant: Callable[[str, int], None] | None = None,
                  method: str = "cub", accuracy: float | str = "1%",
                  rule: str = "denoised", frame: str = "auto", units: str | None = None,
                  blade_only: bool = True, **fit_options) -> BuildReport:
    """Fit every leaf of labelled whole-plant scans into templates of ``species``.

    Parameters
    ----------
    inputs : iterable of path
        Labelled plant files (text, PLY, LAS: :func:`leafsurf.scans.labelled.read_labelled`).
    library : path or Library
        Created if missing.
    species : str
    executor : concurrent.futures.Executor or distributed.Client, optional
        Where the fits run (not closed here). Default: from ``scheduler`` / ``workers``.
    workers : int or None
        Without ``executor`` or ``scheduler``: 0 fits in this process (a local executor);
        N > 0 on a new Dask ``LocalCluster`` of N worker processes; None, the machine's cores
        on a ``LocalCluster``. At most :data:`MAX_WORKERS`.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``).
    retry_failed : bool
        Refit the leaves the manifest lists as failed with the same key (otherwise they stay
        failed and are not refitted).
    label, columns : see :func:`~leafsurf.scans.labelled.read_labelled`
    skip_labels, stem_label, min_points, up : see :func:`~leafsurf.scans.labelled.split_organs`
    metadata_pattern : str, optional
        :func:`~leafsurf.scans.labelled.filename_metadata` pattern for each plant file.
    max_pending : int, optional
        Leaves submitted and not yet back at any time (default 4 per worker, at least 4):
        bounds the memory of the points in flight.
    progress : callable(entry), optional
        Called with each leaf's manifest entry as it finishes (or is found stored).
    on_plant : callable(path, n_leaves), optional
        Called as each plant file has been read.
    method, accuracy, rule, frame, units, blade_only, **fit_options
        :func:`leafsurf.fitting.fit.fit_leaf` options (``max_points``, ``clean``,
        ``approximate``, ``compact``); they enter the build key.

    Returns
    -------
    BuildReport

    Raises
    ------
    LeafsurfError
        Bad options or no leaf to fit in the inputs (before any work), an unreadable plant
        file (the leaves stored before it stay stored), a manifest that is not one.
    MissingDependencyError
        Dask asked for (``workers`` > 0, ``scheduler``) but ``distributed`` is not installed.
    """
    from ..fitting.fit import fit_leaf  # noqa: F401  (fail here, not on every worker)

    options = _check_build_options(species, workers, max_pending, fit_options, dict(
        method=method, accuracy=accuracy, rule=rule, frame=frame, units=units,
        blade_only=blade_only))
    inputs, notes = unique_inputs(inputs)
    read = dict(label=label, columns=columns, skip_labels=skip_labels, stem_label=stem_label,
                min_points=min_points, metadata_pattern=metadata_pattern, up=up)
    check_plants(inputs, species=species, options=options, **read)
    needs_dask = executor is None and (scheduler is not None or workers is None
                                       or int(workers) > 0)
    if needs_dask:
        _import_distributed()          # before anything is created
    lib = library if isinstance(library, Library) else Library(library, create="on_write")
    lib.check_writable(species)
    species = lib.species_named(species)      # ('Tomato' into a library's 'tomato': that)
    _check_units(lib, species, inputs, options.get("units"))
    mpath = lib.root / MANIFEST
    previous = {e["key"]: e for e in _read_manifest(mpath).get("leaves", [])}

    own = None
    if executor is None:
        if needs_dask:
            _SYNC_FILTER.install()        # (before the client: starting it makes such calls)
            try:
                own = executor = dask_client(workers=workers, scheduler=scheduler)
            except BaseException:
                _SYNC_FILTER.remove()
                raise
        else:
            own = executor = local_executor()
    if max_pending is None:
        n = _n_workers(executor)
        max_pending = max(4, 4 * n)

    t_start = time.time()                 # (epoch, for the manifest; durations by t0)
    t0 = time.perf_counter()
    entries: dict[str, dict] = {}         # key -> entry, this run
    order: list[str] = []                 # keys in input order (the manifest's order)
    seen: set[str] = set()
    skipped: list[dict] = []
    pending: dict = {}                    # future -> job
    owner: dict[str, str] = {}            # key -> the plant file whose leaf it is, this run
    claimed: dict[str, str] = {}          # name prefix -> plant file (real path), this run
    last_write = [0.0]

    def document() -> dict:
        now = [entries[k] for k in order if k in entries]
        return {"format": BUILD_FORMAT, "version": BUILD_VERSION, "species": species,
                "inputs": inputs, "options": options,
                "executor": _describe(executor), "started": t_start,
                "seconds": time.perf_counter() - t0,
                "counts": _count(now), "leaves": now, "skipped_labels": skipped}

    def save(force: bool = False) -> None:
        now = time.time()
        if force or now - last_write[0] >= MANIFEST_EVERY:
            _save_manifest(lib, document())
            last_write[0] = now

    def finish(job: LeafJob, status: str, **info) -> None:
        e = {"key": job.key, "plant": job.plant, "input": job.path, "path": job.input_id,
             "label": job.label,
             "rank": job.rank, "name": job.name, "n_points": len(job.points),
             "status": status, **info}
        entries[job.key] = e
        if progress is not None:
            progress(e)
        save()

    def harvest(futs) -> None:
        for fut in futs:
            job = pending.pop(fut)
            try:
                res = fut.result()
            except BaseException as exc:    # worker died too often, cancelled, ...
                if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                    raise
                finish(job, "failed", reason=f"{type(exc).__name__}: {exc}", seconds=None)
                continue
            info = {"seconds": res.get("seconds"), "cpu_seconds": res.get("cpu_seconds"),
                    "maxrss_kb": res.get("maxrss_kb"), "pid": res.get("pid"),
                    "started": res.get("started"), "ended": res.get("ended")}
            if res["status"] == "done":
                from .template import LeafTemplate

                lib.add(LeafTemplate.from_dict(res["template"]), name=job.name, overwrite=True)
                finish(job, "done", **info)
            else:
                finish(job, "failed", reason=res["reason"], **info)

    completed = False
    try:
        for path in inputs:
            jobs, skip = plant_jobs(path, species=species, options=options, **read)
            prefix = plant_prefix(lib, species, path, [j.key for j in jobs], claimed)
            jobs = [replace(j, name=f"{prefix}-L{j.label}") for j in jobs]
            skipped.extend(skip)
            notes.extend(_stale_notes(lib, species, path, prefix, skip))
            if entries:
                save()
            if on_plant is not None:
                on_plant(path, len(jobs))
            todo = []
            for job in jobs:
                if job.key in seen:             # the same leaf twice in the inputs
                    continue
                seen.add(job.key)
                owner[job.key] = path
                order.append(job.key)
                todo.append(job)
            notes.extend(_same_leaves_notes(path, jobs, owner))
            # a plant's largest leaves first: the run then ends on small ones, and no worker
            # idles long while another finishes the last large fit
            for job in sorted(todo, key=lambda j: len(j.points), reverse=True):
                if _stored_key(lib, species, job.name) == job.key:
                    # fitted before with these options; its plant fields (plant, label,
                    # rank, metadata: --stem-label, --metadata-pattern, ...) may be another
                    # run's: rewritten (no refit), so the templates agree with this manifest
                    fresh = _refreshed(lib, species, job)
                    if fresh is None:
                        finish(job, "stored", seconds=None)
                    else:
                        lib.add(fresh, name=job.name, overwrite=True)
                        finish(job, "updated", seconds=None)
                    continue
                prev = previous.get(job.key)
                if prev is not None and prev.get("status") == "failed" and not retry_failed:
                    finish(job, "failed", reason=prev.get("reason"), seconds=None,
                           note="failed before; not retried (retry_failed)")
                    continue
                while len(pending) >= max_pending:
                    harvest(_wait_first(executor, pending))
                pending[_submit(executor, job, species, options)] = job
        while pending:
            harvest(_wait_first(executor, pending))
        completed = True
    finally:
        for fut in pending:
            fut.cancel()
        # a run that did nothing (it failed first) leaves no library and no manifest behind,
        # and an existing manifest as it was
        if completed or entries:
            save(force=True)
        if own is not None:
            try:
                _close(own)
            finally:
                _SYNC_FILTER.remove()
    return BuildReport(library=lib.root, leaves=[entries[k] for k in order], skipped=skipped,
                       seconds=time.perf_counter() - t0, notes=notes)


def unique_inputs(inputs: Iterable[str | os.PathLike]) -> tuple[list[str], list[str]]:
    """The plant files, each once (by real path, the first spelling kept), and a note for
    each one dropped.

    Examples
    --------
    >>> kept, notes = unique_inputs(["day1/plant.txt", "./day1/plant.txt", "day2/plant.txt"])
    >>> kept
    ['day1/plant.txt', 'day2/plant.txt']
    >>> print(*notes)  # doctest: +NORMALIZE_WHITESPACE
    ./day1/plant.txt: the same file as day1/plant.txt, given again: dropped (each plant
    file is built once)
    """
    kept: dict[str, str] = {}
    notes = []
    for p in map(os.fspath, inputs):
        real = os.path.realpath(p)
        if real in kept:
            notes.append(f"{p}: the same file as {kept[real]}, given again: dropped (each "
                         "plant file is built once)")
        else:
            kept[real] = p
    return list(kept.values()), notes


def _same_leaves_notes(path: str, jobs: Sequence[LeafJob], owner: dict[str, str]) -> list[str]:
    """One note per other plant file whose leaves some of ``path``'s are (the same points
    and options, so the same key: fitted and stored once, under that file's names)."""
    others: dict[str, int] = {}
    for job in jobs:
        first = owner.get(job.key, path)
        if first != path:
            others[first] = others.get(first, 0) + 1

    def share(n: int) -> str:
        if n < len(jobs):
            return f"{n} of its {len(jobs)} leaves {'is' if n == 1 else 'are'}"
        return "its leaf is" if n == 1 else f"its {n} leaves are"

    return [f"{path}: {share(n)} already among {other}'s leaves (the same points): fitted and "
            f"stored once, under {other}'s names" for other, n in others.items()]


def skip_kinds(skipped: Iterable[dict]) -> dict[str, int]:
    """Skipped labels by why: ``{'stem': n, 'skip-labels': n, 'too few points': n}`` (the
    kinds present, in that order)."""
    out = {"stem": 0, "skip-labels": 0, "too few points": 0}
    for s in skipped:
        kind = s["reason"] if s["reason"] in ("stem", "skip-labels") else "too few points"
        out[kind] += 1
    return {k: n for k, n in out.items() if n}


def _check_build_options(species: str, workers, max_pending, fit_options: dict,
                         options: dict) -> dict:
    """The build's options checked (before any work) and normalized (:func:`normal_options`)."""
    from .._validate import check_choice
    from .store import species_slug

    species_slug(species)
    unknown = set(fit_options) - set(FIT_OPTIONS)
    if unknown:
        raise ValueError(f"build_library: unknown fit option(s) {', '.join(sorted(unknown))}; "
                         f"known: {', '.join(FIT_OPTIONS)}")
    if workers is not None and not 0 <= int(workers) <= MAX_WORKERS:
        raise ValueError(f"workers: must be 0 (in-process) to {MAX_WORKERS}, got {workers}")
    if max_pending is not None and not 1 <= int(max_pending) <= 100_000:
        raise ValueError(f"max_pending: must be 1 to 100000, got {max_pending}")
    check_choice(options["method"], "method", ("lin", "cub"))
    check_choice(options["rule"], "rule", ("denoised", "max", "rms", "p99"))
    check_choice(options["frame"], "frame", ("auto", "plane", "midrib"))
    return normal_options({**options, **fit_options})


def check_plants(inputs: Sequence[str], *, species: str, options: dict, **read) -> None:
    """Every plant file read and split as the build will (:func:`plant_jobs`, the points
    then dropped), so that a bad file, label column or ``metadata_pattern``, or inputs
    without a leaf to fit, are reported before anything is created or fitted. Costs one
    more read of each file."""
    if not inputs:
        raise ValueError("inputs: no plant files given")
    for p in inputs:
        if os.path.isdir(p):
            raise LeafsurfError(f"{p}: a directory, not a plant file (give the plant files "
                                f"in it, e.g. {os.path.join(p, '*.txt')})")
        if not os.path.isfile(p):
            raise LeafsurfError(f"{p}: no such plant file")
    n_leaves, skipped = 0, []
    for p in inputs:
        jobs, skip = plant_jobs(p, species=species, options=options, **read)
        n_leaves += len(jobs)
        skipped.extend(skip)
    if not n_leaves:
        raise LeafsurfError(_no_leaf_message(inputs, skipped, read))


def _check_units(lib: Library, species: str, inputs: Sequence[str], units: str | None) -> None:
    """Refuse, before any fit, a build in units (or without) that the species' stored
    templates are not in: templates with and without units cannot be averaged (as ``library
    add``: :func:`leafsurf.library.store._check_species_units`)."""
    from types import SimpleNamespace

    from .store import _check_species_units

    if not lib.root.is_dir() or species not in lib:
        return
    _check_species_units(lib, species, list(inputs), [SimpleNamespace(units=units)] * len(inputs),
                         errors="raise")


def _no_leaf_message(inputs: Sequence[str], skipped: Sequence[dict], read: dict) -> str:
    """Why no label of ``inputs`` is a leaf to fit: the skipped labels, by the option that
    skipped them."""
    from ..scans.labelled import MIN_ORGAN_POINTS

    where, its = ((inputs[0], "its") if len(inputs) == 1 else
                  (f"the {len(inputs)} plant files", "their"))
    min_points = MIN_ORGAN_POINTS if read.get("min_points") is None else read["min_points"]
    skip = [int(x) for x in read.get("skip_labels") or ()]
    skip_hint = option_hint("skip_labels", repr(skip), cli_value=",".join(map(str, skip)))
    why = {"stem": ("is", "are",
                    f"the stem ({option_hint('stem_label', str(read.get('stem_label')))})"),
           "skip-labels": ("is", "are", f"in {skip_hint}"),
           "too few points": ("has", "have",
                              f"fewer points than {option_hint('min_points', str(min_points))}")}

    def said(kind: str, n: int) -> str:
        one, many, what = why[kind]
        return f"{one if n == 1 else many} {what}"

    kinds = skip_kinds(skipped)
    if len(kinds) == 1:
        ((kind, n),) = kinds.items()
        head = f"{its} only label" if n == 1 else f"all {n} of {its} labels"
        reason = f"{head} {said(kind, n)}"
    else:
        reason = f"of {its} {len(skipped)} labels, " + ", ".join(
            f"{n} {said(kind, n)}" for kind, n in kinds.items())
    return f"no leaf to fit in {where}: {reason}; nothing created"


def _save_manifest(lib: Library, run: dict) -> None:
    """Write this run's manifest merged with the one on disk (:func:`merge_manifest`), under
    the library's lock (the library is created first if need be)."""
    lib.create()
    mpath = lib.root / MANIFEST
    names = {e["name"] for e in run["leaves"]}
    with lib._lock():
        _write_manifest(mpath, merge_manifest(_read_manifest(mpath), run, names))


def _count(entries) -> dict[str, int]:
    out: dict[str, int] = {}
    for e in entries:
        out[e["status"]] = out.get(e["status"], 0) + 1
    return out


def _n_workers(executor) -> int:
    if _is_dask(executor):
        try:
            return max(1, len(executor.scheduler_info().get("workers", {})))
        except Exception:       # pragma: no cover - a scheduler that does not answer
            return 1
    return int(getattr(executor, "_max_workers", 1) or 1)


def _describe(executor) -> str:
    if _is_dask(executor):
        return f"dask {executor.scheduler.address} ({_n_workers(executor)} workers)"
    return f"{type(executor).__name__} ({_n_workers(executor)} workers, in-process)"


def _close(executor) -> None:
    if not _is_dask(executor):
        executor.shutdown(wait=True, cancel_futures=True)
        return
    cluster = getattr(executor, "cluster", None)
    if cluster is None:                      # (a user's cluster: only the client is closed)
        executor.close()
        return
    # the cluster leafsurf started: its scheduler's and workers' logs silenced first, or
    # each worker logged its lost heartbeats to the scheduler that closes before them (30
    # lines of tracebacks after an interrupted build), and the scheduler the workers a
    # group-wide SIGTERM had ended; their faults during the build were the leaves' failures,
    # in the manifest
    levels = _quiet_logs()
    try:
        with contextlib.suppress(Exception):
            executor.run(_quiet_logs, wait=True)
        executor.close()
        cluster.close()
    finally:
        _restore_logs(levels)

