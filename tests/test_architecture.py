"""The package's shape: no import cycle among its modules, no module over MAX_LINES lines, no module
reaching into another module's private (underscore) names, and a top level of a few modules beside its
sub-packages.

The import graph has an edge for every ``import`` or ``from ... import`` of a cdpr_cosim module, at module
level, inside a function (a function-level import is still a dependency) or under ``if TYPE_CHECKING:`` (an
annotation is a dependency too: a cycle through one is a cycle in the design). ``from package import name``
is an edge to the submodule ``package.name`` when there is one, else to the package.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent.parent / "cdpr_cosim"
PACKAGE = PACKAGE_DIR.name
MAX_LINES = 500
#: the most modules the package's top level may have beside its sub-packages (``__init__`` not counted)
MAX_TOP_LEVEL_MODULES = 8

# Known violations (a place to list one while its fix is on the way; all empty now).
#: import cycles tolerated: a strongly connected component within one of these sets (none left)
KNOWN_CYCLES: list[frozenset[str]] = []
#: modules tolerated over MAX_LINES lines (none left)
KNOWN_LONG_MODULES: frozenset[str] = frozenset()
#: (importing module, private name it uses) tolerated (none left)
KNOWN_PRIVATE_ACCESS: frozenset[tuple[str, str]] = frozenset()


@cache
def modules() -> dict[str, Path]:
    """Every module of the package by dotted name (a package by its own name, for its __init__.py)."""
    out = {}
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


@cache
def tree(name: str) -> ast.Module:
    return ast.parse(modules()[name].read_text(), str(modules()[name]))


def _base(name: str, node: ast.ImportFrom) -> str:
    """The absolute module name of ``from <node.module> import ...`` inside module ``name``."""
    if not node.level:
        return node.module or ""
    package = name.split(".") if modules()[name].name == "__init__.py" else name.split(".")[:-1]
    package = package[:len(package) - (node.level - 1)]
    return ".".join(package + ([node.module] if node.module else []))


def _runtime_nodes(module: ast.Module):  # noqa: ANN202
    """Every node of the module except those inside an ``if TYPE_CHECKING:`` block."""
    stack: list[ast.AST] = [module]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            test = child.test if isinstance(child, ast.If) else None
            if test is not None and "TYPE_CHECKING" in ast.unparse(test):
                stack.extend(child.orelse)
                continue
            stack.append(child)


def _all_nodes(module: ast.Module):  # noqa: ANN202
    """Every node of the module, ``if TYPE_CHECKING:`` blocks included."""
    return ast.walk(module)


def imports(name: str) -> dict[str, set[str]]:
    """The package modules that module ``name`` imports -> the names it takes from each (``*`` for the
    module itself)."""
    known = modules()
    out: dict[str, set[str]] = {}
    for node in _all_nodes(tree(name)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in known:
                    out.setdefault(alias.name, set()).add("*")
        elif isinstance(node, ast.ImportFrom):
            base = _base(name, node)
            for alias in node.names:
                if f"{base}.{alias.name}" in known:
                    out.setdefault(f"{base}.{alias.name}", set()).add("*")
                elif base in known:
                    out.setdefault(base, set()).add(alias.name)
    return out


def import_cycles() -> list[frozenset[str]]:
    """The strongly connected components of the import graph with more than one module (Tarjan)."""
    graph = {m: sorted(imports(m)) for m in modules()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[frozenset[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph[v]:
                components.append(frozenset(component))

    for v in graph:
        if v not in index:
            visit(v)
    return components


def private_access(name: str) -> set[str]:
    """``module._name`` of another package module that module ``name`` uses: imported by name, or read as an
    attribute of the module (dunder names are not private)."""
    known = modules()
    private = lambda attr: attr.startswith("_") and not attr.endswith("__")  # noqa: E731
    found = set()
    aliases: dict[str, str] = {}  # local name -> package module it is bound to
    for node in _runtime_nodes(tree(name)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in known:
                    aliases[alias.asname or alias.name.split(".")[0]] = alias.name if alias.asname else PACKAGE
        elif isinstance(node, ast.ImportFrom):
            base = _base(name, node)
            for alias in node.names:
                if f"{base}.{alias.name}" in known:
                    aliases[alias.asname or alias.name] = f"{base}.{alias.name}"
                elif base in known and base != name and private(alias.name):
                    found.add(f"{base}.{alias.name}")
    for node in _runtime_nodes(tree(name)):
        if isinstance(node, ast.Attribute) and private(node.attr):
            chain, value = [], node.value
            while isinstance(value, ast.Attribute):
                chain.insert(0, value.attr)
                value = value.value
            if isinstance(value, ast.Name) and value.id in aliases:
                target = ".".join([aliases[value.id], *chain])
                if target in known and target != name:
                    found.add(f"{target}.{node.attr}")
    return found


def test_the_import_graph_sees_function_level_and_type_checking_imports() -> None:
    assert "cdpr_cosim.scenario.trajectory" in imports("cdpr_cosim.system.robot_loop")  # inside trajectory_extras
    assert "cdpr_cosim.studies.report" in imports("cdpr_cosim.studies.sweep")  # inside run_sweep
    assert "cdpr_cosim.scenario.schema" in imports("cdpr_cosim.studies.multirate")  # under TYPE_CHECKING


def test_the_top_level_is_a_few_modules_beside_sub_packages() -> None:
    top = sorted(p.stem for p in PACKAGE_DIR.glob("*.py") if p.stem != "__init__")
    assert len(top) <= MAX_TOP_LEVEL_MODULES, top


def test_no_import_cycle() -> None:
    cycles = [sorted(c) for c in import_cycles() if not any(c <= known for known in KNOWN_CYCLES)]
    assert cycles == []


def test_no_module_over_max_lines() -> None:
    long = {name: n for name, path in modules().items()
            if (n := len(path.read_text().splitlines())) > MAX_LINES and name not in KNOWN_LONG_MODULES}
    assert long == {}


def test_no_module_uses_another_modules_private_names() -> None:
    found = {(name, target) for name in modules() for target in private_access(name)}
    assert sorted(found - KNOWN_PRIVATE_ACCESS) == []
