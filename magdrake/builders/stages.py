"""Build stages with their times, for the progress lines of ``magdrake run``.

The builders mark the end of each stage (``mark_stage("anatomy")``); a caller that wants the
lines wraps the build in ``with reporting_build_stages(callback):`` and gets
``callback(name, seconds)`` per stage, ``seconds`` being the wall-clock time since the previous
mark (or since the ``with``).  Without a reporter a mark does nothing.  The reporter is a
``contextvars.ContextVar``, so concurrent builds in threads (a Dask worker) do not mix.

Inside the ``with``, a start-up cache miss (:mod:`magdrake.models.cache`: a table or mesh computed
because no stored copy matches its inputs, the slow part of a cold start) is reported at once as
``callback("<stage so far>: computing <kind> (not in the start-up cache; stored for the next
start)", seconds so far)`` without ending the stage, so a long cold build shows what it is doing.
"""
from __future__ import annotations

import contextlib
import contextvars
import time
from typing import Callable

from ..models.cache import MISS_REPORTER

__all__ = ["mark_stage", "reporting_build_stages"]

_REPORTER: contextvars.ContextVar = contextvars.ContextVar("magdrake_build_stages", default=None)


@contextlib.contextmanager
def reporting_build_stages(callback: Callable[[str, float], None]):
    """Report every :func:`mark_stage` inside the ``with`` as ``callback(name, seconds)``."""
    r = {"callback": callback, "last": time.perf_counter()}
    token = _REPORTER.set(r)

    def miss(kind: str) -> None:
        callback(f"  computing {kind}: not in the start-up cache (stored for the next start); time into the stage",
                 time.perf_counter() - r["last"])

    miss_token = MISS_REPORTER.set(miss)
    try:
        yield
    finally:
        MISS_REPORTER.reset(miss_token)
        _REPORTER.reset(token)


def mark_stage(name: str) -> None:
    """The stage ``name`` ends now (wall-clock seconds since the previous mark are reported)."""
    r = _REPORTER.get()
    if r is None:
        return
    now = time.perf_counter()
    seconds, r["last"] = now - r["last"], now
    r["callback"](name, seconds)
