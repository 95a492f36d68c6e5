"""Study files: design studies over a base scenario (typed like scenarios, path-aware errors).

A study names a ``base`` scenario (bundled name or YAML path, relative paths from the study's
folder), fixed ``overrides`` for it (``--set`` syntax), ``parameters`` to vary, each a dotted
path with the ``--set`` syntax (``robots[0].magnet_moment``, ``actuators[0].currents[0]``) and
one of

  - ``values``: an explicit list (any YAML value, e.g. a whole current vector);
  - ``range: [start, stop]`` with ``num``: ``numpy.linspace(start, stop, num)`` (inclusive);
  - ``distribution``: ``uniform`` (``low``, ``high``), ``normal`` (``mean``, ``std``) or
    ``log-uniform`` (``low``, ``high`` > 0: log x uniform),

``sampling`` (``grid``: the Cartesian product of values/ranges; ``random``: ``samples`` i.i.d.
draws; ``lhs``: a Latin hypercube of ``samples`` points, McKay, Beckman & Conover,
Technometrics 21 (1979), via ``scipy.stats.qmc.LatinHypercube``, mapped through each
parameter's inverse CDF), a ``seed``, the ``metrics`` to collect (dotted paths into
``metrics.json``: ``realtime_factor``, ``robots.capsule.position_rms_m``,
``robots.capsule.final_position_m[2]``) and an optional ``objective`` (minimise or maximise a
metric, or a parameter, subject to ``min``/``max`` constraints on others) that turns the study
into an optimisation (see :mod:`magdrake.sweep`).

Each variant's identity is a stable hash of its parameter values (:func:`variant_id`), which is
what a resumed sweep uses to skip finished variants.
"""
# No ``from __future__ import annotations``: the schema walk of scenario_io reads real types.
import dataclasses as dc
import difflib
import hashlib
import itertools
import json
import math
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, List, Optional

import numpy as np
import yaml

from . import scenario as sc
from .config_fields import config_field as _f
from .scenario_io import ScenarioError, parse_scenario_text, resolve_scenario_source
from .scenario_io.overrides import apply_override, split_path
from .scenario_io.schema import check_ranges, check_raw, describe_value, record_hints
from .scenario_io.yaml_text import ScenarioLoader, Tagged, dump_raw

MAX_VARIANTS = 1_000_000


class StudyError(ScenarioError):
    """A study file is invalid.  The message names the file, the field and the expectation."""


# ---------------------------------------------------------------------------------------------
# Schema
# ---------------------------------------------------------------------------------------------
@dataclass
class ParameterSpec:
    """One varied field of the base scenario; exactly one of values, range or distribution."""

    path: str = _f("", "", "dotted path into the scenario, as for --set (robots[0].magnet_moment)")
    values: List[Any] = _f([], "", "explicit values (any YAML value)")
    range: List[float] = _f([], "", "[start, stop] of an evenly spaced, inclusive range")
    num: int = _f(0, "", "number of range points for grid sampling", min=0)
    distribution: str = _f("", "", "distribution for random / lhs sampling",
                           choices=["", "uniform", "normal", "log-uniform"])
    low: Optional[float] = _f(None, "", "lower bound (uniform, log-uniform)")
    high: Optional[float] = _f(None, "", "upper bound (uniform, log-uniform)")
    mean: Optional[float] = _f(None, "", "mean (normal)")
    std: Optional[float] = _f(None, "", "standard deviation (normal)")
    integer: bool = _f(False, "", "round sampled values to integers (counts, turns)")
    label: str = _f("", "", "axis label in plots (default: the path and its unit)")

    def kind(self) -> str:
        return "values" if self.values else "range" if self.range else "distribution" if self.distribution else ""

    def validate(self) -> list:
        given = [k for k, on in (("values", bool(self.values)), ("range", bool(self.range)),
                                 ("distribution", bool(self.distribution))) if on]
        if len(given) != 1:
            return [f"values: give exactly one of values, range or distribution, got "
                    f"{', '.join(given) if given else 'none'}"]
        errors = []
        if self.range:
            if len(self.range) != 2:
                errors.append(f"range: expected [start, stop], got {len(self.range)} values")
            elif not all(math.isfinite(v) for v in self.range):
                errors.append(f"range: must be finite, got {self.range}")
        if self.distribution in ("uniform", "log-uniform"):
            if self.low is None or self.high is None:
                errors.append(f"distribution: {self.distribution} needs low and high")
            elif not self.low < self.high:
                errors.append(f"high: must be > low ({self.low}), got {self.high}")
            elif self.distribution == "log-uniform" and not self.low > 0:
                errors.append(f"low: must be > 0 for log-uniform, got {self.low}")
        if self.distribution == "normal":
            if self.mean is None or self.std is None:
                errors.append("distribution: normal needs mean and std")
            elif not self.std > 0:
                errors.append(f"std: must be > 0, got {self.std}")
        return errors


