"""Load a fit's numba kernels from numba's on-disk cache in a background thread.

A fit calls about 25 numba kernels from Python. In a new process each is loaded from numba's
cache on its first call (``cache=True``): once per process numba sets up its CPU target
(imports its lowering registries), then LLVM parses each kernel's bitcode and maps its
object code, 5-40 ms a kernel. The main thread would pay that at each kernel's first call,
one after the other, between the stages of the fit.

:func:`start` does it instead in a thread, in the order in which a fit first calls the
kernels, while the main thread imports, reads the scan and cleans it. LLVM's parsing runs
without the GIL, and so, on a second core, beside the main thread's work. The main thread
meets a kernel the thread has loaded as loaded; one it reaches first it loads itself (numba's
compiler lock makes the two wait for each other, never load one twice).

Only what the cache already holds for this machine and this source is loaded: nothing is
compiled here. With an empty or stale cache (a new checkout, ``NUMBA_CACHE_DIR`` elsewhere,
an edited kernel) the thread finds nothing and the main thread compiles as usual. Any failure
here (numba's cache layout changed, ``NUMBA_DISABLE_JIT``) only means nothing is loaded ahead.
"""

from __future__ import annotations

import importlib
import os
import sys
import threading
from typing import Iterable, Sequence

__all__ = ["fit_kernels", "start", "stop"]

#: whether :func:`start` starts anything (off: every kernel loads at its first call)
ENABLED = True

#: the kernels every fit calls from Python, (module, names), in the order of the first calls:
#: the cleaning's components, the plane frame's normals, the noise estimate, the outline's
#: simplification, then the greedy reduction (``_tin``), the point location and the 3D
#: distances
_COMMON_HEAD = (
    ("leafsurf.scans._components", ("union_knn", "labels", "union_edges")),
    ("leafsurf.fitting._frame_kernels", ("normal_z",)),
    ("leafsurf.fitting._noise_kernels", ("local_rss",)),
)
#: the denoiser's (``rule='denoised'``)
_DENOISE = (("leafsurf.fitting._mls_kernels",
             ("_mls_multiscale", "_field_reduce", "_knn_median_kernel")),)
_OUTLINE = (("leafsurf.fitting._simplify", ("shortcuts", "shortest_cycle")),)
#: the local quadratic fits (CUB gradients; LIN's metric triangles with ``'denoised'``)
_QUADRATIC = (("leafsurf.fitting._ct_kernels", ("lsq_quadratic_fits",)),)
_GREEDY = (("leafsurf.fitting._tin", ("ear_clip", "_update_boundary_tris", "distribute",
                                      "attach_outside", "scan_all", "done", "run")),)
#: the least-squares vertex heights and the shortened fit (``approximate``, ``compact``)
_INSERT = (("leafsurf.fitting._tin", ("_insert",)),)
_LOCATE = (("leafsurf.fitting._locate", ("_bin", "_find")),
           ("leafsurf.fitting.approximate", ("_nearest_boundary",)))
_ROWS = {"lin": (("leafsurf.fitting.approximate", ("_lin_rows",)),),
         "cub": (("leafsurf.fitting.approximate", ("_cub_rows",)),)}
#: the LIN shortened fit's exact minimax (``compact``)
_MINIMAX = {"lin": (("leafsurf.fitting._chebyshev", ("_simplex",)),),
            "cub": (("leafsurf.fitting._ct_kernels",
                     ("ct_control_points_all", "ct_eval_control_many")),)}
_DISTANCES = (("leafsurf.fitting._distance", ("_bin_triangles", "_distances")),)

_lock = threading.Lock()
_thread: threading.Thread | None = None
_stop = threading.Event()


