"""The results store: ``results.csv`` (appended and fsync'ed, the journal a resumed sweep reads) and
``results.parquet`` (rewritten at most every PARQUET_INTERVAL_S and at the end), one row per variant."""
from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from pathlib import Path
from typing import Optional

import numpy as np

from ..study import Study
from .errors import SweepError


DONE_STATUSES = ("ok", "diverged", "failed", "invalid")
STATUSES = DONE_STATUSES + ("crashed",)
PARQUET_INTERVAL_S = 1.0


def _param_numeric(spec) -> bool:
    if spec.values:
        return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in spec.values)
    return True


def result_columns(study: Study) -> tuple[list, dict]:
    """Column names and kinds of a study's results table."""
    cols = {"variant_id": "str", "status": "str", "message": "str", "source": "str", "batch": "int",
            "wall_time_s": "float", "run_dir": "str", "worker": "str", "finished_at": "str"}
    for p in study.parameters:
        cols[f"param:{p.path}"] = "float" if _param_numeric(p) else "json"
    for m in study.metrics:
        cols[f"metric:{m}"] = "auto"
    if study.objective is not None:
        cols["energy"] = "float"
        cols["feasible"] = "bool"
    return list(cols), cols


def encode_value(value, kind: str):
    """A row value -> its stored form (floats, JSON text for structures, None for missing)."""
    if value is None:
        return None
    if kind == "json":
        return json.dumps(value)
    if kind in ("float", "auto") and isinstance(value, (bool, int, float, np.number)):
        v = float(value)
        return v if math.isfinite(v) or kind == "float" else None
    if kind == "auto":
        return value if isinstance(value, str) else json.dumps(value)
    if kind == "int":
        return int(value)
    if kind == "bool":
        return bool(value)
    return str(value)