@dataclass
class SamplingConfig:
    method: str = _f("grid", "", "how variants are drawn", choices=["grid", "random", "lhs"])
    samples: int = _f(0, "", "number of variants (random, lhs)", min=0)
    seed: int = _f(0, "", "seed of the random and Latin-hypercube draws", min=0)


@dataclass
class ConstraintSpec:
    metric: str = _f("", "", "metric path (or parameter path) the bound applies to")
    min: Optional[float] = _f(None, "", "smallest allowed value")
    max: Optional[float] = _f(None, "", "largest allowed value")

    def validate(self) -> list:
        if self.min is None and self.max is None:
            return ["max: give min, max or both"]
        if self.min is not None and self.max is not None and not self.min <= self.max:
            return [f"max: must be >= min ({self.min}), got {self.max}"]
        return []


@dataclass
class OptimizerConfig:
    """Settings of ``scipy.optimize.differential_evolution`` (Storn & Price, J. Glob. Optim. 11, 1997)."""

    method: str = _f("differential_evolution", "", "optimiser", choices=["differential_evolution"])
    maxiter: int = _f(10, "", "generations after the initial population", min=0)
    popsize: int = _f(5, "", "population = popsize x number of parameters (at least 5)", min=1)
    seed: int = _f(0, "", "seed of the optimiser", min=0)
    tol: float = _f(0.01, "", "relative convergence tolerance of the population energies", min=0.0)
    mutation: List[float] = _f([0.5, 1.0], "", "differential weight F, or [min, max] for dithering", gt=0.0, max=2.0)
    recombination: float = _f(0.7, "", "crossover probability", min=0.0, max=1.0)
    init: str = _f("latinhypercube", "", "initial population", choices=["latinhypercube", "sobol", "halton", "random"])

    def validate(self) -> list:
        if len(self.mutation) not in (1, 2):
            return [f"mutation: expected F or [F_min, F_max], got {len(self.mutation)} values"]
        return []


@dataclass
class ObjectiveConfig:
    metric: str = _f("", "", "metric path (or parameter path) to optimise")
    sense: str = _f("minimize", "", "direction", choices=["minimize", "maximize", "minimise", "maximise"])
    constraints: List[ConstraintSpec] = field(default_factory=list)
    optimizer: OptimizerConfig = field(default_factory=OptimizerConfig)

    @property
    def sign(self) -> float:
        return 1.0 if self.sense.startswith("min") else -1.0


@dataclass
class Study:
    name: str = _f("study", "", "study name (results folder default)")
    description: str = _f("", "", "one line shown by 'magdrake sweep --list'")
    base: str = _f("", "", "base scenario: bundled name or YAML path (relative to the study file)")
    overrides: List[str] = _f([], "", "fixed --set assignments applied to the base before the parameters")
    parameters: List[ParameterSpec] = field(default_factory=list)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    metrics: List[str] = _f([], "", "dotted paths into metrics.json")
    objective: Optional[ObjectiveConfig] = None


