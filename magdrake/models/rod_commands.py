"""The rod command file (CSV): read, validate, write.

Header ``time_s,insertion_m_per_s|insertion_m,field_x,field_y,field_z`` (or ``heading_x,...``),
one row per change, first row at t = 0, times strictly increasing; the command is held
(zero-order hold) from a row's time to the next row.  Rows are written with ``repr`` floats (the
shortest exact round trip), so replaying a recorded file reproduces the run exactly.  Used by the
scenario checks (:mod:`magdrake.rod_config`) and the input devices
(:mod:`magdrake.systems.rod`).
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

__all__ = ["INSERTION_COLUMNS", "DIRECTION_COLUMNS", "CommandFileError", "CommandTable", "resolve_command_file",
           "read_command_file", "write_command_file", "command_file_header", "command_file_row"]

INSERTION_COLUMNS = {"insertion_m_per_s": "velocity", "insertion_m": "position"}
DIRECTION_COLUMNS = {"field": ("field_x", "field_y", "field_z"),
                     "heading": ("heading_x", "heading_y", "heading_z")}


class CommandFileError(ValueError):
    """A command CSV is malformed (names the file, the row and what was expected)."""


@dataclass(frozen=True)
class CommandTable:
    """A parsed command file: row times (s), insertion commands, directions (N, 3)."""

    times: np.ndarray
    insertion: np.ndarray
    directions: np.ndarray
    insertion_mode: str   # "velocity" (m/s) or "position" (m)
    direction_kind: str   # "field" or "heading"
    source: str = ""

    def at(self, t: float) -> np.ndarray:
        """Zero-order hold: the row with the largest time <= t (the first row before it)."""
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        k = min(max(k, 0), len(self.times) - 1)
        return np.concatenate([[self.insertion[k]], self.directions[k]])

    @property
    def end_time(self) -> float:
        return float(self.times[-1])


def resolve_command_file(name: str | Path) -> Path:
    """A command file path: absolute, relative to the working directory, or bundled."""
    p = Path(name)
    if p.is_file():
        return p
    if not p.is_absolute():
        bundled = resources.files("magdrake.scenarios") / str(name)
        if bundled.is_file():
            return Path(str(bundled))
    raise FileNotFoundError(f"command file not found: '{name}' (not a file, and not in magdrake/scenarios/)")


def read_command_file(path: str | Path) -> CommandTable:
    """Parse and validate a command CSV (see module docstring); raises :class:`CommandFileError`."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise CommandFileError(f"{path}: cannot read: {exc}") from None
    rows = [r for r in csv.reader(line for line in text.splitlines() if line.strip() and not line.startswith("#"))]
    if not rows:
        raise CommandFileError(f"{path}: empty command file (expected a header row)")
    header = [h.strip() for h in rows[0]]
    ins = [h for h in header if h in INSERTION_COLUMNS]
    kinds = [k for k, cols in DIRECTION_COLUMNS.items() if all(c in header for c in cols)]
    if header[:1] != ["time_s"] or len(ins) != 1 or len(kinds) != 1 or len(header) != 5:
        raise CommandFileError(
            f"{path}: header must be time_s, insertion_m_per_s (or insertion_m), field_x, field_y, field_z "
            f"(or heading_x, heading_y, heading_z); got {header}")
    cols = [header.index(c) for c in ("time_s", ins[0], *DIRECTION_COLUMNS[kinds[0]])]
    data = []
    for i, r in enumerate(rows[1:], start=2):
        if len(r) != 5:
            raise CommandFileError(f"{path}: line {i}: expected 5 values, got {len(r)}")
        try:
            vals = [float(r[c]) for c in cols]
        except ValueError:
            raise CommandFileError(f"{path}: line {i}: values must be numbers, got {r}") from None
        if not all(math.isfinite(v) for v in vals):
            raise CommandFileError(f"{path}: line {i}: values must be finite, got {r}")
        if math.sqrt(sum(v * v for v in vals[2:])) <= 1e-12:
            raise CommandFileError(f"{path}: line {i}: the direction must be non-zero, got {vals[2:]}")
        data.append(vals)
    if not data:
        raise CommandFileError(f"{path}: no command rows after the header")
    a = np.array(data)
    if a[0, 0] != 0.0:
        raise CommandFileError(f"{path}: the first command must be at time_s = 0, got {a[0, 0]}")
    bad = np.flatnonzero(np.diff(a[:, 0]) <= 0)
    if bad.size:
        raise CommandFileError(f"{path}: time_s must increase strictly; line {bad[0] + 3} has "
                               f"{a[bad[0] + 1, 0]} after {a[bad[0], 0]}")
    return CommandTable(a[:, 0].copy(), a[:, 1].copy(), a[:, 2:5].copy(), INSERTION_COLUMNS[ins[0]], kinds[0],
                        str(path))


def command_file_header(insertion_mode: str, direction_kind: str) -> str:
    """The header row for an insertion mode ("velocity", "position") and a direction kind ("field", "heading")."""
    ins = {v: k for k, v in INSERTION_COLUMNS.items()}[insertion_mode]
    return ",".join(["time_s", ins, *DIRECTION_COLUMNS[direction_kind]])


def command_file_row(t: float, u) -> str:
    """One row: time and the 4 command values, as exact floats."""
    return ",".join(repr(float(v)) for v in (t, *u))  # repr: the shortest exact round trip


def write_command_file(path: str | Path, times, commands, insertion_mode="velocity", direction_kind="field"):
    """Write rows (times (N,), commands (N, 4)) in the command-file format (exact floats)."""
    lines = [command_file_header(insertion_mode, direction_kind)]
    lines += [command_file_row(t, u) for t, u in zip(np.asarray(times, float), np.asarray(commands, float))]
    Path(path).write_text("\n".join(lines) + "\n")
