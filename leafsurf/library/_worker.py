"""What each worker of the ``LocalCluster`` that :func:`leafsurf.library.build.dask_client`
starts imports as it starts (Dask's ``preload``): the fitting code, once per worker process and
in parallel with the other workers, while the cluster comes up, instead of inside the first leaf
each worker is given (where it cost every worker 1-2 s of a fit's time on an idle machine).

A worker of a cluster that leafsurf did not start (``--scheduler``) imports the same code on its
first leaf.

It also makes the worker process ignore SIGINT. Ctrl-C in a terminal reaches every process of
the foreground group, the workers too: each printed its own tracebacks of the interrupted event
loop (67-101 lines measured on an interrupted ``library build --workers 2``), where the command
itself says in one line what it keeps. The command closes the cluster, which ends the workers.
"""

from __future__ import annotations

import signal
import threading

from ..fitting.fit import fit_leaf  # noqa: F401
from .template import template_from_fit  # noqa: F401

if threading.current_thread() is threading.main_thread():     # (signal handlers: main only)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
