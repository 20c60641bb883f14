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
