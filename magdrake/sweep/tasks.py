"""Variant tasks: what every task of one sweep shares (:class:`SweepContext`), the task a worker
receives and what it runs (:func:`evaluate_variant`), and the rows of a worker that died."""
from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path

from ..study import Study, Variant, base_source, extract_metric


def evaluate_variant(task: dict) -> dict:
    """Build, validate and run one variant from YAML text; never raises for a bad variant.

    ``task``: ``variant_id``, ``params`` (path -> value), ``base_text``, ``base_label``,
    ``overrides`` (base overrides then the variant's, ``--set`` syntax), ``metrics`` (paths into
    metrics.json), ``run_dir`` (absolute) and ``run_rel`` (as recorded in the row).
    Returns ``variant_id``, ``status``, ``message``, ``wall_time_s``, ``run_dir``, ``worker``,
    ``params`` and ``metrics`` (path -> value or None).
    """
    from ..builders import BuildError
    from ..runner import run_scenario
    from ..scenario_io import ScenarioError, parse_scenario_text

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


def probe_worker(out_dir: str) -> dict:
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


def crashed_row(task: dict, exc: BaseException) -> dict:
    return {"variant_id": task["variant_id"], "status": "crashed", "message": f"{type(exc).__name__}: {exc}",
            "run_dir": "", "worker": "", "params": dict(task["params"]),
            "metrics": {m: None for m in task["metrics"]}, "wall_time_s": float("nan")}


class SweepContext:
    """What every task of one sweep shares."""

    def __init__(self, study: Study, out_dir: Path, extra_overrides=()):
        self.study = study
        self.out_dir = Path(out_dir).resolve()
        self.base_text, self.base_label = base_source(study)
        self.overrides = list(study.overrides) + list(extra_overrides)
        from ..scenario_io import parse_scenario_text

        parse_scenario_text(self.base_text, self.base_label, self.overrides)  # bad --set: fail early
        self.fingerprint = {"base_label": self.base_label, "base_text_sha256": sha256_text(self.base_text),
                            "overrides": self.overrides}

    def task(self, v: Variant) -> dict:
        rel = f"runs/{v.variant_id}"
        return {"variant_id": v.variant_id, "params": v.params, "base_text": self.base_text,
                "base_label": self.base_label, "overrides": self.overrides + v.overrides(),
                "metrics": list(self.study.metrics), "run_dir": str(self.out_dir / rel), "run_rel": rel}


def sha256_text(text: str) -> str:
    import hashlib

    return hashlib.sha256(text.encode()).hexdigest()