def fit_kernels(method: str = "lin", rule: str = "denoised"
                ) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """The numba kernels a plane-frame fit with these options calls from Python, as
    ``(module, names)`` in the order of their first calls.

    ``method`` 'lin' or 'cub'; ``rule`` as :func:`leafsurf.fitting.fit.fit_leaf` takes it,
    with its default ``approximate`` (on unless ``'max'``) and ``compact`` (with
    ``'denoised'``).
    """
    method = "cub" if method == "cub" else "lin"
    denoised, approximate = rule == "denoised", rule != "max"
    groups = [_COMMON_HEAD]
    if denoised:
        groups.append(_DENOISE)
    groups.append(_OUTLINE)
    if method == "cub" or denoised:
        groups.append(_QUADRATIC)
    groups.append(_GREEDY)
    if approximate:
        groups.append(_INSERT)
    groups.append(_LOCATE)
    groups.append(_ROWS[method])
    if denoised:
        groups.append(_MINIMAX[method])
    groups.append(_DISTANCES)
    return tuple(entry for group in groups for entry in group)


def start(kernels: Sequence[tuple[str, Iterable[str]]] | None = None) -> threading.Thread | None:
    """Start loading ``kernels`` (default :func:`fit_kernels`) from numba's cache in a
    thread, once per process; the thread, or None when one was started before (or
    :data:`ENABLED` is off).

    The thread is not a daemon: the interpreter waits for it at exit (a kernel is never left
    half-mapped while the interpreter shuts down); :func:`stop` ends it early.
    """
    global _thread
    if not ENABLED:
        return None
    with _lock:
        if _thread is not None:
            return None
        todo = tuple((m, tuple(n)) for m, n in (fit_kernels() if kernels is None else kernels))
        _thread = threading.Thread(target=_load_all, args=(todo, _stop),
                                   name="leafsurf-preload")
        _thread.start()
        return _thread


def stop() -> None:
    """Stop the loading thread after the kernel it is loading, and wait for it (also run
    before the process forks: a child must not inherit numba's compiler lock held by a
    thread it does not have)."""
    _stop.set()
    thread = _thread
    if thread is not None and thread is not threading.current_thread():
        thread.join()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(before=stop)


def _module(name: str):
    """The module ``name`` for the loading thread: a kernel module (``_name``: imports only
    numpy, numba and other kernel modules) imported here if need be; any other only once the
    main thread has imported it (None before). Two threads importing modules that import
    each other could deadlock, which Python reports as an error in one of them."""
    if name.rpartition(".")[2].startswith("_"):
        try:
            return importlib.import_module(name)
        except Exception:                  # (the main thread will say what is wrong)
            return None
    return sys.modules.get(name)


def _load_all(kernels: tuple[tuple[str, tuple[str, ...]], ...], stop: threading.Event) -> None:
    for module, names in kernels:
        if stop.is_set():
            return
        mod = _module(module)
        if mod is None:
            continue
        for name in names:
            if stop.is_set():
                return
            _load(getattr(mod, name, None))


def _load(dispatcher) -> None:
    """Load every specialisation of ``dispatcher`` that numba's cache holds for this
    machine and this source, and that is not loaded yet; nothing is compiled."""
    try:
        for sig in cached_signatures(dispatcher):
            dispatcher.compile(sig)
    except Exception:                      # pragma: no cover - numba internals changed
        return


def cached_signatures(dispatcher) -> list:
    """The argument types of the specialisations of a numba ``dispatcher`` that its on-disk
    cache holds for this machine and the dispatcher's current code, not loaded yet (empty
    when it has no cache, or the cache is stale or unreadable).

    Reads numba's cache index (numba's private ``Cache._cache_file._load_index`` and
    ``Cache._index_key``: the keys the dispatcher itself looks up, so a listed signature
    loads and does not compile).
    """
    cache = getattr(dispatcher, "_cache", None)
    try:
        index = cache._cache_file._load_index()
        codegen = dispatcher.targetctx.codegen()
        return [key[0] for key in index
                if key == cache._index_key(key[0], codegen)
                and tuple(key[0]) not in dispatcher.overloads]
    except Exception:
        return []
