"""Test-wide settings: the start-up cache (magdrake.models.cache) lives in a temporary folder per test
session (worker), never in the user's ~/.cache; subprocesses (the CLI tests) inherit it."""
from __future__ import annotations

import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _tmp_magdrake_cache(tmp_path_factory):
    old = os.environ.get("MAGDRAKE_CACHE_DIR")
    os.environ["MAGDRAKE_CACHE_DIR"] = str(tmp_path_factory.mktemp("magdrake_cache"))
    yield
    if old is None:
        os.environ.pop("MAGDRAKE_CACHE_DIR", None)
    else:
        os.environ["MAGDRAKE_CACHE_DIR"] = old
