"""The results folder of a run: its default name, and preparing it safely.

A results folder holds one run's files (``scenario.yaml``, ``timeseries.csv``, ``metrics.json``,
``plots/``, ``report.html``, ``replay.html``, ``export/``).  Two runs never share one: a
non-empty folder is refused unless the caller asks to overwrite it, and then it is emptied
first, so no file of an older run (an old ``report.html`` or ``metrics.json``) is left beside
the new run's time series.
"""
from __future__ import annotations

import os
import re
import shutil
import time
from pathlib import Path

__all__ = ["ResultsFolderError", "default_run_folder", "prepare_results_folder", "safe_folder_name",
           "MAX_NAME_LENGTH", "RESULT_FILES"]

#: Longest folder name made from a scenario name (bytes); most file systems allow 255.
MAX_NAME_LENGTH = 80

#: Files and folders a run writes; a folder holding any of them is a results folder.
RESULT_FILES = ("scenario.yaml", "timeseries.csv", "metrics.json", "report.html", "replay.html",
                "plots", "export")


class ResultsFolderError(ValueError):
    """The results folder cannot be used (exists and is not empty, is a file, is not writable)."""


def safe_folder_name(name: str, max_length: int = MAX_NAME_LENGTH) -> str:
    """``name`` as one folder name: letters, digits, ``. _ -``; no separators, no leading dot
    (so never ``..``), at most ``max_length`` characters; ``"run"`` when nothing is left."""
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).strip("._-")
    s = s[:max_length].rstrip("._-")
    return s or "run"


def default_run_folder(scenario_name: str, root: Path | str = "runs") -> Path:
    """``runs/<name>-<YYYYmmdd-HHMMSS>`` with the name made safe (see :func:`safe_folder_name`)."""
    return Path(root) / f"{safe_folder_name(scenario_name)}-{time.strftime('%Y%m%d-%H%M%S')}"


def _describe_os_error(path: Path, exc: OSError) -> str:
    reason = exc.strerror or str(exc)
    return f"results folder '{_short(path)}': {reason}"


def _short(path) -> str:
    s = str(path)
    return s if len(s) <= 200 else s[:120] + f"...({len(s)} characters)"


def prepare_results_folder(path: Path | str, *, overwrite: bool = False) -> Path:
    """Create ``path`` for a new run, or refuse with :class:`ResultsFolderError`.

    - A missing folder is created (with its parents).
    - An existing empty folder is used.
    - An existing non-empty folder is refused unless ``overwrite``; with ``overwrite`` it is
      emptied first, but only when it looks like a results folder (it holds one of
      :data:`RESULT_FILES`), so a mistyped ``--out .`` cannot empty a source tree.
    - A path that is a file, lies inside a file, is too long or is not writable is refused,
      naming the path and the reason.
    """
    path = Path(path)
    try:
        if path.exists() and not path.is_dir():
            raise ResultsFolderError(f"results folder '{_short(path)}' is a file, expected a folder "
                                     "(choose another --out)")
        if path.is_dir():
            entries = list(path.iterdir())
            if entries and not overwrite:
                raise ResultsFolderError(
                    f"results folder '{_short(path)}' exists and is not empty ({len(entries)} entries): "
                    "pass --overwrite to empty it first, or choose another --out")
            if entries:
                if not any((path / f).exists() for f in RESULT_FILES):
                    raise ResultsFolderError(
                        f"results folder '{_short(path)}' is not empty and holds no magdrake results "
                        f"(none of {', '.join(RESULT_FILES)}): refusing to empty it; choose another --out")
                for e in entries:
                    if e.is_dir() and not e.is_symlink():
                        shutil.rmtree(e)
                    else:
                        e.unlink()
        else:
            path.mkdir(parents=True)
        if not os.access(path, os.W_OK | os.X_OK):
            raise ResultsFolderError(f"results folder '{_short(path)}' is not writable")
        probe = path / ".magdrake-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except ResultsFolderError:
        raise
    except OSError as exc:
        raise ResultsFolderError(_describe_os_error(path, exc)) from None
    return path
