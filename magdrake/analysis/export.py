"""Export a run for other tools (``magdrake export``): time series, error table and events.

Parquet files carry metrics.json and scenario.yaml in their schema metadata, so
:func:`magdrake.analysis.run_data.load_run` restores the whole run from ``timeseries.parquet``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

import pandas as pd

from .run_data import PARQUET_META_METRICS, PARQUET_META_SCENARIO, RunData, load_run
from .statistics import error_summary

__all__ = ["export_run", "export_main", "add_export_arguments", "run_export", "EXPORT_FORMATS"]

EXPORT_FORMATS = ("parquet", "csv")


def _write_table(df: pd.DataFrame, path: Path, fmt: str, run: RunData | None = None) -> None:
    if fmt == "csv":
        df.to_csv(path, index=False)  # shortest round-trip float repr: exact on reading back
        return
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:  # pragma: no cover - pyarrow is a dependency
        raise ValueError("format 'parquet' needs the pyarrow package (pip install pyarrow); "
                         "use --format csv otherwise") from None
    table = pa.Table.from_pandas(df, preserve_index=False)
    if run is not None:
        meta = dict(table.schema.metadata or {})
        meta[PARQUET_META_METRICS] = json.dumps(run.metrics).encode()
        meta[PARQUET_META_SCENARIO] = run.scenario_text.encode()
        table = table.replace_schema_metadata(meta)
    pq.write_table(table, path)


def export_run(path, format: str = "parquet", out=None) -> dict[str, Path]:
    """Export a run for other tools; returns ``{"timeseries": p, "errors": p, "events": p}``.

    ``out`` None: the folder ``<run>/export/``; a path ending in ``.parquet``/``.csv``: only the
    time series, to that file; any other path: a folder.  In a folder it writes
    ``timeseries.<ext>`` (every logged column, unchanged), ``errors.<ext>`` (the eqs. 1-3
    summary of :func:`magdrake.analysis.statistics.error_summary`, one row per robot and error
    kind) and ``events.<ext>``.  Parquet files carry metrics.json and scenario.yaml in their
    schema metadata (``magdrake.metrics``, ``magdrake.scenario``), so
    ``load_run("timeseries.parquet")`` restores the whole run.
    """
    if format not in EXPORT_FORMATS:
        raise ValueError(f"format: expected one of {', '.join(EXPORT_FORMATS)}, got '{format}'")
    run = path if isinstance(path, RunData) else load_run(path)
    ext = "." + format
    if out is not None and Path(out).suffix in (".parquet", ".csv"):
        target = Path(out)
        if target.suffix != ext:
            raise ValueError(f"out: '{target}' ends in {target.suffix} but format is '{format}'")
        target.parent.mkdir(parents=True, exist_ok=True)
        _write_table(run.timeseries, target, format, run)
        return {"timeseries": target}
    if out is None:
        if run.path is None:
            raise ValueError("out: required for a run that has no folder")
        folder = run.path / "export"
    else:
        folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    written = {"timeseries": folder / f"timeseries{ext}", "errors": folder / f"errors{ext}",
               "events": folder / f"events{ext}"}
    _write_table(run.timeseries, written["timeseries"], format, run)
    _write_table(error_summary(run).reset_index(), written["errors"], format)
    ev = run.events()
    ev = ev.astype({"time": float, "kind": str, "detail": str})
    _write_table(ev, written["events"], format)
    return written


def add_export_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("run_dir", metavar="RUN_DIR", help="results folder of a run")
    p.add_argument("--format", choices=EXPORT_FORMATS, default="parquet", help="file format (default parquet)")
    p.add_argument("--out", help="output folder (default RUN_DIR/export) or a .parquet/.csv file for the "
                                 "time series only")
    return p


def run_export(args) -> int:
    """Body of ``magdrake export`` for parsed ``args`` (see :func:`add_export_arguments`)."""
    written = export_run(args.run_dir, args.format, args.out)
    for kind, p in written.items():
        print(f"{kind}: {p}")
    return 0


def export_main(argv: Sequence[str] | None = None) -> int:
    """``magdrake export RUN_DIR [--format parquet|csv] [--out PATH]``; 0 on success, 2 on a user error."""
    p = add_export_arguments(argparse.ArgumentParser(prog="magdrake export",
                                                     description="Export a run for other tools."))
    args = p.parse_args(list(argv) if argv is not None else None)
    try:
        return run_export(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"magdrake export: error: {exc}", file=sys.stderr)
        return 2
