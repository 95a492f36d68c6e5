"""Design-study execution: parameter sweeps and optimisation, serial or on Dask.

``magdrake sweep STUDY [--workers N [--host HOST] | --scheduler ADDRESS] [--out DIR] [--resume]``

Every variant is an independent simulation: the worker receives the base scenario as YAML
*text* with ``--set`` overrides (Drake objects do not pickle), applies and validates them
(:func:`magdrake.scenario_io.parse_scenario_text`), runs :func:`magdrake.runner.run_scenario`
into its own run folder ``runs/<variant_id>/`` and returns one row.  Rows go to
``results.csv`` (appended and fsync'ed as each variant finishes: the journal an interrupted sweep
resumes from) and ``results.parquet`` (rewritten at most once a second and at the end).

Statuses: ``ok``, ``diverged``, ``failed`` (from the run), ``invalid`` (the override or the
resulting scenario does not validate, or the scenario cannot be built; the message says why) and
``crashed`` (the worker process died or the task raised outside the run).  None aborts the
sweep; ``--resume`` skips every variant whose id already has a row, except ``crashed`` ones and
those whose run folder does not back up their row (:func:`verify_resumed_rows`; one line each).
A damaged ``results.csv`` or ``sweep.json`` is a :class:`SweepError` naming the file.

Executors: ``--workers 0`` runs serially in this process; ``--workers N`` (default: one per
core) starts a local Dask cluster of N worker processes with one thread each, every listening
socket (scheduler, workers, nannies, dashboard) on 127.0.0.1 unless ``--host`` names another
address (with a warning: the cluster is then reachable from the network); ``--scheduler
ADDRESS`` connects to an existing scheduler.

A study with an ``objective`` runs ``scipy.optimize.differential_evolution`` instead of the
sampling design; its ``workers=`` map function evaluates each generation as one batch through
the same executor (``updating='deferred'``), and every evaluation is recorded as a row
(``source`` = optimizer, ``batch`` = generation).  Constraints are handled by penalties
(Deb's feasibility rule as a scalar, Deb, Comput. Methods Appl. Mech. Eng. 186 (2000)):
feasible rows have energy sign * objective, infeasible ones INFEASIBLE * (1 + relative
violation), rows without a usable objective FAILED_ENERGY.
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import math
import os
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator, Optional

import numpy as np

from .study import (Study, StudyError, Variant, bundled_studies, base_source, extract_metric, load_study,
                    make_variant, study_to_yaml, study_variants)

DONE_STATUSES = ("ok", "diverged", "failed", "invalid")
STATUSES = DONE_STATUSES + ("crashed",)
FAILED_ENERGY = 1e12
INFEASIBLE = 1e9
PARQUET_INTERVAL_S = 1.0


class SweepError(ValueError):
    """A sweep cannot start (e.g. its results folder belongs to another study)."""


# ---------------------------------------------------------------------------------------------
# The worker side
# ---------------------------------------------------------------------------------------------
def evaluate_variant(task: dict) -> dict:
    """Build, validate and run one variant from YAML text; never raises for a bad variant.

    ``task``: ``variant_id``, ``params`` (path -> value), ``base_text``, ``base_label``,
    ``overrides`` (base overrides then the variant's, ``--set`` syntax), ``metrics`` (paths into
    metrics.json), ``run_dir`` (absolute) and ``run_rel`` (as recorded in the row).
    Returns ``variant_id``, ``status``, ``message``, ``wall_time_s``, ``run_dir``, ``worker``,
    ``params`` and ``metrics`` (path -> value or None).
    """
    from .builders import BuildError
    from .runner import run_scenario
    from .scenario_io import ScenarioError, parse_scenario_text

    t0 = time.perf_counter()
    row = {"variant_id": task["variant_id"], "status": "failed", "message": "", "run_dir": "",
           "worker": f"{socket.gethostname()}:{os.getpid()}", "params": dict(task["params"]),
           "metrics": {m: None for m in task["metrics"]}}
    try:
        scenario = parse_scenario_text(task["base_text"], f"{task['base_label']} [variant {task['variant_id']}]",
                                       task["overrides"])
    except ScenarioError as exc:
        row.update(status="invalid", message=str(exc))
    else:
        try:
            metrics = run_scenario(scenario, Path(task["run_dir"]))
            row.update(status=metrics["status"], message=metrics.get("message", ""), run_dir=task["run_rel"],
                       metrics={m: extract_metric(metrics, m) for m in task["metrics"]})
        except BuildError as exc:
            row.update(status="invalid", message=f"cannot build: {exc}", run_dir=task["run_rel"])
        except Exception as exc:  # a failure of this variant only
            row.update(status="failed", message=f"{type(exc).__name__}: {exc}", run_dir=task["run_rel"])
            try:  # what run_scenario wrote before raising, so that the row agrees with its folder
                written = json.loads((Path(task["run_dir"]) / "metrics.json").read_text(encoding="utf-8"))
                row["metrics"] = {m: extract_metric(written, m) for m in task["metrics"]}
            except (OSError, ValueError, TypeError):
                pass
    row["wall_time_s"] = time.perf_counter() - t0
    return row


def _probe_worker(out_dir: str) -> dict:
    """Import the simulation stack once (warm-up) and report whether ``out_dir`` is writable."""
    import magdrake.builders  # noqa: F401
    import magdrake.runner  # noqa: F401

    probe = Path(out_dir) / f".probe-{socket.gethostname()}-{os.getpid()}"
    try:
        probe.write_text("ok")
        probe.unlink()
        writable = True
    except OSError:
        writable = False
    return {"host": socket.gethostname(), "pid": os.getpid(), "writable": writable}


def _crashed_row(task: dict, exc: BaseException) -> dict:
    return {"variant_id": task["variant_id"], "status": "crashed", "message": f"{type(exc).__name__}: {exc}",
            "run_dir": "", "worker": "", "params": dict(task["params"]),
            "metrics": {m: None for m in task["metrics"]}, "wall_time_s": float("nan")}


# ---------------------------------------------------------------------------------------------
# Executors
# ---------------------------------------------------------------------------------------------
class SerialExecutor:
    """Runs variants one after the other in this process (debugging, benchmarks' baseline)."""

    description = "serial (this process)"
    n_workers = 1

    def run(self, tasks: Iterable[dict]) -> Iterator[dict]:
        for task in tasks:
            try:
                yield evaluate_variant(task)
            except Exception as exc:  # defensive: evaluate_variant catches the run's errors
                yield _crashed_row(task, exc)


class DaskExecutor:
    """Submits variants to a ``distributed.Client``; yields rows as they complete."""

    def __init__(self, client, description: str = ""):
        self.client = client
        info = client.scheduler_info()
        self.n_workers = max(1, len(info.get("workers", {})))
        self.description = description or f"Dask scheduler {client.scheduler.address} ({self.n_workers} workers)"

    def run(self, tasks: Iterable[dict]) -> Iterator[dict]:
        from distributed import as_completed

        tasks = list(tasks)
        futures = {}
        for task in tasks:
            fut = self.client.submit(evaluate_variant, task, pure=False,
                                     key=f"magdrake-variant-{task['variant_id']}-{os.urandom(4).hex()}")
            futures[fut] = task
        try:
            for fut in as_completed(futures):
                task = futures[fut]
                try:
                    row = fut.result()
                except Exception as exc:  # worker died (KilledWorker) or the task raised
                    row = _crashed_row(task, exc)
                fut.release()
                yield row
        finally:
            pending = [f for f in futures if not f.done()]
            if pending:
                self.client.cancel(pending)


def default_worker_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


LOOPBACK = "127.0.0.1"


def check_listen_host(host: str) -> bool:
    """Raise :class:`SweepError` unless this machine can listen on ``host``; True when ``host``
    is a loopback address (nothing then reaches the cluster from the network)."""
    import ipaddress

    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as exc:
        raise SweepError(f"--host {host!r}: not an address or host name ({exc}); expected an address of "
                         f"this machine, e.g. 0.0.0.0 (every interface) or a LAN address such as 10.0.0.5")
    family, _, _, _, addr = infos[0]
    try:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.bind(addr[:2] if family == socket.AF_INET else addr)
    except OSError as exc:
        raise SweepError(f"--host {host}: cannot listen on that address ({exc.strerror}); expected an "
                         f"address of this machine, e.g. 0.0.0.0 (every interface) or a LAN address")
    return all(ipaddress.ip_address(i[4][0].split("%")[0]).is_loopback for i in infos)


def _with_port(host: str, port: int = 0) -> str:
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


@contextlib.contextmanager
def open_executor(workers: Optional[int] = None, scheduler: Optional[str] = None, client=None,
                  out_dir: Optional[Path] = None, log: Callable = print, host: Optional[str] = None):
    """An executor as a context manager.

    ``client``: use this ``distributed.Client`` (left open); ``scheduler``: connect to that
    address (the cluster is left running); ``workers == 0``: serial; otherwise a local cluster of
    ``workers`` processes (default one per core), ``threads_per_worker=1``, every listening
    socket (scheduler, workers, nannies, their HTTP/dashboard ports, random ports) on ``host``:
    127.0.0.1 unless given (``magdrake sweep --host``, which warns that the cluster is then
    reachable from the network).
    """
    if host is not None and (client is not None or scheduler or workers == 0):
        raise SweepError("--host applies to the local Dask cluster only (not with --scheduler or --workers 0)")
    if client is not None:
        ex = DaskExecutor(client)
        _check_workers(client, out_dir, log)
        yield ex
        return
    if scheduler:
        from distributed import Client

        c = Client(scheduler, timeout="30s")
        try:
            ex = DaskExecutor(c, f"Dask scheduler {scheduler}")
            if ex.n_workers == 0:
                log("waiting for a worker to join the scheduler ...")
            c.wait_for_workers(1, timeout=120)
            ex.n_workers = max(1, len(c.scheduler_info()["workers"]))
            ex.description = f"Dask scheduler {scheduler} ({ex.n_workers} workers)"
            _check_workers(c, out_dir, log)
            yield ex
        finally:
            c.close()
        return
    if workers == 0:
        yield SerialExecutor()
        return
    import logging

    from distributed import Client, LocalCluster

    n = workers or default_worker_count()
    host = host or LOOPBACK
    # host= binds the scheduler, nannies and workers (and the workers' HTTP ports); the scheduler's
    # dashboard takes its own address, and a bare ":0" there would listen on every interface.
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host=host,
                           dashboard_address=_with_port(host), worker_dashboard_address=None,
                           silence_logs=logging.CRITICAL)
    c = Client(cluster)
    try:
        ex = DaskExecutor(c, f"local Dask cluster, {n} worker process(es) x 1 thread at {cluster.scheduler_address}")
        _check_workers(c, out_dir, log)
        yield ex
    finally:
        c.close()
        cluster.close()