# ---------------------------------------------------------------------------------------------
# Variants
# ---------------------------------------------------------------------------------------------
def _plain(value):
    """Python scalars/lists from numpy values (stable JSON, YAML-dumpable)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    return value


def variant_id(params: dict) -> str:
    """Stable id of a variant: the first 12 hex digits of SHA-256 of its sorted parameter JSON."""
    text = json.dumps({k: _plain(params[k]) for k in sorted(params)}, sort_keys=True,
                      separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


@dataclass(frozen=True)
class Variant:
    variant_id: str
    params: dict

    def overrides(self) -> list:
        """``--set`` assignments; values as JSON, which is YAML flow syntax."""
        return [f"{p}={json.dumps(_plain(v))}" for p, v in self.params.items()]


def make_variant(params: dict) -> Variant:
    params = {k: _plain(v) for k, v in params.items()}
    return Variant(variant_id(params), params)


def _round(spec: ParameterSpec, x):
    return int(round(float(x))) if spec.integer else float(x)


def grid_levels(spec: ParameterSpec) -> list:
    """The levels of one parameter in a grid: its values, or linspace over its range."""
    if spec.values:
        return list(spec.values)
    levels = [_round(spec, x) for x in np.linspace(spec.range[0], spec.range[1], spec.num)]
    return list(dict.fromkeys(levels)) if spec.integer else levels


def inverse_cdf(spec: ParameterSpec, u: np.ndarray) -> list:
    """Map uniform [0, 1) samples to the parameter's distribution (inverse transform sampling).

    uniform: low + u (high - low); log-uniform: exp(ln low + u (ln high - ln low));
    normal: mean + std Phi^-1(u); a range is uniform over it; values are chosen as
    values[floor(u n)] (equal probability).
    """
    from scipy.stats import norm

    u = np.asarray(u, float)
    if spec.values:
        idx = np.minimum((u * len(spec.values)).astype(int), len(spec.values) - 1)
        return [spec.values[i] for i in idx]
    if spec.range:
        x = spec.range[0] + u * (spec.range[1] - spec.range[0])
    elif spec.distribution == "uniform":
        x = spec.low + u * (spec.high - spec.low)
    elif spec.distribution == "log-uniform":
        x = np.exp(np.log(spec.low) + u * (np.log(spec.high) - np.log(spec.low)))
    else:
        x = spec.mean + spec.std * norm.ppf(np.clip(u, 1e-12, 1 - 1e-12))
    return [_round(spec, v) for v in x]


def unit_samples(method: str, n: int, d: int, seed: int) -> np.ndarray:
    """(n, d) points in [0, 1)^d: i.i.d. uniform ('random') or a Latin hypercube ('lhs')."""
    if method == "lhs":
        from scipy.stats import qmc

        return qmc.LatinHypercube(d=d, rng=np.random.default_rng(seed)).random(n)
    return np.random.default_rng(seed).random((n, d))


def study_variants(study: Study) -> list:
    """The variants of a study's sampling design, in design order, duplicates removed."""
    specs = study.parameters
    paths = [p.path for p in specs]
    if study.sampling.method == "grid":
        combos = itertools.product(*[grid_levels(p) for p in specs])
    else:
        u = unit_samples(study.sampling.method, study.sampling.samples, len(specs), study.sampling.seed)
        columns = [inverse_cdf(p, u[:, j]) for j, p in enumerate(specs)]
        combos = zip(*columns)
    out = {}
    for combo in combos:
        v = make_variant(dict(zip(paths, combo)))
        out.setdefault(v.variant_id, v)
    return list(out.values())


def grid_size(study: Study) -> int:
    n = 1
    for p in study.parameters:
        n *= len(p.values) if p.values else p.num
    return n


# ---------------------------------------------------------------------------------------------
# Metric paths
# ---------------------------------------------------------------------------------------------
def split_metric_path(path: str) -> list:
    """``robots.capsule.final_position_m[2]`` -> ['robots', 'capsule', 'final_position_m', 2]."""
    parts: list = []
    if not path or path != path.strip():
        raise ValueError(f"metric path '{path}': expected dotted names such as robots.capsule.position_rms_m")
    for token in path.split("."):
        head, *idx = token.split("[")
        if not head and not parts:
            raise ValueError(f"metric path '{path}': empty name")
        if head:
            parts.append(head)
        elif not idx:
            raise ValueError(f"metric path '{path}': empty name")
        for i in idx:
            if not i.endswith("]") or not i[:-1].lstrip("-").isdigit():
                raise ValueError(f"metric path '{path}': list index must be an integer in [ ]")
            parts.append(int(i[:-1]))
    return parts


def extract_metric(metrics: dict, path: str):
    """The value at a dotted metric path, or None when the run did not produce it."""
    node: Any = metrics
    for part in split_metric_path(path):
        if isinstance(part, int):
            if not isinstance(node, list) or not -len(node) <= part < len(node):
                return None
        elif not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


