"""The layers of docs/architecture.md (Layers), checked on the import graph of the project.

Every module under ``pipeline/`` and ``server/`` is parsed with ``ast`` (nothing is
imported). Its imports of project modules are the absolute ones (``import a.b``,
``from a.b import c``: module ``a.b.c`` when ``c`` is a module, else ``a.b``) and the
relative ones resolved against its package, those inside functions included. An import is
at module level unless it sits in a function (run when the function is called) or under
``if TYPE_CHECKING:`` (never run); only module-level imports run when a module is first
imported, so only they can form an import cycle that fails. Importing ``a.b.c`` also runs
the packages ``a`` and ``a.b`` first; the graph leaves those implicit edges out (package
``__init__`` modules import little).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pipeline", "server")
MAX_LINES = 600
"""Longest module file (lines). The longest today is server/api/schemas.py (535)."""
STAGE_PACKAGE = "pipeline.stages"
SERVER_LAYERS = (
    "server.core",
    "server.catalog",
    "server.jobs",
    "server.review",
    "server.api",
    "server.cli",
)


@dataclass(frozen=True)
class Import:
    """One import of a project module by another: where it is and whether it runs when the
    importing module is imported (``module_level``)."""

    source: str
    target: str
    line: int
    module_level: bool

    def __str__(self) -> str:
        where = "" if self.module_level else " (inside a function or TYPE_CHECKING)"
        return f"{module_path(self.source)}:{self.line} imports {self.target}{where}"


@cache
def modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the project's packages."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def module_path(name: str) -> str:
    return str(modules()[name].relative_to(ROOT))


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports_of(name: str) -> list[Import]:
    """The project modules ``name`` imports, in the order of its source."""
    path, known = modules()[name], modules()
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: list[Import] = []

    def visit(node: ast.AST, module_level: bool) -> None:
        for child in ast.iter_child_nodes(node):
            runs = module_level and not isinstance(
                child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)
            )
            if isinstance(child, ast.If) and _is_type_checking(child):
                runs = False
            targets: list[str] = []
            if isinstance(child, ast.Import):
                targets = [alias.name for alias in child.names]
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    parts = package.split(".")
                    base = parts[: len(parts) - child.level + 1]
                    origin = ".".join(base + ([child.module] if child.module else []))
                else:
                    origin = child.module or ""
                targets = [
                    f"{origin}.{alias.name}" if f"{origin}.{alias.name}" in known else origin
                    for alias in child.names
                ]
            found.extend(
                Import(name, target, child.lineno, module_level)
                for target in dict.fromkeys(targets)
                if target in known
            )
            visit(child, runs)

    visit(ast.parse(path.read_text(), str(path)), True)
    return found


@cache
def all_imports() -> tuple[Import, ...]:
    return tuple(i for name in modules() for i in imports_of(name) if i.target != i.source)


def in_package(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def cycles(edges: list[Import]) -> list[list[str]]:
    """The import cycles (strongly connected components of more than one module) of
    ``edges``, each as its sorted module names (Tarjan's algorithm, iterative)."""
    graph: dict[str, list[str]] = {name: [] for name in modules()}
    for edge in edges:
        graph[edge.source].append(edge.target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(graph[start]))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, successors = work[-1]
            for successor in successors:
                if successor not in index:
                    index[successor] = low[successor] = len(index)
                    stack.append(successor)
                    on_stack.add(successor)
                    work.append((successor, iter(graph[successor])))
                    break
                if successor in on_stack:
                    low[node] = min(low[node], index[successor])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        found.append(sorted(component))
    return found


def _cycle_report(found: list[list[str]], edges: list[Import]) -> str:
    lines = []
    for component in found:
        members = set(component)
        lines.append("cycle: " + ", ".join(component))
        lines += [
            f"  {edge}" for edge in edges if edge.source in members and edge.target in members
        ]
    return "\n".join(lines)


def test_the_graph_covers_every_module():
    names = modules()
    assert len(names) > 150, sorted(names)
    for name, path in names.items():
        if path.name != "__init__.py":
            assert name.rpartition(".")[0] in names, f"{path}: its folder has no __init__.py"
    assert any(i.target == "pipeline.stage" for i in all_imports())
    assert any(not i.module_level for i in all_imports())  # imports inside functions seen


def test_pipeline_never_imports_server():
    wrong = [
        str(i)
        for i in all_imports()
        if in_package(i.source, "pipeline") and in_package(i.target, "server")
    ]
    assert not wrong, "pipeline/ must not import server/:\n" + "\n".join(wrong)


def test_no_import_cycle_at_module_level():
    edges = [i for i in all_imports() if i.module_level]
    found = cycles(edges)
    assert not found, _cycle_report(found, edges)


def test_no_import_cycle_even_through_imports_inside_functions():
    """Imports inside functions may break a cycle at import time, but none does today: a
    new one needs a reason (move the shared code to a module both can import instead)."""
    edges = list(all_imports())
    found = cycles(edges)
    assert not found, _cycle_report(found, edges)


def stage_modules() -> set[str]:
    """The modules of pipeline/stages that are a stage: those that define ``run``."""
    names = set()
    for name, path in modules().items():
        if in_package(name, STAGE_PACKAGE) and name != STAGE_PACKAGE:
            tree = ast.parse(path.read_text())
            if any(isinstance(node, ast.FunctionDef) and node.name == "run" for node in tree.body):
                names.add(name)
    return names


def test_stages_share_modules_instead_of_borrowing_from_one_another():
    stages = stage_modules()
    assert {"pipeline.stages.crop", "pipeline.stages.validate"} <= stages
    wrong = [str(i) for i in all_imports() if i.source in stages and i.target in stages]
    assert not wrong, (
        "a stage imports another stage; move what they share to a shared "
        "module (pipeline/stages/chips.py, cameras.py, dems.py...):\n" + "\n".join(wrong)
    )
    upward = [
        str(i)
        for i in all_imports()
        if in_package(i.source, STAGE_PACKAGE) and in_package(i.target, "pipeline.pipelines")
    ]
    assert not upward, "stages must not import the pipelines made of them:\n" + "\n".join(upward)


def test_server_layers():
    """``server.core`` imports no other part of the server; only ``server.cli`` imports
    ``server.api``, whose routers import no other router (they share ``server.api.deps``);
    nothing imports ``server.cli``."""
    layer_of = {
        name: next((layer for layer in SERVER_LAYERS if in_package(name, layer)), None)
        for name in modules()
    }
    wrong = []
    for i in all_imports():
        source, target = layer_of[i.source], layer_of[i.target]
        if in_package(i.source, "server.api.routers") and in_package(
            i.target, "server.api.routers"
        ):
            wrong.append(str(i))
        if source == target or target is None:
            continue
        if (
            source == "server.core"
            or target == "server.cli"
            or (target == "server.api" and source != "server.cli")
        ):
            wrong.append(str(i))
    assert not wrong, "\n".join(wrong)


def test_every_module_is_short_enough():
    lengths = {name: len(path.read_text().splitlines()) for name, path in modules().items()}
    longest = max(lengths, key=lengths.get)
    long = [
        f"{module_path(name)}: {count} lines"
        for name, count in lengths.items()
        if count > MAX_LINES
    ]
    assert not long, f"modules longer than {MAX_LINES} lines (split them):\n" + "\n".join(long)
    assert lengths[longest] > MAX_LINES // 2, (longest, lengths[longest])  # all files counted
