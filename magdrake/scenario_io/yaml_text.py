"""Scenario YAML as data: tags kept (``- !CapsuleRobot {...}``), numbers as YAML 1.2 reads them,
and guards against YAML bombs, deep nesting and integers with thousands of digits."""
from __future__ import annotations

import re

import yaml

from .errors import ScenarioError, one_line

#: Largest scenario file or text (the bundled ones are below 40 kB).
MAX_FILE_BYTES = 16 * 1024 * 1024
#: Most YAML values in one document, aliases counted at every use.
MAX_YAML_NODES = 1_000_000
#: Deepest YAML nesting (a scenario needs about 6 levels).
MAX_YAML_DEPTH = 64
#: Integers with more digits than this are not parsed (Python refuses above 4300).
_MAX_INT_DIGITS = 30


class Tagged(dict):
    """A mapping that carried a YAML tag such as ``!CapsuleRobot``."""

    def __init__(self, tag: str, mapping: dict):
        super().__init__(mapping)
        self.tag = tag


class BigNumber:
    """An integer literal with too many digits to be meant (or parsed: Python refuses > 4300)."""

    def __init__(self, text: str):
        self.text = text
        self.digits = sum(c.isdigit() for c in text)

    def __repr__(self) -> str:
        return f"a {self.digits}-digit integer"


class ScenarioLoader(yaml.SafeLoader):
    pass


def _construct_tagged(loader, tag_suffix, node):
    if isinstance(node, yaml.MappingNode):
        return Tagged(tag_suffix, loader.construct_mapping(node, deep=True))
    raise yaml.constructor.ConstructorError(
        None, None, f"tag !{tag_suffix} must be applied to a mapping", node.start_mark)


def _construct_int(loader, node):
    text = loader.construct_scalar(node)
    if sum(c.isdigit() for c in str(text)) > _MAX_INT_DIGITS:
        return BigNumber(str(text))
    return yaml.SafeLoader.construct_yaml_int(loader, node)


ScenarioLoader.add_multi_constructor("!", _construct_tagged)
ScenarioLoader.add_constructor("tag:yaml.org,2002:int", _construct_int)
# A date-like scalar (2024-01-31) stays a string: no scenario field is a date, and an invalid
# date (2024-13-45) would otherwise fail with a bare ValueError.
ScenarioLoader.add_constructor("tag:yaml.org,2002:timestamp", yaml.SafeLoader.construct_yaml_str)
# YAML 1.1 (PyYAML) reads 1e-3 as a string; scenario authors mean a number (as YAML 1.2 does).
ScenarioLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                    |[-+]?\.(?:inf|Inf|INF)
                    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


class _Dumper(yaml.SafeDumper):
    pass


def _represent_tagged(dumper, data: Tagged):
    return dumper.represent_mapping("!" + data.tag, dict(data))


_Dumper.add_representer(Tagged, _represent_tagged)


def dump_raw(tree) -> str:
    return yaml.dump(tree, Dumper=_Dumper, sort_keys=False, default_flow_style=None)


def _node_children(node) -> list:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for kv in node.value for n in kv]
    return []


def _check_node_graph(root, label: str) -> None:
    """Reject recursive aliases, nesting deeper than MAX_YAML_DEPTH and documents that expand
    (aliases counted at every use) to more than MAX_YAML_NODES values, without expanding them."""
    size: dict[int, int] = {}
    depth: dict[int, int] = {}
    state: dict[int, int] = {}  # 1: on the current path, 2: done
    stack = [(root, False)]
    while stack:
        node, done = stack.pop()
        nid = id(node)
        children = _node_children(node)
        if done:
            size[nid] = 1 + sum(size[id(c)] for c in children)
            depth[nid] = 1 + max((depth[id(c)] for c in children), default=0)
            state[nid] = 2
            if size[nid] > MAX_YAML_NODES:
                raise ScenarioError(f"{label}: the YAML expands to more than {MAX_YAML_NODES:,} values (aliases "
                                    f"counted at every use, line {node.start_mark.line + 1}); a scenario has far fewer")
            if depth[nid] > MAX_YAML_DEPTH:
                raise ScenarioError(f"{label}: the YAML is nested more than {MAX_YAML_DEPTH} levels deep "
                                    f"(line {node.start_mark.line + 1}); a scenario needs about 6")
            continue
        if state.get(nid) == 2:
            continue
        state[nid] = 1
        stack.append((node, True))
        for c in children:
            if state.get(id(c)) == 1:
                raise ScenarioError(f"{label}: recursive YAML alias at line {c.start_mark.line + 1}: a node "
                                    "refers to itself")
            stack.append((c, False))


def load_yaml_text(text: str, label: str):
    """Parse YAML ``text`` with the scenario loader, guarded against bombs and deep nesting.

    Raises :class:`ScenarioError` naming ``label`` for text that is too long, not valid YAML,
    nested deeper than :data:`MAX_YAML_DEPTH`, with recursive aliases, or expanding to more
    than :data:`MAX_YAML_NODES` values.
    """
    if not isinstance(text, str):
        raise ScenarioError(f"{label}: expected YAML text, got {type(text).__name__}")
    if len(text) > MAX_FILE_BYTES:
        raise ScenarioError(f"{label}: the text is {len(text):,} characters long; scenario files are at most "
                            f"{MAX_FILE_BYTES // 2**20} MB")
    loader = None
    try:
        loader = ScenarioLoader(text)  # the reader rejects control characters here
        node = loader.get_single_node()
        if node is None:
            return None
        _check_node_graph(node, label)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{label}: not valid YAML: {one_line(exc)}") from None
    except RecursionError:
        raise ScenarioError(f"{label}: the YAML is nested too deeply (more than {MAX_YAML_DEPTH} levels); "
                            "a scenario needs about 6") from None
    except (ValueError, TypeError, OverflowError) as exc:  # a scalar PyYAML cannot construct
        if isinstance(exc, ScenarioError):
            raise
        raise ScenarioError(f"{label}: not valid YAML: {one_line(exc)}") from None
    finally:
        if loader is not None:
            loader.dispose()
