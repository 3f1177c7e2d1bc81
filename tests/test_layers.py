"""The import graph of ``histmuscle`` points one way.

Layers, lowest first; a module may import the modules of its own subpackage (without
cycles) and any lower layer, never a higher one; the subpackages of one layer do not import
each other, except the utilities of layer 0::

    0  maths, jit, resources, io        utilities: import only each other
    1  muscles                          plugins, curves, parameters, registry
    2  model                            body, paths, contact, excitations, symbolic body
    3  simulate                         forward engines, events, results
    4  optimize, collocation,           users of the model and the engines; peers runs
       experiments, peers               other programs (OpenSim) beside ours
    5  cli                              subcommands

Every import statement counts: at module level, inside functions and under
``TYPE_CHECKING``. The graph is checked for cycles between modules and between subpackages.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import histmuscle

PACKAGE = Path(histmuscle.__file__).parent
LAYERS: tuple[frozenset[str], ...] = (
    frozenset({"maths", "jit", "resources", "io"}),
    frozenset({"muscles"}),
    frozenset({"model"}),
    frozenset({"simulate"}),
    frozenset({"optimize", "collocation", "experiments", "peers"}),
    frozenset({"cli"}),
)


def _module_name(path: Path) -> str:
    parts = ("histmuscle", *path.relative_to(PACKAGE).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imports(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """The histmuscle modules ``path`` imports (``from pkg import sub`` counts as ``pkg.sub``
    when ``sub`` is a module)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            targets = [
                f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names
            ]
        else:
            continue
        for t in targets:
            while t and t not in modules:
                t = t.rpartition(".")[0]
            if t.startswith("histmuscle.") and t != name:
                found.add(t)
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(path, name, modules) for name, path in modules.items()}


def _unit(module: str) -> str:
    """The top-level module or subpackage of ``histmuscle`` that ``module`` belongs to."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected component with more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _layer(unit: str) -> int:
    for i, members in enumerate(LAYERS):
        if unit in members:
            return i
    raise AssertionError(f"histmuscle.{unit} is in no layer of {__name__}.LAYERS")


def test_the_parser_sees_known_imports() -> None:
    g = _graph()
    assert "histmuscle.model.body" in g["histmuscle.model.paths"]
    assert "histmuscle.muscles.registry" in g["histmuscle.cli"]  # inside a function
    assert "histmuscle.muscles.hill" in g["histmuscle.muscles"]  # from pkg import module


def test_no_cycle_between_modules() -> None:
    assert _cycles(_graph()) == []


def test_no_cycle_between_subpackages() -> None:
    units: dict[str, set[str]] = {}
    for src, targets in _graph().items():
        units.setdefault(_unit(src), set()).update(
            _unit(t) for t in targets if _unit(t) != _unit(src)
        )
    assert _cycles(units) == []


@pytest.mark.parametrize("unit", sorted({_unit(m) for m in _modules()} - {""}))
def test_imports_point_down_the_layers(unit: str) -> None:
    mine = _layer(unit)
    wrong = sorted(
        f"{src} -> {t}"
        for src, targets in _graph().items()
        if _unit(src) == unit
        for t in targets
        if _unit(t) not in ("", unit) and _layer(_unit(t)) >= max(mine, 1)
    )
    assert wrong == []
