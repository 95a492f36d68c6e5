"""Load a run folder into pandas, find signals by name pattern, export for other tools.

A run folder (written by :func:`magdrake.runner.run_scenario`) holds ``scenario.yaml``,
``timeseries.csv`` (``time_s`` then one column per signal, the SI unit in the name) and
``metrics.json``.  Column names follow ``<owner>.<signal>[_<unit>]``; the patterns used here:

==========================================  ====================================================
``<r>.x_m, .y_m, .z_m``                       true robot position (m); a robot is any owner with
                                              these (or ``<r>.tip_x_m..``: rods, the tip)
``<r>.desired_x_m..`` / ``.estimated_x_m..``  planned / tracked position (``desired_tip_x_m``
                                              and ``estimated_tip_x_m`` for rods)
``<r>.heading_x..`` (+ ``desired_``,         unit magnet-moment direction (true, planned,
``estimated_`` prefixes; ``tip_heading_x``)   tracked)
``<r>.axis_x..``                              capsule long axis (body x)
``<r>.field_x_T.., .force_x_N.., .torque_x_Nm..``  field, force and torque at the robot magnet
``<r>.contact_force_x_N..``                   contact force on the robot (when logged)
``<a>.<input>_A``                             coil / pair current commands of actuator ``a``
``<a>.q1_rad..q6_rad, <a>.magnet_x_m..``      arm joint angles and actuating-magnet position
==========================================  ====================================================

Absent columns simply mean "not logged in this scenario": every accessor returns ``None``
(or an empty list) then, never raises.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import pandas as pd
import yaml

TIME = "time_s"
AXES = ("x", "y", "z")
#: position stems tried in order for a robot's tracked point: body origin, then a rod's tip
POSITION_STEMS = ("", "tip_")
#: direction stems tried in order: magnet heading, then a rod tip's heading / direction
DIRECTION_STEMS = ("heading_", "tip_heading_", "tip_direction_")
#: which prefix each kind of pose uses
POSE_KINDS = {"true": "", "desired": "desired_", "estimated": "estimated_"}


def _scenario_loader():
    """A YAML loader that keeps ``!Tag`` mappings as data and reads ``1e-3`` as a float.

    The scenario I/O module's loader does both; reused so run folders parse exactly as
    scenario files do.
    """
    from ..scenario_io.yaml_text import ScenarioLoader  # noqa: PLC0415  (package-internal, same parsing rules)

    return ScenarioLoader


@dataclass
class RunData:
    """One run folder in memory.

    Attributes: ``path`` (folder or None for a synthetic run), ``timeseries`` (DataFrame, one row
    per logged time, column ``time_s`` first), ``metrics`` (metrics.json as a dict, ``{}`` when
    absent), ``scenario_text`` (scenario.yaml verbatim, ``""`` when absent) and ``scenario``
    (parsed dict; tagged entries such as ``!CapsuleRobot`` are dicts with a ``.tag``).
    """

    timeseries: pd.DataFrame
    metrics: dict = field(default_factory=dict)
    scenario_text: str = ""
    scenario: dict = field(default_factory=dict)
    path: Path | None = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_frame(cls, frame: pd.DataFrame, metrics: dict | None = None, scenario: dict | str | None = None,
                   path=None) -> "RunData":
        """A run from an in-memory frame (synthetic data, notebooks); needs a ``time_s`` column."""
        if TIME not in frame.columns:
            raise ValueError(f"frame: expected a '{TIME}' column, got columns {list(frame.columns)[:8]}")
        text, parsed = "", {}
        if isinstance(scenario, str):
            text = scenario
            parsed = yaml.load(text, Loader=_scenario_loader()) or {}
        elif scenario is not None:
            parsed = dict(scenario)
        return cls(frame.reset_index(drop=True), dict(metrics or {}), text, parsed,
                   Path(path) if path is not None else None)

    # ------------------------------------------------------------------ identity
    @property
    def name(self) -> str:
        """The scenario name (metrics, then scenario.yaml), else the folder name."""
        return str(self.metrics.get("scenario") or self.scenario.get("name")
                   or (self.path.name if self.path else "run"))

    @property
    def label(self) -> str:
        """A short label for comparisons: the folder name (distinct runs of one scenario differ)."""
        return self.path.name if self.path is not None else self.name

    @property
    def status(self) -> str:
        return str(self.metrics.get("status", "unknown"))

    @property
    def time(self) -> np.ndarray:
        return self.timeseries[TIME].to_numpy(float)

    @property
    def columns(self) -> list[str]:
        return list(self.timeseries.columns)

    # ------------------------------------------------------------------ catalogue
    def owners(self) -> list[str]:
        """Column prefixes (robots and actuators) in order of first appearance."""
        seen: dict[str, None] = {}
        for c in self.columns:
            if "." in c:
                seen.setdefault(c.split(".", 1)[0], None)
        return list(seen)

    def has(self, *cols: str) -> bool:
        return all(c in self.timeseries.columns for c in cols)

    def robots(self) -> list[str]:
        """Owners with a position (``<r>.x_m``.. or ``<r>.tip_x_m``..)."""
        return [o for o in self.owners() if self.position_stem(o) is not None]

    def coil_actuators(self) -> list[str]:
        """Owners with current columns (``<a>.<input>_A``)."""
        return [o for o in self.owners() if self.currents(o) is not None]

    def arms(self) -> list[str]:
        """Owners with joint-angle columns (``<a>.q1_rad``..)."""
        return [o for o in self.owners() if self.joint_angles(o) is not None]

    def actuators(self) -> list[str]:
        """Coil actuators and arms, in column order."""
        found = set(self.coil_actuators()) | set(self.arms())
        return [o for o in self.owners() if o in found]

    def owner_columns(self, owner: str) -> list[str]:
        return [c for c in self.columns if c.startswith(owner + ".")]

    # ------------------------------------------------------------------ vectors by pattern
    def vector_columns(self, owner: str, stem: str, unit: str = "") -> list[str] | None:
        """``[<owner>.<stem>x<unit>, ..y.., ..z..]`` when all three exist, else None."""
        cols = [f"{owner}.{stem}{a}{unit}" for a in AXES]
        return cols if self.has(*cols) else None

    def vector(self, owner: str, stem: str, unit: str = "") -> np.ndarray | None:
        """(K, 3) values of :meth:`vector_columns`, or None."""
        cols = self.vector_columns(owner, stem, unit)
        return None if cols is None else self.timeseries[cols].to_numpy(float)

    def position_stem(self, robot: str) -> str | None:
        """``""`` for ``<r>.x_m``, ``"tip_"`` for a rod's ``<r>.tip_x_m``, None without a position."""
        for s in POSITION_STEMS:
            if self.vector_columns(robot, s, "_m") is not None:
                return s
        return None

    def position_columns(self, robot: str, kind: str = "true") -> list[str] | None:
        """Columns of the ``kind`` ("true", "desired", "estimated") position of ``robot``."""
        if kind not in POSE_KINDS:
            raise ValueError(f"kind: expected one of {list(POSE_KINDS)}, got '{kind}'")
        stem = self.position_stem(robot)
        if stem is None:
            return None
        pre = POSE_KINDS[kind]
        return self.vector_columns(robot, pre + stem, "_m") or (
            self.vector_columns(robot, pre, "_m") if pre else None)

    def position(self, robot: str, kind: str = "true") -> np.ndarray | None:
        """(K, 3) position in m of ``kind`` ("true", "desired", "estimated"), or None."""
        cols = self.position_columns(robot, kind)
        return None if cols is None else self.timeseries[cols].to_numpy(float)

    def direction_columns(self, robot: str, kind: str = "true") -> list[str] | None:
        """Columns of the ``kind`` unit direction (magnet heading, or a rod tip's direction)."""
        if kind not in POSE_KINDS:
            raise ValueError(f"kind: expected one of {list(POSE_KINDS)}, got '{kind}'")
        for s in DIRECTION_STEMS:
            cols = self.vector_columns(robot, POSE_KINDS[kind] + s)
            if cols is not None:
                return cols
        return None

    def direction(self, robot: str, kind: str = "true") -> np.ndarray | None:
        cols = self.direction_columns(robot, kind)
        return None if cols is None else self.timeseries[cols].to_numpy(float)

    def currents(self, actuator: str) -> pd.DataFrame | None:
        """Current columns ``<a>.*_A`` (A), or None."""
        cols = [c for c in self.owner_columns(actuator) if c.endswith("_A")]
        return self.timeseries[cols] if cols else None

    def joint_angles(self, arm: str) -> pd.DataFrame | None:
        """Joint angles ``<a>.q<i>_rad`` (rad), or None."""
        cols = [c for c in self.owner_columns(arm)
                if c.endswith("_rad") and c.split(".", 1)[1][:1] == "q" and c.split(".", 1)[1][1:-4].isdigit()]
        return self.timeseries[cols] if cols else None

    # ------------------------------------------------------------------ scenario helpers
    def scenario_value(self, dotted: str, default=None):
        """A value of the parsed scenario by dotted path (``controller.kind``), else ``default``."""
        node = self.scenario
        for part in dotted.split("."):
            if isinstance(node, dict) and part in node:
                node = node[part]
            else:
                return default
        return node

    def events(self) -> pd.DataFrame:
        """metrics.json events as a frame (time, kind, detail)."""
        ev = self.metrics.get("events") or []
        return pd.DataFrame(ev, columns=["time", "kind", "detail"]) if ev else \
            pd.DataFrame(columns=["time", "kind", "detail"])

    def __repr__(self) -> str:
        return (f"RunData({self.name!r}, status={self.status!r}, rows={len(self.timeseries)}, "
                f"robots={self.robots()}, actuators={self.actuators()}, path={str(self.path)!r})")


