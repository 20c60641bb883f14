"""What each worker of the ``LocalCluster`` that :func:`leafsurf.library.build.dask_client`
starts imports as it starts (Dask's ``preload``): the fitting code, once per worker process and
in parallel with the other workers, while the cluster comes up, instead of inside the first leaf
each worker is given (where it cost every worker 1-2 s of a fit's time on an idle machine).

A worker of a cluster that leafsurf did not start (``--scheduler``) imports the same code on its
first leaf.
"""

from __future__ import annotations

from ..fitting.fit import fit_leaf  # noqa: F401
from .template import template_from_fit  # noqa: F401
