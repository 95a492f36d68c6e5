"""Servers listen on loopback by default: a static check that no code opens a Meshcat on every interface.

Drake's ``Meshcat()`` with no parameters (or ``MeshcatParams()`` with no ``host``) listens on
``*``. The run-time check (``ss``-style, on the real sockets) is in tests/test_visualization.py and
tests/test_sweep.py; this test catches a new call site before it ships, in the package, the
benchmarks, the examples and the tests themselves.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted(p for d in ("magdrake", "benchmarks", "examples", "tests") for p in (ROOT / d).rglob("*.py"))


def _meshcat_calls_without_host(tree: ast.AST):
    """Yield (line, text) of ``Meshcat(...)`` / ``MeshcatParams(...)`` calls that do not set a host.

    ``p = MeshcatParams()`` followed by ``p.host = ...`` in the same scope sets it too.
    """
    scopes = [n for n in ast.walk(tree) if isinstance(n, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef))]
    host_set = set()  # (scope id, variable name) pairs whose .host is assigned
    params_var = {}  # id of a MeshcatParams() call -> (scope id, variable it is assigned to)
    for scope in scopes:
        for n in ast.walk(scope):
            if isinstance(n, ast.Assign):
                for t in n.targets:
                    if isinstance(t, ast.Attribute) and t.attr == "host" and isinstance(t.value, ast.Name):
                        host_set.add((id(scope), t.value.id))
                    if isinstance(t, ast.Name) and isinstance(n.value, ast.Call):
                        params_var.setdefault(id(n.value), (id(scope), t.id))
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        name = node.func.id if isinstance(node.func, ast.Name) else getattr(node.func, "attr", None)
        if name == "MeshcatParams":
            if not any(k.arg == "host" for k in node.keywords) and params_var.get(id(node)) not in host_set:
                yield node.lineno, "MeshcatParams() without host="
        elif name == "Meshcat":
            if not node.args and not node.keywords:
                yield node.lineno, "Meshcat() with no parameters"
            elif node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, int):
                yield node.lineno, "Meshcat(port) with no host"


def test_the_checker_catches_the_wide_defaults():
    bad = ast.parse("from pydrake.geometry import Meshcat, MeshcatParams\n"
                    "a = Meshcat()\nb = Meshcat(7001)\nc = MeshcatParams()\nd = Meshcat(MeshcatParams(port=1))\n")
    assert [line for line, _ in _meshcat_calls_without_host(bad)] == [2, 3, 4, 5]
    good = ast.parse("a = Meshcat(MeshcatParams(host='127.0.0.1'))\nb = Meshcat(params)\n"
                     "def f(h):\n    p = MeshcatParams()\n    p.host = h\n    return Meshcat(p)\n")
    assert list(_meshcat_calls_without_host(good)) == []


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_meshcat_on_every_interface(path):
    if path.name == Path(__file__).name:
        return  # this file holds the bad examples on purpose
    found = list(_meshcat_calls_without_host(ast.parse(path.read_text(encoding="utf-8"), str(path))))
    assert not found, f"{path.relative_to(ROOT)}: " + "; ".join(f"line {n}: {t}" for n, t in found) + \
        " listens on every interface; use magdrake.systems.visualization.open_meshcat() or " \
        "MeshcatParams(host='127.0.0.1')"
