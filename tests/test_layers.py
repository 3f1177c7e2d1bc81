"""The import graph of ``histmuscle`` points one way.

Layers, lowest first; a module may import the modules of its own subpackage (without
cycles) and any lower layer, never a higher one; the subpackages of one layer do not import
each other, except the utilities of layer 0::

    0  maths, jit, resources, io, blas  utilities: import only each other
    1  muscles                          plugins, curves, parameters, registry
    2  model                            body, paths, contact, excitations, symbolic body
    3  simulate                         forward engines, events, results
    4  optimize, collocation,           users of the model and the engines; peers runs
       experiments, peers, viz          other programs (OpenSim) beside ours; viz draws runs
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
    frozenset({"maths", "jit", "resources", "io", "blas"}),
    frozenset({"muscles"}),
    frozenset({"model"}),
    frozenset({"simulate"}),
    frozenset({"optimize", "collocation", "experiments", "peers", "viz"}),
    frozenset({"cli"}),
)


def _module_name(path: Path) -> str:
    parts = ("histmuscle", *path.relative_to(PACKAGE).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _from_base(node: ast.ImportFrom, path: Path, name: str) -> str:
    """The absolute module of ``from <module> import ...`` in module ``name`` at ``path``."""
    base = node.module or ""
    if node.level:
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
        base = ".".join([*anchor, *([base] if base else [])])
    return base


def _private(attr: str) -> bool:
    return attr.startswith("_") and not attr.startswith("__")


def _imports(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """The histmuscle modules ``path`` imports (``from pkg import sub`` counts as ``pkg.sub``
    when ``sub`` is a module)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _from_base(node, path, name)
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


def _private_uses(path: Path, name: str, modules: dict[str, Path]) -> list[str]:
    """Private names of other histmuscle modules that ``path`` uses: ``from mod import _x``,
    and ``alias._x`` where ``alias`` is bound to a histmuscle module by an import."""
    tree = ast.parse(path.read_text(), str(path))
    aliases: set[str] = set()
    found: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            aliases.update(a.asname for a in node.names if a.asname and a.name in modules)
        elif isinstance(node, ast.ImportFrom):
            base = _from_base(node, path, name)
            for a in node.names:
                if f"{base}.{a.name}" in modules:
                    aliases.add(a.asname or a.name)
                elif base in modules and base != name and _private(a.name):
                    found.append(f"{name}:{node.lineno}: from {base} import {a.name}")
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in aliases
            and _private(node.attr)
        ):
            found.append(f"{name}:{node.lineno}: {node.value.id}.{node.attr}")
    return found


def test_no_module_uses_the_private_names_of_another() -> None:
    """A module reaches another module's names through its public API: no ``from mod import
    _name`` and no ``mod._name`` across ``histmuscle`` modules."""
    modules = _modules()
    found = [u for name, path in modules.items() for u in _private_uses(path, name, modules)]
    assert found == []