# ---------------------------------------------------------------------------------------------
# Parameter paths against the scenario schema
# ---------------------------------------------------------------------------------------------
def resolve_parameter_field(base_tree: dict, path: str) -> dict:
    """Walk ``path`` through the base scenario's raw tree and schema; return the field metadata.

    Raises ValueError naming the first component that does not exist: an unknown field (with a
    suggestion), an index beyond a list in the base, or a step into a plain value.
    """
    try:
        parts = split_path(path)
    except ScenarioError as exc:
        raise ValueError(str(exc).replace("--set ", "")) from None
    tp: Any = sc.Scenario
    node: Any = base_tree
    meta: dict = {}
    walked = ""
    for part in parts:
        origin = typing.get_origin(tp)
        if origin is typing.Union:
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if all(dc.is_dataclass(a) for a in args):
                tag = node.tag if isinstance(node, Tagged) else args[0].__name__
                tp = next((a for a in args if a.__name__ == tag), args[0])
            else:
                tp = args[0]
            origin = typing.get_origin(tp)
        if isinstance(part, int):
            if origin not in (list, typing.List):
                raise ValueError(f"'{walked}' is not a list, so [{part}] does not apply")
            n = len(node) if isinstance(node, list) else 0
            if not -n <= part < n:
                raise ValueError(f"'{walked}' has {n} items in the base scenario, no index {part}")
            tp = typing.get_args(tp)[0]
            node = node[part]
            walked += f"[{part}]"
            continue
        if not dc.is_dataclass(tp):
            raise ValueError(f"'{walked}' is a value, it has no field '{part}'")
        hints = record_hints(tp)
        if part not in hints:
            close = difflib.get_close_matches(part, list(hints), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise ValueError(f"'{part}' is not a field of {tp.__name__} at '{walked or '<top>'}'{hint}")
        meta = sc.field_metadata(tp, part)
        tp = hints[part]
        node = node.get(part) if isinstance(node, dict) else None
        walked = f"{walked}.{part}" if walked else part
    return meta


def parameter_unit(base_tree: dict, path: str) -> str:
    """The SI unit of a parameter path from the scenario schema ('' if none or unknown)."""
    try:
        return resolve_parameter_field(base_tree, path).get("unit", "")
    except ValueError:
        return ""


_METRIC_UNITS = [("_m", "m"), ("_deg", "deg"), ("_s", "s"), ("_n", "N"), ("_t", "T"), ("_a", "A")]


def metric_unit(path: str) -> str:
    """The unit a metric's name carries by magdrake's naming rule (``*_m``, ``*_deg``, ``*_s``)."""
    name = [p for p in split_metric_path(path) if isinstance(p, str)][-1]
    for suffix, unit in _METRIC_UNITS:
        if name.lower().endswith(suffix):
            return unit
    return ""


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------
def bundled_studies() -> dict:
    """Bundled study name -> its one-line description."""
    out = {}
    for entry in sorted(resources.files("magdrake.studies").iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".yaml"):
            raw = yaml.load(entry.read_text(), Loader=ScenarioLoader) or {}
            out[entry.name[:-5]] = str(raw.get("description", "")).strip()
    return out


def resolve_study_source(name_or_path: str) -> tuple:
    """(yaml text, label, folder for relative base paths) of a bundled study name or a path."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise StudyError(f"study file not found: {name_or_path}")
        return path.read_text(), str(path), path.resolve().parent
    entry = resources.files("magdrake.studies") / f"{name_or_path}.yaml"
    if not entry.is_file():
        names = list(bundled_studies())
        close = difflib.get_close_matches(name_or_path, names, n=3)
        hint = f" Did you mean {', '.join(close)}?" if close else ""
        raise StudyError(f"unknown study '{name_or_path}': not a file and not a bundled study "
                         f"(bundled: {', '.join(names) or 'none'}).{hint}")
    return entry.read_text(), f"bundled-study:{name_or_path}", None


def _build(value, tp):
    """Construct the typed tree from a raw tree that passed the schema walk."""
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return None if value is None else _build(value, args[0])
    if origin in (list, typing.List):
        (item,) = typing.get_args(tp)
        return [_build(v, item) for v in value]
    if dc.is_dataclass(tp):
        hints = typing.get_type_hints(tp)
        return tp(**{k: _build(v, hints[k]) for k, v in value.items()})
    if tp is float:
        return float(value)
    if isinstance(value, Tagged):
        return dict(value)
    return value


def base_source(study: Study, base_dir=None) -> tuple:
    """(yaml text, label) of the study's base scenario."""
    base = study.base
    if base_dir is not None and not Path(base).is_absolute():
        candidate = Path(base_dir) / base
        if candidate.is_file():
            base = str(candidate)
    return resolve_scenario_source(base)


def parse_study_text(text: str, label: str = "<string>", base_dir=None) -> Study:
    """Parse and validate study YAML text; errors name ``label`` and dotted paths.

    Besides the schema and ranges, checks that the base scenario loads with the overrides, that
    every parameter path exists in the base scenario (unknown fields get a suggestion), that grid
    sampling has levels for every parameter and random/lhs a sample count, that metric paths are
    well formed, and that an objective's names are metrics or parameters with bounded ranges.
    """
    try:
        tree = yaml.load(text, Loader=ScenarioLoader)
    except yaml.YAMLError as exc:
        raise StudyError(f"{label}: not valid YAML: {exc}") from None
    if not isinstance(tree, dict):
        raise StudyError(f"{label}: the top level must be a mapping of study fields, got {describe_value(tree)}")
    errors: list = []
    check_raw(tree, Study, "", errors)
    if errors:
        raise StudyError(_format(label, errors))
    study = _build(tree, Study)
    check_ranges(study, "", errors)
    if errors:
        raise StudyError(_format(label, errors))
    _check_study(study, base_dir, errors)
    if errors:
        raise StudyError(_format(label, errors))
    if base_dir is not None:  # make the base path independent of the working directory
        candidate = Path(base_dir) / study.base
        if not Path(study.base).is_absolute() and candidate.is_file():
            study.base = str(candidate)
    return study


def _check_study(study: Study, base_dir, errors: list) -> None:
    if not study.base:
        errors.append("base: name the base scenario (bundled name or YAML path)")
        return
    try:
        text, blabel = base_source(study, base_dir)
        parse_scenario_text(text, blabel, study.overrides)
    except ScenarioError as exc:
        errors.append(f"base: {exc}")
        return
    base_tree = yaml.load(text, Loader=ScenarioLoader) or {}
    for a in study.overrides:
        apply_override(base_tree, a)
    if not study.parameters:
        errors.append("parameters: give at least one parameter to vary")
    paths = [p.path for p in study.parameters]
    for i, p in enumerate(study.parameters):
        if paths.count(p.path) > 1:
            errors.append(f"parameters[{i}].path: '{p.path}' is listed more than once")
        try:
            resolve_parameter_field(base_tree, p.path)
        except ValueError as exc:
            errors.append(f"parameters[{i}].path: {exc}")
        if study.objective is not None:
            continue  # the optimiser draws the values; the checks below are for the design
        if study.sampling.method == "grid" and p.kind() == "distribution":
            errors.append(f"parameters[{i}]: grid sampling needs values or a range with num; "
                          f"use sampling.method random or lhs for a distribution")
        if study.sampling.method == "grid" and p.kind() == "range" and p.num < 1:
            errors.append(f"parameters[{i}].num: grid sampling of a range needs num >= 1")
    if study.sampling.method in ("random", "lhs") and study.sampling.samples < 1 and study.objective is None:
        errors.append(f"sampling.samples: {study.sampling.method} sampling needs samples >= 1")
    if study.sampling.method == "grid" and study.objective is None and grid_size(study) > MAX_VARIANTS:
        errors.append(f"sampling: the grid has {grid_size(study)} variants, more than {MAX_VARIANTS}")
    for i, m in enumerate(study.metrics):
        try:
            split_metric_path(m)
        except ValueError as exc:
            errors.append(f"metrics[{i}]: {exc}")
    if study.objective is not None:
        _check_objective(study, errors)


def _check_objective(study: Study, errors: list) -> None:
    obj = study.objective
    names = set(study.metrics) | {p.path for p in study.parameters}
    listed = ", ".join(study.metrics) or "none"
    if obj.metric not in names:
        errors.append(f"objective.metric: '{obj.metric}' is neither in metrics ({listed}) nor a parameter path")
    for i, c in enumerate(obj.constraints):
        if c.metric not in names:
            errors.append(f"objective.constraints[{i}].metric: '{c.metric}' is neither in metrics ({listed}) "
                          f"nor a parameter path")
    for i, p in enumerate(study.parameters):
        if p.kind() == "values" or p.distribution == "normal":
            errors.append(f"parameters[{i}]: an objective needs bounds: give a range or a uniform / "
                          f"log-uniform distribution, not {p.kind() if p.values else 'normal'}")


def _format(label: str, errors: list) -> str:
    head = f"{label}: {len(errors)} problem{'s' if len(errors) > 1 else ''} in the study:"
    return head + "".join(f"\n  - {e}" for e in errors)


def load_study(name_or_path: str) -> Study:
    """Load a bundled study by name, or a study YAML file by path."""
    text, label, base_dir = resolve_study_source(name_or_path)
    return parse_study_text(text, label, base_dir)


def study_to_yaml(study: Study) -> str:
    """The resolved study as YAML (every field)."""
    return dump_raw(_plain(dc.asdict(study)))
