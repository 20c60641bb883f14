"""Test-session settings: the per-user leaf library is a temporary directory (never the real
home's), for this process and the ``leafsurf`` subprocesses the tests start."""

from __future__ import annotations

import os

import pytest


@pytest.fixture(autouse=True, scope="session")
def _user_library(tmp_path_factory):
    old = os.environ.get("LEAFSURF_LIBRARY")
    os.environ["LEAFSURF_LIBRARY"] = str(tmp_path_factory.mktemp("user-library") / "library")
    yield
    if old is None:
        os.environ.pop("LEAFSURF_LIBRARY", None)
    else:
        os.environ["LEAFSURF_LIBRARY"] = old


# ------------------------------------------------------------ the shared data beside the checkout
#: what a test module names when it reads ../shared (the real scans, plants, L-Py runs)
_SHARED_NAMES = ("SHARED_DIR", "SCAN_DIR", "scan_path", "default_fit", "scan_height_field")


def pytest_collection_modifyitems(config, items):
    """Without ``../shared`` beside the checkout, the tests of every module that reads it are
    skipped with that reason (instead of erroring on a missing file); CI has it."""
    from common import SHARED_DIR

    if SHARED_DIR.is_dir():
        return
    reason = (f"the shared data is not at {SHARED_DIR} (clone the repository next to "
              "'shared/', as CI does)")
    reads_shared: dict[str, bool] = {}
    for item in items:
        path = str(item.fspath)
        if path not in reads_shared:
            try:
                text = open(path, encoding="utf-8").read()
            except OSError:
                text = ""
            reads_shared[path] = any(name in text for name in _SHARED_NAMES)
        if reads_shared[path]:
            item.add_marker(pytest.mark.skip(reason=reason))