def _check_workers(client, out_dir, log) -> None:
    if out_dir is None:
        return
    probes = client.run(_probe_worker, str(Path(out_dir).resolve()))
    blind = [p["host"] for p in probes.values() if not p["writable"]]
    if blind:
        log(f"warning: workers on {sorted(set(blind))} cannot write to {out_dir}: their run folders "
            f"stay on their own disks (use a shared file system for --out)")


# ---------------------------------------------------------------------------------------------
# Results store
# ---------------------------------------------------------------------------------------------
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


def _encode(value, kind: str):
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
                                f"{_short(','.join(header))!r})")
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
                    raise self._damaged(f"line {first}, column {c}: {_short(t)!r} is not "
                                        f"{'a number' if kind == 'float' else 'an integer'}") from None
            if row.get("status") not in STATUSES:
                raise self._damaged(f"line {first}: status {_short(row.get('status'))!r} is not one of "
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
        row[c] = _encode(raw["params"].get(p.path), kinds[c])
    for m in study.metrics:
        row[f"metric:{m}"] = _encode(raw["metrics"].get(m), "auto")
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


# ---------------------------------------------------------------------------------------------
# Sweep driver
# ---------------------------------------------------------------------------------------------
@dataclass
class SweepSummary:
    out_dir: Path
    executor: str
    total: int = 0
    executed: int = 0
    skipped: int = 0
    statuses: dict = field(default_factory=dict)
    wall_time_s: float = 0.0
    optimum: Optional[dict] = None


class _Context:
    """What every task of one sweep shares."""

    def __init__(self, study: Study, out_dir: Path, extra_overrides=()):
        self.study = study
        self.out_dir = Path(out_dir).resolve()
        self.base_text, self.base_label = base_source(study)
        self.overrides = list(study.overrides) + list(extra_overrides)
        from .scenario_io import parse_scenario_text

        parse_scenario_text(self.base_text, self.base_label, self.overrides)  # bad --set: fail early
        self.fingerprint = {"base_label": self.base_label, "base_text_sha256": _sha(self.base_text),
                            "overrides": self.overrides}

    def task(self, v: Variant) -> dict:
        rel = f"runs/{v.variant_id}"
        return {"variant_id": v.variant_id, "params": v.params, "base_text": self.base_text,
                "base_label": self.base_label, "overrides": self.overrides + v.overrides(),
                "metrics": list(self.study.metrics), "run_dir": str(self.out_dir / rel), "run_rel": rel}


def _sha(text: str) -> str:
    import hashlib

    return hashlib.sha256(text.encode()).hexdigest()


RAN_STATUSES = ("ok", "diverged", "failed")  # rows with a run folder and its metrics.json
VALUE_RTOL = 1e-9  # stored values against their run folder: float text round-off only


def _norm(v):
    if isinstance(v, np.generic):
        v = v.item()
    return None if isinstance(v, float) and math.isnan(v) else v


def _same(a, b, subset: bool = False) -> bool:
    """Two stored values agree: numbers to VALUE_RTOL (booleans as 0/1), strings exactly or as
    the same JSON, lists item by item, mappings key by key (``subset``: only ``b``'s keys, for a
    scenario field against the override that set part of it); None and NaN are both "missing"."""
    a, b = _norm(a), _norm(b)
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, str) or isinstance(b, str):
        if a == b:
            return True
        try:
            a2 = json.loads(a) if isinstance(a, str) else a
            b2 = json.loads(b) if isinstance(b, str) else b
        except ValueError:
            return False
        return not (isinstance(a2, str) and isinstance(b2, str)) and _same(a2, b2, subset)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(float(a), float(b), rel_tol=VALUE_RTOL, abs_tol=0.0)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y, subset) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        if not subset and set(a) != set(b):
            return False
        return all(k in a and _same(a[k], v, subset) for k, v in b.items())
    return False