def _read_timeseries(path: Path) -> pd.DataFrame:
    if path.suffix == ".parquet":
        return pd.read_parquet(path)
    raw = path.read_bytes()
    text = raw.decode()
    if text and not text.endswith("\n"):
        # A run killed while writing leaves a partial last line: drop it.
        text = text[: text.rfind("\n") + 1]
    if not text.strip():
        raise ValueError(f"{path}: empty file, expected a header line starting with '{TIME}'")
    from io import StringIO

    df = pd.read_csv(StringIO(text))
    if TIME not in df.columns:
        raise ValueError(f"{path}: expected a '{TIME}' column first, got {list(df.columns)[:5]}")
    return df


def load_run(path) -> RunData:
    """Read a run folder (``scenario.yaml``, ``timeseries.csv`` or ``timeseries.parquet``,
    ``metrics.json``) into a :class:`RunData`.  ``path`` may also be an exported
    ``timeseries.parquet`` file (its metadata carries the metrics and the scenario).

    Raises FileNotFoundError naming the missing folder/file; a missing metrics.json or
    scenario.yaml gives ``{}`` / ``""`` (a run interrupted before the end).
    """
    p = Path(path)
    if p.is_file() and p.suffix == ".parquet":
        return _load_parquet_file(p)
    if not p.is_dir():
        raise FileNotFoundError(f"run folder '{p}' does not exist (expected a folder with timeseries.csv)")
    ts = p / "timeseries.csv"
    if not ts.exists() and (p / "timeseries.parquet").exists():
        ts = p / "timeseries.parquet"
    if not ts.exists():
        raise FileNotFoundError(f"run folder '{p}': no timeseries.csv (is this a magdrake results folder?)")
    df = _read_timeseries(ts)
    metrics = json.loads((p / "metrics.json").read_text()) if (p / "metrics.json").exists() else {}
    text = (p / "scenario.yaml").read_text() if (p / "scenario.yaml").exists() else ""
    parsed = (yaml.load(text, Loader=_scenario_loader()) or {}) if text else {}
    return RunData(df, metrics, text, parsed, p)


