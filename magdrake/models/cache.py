"""A per-user on-disk cache of start-up tables: parsed anatomy meshes, rod statics tables.

No physics; it sits in models/ (stdlib and numpy only) so that every layer may use it.

Entries are numpy arrays (``.npz``, no pickles) keyed on a SHA-256 of everything they are
computed from (the caller's ``key`` parts: file names with their size and modification time,
parameters, a version tag) and of this cache's format version.  A changed input is a new key;
an old entry is never used for new inputs.  Values read back are bit-identical to the stored
arrays, so a warm start gives the same numbers as a cold one.

Where: ``$MAGDRAKE_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/magdrake``, else
``~/.cache/magdrake``.  ``MAGDRAKE_CACHE=0`` (or ``off``/``no``/``false``) disables it: every
lookup computes.  Size bound: ``MAGDRAKE_CACHE_MAX_MB`` (default 512 MB); after each store the
least recently used entries are deleted until the cache fits.  Writes are atomic (a temporary
file renamed into place), so concurrent runs at worst compute the same entry twice; an
unreadable entry is deleted and recomputed.  A cache that cannot be written (read-only home) is
skipped silently: the value is computed and returned.
"""
from __future__ import annotations

import contextvars
import hashlib
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["cache_dir", "cache_enabled", "max_bytes", "entry_key", "cached_arrays", "file_stamp", "source_stamp", "clear",
           "MISS_REPORTER"]

FORMAT = 1
DEFAULT_MAX_MB = 512.0
_OFF = {"0", "off", "no", "false"}
_STALE_TMP_S = 3600.0  # a temporary file this old is a write that died: removed by prune()
#: ``callable(kind)`` told before an entry is computed (a cache miss: the slow path of a cold
#: start); set by :func:`magdrake.builders.stages.reporting_build_stages` for its progress lines.
MISS_REPORTER: contextvars.ContextVar = contextvars.ContextVar("magdrake_cache_miss", default=None)


def cache_enabled() -> bool:
    """False when ``MAGDRAKE_CACHE`` is 0/off/no/false."""
    return os.environ.get("MAGDRAKE_CACHE", "1").strip().lower() not in _OFF


def cache_dir() -> Path:
    """The cache folder (see the module docstring); not created here."""
    d = os.environ.get("MAGDRAKE_CACHE_DIR")
    if d:
        return Path(d)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "magdrake"


def max_bytes() -> int:
    """The size bound in bytes (``MAGDRAKE_CACHE_MAX_MB``, default 512 MB)."""
    raw = os.environ.get("MAGDRAKE_CACHE_MAX_MB", "")
    try:
        mb = float(raw) if raw else DEFAULT_MAX_MB
    except ValueError:
        raise ValueError(f"MAGDRAKE_CACHE_MAX_MB must be a number of megabytes, got {raw!r}") from None
    if not mb >= 0:
        raise ValueError(f"MAGDRAKE_CACHE_MAX_MB must be >= 0, got {raw!r}")
    return int(mb * 1e6)


def file_stamp(path) -> list:
    """[resolved path, size, mtime in ns] of a file: the key part that changes when it does."""
    p = Path(path).resolve()
    st = p.stat()
    return [str(p), int(st.st_size), int(st.st_mtime_ns)]


def source_stamp(*modules) -> list:
    """SHA-256 of the source files of ``modules`` (module objects): a key part that changes when
    the code computing an entry does."""
    out = []
    for m in modules:
        f = getattr(m, "__file__", None)
        out.append(hashlib.sha256(Path(f).read_bytes()).hexdigest() if f else getattr(m, "__name__", str(m)))
    return out


def entry_key(kind: str, parts) -> str:
    """Hex SHA-256 of ``kind``, the format version and ``parts`` (JSON-serialisable; numpy arrays
    are hashed by dtype, shape and bytes)."""
    h = hashlib.sha256(f"{kind}\0{FORMAT}\0".encode())

    def default(o):
        if isinstance(o, np.ndarray):
            a = np.ascontiguousarray(o)
            return {"dtype": str(a.dtype), "shape": list(a.shape), "sha": hashlib.sha256(a.tobytes()).hexdigest()}
        if isinstance(o, (np.floating, np.integer, np.bool_)):
            return o.item()
        if isinstance(o, Path):
            return str(o)
        raise TypeError(f"cache key part of type {type(o).__name__} is not supported")

    h.update(json.dumps(parts, default=default, sort_keys=True).encode())
    return h.hexdigest()


def _path(kind: str, key: str) -> Path:
    return cache_dir() / kind / f"{key}.npz"


def _load(path: Path) -> dict | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files}
    except FileNotFoundError:
        return None
    except Exception:  # a truncated or foreign file: drop it, compute again
        try:
            path.unlink()
        except OSError:
            pass
        return None
    try:
        os.utime(path)  # most recently used
    except OSError:
        pass
    return out


def _store(path: Path, arrays: dict) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except OSError:
        return
    prune()


def prune(limit: int | None = None) -> int:
    """Delete least recently used entries until the cache is within ``limit`` bytes (default:
    :func:`max_bytes`); returns the bytes left."""
    limit = max_bytes() if limit is None else int(limit)
    root = cache_dir()
    now = time.time()
    for p in root.glob("*/*.tmp"):  # left by a process killed while writing
        try:
            if now - p.stat().st_mtime > _STALE_TMP_S:
                p.unlink()
        except OSError:
            pass
    files = []
    for p in root.glob("*/*.npz"):
        try:
            st = p.stat()
        except OSError:
            continue
        files.append((st.st_mtime, st.st_size, p))
    total = sum(f[1] for f in files)
    for _, size, p in sorted(files, key=lambda f: f[0]):
        if total <= limit:
            break
        try:
            p.unlink()
            total -= size
        except OSError:
            pass
    return total


def cached_arrays(kind: str, parts, compute: Callable[[], dict], *, stats: dict | None = None) -> dict:
    """``compute()`` (a dict of numpy arrays), or its stored copy for the same ``kind`` and key
    ``parts``.  ``stats``, if given, gets ``hit`` (bool) and ``path``."""
    if not cache_enabled():
        if stats is not None:
            stats.update(hit=False, path=None)
        return compute()
    path = _path(kind, entry_key(kind, parts))
    got = _load(path)
    if stats is not None:
        stats.update(hit=got is not None, path=path)
    if got is not None:
        return got
    report = MISS_REPORTER.get()
    if report is not None:
        report(kind)
    arrays = {k: np.asarray(v) for k, v in compute().items()}
    _store(path, arrays)
    return arrays


def clear() -> None:
    """Delete every entry of the cache."""
    for p in cache_dir().glob("*/*.npz"):
        try:
            p.unlink()
        except OSError:
            pass
