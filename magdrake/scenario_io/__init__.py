"""Loading, validating, overriding and writing scenario files.

The typed load itself is Drake's ``pydrake.common.yaml.yaml_load_typed``.  Before it, the raw
YAML tree is checked against the dataclass schema so that every problem is reported with the
file, the dotted path of the field (``robots[0].mass``) and what was expected; after it, the
value ranges declared in the fields' metadata (:mod:`magdrake.config_fields`), each config's own
``validate`` hook and the cross-field checks of :func:`check_cross` run.

Bad input of any kind ends in a :class:`ScenarioError` whose message names the file (or the
``--set`` assignment), the dotted path and the expectation: a file that is not UTF-8 text, a
name or path too long for the file system, YAML that is not a mapping, nested too deeply, or
expands aliases beyond :data:`MAX_YAML_NODES` values ("billion laughs"), numbers with thousands
of digits, NaN, inf and values outside the accepted ranges.

Modules: :mod:`.errors` (the error and its messages), :mod:`.yaml_text` (YAML as data, bomb
guards), :mod:`.values` (one value against its metadata), :mod:`.schema` (the schema walks),
:mod:`.checks` (cross-field checks), :mod:`.overrides` (``--set``); this package holds locating,
loading and writing scenarios.
"""
from __future__ import annotations

import codecs
import difflib
from importlib import resources
from pathlib import Path
from typing import Iterable

import yaml

from .. import scenario as sc
from .checks import check_cross
from .errors import ScenarioError, format_problems, one_line, short_text
from .overrides import apply_override
from .schema import check_ranges, check_raw, describe_value, for_drake, to_tree
from .yaml_text import MAX_FILE_BYTES, ScenarioLoader, dump_raw, load_yaml_text

__all__ = ["ScenarioError", "bundled_scenarios", "decode_scenario_bytes", "resolve_scenario_source",
           "parse_scenario_text", "load_scenario", "scenario_to_yaml"]

#: Longest scenario name or path argument (PATH_MAX on Linux).
MAX_SOURCE_CHARS = 4096


def bundled_scenarios() -> dict[str, str]:
    """Bundled scenario name -> its one-line description."""
    out = {}
    folder = resources.files("magdrake.scenarios")
    for entry in sorted(folder.iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".yaml"):
            raw = yaml.load(entry.read_text(), Loader=ScenarioLoader) or {}
            out[entry.name[:-5]] = str(raw.get("description", "")).strip()
    return out


def decode_scenario_bytes(data: bytes, label: str) -> str:
    """UTF-8 text of a scenario file (a UTF-8 byte-order mark is dropped); ScenarioError naming
    ``label`` for UTF-16/32, another encoding or a binary file."""
    for bom, name in ((codecs.BOM_UTF32_LE, "UTF-32"), (codecs.BOM_UTF32_BE, "UTF-32"),
                      (codecs.BOM_UTF16_LE, "UTF-16"), (codecs.BOM_UTF16_BE, "UTF-16")):
        if data.startswith(bom):
            raise ScenarioError(f"{label}: not UTF-8 YAML text: the file is {name} encoded (byte-order mark "
                                f"{' '.join(f'0x{b:02x}' for b in bom)}); save it as UTF-8")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{label}: not UTF-8 YAML text: byte 0x{data[exc.start]:02x} at offset {exc.start} is "
                            "not valid UTF-8 (a binary file, or text in another encoding: save it as UTF-8)") from None
    if "\x00" in text:
        raise ScenarioError(f"{label}: not UTF-8 YAML text: it contains NUL bytes (offset {text.index(chr(0))}; "
                            "a binary file, or UTF-16 text without a byte-order mark)")
    return text


def _read_scenario_file(path: Path, shown: str) -> str:
    try:
        if path.is_dir():
            raise ScenarioError(f"scenario path '{shown}' is a folder, not a YAML file")
        if not path.is_file():
            raise ScenarioError(f"scenario file not found: {shown}")
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ScenarioError(f"{shown}: the file is {size:,} bytes; scenario files are at most "
                                f"{MAX_FILE_BYTES // 2**20} MB")
        data = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario file '{shown}': {exc.strerror or exc}") from None
    return decode_scenario_bytes(data, shown)


