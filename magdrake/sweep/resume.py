"""Resuming a sweep: stored rows checked against their run folders, new metric columns filled in,
``sweep.json`` read."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..study import Study, Variant, extract_metric, make_variant, study_variants
from .errors import SweepError
from .results import ResultsStore, encode_value, short_value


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
    from ..scenario_io.overrides import split_path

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

    from ..scenario_io import ScenarioError
    from ..scenario_io.yaml_text import ScenarioLoader

    vid = row["variant_id"]
    for p in study.parameters:
        c = f"param:{p.path}"
        if not _same(row.get(c), variant.params.get(p.path)):
            return (f"results.csv records {c} = {short_value(row.get(c))}, but the variant id stands for "
                    f"{short_value(variant.params.get(p.path))}")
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
        return f"{label} has status {short_value(metrics['status'])!r}, results.csv {row['status']!r}"
    for c in store.header:
        if not c.startswith("metric:"):
            continue
        try:
            want = encode_value(extract_metric(metrics, c[len("metric:"):]), "auto")
        except ValueError:  # not a metric path (a foreign column): nothing to compare
            continue
        if not _same(row.get(c), want):
            return f"{label} has {c[len('metric:'):]} = {short_value(want)}, results.csv {short_value(row.get(c))}"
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
            return f"{label} has no {path}, which the study sets to {short_value(want)}"
        if not _same(have, want, subset=True):
            return f"{label} has {path} = {short_value(have)}, the study sets {short_value(want)}"
    return None


def row_variant(row: dict, study: Study) -> Optional[Variant]:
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
        variant_of = lambda vid: row_variant(store.rows[vid], study)  # noqa: E731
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


def refresh_metrics(store: ResultsStore, study: Study) -> None:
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
            row[f"metric:{m}"] = encode_value(extract_metric(metrics, m), "auto")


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
