"""Test-wide settings: the start-up cache (magdrake.models.cache) lives in a temporary folder of the
test run, never in the user's ~/.cache; subprocesses (the CLI tests) inherit it.  The pytest-xdist
workers of one run share it (entries are written to a temporary file and renamed into place), so a
statics table or wall-piece set one worker computed is read by the other.  Tests of the cache itself
use their own folders."""
from __future__ import annotations

import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _tmp_magdrake_cache(tmp_path_factory):
    old = os.environ.get("MAGDRAKE_CACHE_DIR")
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):  # popen-gwN: the run's folder is the parent
        base = base.parent
    cache = base / "magdrake_cache"
    cache.mkdir(exist_ok=True)
    os.environ["MAGDRAKE_CACHE_DIR"] = str(cache)
    yield
    if old is None:
        os.environ.pop("MAGDRAKE_CACHE_DIR", None)
    else:
        os.environ["MAGDRAKE_CACHE_DIR"] = old
