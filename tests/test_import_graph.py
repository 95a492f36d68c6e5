"""The import graph of ``magdrake``: no cycles, and the layers import only downwards.

Every ``import`` / ``from ... import`` statement of every module counts, at module level and
inside functions (a lazy import still ties the two modules together).  Layers:

* models (``magdrake.models``): pure numerics; imports nothing else of magdrake.
* plant (``magdrake.plant``): MultibodyPlant builders; imports only models.
* config (the scenario dataclasses, their fields and their loader): imports neither plant nor
  systems (nor the builders above them).

And no module is over MAX_MODULE_LINES lines, but the single-algorithm ones in LONG_MODULES.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "magdrake"
CONFIG = {"magdrake.scenario", "magdrake.rod_config", "magdrake.config_fields", "magdrake.scenario_io",
          "magdrake.environment_anatomy", "magdrake.pose_config", "magdrake.environment_config",
          "magdrake.robot_config", "magdrake.actuator_config", "magdrake.tracking_config", "magdrake.drake_config"}
#: Config packages: every module in them is config.
CONFIG_PACKAGES = ("magdrake.scenario_io",)


def _is_config(module: str) -> bool:
    return module in CONFIG or any(module.startswith(p + ".") for p in CONFIG_PACKAGES)


def _modules(package: Path) -> dict[str, Path]:
    out = {}
    for f in sorted(package.rglob("*.py")):
        parts = f.relative_to(package.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = f
    return out


def _imported(module: str, path: Path, node: ast.AST) -> list[str]:
    """Candidate module names an import statement names (the module and module.name)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if node.level:
        base = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module or ""
    return [target] + [f"{target}.{a.name}" for a in node.names]


def import_graph(package: Path = PACKAGE) -> dict[str, set[str]]:
    """{module: modules of the package it imports}, every import statement included."""
    mods = _modules(package)
    top = package.name
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            for t in _imported(m, f, node):
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                # a package's own __init__ and the top-level package are not edges
                if t and t != m and t != top and not m.startswith(t + "."):
                    edges[m].add(t)
    return edges


def find_cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index, low, on, stack, out, n = {}, {}, set(), [], [], 0
    for root in edges:
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = n
        n += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = n
                    n += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def _in(module: str, layer: str) -> bool:
    return module == layer or module.startswith(layer + ".")


@pytest.fixture(scope="module")
def graph():
    return import_graph()


def test_the_checker_sees_relative_and_lazy_imports(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .sub import b\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    from ..a import x\n")
    (pkg / "c.py").write_text("import pkg.sub.b\n")
    edges = import_graph(pkg)
    assert edges["pkg.a"] == {"pkg.sub", "pkg.sub.b"}  # importing pkg.sub.b runs pkg/sub/__init__.py
    assert edges["pkg.sub.b"] == {"pkg.a"}
    assert edges["pkg.c"] == {"pkg.sub.b"}
    assert find_cycles(edges) == [["pkg.a", "pkg.sub.b"]]


def test_no_import_cycles(graph):
    cycles = find_cycles(graph)
    assert not cycles, "import cycles:\n" + "\n".join(
        "; ".join(f"{a} -> {b}" for a in c for b in sorted(graph[a]) if b in c) for c in cycles)


def _violations(graph, source, allowed):
    return sorted(f"{m} -> {t}" for m, ts in graph.items() if source(m) for t in ts if not allowed(t))


def test_models_import_only_models(graph):
    bad = _violations(graph, lambda m: _in(m, "magdrake.models"), lambda t: _in(t, "magdrake.models"))
    assert not bad, "models/ must import only models/:\n" + "\n".join(bad)


def test_plant_imports_only_models(graph):
    bad = _violations(graph, lambda m: _in(m, "magdrake.plant"),
                      lambda t: _in(t, "magdrake.models") or _in(t, "magdrake.plant"))
    assert not bad, "plant/ must import only models/:\n" + "\n".join(bad)


def test_config_imports_neither_plant_nor_systems(graph):
    assert CONFIG <= set(graph), CONFIG - set(graph)
    bad = _violations(graph, _is_config, lambda t: _is_config(t) or _in(t, "magdrake.models"))
    assert not bad, "config modules must import only config modules and models/:\n" + "\n".join(bad)


def test_no_private_names_cross_modules(graph):
    """``from magdrake.x import _name`` and ``x._name`` on an imported magdrake module."""
    mods = _modules(PACKAGE)
    bad = []
    for m, f in mods.items():
        tree = ast.parse(f.read_text(), str(f))
        aliases = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                targets = _imported(m, f, node)
                if not targets[0].startswith("magdrake"):
                    continue
                for a, full in zip(node.names, targets[1:]):
                    if full in mods:
                        aliases[a.asname or a.name] = full
                    elif a.name.startswith("_"):
                        bad.append(f"{m}: from {targets[0]} import {a.name}")
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("magdrake") and a.asname:
                        aliases[a.asname] = a.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith("_") and not node.attr.startswith("__")):
                bad.append(f"{m}: {aliases[node.value.id]}.{node.attr}")
    assert not bad, "private names used across modules:\n" + "\n".join(sorted(bad))


def test_benchmarks_have_no_import_cycles():
    """The benchmark scripts import each other by plain module name (run from benchmarks/)."""
    bench = ROOT / "benchmarks"
    names = {f.stem for f in bench.glob("*.py")}
    edges = {n: set() for n in names}
    for f in bench.glob("*.py"):
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import):
                edges[f.stem] |= {a.name for a in node.names if a.name in names}
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module in names:
                edges[f.stem].add(node.module)
    assert not find_cycles(edges), find_cycles(edges)


#: Most lines of one module (``wc -l``): one concept per module.
MAX_MODULE_LINES = 600

#: Modules allowed above MAX_MODULE_LINES, with the reason.  Only shrink this set.
LONG_MODULES = {
    # One algorithm each (a pipeline whose steps share the voxel grid and its bookkeeping).
    "magdrake/models/anatomy/centerline_extraction.py": "one algorithm: TEASAR medial tree and its refinement",
    "magdrake/models/anatomy/voxel_lumen.py": "one algorithm: the voxelised lumen (capped / inside / cavity)",
}


def test_modules_are_at_most_600_lines():
    lines = {f.relative_to(ROOT).as_posix(): len(f.read_text().splitlines()) for f in _modules(PACKAGE).values()}
    assert set(LONG_MODULES) <= set(lines), sorted(set(LONG_MODULES) - set(lines))
    long = {f: n for f, n in lines.items() if n > MAX_MODULE_LINES and f not in LONG_MODULES}
    assert not long, (f"modules over {MAX_MODULE_LINES} lines (split by concept, or add a single-algorithm "
                      "module to LONG_MODULES with its reason):\n"
                      + "\n".join(f"{f}: {n}" for f, n in sorted(long.items())))