#: schema-metadata keys of an exported parquet time series (metrics.json, scenario.yaml)
PARQUET_META_METRICS = b"magdrake.metrics"
PARQUET_META_SCENARIO = b"magdrake.scenario"


def _load_parquet_file(p: Path) -> RunData:
    import pyarrow.parquet as pq

    table = pq.read_table(p)
    meta = table.schema.metadata or {}
    metrics = json.loads(meta[PARQUET_META_METRICS]) if PARQUET_META_METRICS in meta else {}
    text = meta[PARQUET_META_SCENARIO].decode() if PARQUET_META_SCENARIO in meta else ""
    parsed = (yaml.load(text, Loader=_scenario_loader()) or {}) if text else {}
    return RunData(table.to_pandas(), metrics, text, parsed, p.parent)


def as_run(obj) -> RunData:
    """A :class:`RunData` from a RunData, a run folder path, or a DataFrame with ``time_s``."""
    if isinstance(obj, RunData):
        return obj
    if isinstance(obj, pd.DataFrame):
        return RunData.from_frame(obj)
    if isinstance(obj, (str, Path)):
        return load_run(obj)
    raise ValueError(f"run: expected a RunData, a run folder path or a DataFrame, got {type(obj).__name__}")


def load_runs(paths: Iterable) -> list[RunData]:
    return [as_run(p) for p in paths]


__all__ = ["RunData", "load_run", "load_runs", "as_run", "TIME", "PARQUET_META_METRICS", "PARQUET_META_SCENARIO"]
