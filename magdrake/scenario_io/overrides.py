"""``--set path.to.field=value`` overrides applied to the raw YAML tree."""
from __future__ import annotations

from typing import Any

from .errors import ScenarioError, short_text
from .yaml_text import load_yaml_text

_MAX_OVERRIDE_PATH = 1000


def split_path(path: str) -> list:
    if len(path) > _MAX_OVERRIDE_PATH:
        raise ScenarioError(f"--set {short_text(path, 60)}: the path is {len(path):,} characters long; expected a dotted "
                            f"field path such as robots[0].mass")
    parts: list = []
    for token in path.replace("]", "").split("."):
        if not token:
            raise ScenarioError(f"--set {path}: empty path component")
        head, *idx = token.split("[")
        if head:
            parts.append(head)
        for i in idx:
            if not i.lstrip("-").isdigit() or not i.lstrip("-").isascii():
                raise ScenarioError(f"--set {path}: list index must be an integer, got '{short_text(i, 40)}'")
            if len(i.lstrip("-")) > 9:
                raise ScenarioError(f"--set {short_text(path, 80)}: list index '{short_text(i, 20)}' is too large")
            parts.append(int(i))
    return parts


def apply_override(tree: dict, assignment: str) -> None:
    """Apply one ``path.to.field=value`` (value parsed as YAML) to the raw tree in place."""
    if "=" not in assignment:
        raise ScenarioError(f"--set '{short_text(assignment)}': expected path.to.field=value")
    path, text = assignment.split("=", 1)
    path = path.strip()
    parts = split_path(path)
    value = load_yaml_text(text, f"--set {short_text(path, 80)}")
    node: Any = tree
    walked = ""
    for k, part in enumerate(parts):
        last = k == len(parts) - 1
        if isinstance(part, int):
            if not isinstance(node, list) or not -len(node) <= part < len(node):
                n = len(node) if isinstance(node, list) else 0
                raise ScenarioError(f"--set {path}: {walked or '<top>'} has {n} items, no index {part}")
            if last:
                node[part] = value
            else:
                node = node[part]
        else:
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {path}: {walked or '<top>'} is not a mapping")
            if last:
                node[part] = value
            else:
                if part not in node or node[part] is None:
                    node[part] = {}
                node = node[part]
        walked = f"{walked}[{part}]" if isinstance(part, int) else (f"{walked}.{part}" if walked else part)