def _first_line(exc) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _read_run_file(path: Path, label: str, parse):
    """(value, None) or (None, why ``path`` is unusable)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None, f"{label} is missing"
    except OSError as exc:
        return None, f"{label} cannot be read ({exc.strerror})"
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        return None, f"{label} is not UTF-8 text (byte {exc.start})"
    try:
        return parse(text), None
    except Exception as exc:  # json.JSONDecodeError, yaml.YAMLError
        return None, f"{label} does not parse ({_first_line(exc)})"


def _tree_get(tree, path: str):
    """(True, value) at a ``--set`` path of a raw scenario tree, or (False, None)."""
    from .scenario_io import split_path

    node = tree
    for part in split_path(path):
        if isinstance(part, int):
            if not isinstance(node, list) or not -len(node) <= part < len(node):
                return False, None
        elif not isinstance(node, dict) or part not in node:
            return False, None
        node = node[part]
    return True, node


def stored_variant_problem(store: ResultsStore, study: Study, ctx, row: dict, variant: Variant) -> Optional[str]:
    """Why a finished row of a resumed sweep cannot be kept, or None.  The row's parameters must
    be the variant's; an ``invalid`` row must have no finished run; a row that ran must name
    ``runs/<variant_id>``, whose ``metrics.json`` parses and gives the row's status and every
    metric column of results.csv (to VALUE_RTOL), and whose ``scenario.yaml`` holds the value of
    every override of the study, of ``--set`` and of the variant."""
    import yaml

    from .scenario_io import ScenarioError, ScenarioLoader

    vid = row["variant_id"]
    for p in study.parameters:
        c = f"param:{p.path}"
        if not _same(row.get(c), variant.params.get(p.path)):
            return (f"results.csv records {c} = {_short(row.get(c))}, but the variant id stands for "
                    f"{_short(variant.params.get(p.path))}")
    rel = f"runs/{vid}"
    if row.get("status") == "invalid":  # no run, or one whose build failed (metrics.json: failed)
        metrics, why = _read_run_file(store.out_dir / rel / "metrics.json", "", json.loads)
        if why is None and isinstance(metrics, dict) and metrics.get("status") in ("ok", "diverged"):
            return f"results.csv has status 'invalid', but {rel}/metrics.json records a run ({metrics['status']!r})"
    if row.get("status") not in RAN_STATUSES:
        return None
    if row.get("run_dir") != rel:
        return f"results.csv gives the run folder {row.get('run_dir')!r}, expected {rel!r}"
    folder = store.out_dir / rel
    label = f"{rel}/metrics.json"
    metrics, why = _read_run_file(folder / "metrics.json", label, json.loads)
    if why:
        return why
    if not isinstance(metrics, dict) or "status" not in metrics:
        return f"{label} is not a run's metrics (a JSON object with a status)"
    if metrics["status"] != row["status"]:
        return f"{label} has status {_short(metrics['status'])!r}, results.csv {row['status']!r}"
    for c in store.header:
        if not c.startswith("metric:"):
            continue
        try:
            want = _encode(extract_metric(metrics, c[len("metric:"):]), "auto")
        except ValueError:  # not a metric path (a foreign column): nothing to compare
            continue
        if not _same(row.get(c), want):
            return f"{label} has {c[len('metric:'):]} = {_short(want)}, results.csv {_short(row.get(c))}"
    label = f"{rel}/scenario.yaml"
    tree, why = _read_run_file(folder / "scenario.yaml", label, lambda t: yaml.load(t, Loader=ScenarioLoader))
    if why:
        return why
    if not isinstance(tree, dict):
        return f"{label} is not a scenario (a YAML mapping)"
    for assignment in ctx.overrides + variant.overrides():
        path, text = (t.strip() for t in assignment.split("=", 1))
        try:
            want = yaml.load(text, Loader=ScenarioLoader)
            found, have = _tree_get(tree, path)
        except (yaml.YAMLError, ScenarioError):  # validated when the sweep started
            continue
        if not found:
            return f"{label} has no {path}, which the study sets to {_short(want)}"
        if not _same(have, want, subset=True):
            return f"{label} has {path} = {_short(have)}, the study sets {_short(want)}"
    return None


def _row_variant(row: dict, study: Study) -> Optional[Variant]:
    """The variant an optimisation row stands for (its parameters give its id), else None."""
    params = {}
    for p in study.parameters:
        v = row.get(f"param:{p.path}")
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            return None
        params[p.path] = int(round(v)) if p.integer else float(v)
    v = make_variant(params)
    return v if v.variant_id == row.get("variant_id") else None


def verify_resumed_rows(store: ResultsStore, study: Study, ctx, log: Callable = print) -> list:
    """Drop (so that they run again) the loaded rows of this study's variants whose run folder
    does not back them up (:func:`stored_variant_problem`), with one line each; returns their ids.
    Rows of variants the study no longer has are kept as they are."""
    if study.objective is None:
        design = {v.variant_id: v for v in study_variants(study)}
        variant_of = design.get
    else:
        variant_of = lambda vid: _row_variant(store.rows[vid], study)  # noqa: E731
    dropped = []
    for vid in list(store.rows):
        v = variant_of(vid)
        if v is None:
            continue
        why = stored_variant_problem(store, study, ctx, store.rows[vid], v)
        if why:
            log(f"resume: variant {vid}: {why}; running it again")
            del store.rows[vid]
            dropped.append(vid)
    return dropped


def _refresh_metrics(store: ResultsStore, study: Study) -> None:
    """Metrics the study lists but results.csv has no column for (a resumed study may list new
    ones), read from the finished run folders."""
    new = [m for m in study.metrics if f"metric:{m}" not in store.header]
    if not new:
        return
    for row in store.rows.values():
        folder = row.get("run_dir")
        if row.get("status") not in RAN_STATUSES or not folder:
            continue
        metrics, why = _read_run_file(store.out_dir / folder / "metrics.json", "", json.loads)
        if why or not isinstance(metrics, dict):
            continue
        for m in new:
            row[f"metric:{m}"] = _encode(extract_metric(metrics, m), "auto")


def read_sweep_meta(path: Path) -> dict:
    """``sweep.json`` of a results folder; :class:`SweepError` naming it when it is damaged."""
    fix = (f"run without --resume into a new --out, or, if the results in {path.parent} are this "
           f"study's, delete sweep.json (it is written again; the check that they come from the same "
           f"base scenario is then skipped once)")
    meta, why = _read_run_file(path, str(path), json.loads)
    if why is None and not (isinstance(meta, dict) and isinstance(meta.get("fingerprint", {}), dict)):
        why = f"{path} is not a JSON object with a fingerprint object"
    if why:
        raise SweepError(f"{why}; expected the sweep's metadata that magdrake sweep writes "
                         f"({{\"study\": ..., \"fingerprint\": {{...}}}}): {fix}")
    return meta


def _describe_row(row: dict, study: Study) -> str:
    ps = " ".join(f"{p.path}={_short(row.get('param:' + p.path))}" for p in study.parameters)
    ms = " ".join(f"{m}={_short(row.get('metric:' + m))}" for m in study.metrics[:3])
    return f"{ps}  {ms}".rstrip()


def _short(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    s = str(v)
    return s if len(s) <= 40 else s[:37] + "..."


def run_sweep(study: Study, out_dir, *, workers: Optional[int] = None, scheduler: Optional[str] = None,
              client=None, resume: bool = False, extra_overrides: Iterable[str] = (),
              on_row: Optional[Callable[[dict], None]] = None, log: Callable = print,
              host: Optional[str] = None) -> SweepSummary:
    """Run a study (its sampling design, or its optimisation when it has an objective).

    Writes ``out_dir``/``study.yaml``, ``sweep.json`` (what the results were made from),
    ``results.csv``, ``results.parquet``, ``runs/<variant_id>/`` and, for an objective,
    ``optimum.json``.  ``resume``: continue an existing folder, skipping variants with a row
    (``crashed`` rows are run again, and so is every variant whose run folder does not back up
    its row: :func:`verify_resumed_rows`); without it an existing results folder is an error.
    ``host``: the address the local Dask cluster listens on (default 127.0.0.1).
    ``on_row(row)`` is called after each stored row (an exception there stops the sweep; the
    rows so far stay written).
    """
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    ctx = _Context(study, out_dir, extra_overrides)
    out_dir.mkdir(parents=True, exist_ok=True)
    columns, kinds = result_columns(study)
    store = ResultsStore(out_dir, columns, kinds)
    meta_path = out_dir / "sweep.json"
    if store.exists():
        if not resume:
            raise SweepError(f"{out_dir} already holds sweep results; pass --resume to continue them "
                             f"or choose another --out")
        if meta_path.is_file():
            old = read_sweep_meta(meta_path).get("fingerprint", {})
            if old and old != ctx.fingerprint:
                raise SweepError(f"{out_dir} holds results of a different base scenario or overrides "
                                 f"({old.get('base_label')}, {old.get('overrides')}); choose another --out")
        store.load()
        if store.cut_line:
            log(f"resume: {store.csv_path.name} line {store.cut_line[0]} was cut off (an interrupted "
                f"write), dropped; its variant runs again")
        verify_resumed_rows(store, study, ctx, log)
        _refresh_metrics(store, study)
    meta_path.write_text(json.dumps({"study": study.name, "fingerprint": ctx.fingerprint}, indent=2) + "\n")
    (out_dir / "study.yaml").write_text(study_to_yaml(study))
    store.open()
    summary = SweepSummary(out_dir=out_dir, executor="")
    try:
        if study.objective is not None:
            _optimise(study, ctx, store, summary, workers, scheduler, client, on_row, log, host)
        else:
            variants = study_variants(study)
            done = {vid for vid, r in store.rows.items() if r.get("status") in DONE_STATUSES}
            todo = [v for v in variants if v.variant_id not in done]
            summary.total, summary.skipped = len(variants), len(variants) - len(todo)
            if summary.skipped:
                log(f"resume: {summary.skipped} of {len(variants)} variants already done, skipped")
            if todo:
                with open_executor(workers, scheduler, client, out_dir, log, host) as ex:
                    summary.executor = ex.description
                    log(f"{study.name}: {len(todo)} variant(s) on {ex.description}")
                    for k, raw in enumerate(ex.run(ctx.task(v) for v in todo), 1):
                        row = store.add(flatten_row(raw, study, kinds))
                        summary.executed += 1
                        log(f"[{k}/{len(todo)}] {row['variant_id']} {row['status']:8s} "
                            f"{row['wall_time_s']:6.2f} s  {_describe_row(row, study)}")
                        if on_row is not None:
                            on_row(row)
    finally:
        store.close()
        summary.wall_time_s = time.perf_counter() - t0
        for r in store.rows.values():
            summary.statuses[r["status"]] = summary.statuses.get(r["status"], 0) + 1
    return summary


# ---------------------------------------------------------------------------------------------
# Optimisation
# ---------------------------------------------------------------------------------------------
class _Optimisation:
    """The objective of differential evolution over a study's parameters, evaluated in batches."""

    def __init__(self, study: Study, ctx: _Context, store: ResultsStore, executor, kinds, on_row, log):
        self.study, self.ctx, self.store, self.ex = study, ctx, store, executor
        self.kinds, self.on_row, self.log = kinds, on_row, log
        self.batch = 0
        self.evaluations = 0
        self.seen: set = set()
        self.bounds, self.log_scale, self.integrality = [], [], []
        for p in study.parameters:
            lo, hi = (p.range if p.range else (p.low, p.high))
            lo, hi = min(lo, hi), max(lo, hi)
            logs = p.distribution == "log-uniform"
            self.log_scale.append(logs)
            self.bounds.append((math.log(lo), math.log(hi)) if logs else (lo, hi))
            self.integrality.append(bool(p.integer) and not logs)

    def params(self, x) -> dict:
        out = {}
        for p, xi, logs in zip(self.study.parameters, np.atleast_1d(x), self.log_scale):
            v = math.exp(xi) if logs else float(xi)
            out[p.path] = int(round(v)) if p.integer else v
        return out

    def value(self, row: dict, name: str):
        v = row.get(f"param:{name}", row.get(f"metric:{name}"))
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else float("nan")

    def energy(self, row: dict) -> tuple[float, bool]:
        """(energy, feasible) of a row: see the module docstring."""
        obj = self.study.objective
        f = self.value(row, obj.metric)
        if row["status"] != "ok" or not math.isfinite(f):
            return FAILED_ENERGY, False
        violation = 0.0
        for c in obj.constraints:
            v = self.value(row, c.metric)
            if not math.isfinite(v):
                return FAILED_ENERGY, False
            for bound, excess in ((c.min, (c.min - v) if c.min is not None else 0.0),
                                  (c.max, (v - c.max) if c.max is not None else 0.0)):
                if excess > 0:
                    violation += excess / max(abs(bound), 1e-12)
        if violation > 0:
            return INFEASIBLE * (1.0 + violation), False
        return obj.sign * f, True

    def evaluate(self, xs, batch: int) -> list:
        variants = [make_variant(self.params(x)) for x in xs]
        self.seen.update(v.variant_id for v in variants)
        todo = {}
        for v in variants:
            r = self.store.rows.get(v.variant_id)
            if r is not None and _row_variant(r, self.study) is None:  # its parameters are not v's
                why = stored_variant_problem(self.store, self.study, self.ctx, r, v)
                self.log(f"resume: variant {v.variant_id}: {why or 'its parameters do not give its id'}; "
                         f"running it again")
                del self.store.rows[v.variant_id]
                r = None
            if (r is None or r.get("status") not in DONE_STATUSES) and v.variant_id not in todo:
                todo[v.variant_id] = v
        for raw in self.ex.run(self.ctx.task(v) for v in todo.values()):
            row = flatten_row(raw, self.study, self.kinds, source="optimizer", batch=batch)
            row["energy"], row["feasible"] = self.energy(row)
            self.store.add(row)
            self.evaluations += 1
            self.log(f"[gen {batch} #{self.evaluations}] {row['variant_id']} {row['status']:8s} "
                     f"energy {row['energy']:.6g}  {_describe_row(row, self.study)}")
            if self.on_row is not None:
                self.on_row(row)
        energies = []
        for v in variants:
            row = self.store.rows[v.variant_id]
            e, feasible = self.energy(row)  # rows from earlier runs get their energy here
            row["energy"], row["feasible"] = e, feasible
            energies.append(e)
        return energies

    def map(self, func, iterable) -> list:
        """The ``workers=`` map of differential_evolution: one generation as one batch."""
        energies = self.evaluate(list(iterable), self.batch)
        self.batch += 1
        return energies

    def __call__(self, x) -> float:
        return self.evaluate([x], -1)[0]


