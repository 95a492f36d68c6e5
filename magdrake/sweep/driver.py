"""The sweep driver: :func:`run_sweep` runs a study's sampling design (or its optimisation) through
an executor into a results folder."""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Optional

from ..study import Study, study_to_yaml, study_variants
from .errors import SweepError
from .executors import open_executor
from .optimisation import optimise
from .results import DONE_STATUSES, ResultsStore, describe_row, flatten_row, result_columns
from .resume import read_sweep_meta, refresh_metrics, verify_resumed_rows
from .tasks import SweepContext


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
    ctx = SweepContext(study, out_dir, extra_overrides)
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
        refresh_metrics(store, study)
    meta_path.write_text(json.dumps({"study": study.name, "fingerprint": ctx.fingerprint}, indent=2) + "\n")
    (out_dir / "study.yaml").write_text(study_to_yaml(study))
    store.open()
    summary = SweepSummary(out_dir=out_dir, executor="")
    try:
        if study.objective is not None:
            optimise(study, ctx, store, summary, workers, scheduler, client, on_row, log, host)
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
                            f"{row['wall_time_s']:6.2f} s  {describe_row(row, study)}")
                        if on_row is not None:
                            on_row(row)
    finally:
        store.close()
        summary.wall_time_s = time.perf_counter() - t0
        for r in store.rows.values():
            summary.statuses[r["status"]] = summary.statuses.get(r["status"], 0) + 1
    return summary