def resolve_scenario_source(name_or_path: str) -> tuple[str, str]:
    """Return (yaml text, label for messages) of a bundled name or a file path."""
    name = str(name_or_path)
    if not name.strip():
        raise ScenarioError("scenario: empty name; give a bundled scenario name (magdrake list) or a YAML file path")
    if "\x00" in name:
        raise ScenarioError(f"scenario '{short_text(name.replace(chr(0), '?'))}': the name contains a NUL character")
    if len(name) > MAX_SOURCE_CHARS:
        raise ScenarioError(f"scenario name or path '{short_text(name, 60)}' is too long ({len(name):,} characters); "
                            f"expected a bundled scenario name or a file path of at most {MAX_SOURCE_CHARS} characters")
    path = Path(name)
    shown = short_text(name, 120)
    try:
        is_file_arg = path.suffix.lower() in (".yaml", ".yml") or path.exists()
    except OSError as exc:  # e.g. a path component longer than the file system allows
        raise ScenarioError(f"cannot access scenario file '{shown}': {exc.strerror or exc}") from None
    if is_file_arg:
        label = str(path) if len(str(path)) <= 300 else shown
        return _read_scenario_file(path, label), label
    folder = resources.files("magdrake.scenarios")
    entry = folder / f"{name}.yaml"
    try:
        found = "/" not in name and "\\" not in name and entry.is_file()
    except OSError:
        found = False
    if found:
        return decode_scenario_bytes(entry.read_bytes(), f"bundled:{name}"), f"bundled:{name}"
    names = list(bundled_scenarios())
    close = difflib.get_close_matches(name, names, n=3) if len(name) <= 100 else []
    hint = f" Did you mean {', '.join(close)}?" if close else ""
    raise ScenarioError(
        f"unknown scenario '{short_text(name)}': not a file and not a bundled scenario "
        f"(bundled: {', '.join(names)}).{hint}")


def parse_scenario_text(text: str, label: str = "<string>", overrides: Iterable[str] = ()) -> sc.Scenario:
    """Parse and validate scenario YAML text; raise :class:`ScenarioError` naming ``label``."""
    from pydrake.common.yaml import yaml_load_typed

    tree = load_yaml_text(text, label)
    if tree is None or (isinstance(tree, dict) and not tree):
        raise ScenarioError(f"{label}: the scenario is empty: expected a mapping of scenario fields "
                            "(name, simulation, robots, ...) with at least one robot")
    if not isinstance(tree, dict):
        raise ScenarioError(f"{label}: the top level must be a mapping of scenario fields, got {describe_value(tree)}")
    for assignment in overrides:
        apply_override(tree, assignment)
    errors: list[str] = []
    check_raw(tree, sc.Scenario, "", errors)
    if errors:
        raise ScenarioError(format_problems(label, errors))
    try:
        scenario = yaml_load_typed(schema=sc.Scenario, data=dump_raw(for_drake(tree, sc.Scenario)))
    except Exception as exc:  # Drake's own message, still with the file named
        raise ScenarioError(f"{label}: {one_line(exc)}") from None
    check_ranges(scenario, "", errors)
    if not errors:  # the cross-field checks need every field in range
        check_cross(scenario, errors)
    if errors:
        raise ScenarioError(format_problems(label, errors))
    return scenario


def load_scenario(name_or_path: str, overrides: Iterable[str] = ()) -> sc.Scenario:
    """Load a bundled scenario by name, or a YAML file by path, with ``--set`` overrides."""
    text, label = resolve_scenario_source(name_or_path)
    return parse_scenario_text(text, label, overrides)


def scenario_to_yaml(scenario: sc.Scenario) -> str:
    """The fully resolved scenario as YAML (every field, tags on every variant)."""
    tree = to_tree(scenario, sc.Scenario)
    return dump_raw(tree)