def _optimise(study, ctx, store, summary, workers, scheduler, client, on_row, log, host=None) -> None:
    from scipy.optimize import differential_evolution

    cfg = study.objective.optimizer
    _, kinds = result_columns(study)
    with open_executor(workers, scheduler, client, ctx.out_dir, log, host) as ex:
        summary.executor = ex.description
        opt = _Optimisation(study, ctx, store, ex, kinds, on_row, log)
        n = len(study.parameters)
        log(f"{study.name}: differential evolution over {n} parameter(s), population "
            f"{max(5, cfg.popsize * n)}, up to {cfg.maxiter} generations, on {ex.description}")
        mutation = cfg.mutation[0] if len(cfg.mutation) == 1 else tuple(cfg.mutation)
        res = differential_evolution(
            opt, opt.bounds, workers=opt.map, updating="deferred", polish=False, maxiter=cfg.maxiter,
            popsize=cfg.popsize, tol=cfg.tol, mutation=mutation,
            recombination=cfg.recombination, init=cfg.init, rng=cfg.seed,
            integrality=opt.integrality if any(opt.integrality) else None)
    best = make_variant(opt.params(res.x))
    row = store.rows.get(best.variant_id, {})
    energy, feasible = opt.energy(row) if row else (float("nan"), False)
    summary.optimum = {"variant_id": best.variant_id, "params": best.params, "energy": energy,
                       "feasible": feasible, "objective": study.objective.metric,
                       "objective_value": opt.value(row, study.objective.metric) if row else None,
                       "sense": study.objective.sense, "nfev": int(res.nfev), "nit": int(res.nit),
                       "evaluated_now": opt.evaluations, "message": str(res.message),
                       "run_dir": row.get("run_dir", "")}
    summary.total = len(opt.seen)
    summary.executed = opt.evaluations
    summary.skipped = len(opt.seen) - opt.evaluations
    from .runner import write_json

    write_json(ctx.out_dir / "optimum.json", summary.optimum)


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------
def make_sweep_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="magdrake sweep", description="Run a design study: every variant an "
                                "independent simulation, serially, on a local Dask cluster or on a scheduler.")
    p.add_argument("study", nargs="?", help="bundled study name or study YAML path")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, metavar="N",
                   help="local Dask cluster of N worker processes (default: one per core; 0: serial in this process)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (its workers need magdrake installed)")
    p.add_argument("--host", metavar="HOST",
                   help="listen address of the local Dask cluster (scheduler, workers, nannies, dashboard; "
                        "default 127.0.0.1, loopback only). Anything else makes the cluster reachable from "
                        "the network, without authentication")
    p.add_argument("--out", help="results folder (default: sweeps/<study name>)")
    p.add_argument("--resume", action="store_true", help="continue the results in --out, skipping finished variants")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                   help="extra override of the base scenario for every variant (repeatable)")
    p.add_argument("--no-plots", action="store_true", help="do not write plots/ at the end")
    p.add_argument("--list", action="store_true", help="list the bundled studies")
    p.add_argument("--quiet", action="store_true", help="print only the summary")
    return p