def _csv_text(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return repr(value) if isinstance(value, float) else str(value)


def _decode(text: str, kind: str):
    if text == "":
        return {"float": float("nan"), "str": ""}.get(kind)
    if kind == "float":
        return float(text)
    if kind == "int":
        return int(text)
    if kind == "bool":
        return text == "True"
    if kind == "auto":
        try:
            return float(text)
        except ValueError:
            return text
    return text


class ResultsStore:
    """``results.csv`` (append-only journal, fsync per row) and ``results.parquet`` (snapshot)."""

    def __init__(self, out_dir: Path, columns: list, kinds: dict):
        self.out_dir = Path(out_dir)
        self.csv_path = self.out_dir / "results.csv"
        self.parquet_path = self.out_dir / "results.parquet"
        self.columns, self.kinds = list(columns), dict(kinds)
        self.rows: dict = {}
        self.header: list = []
        self.cut_line: Optional[tuple] = None  # (line number, variant id) of a dropped cut last line
        self._fh = None
        self._last_parquet = 0.0

    def exists(self) -> bool:
        return self.csv_path.is_file() and self.csv_path.stat().st_size > 0

    def _damaged(self, what: str) -> SweepError:
        return SweepError(f"{self.csv_path}: {what}; expected the results journal that magdrake sweep writes "
                          f"(a CSV table with a header line). Delete it to run every variant again, or run "
                          f"without --resume into a new --out")

    def load(self) -> dict:
        """Rows of an existing journal by variant id (the last row of an id wins).  Columns the
        study no longer has are kept.  The last line, when an interruption cut it (no line end,
        an open quote or a short row), is dropped and reported in ``cut_line``; any other damage
        (not UTF-8, no results header, a mid-file row of the wrong length, a value that does not
        decode) raises :class:`SweepError` naming the file and line."""
        data = self.csv_path.read_bytes()
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            if exc.end != len(data) or exc.reason != "unexpected end of data":
                raise self._damaged(f"not UTF-8 text (byte {exc.start}: {exc.reason})") from None
            text = data[:exc.start].decode("utf-8")  # a character cut at the very end: a cut line
        reader = csv.reader(io.StringIO(text, newline=""), strict=True)
        records = []  # (first line, last line, fields)
        start = 1
        try:
            for fields in reader:
                records.append((start, reader.line_num, fields))
                start = reader.line_num + 1
        except csv.Error as exc:
            if "unexpected end of data" not in str(exc):  # an open quote at the end: a cut line
                raise self._damaged(f"line {reader.line_num} is not CSV ({exc})") from None
            records.append((start, reader.line_num, None))
        self.cut_line = None
        if records and (records[-1][2] is None or not text.endswith(("\n", "\r"))):
            first, _, fields = records.pop()
            self.cut_line = (first, fields[0] if fields else "")
        if not records:
            raise self._damaged("line 1, the header, is cut off" if self.cut_line else "no header line")
        header = records[0][2]
        missing = [c for c in ("variant_id", "status") if c not in header]
        if missing:
            raise self._damaged(f"line 1 is not a results header (no {' or '.join(missing)} column in "
                                f"{short_value(','.join(header))!r})")
        if len(set(header)) != len(header):
            raise self._damaged("line 1, the header, names a column twice")
        self.header = list(header)
        for extra in header:
            if extra not in self.kinds:
                self.columns.append(extra)
                self.kinds[extra] = "auto"
        for k, (first, _, line) in enumerate(records[1:], 2):
            if len(line) != len(header):
                if k == len(records) and self.cut_line is None:  # the last row, cut short
                    self.cut_line = (first, line[0] if line else "")
                    continue
                raise self._damaged(f"line {first} has {len(line)} fields, the header {len(header)}")
            row = {}
            for c, t in zip(header, line):
                kind = self.kinds.get(c, "auto")
                try:
                    row[c] = _decode(t, kind)
                except ValueError:
                    raise self._damaged(f"line {first}, column {c}: {short_value(t)!r} is not "
                                        f"{'a number' if kind == 'float' else 'an integer'}") from None
            if row.get("status") not in STATUSES:
                raise self._damaged(f"line {first}: status {short_value(row.get('status'))!r} is not one of "
                                    f"{', '.join(STATUSES)}")
            if not row.get("variant_id"):
                raise self._damaged(f"line {first}: no variant_id")
            self.rows[row["variant_id"]] = row
        return self.rows

    def _write_csv(self) -> None:
        """The journal rewritten compactly (one row per variant), replaced atomically."""
        tmp = self.csv_path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns)
            for row in self.rows.values():
                w.writerow([_csv_text(row.get(c)) for c in self.columns])
        tmp.replace(self.csv_path)

    def open(self) -> None:
        """Start the journal (compacted from the loaded rows) for appending."""
        self._write_csv()
        self._fh = open(self.csv_path, "a", newline="")
        self._writer = csv.writer(self._fh)
        self.write_parquet()

    def add(self, row: dict) -> dict:
        """Append one flat row (already encoded) and refresh the parquet snapshot if due."""
        self.rows[row["variant_id"]] = row
        self._writer.writerow([_csv_text(row.get(c)) for c in self.columns])
        self._fh.flush()
        os.fsync(self._fh.fileno())
        if time.monotonic() - self._last_parquet >= PARQUET_INTERVAL_S:
            self.write_parquet()
        return row

    def frame(self):
        import pandas as pd

        data = {c: [r.get(c) for r in self.rows.values()] for c in self.columns}
        for c, kind in self.kinds.items():
            vals = data.get(c, [])
            if kind == "auto" and any(isinstance(v, str) for v in vals):
                data[c] = [None if v is None or (isinstance(v, float) and math.isnan(v)) else
                           (v if isinstance(v, str) else json.dumps(v)) for v in vals]
            elif kind in ("auto", "float"):
                data[c] = [float("nan") if v is None else float(v) for v in vals]
        df = pd.DataFrame(data, columns=self.columns)
        if "batch" in df:
            df["batch"] = df["batch"].astype("Int64")
        if "feasible" in df:
            df["feasible"] = df["feasible"].astype("boolean")
        return df

    def write_parquet(self) -> None:
        tmp = self.parquet_path.with_suffix(".parquet.tmp")
        self.frame().to_parquet(tmp, index=False)
        tmp.replace(self.parquet_path)
        self._last_parquet = time.monotonic()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
            self._write_csv()  # re-run variants (crashed before) leave one row each
            self.write_parquet()


def flatten_row(raw: dict, study: Study, kinds: dict, source: str = "sweep", batch: int = 0) -> dict:
    """A worker row (nested params/metrics) -> the stored flat row."""
    row = {"variant_id": raw["variant_id"], "status": raw["status"], "message": raw.get("message", ""),
           "source": source, "batch": batch, "wall_time_s": float(raw.get("wall_time_s", float("nan"))),
           "run_dir": raw.get("run_dir", ""), "worker": raw.get("worker", ""),
           "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    for p in study.parameters:
        c = f"param:{p.path}"
        row[c] = encode_value(raw["params"].get(p.path), kinds[c])
    for m in study.metrics:
        row[f"metric:{m}"] = encode_value(raw["metrics"].get(m), "auto")
    return row


def load_results(out_dir):
    """The results table of a sweep folder as a DataFrame (parquet, else the CSV journal)."""
    import pandas as pd

    out_dir = Path(out_dir)
    if (out_dir / "results.parquet").is_file():
        return pd.read_parquet(out_dir / "results.parquet")
    if (out_dir / "results.csv").is_file():
        return pd.read_csv(out_dir / "results.csv")
    raise FileNotFoundError(f"{out_dir}: no results.parquet or results.csv (not a sweep folder?)")


def describe_row(row: dict, study: Study) -> str:
    ps = " ".join(f"{p.path}={short_value(row.get('param:' + p.path))}" for p in study.parameters)
    ms = " ".join(f"{m}={short_value(row.get('metric:' + m))}" for m in study.metrics[:3])
    return f"{ps}  {ms}".rstrip()


def short_value(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    s = str(v)
    return s if len(s) <= 40 else s[:37] + "..."