def sweep_main(argv=None) -> int:
    """``magdrake sweep`` (``argv`` without the word 'sweep'); exit 0 when the sweep completed
    (individual variants may have failed: they are rows), 2 on a user error, 130 on interrupt."""
    from .scenario_io import ScenarioError

    args = make_sweep_parser().parse_args(argv)
    if args.list:
        items = bundled_studies()
        width = max((len(n) for n in items), default=0)
        for name, desc in items.items():
            print(f"{name.ljust(width)}  {desc}")
        return 0
    if not args.study:
        print("magdrake sweep: error: name a study (or --list)", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 0:
        print("magdrake sweep: error: --workers must be >= 0", file=sys.stderr)
        return 2
    if args.host is not None and (args.scheduler or args.workers == 0):
        print("magdrake sweep: error: --host applies to the local Dask cluster only (not with --scheduler "
              "or --workers 0)", file=sys.stderr)
        return 2
    log = (lambda *a, **k: None) if args.quiet else (lambda msg: print(msg, flush=True))
    try:
        if args.host is not None and not check_listen_host(args.host):
            print(f"magdrake sweep: warning: --host {args.host}: the local Dask cluster (scheduler, workers, "
                  f"nannies, dashboard) listens on {args.host} and is reachable from the network; Dask has "
                  f"no authentication by default", file=sys.stderr, flush=True)
        study = load_study(args.study)
        out = Path(args.out) if args.out else Path("sweeps") / study.name
        summary = run_sweep(study, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                            extra_overrides=args.set, log=log, host=args.host)
    except (SweepError, StudyError, ScenarioError, ValueError, FileNotFoundError, OSError) as exc:
        print(f"magdrake sweep: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("magdrake sweep: interrupted; finished rows are in results.csv / results.parquet, "
              "continue with --resume", file=sys.stderr)
        return 130
    counts = ", ".join(f"{n} {s}" for s, n in sorted(summary.statuses.items())) or "no rows"
    print(f"{study.name}: {summary.executed} run, {summary.skipped} skipped; rows: {counts}; "
          f"in {summary.wall_time_s:.1f} s on {summary.executor or 'nothing (all done)'}")
    if summary.optimum:
        o = summary.optimum
        print(f"  optimum: {o['variant_id']} {o['params']} -> {o['objective']} = {o['objective_value']} "
              f"({'feasible' if o['feasible'] else 'INFEASIBLE'}; {o['nfev']} evaluations, {o['message']})")
    if not args.no_plots:
        try:
            from .analysis.sweep_plots import write_sweep_plots

            files = write_sweep_plots(load_results(out), study, out / "plots")
            if files:
                print(f"  plots: {', '.join(str(f) for f in files)}")
        except Exception as exc:  # plots are a convenience; never fail a finished sweep over them
            print(f"  (plots skipped: {type(exc).__name__}: {exc})")
    print(f"results: {out / 'results.parquet'}, {out / 'results.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(sweep_main(sys.argv[1:]))
