"""The layer rule of docs/architecture.md, checked on the code itself.

Every module of ``app`` is parsed (not imported) and each ``import app.X`` it makes is held to
the layer order: a package may import its own layer and those below, never one above. Imports
inside functions count too (a lazy import is still a dependency); those under
``if TYPE_CHECKING:`` do not (they never run). Because each layer is one package, the rule also
rules out cycles between packages; :func:`test_no_cycle_between_packages` says so directly, with
the modules that close the loop.
"""

from __future__ import annotations

import ast
import itertools
from collections.abc import Iterator
from pathlib import Path

import pytest

APP = Path(__file__).resolve().parents[1] / "app"

# bottom first; a unit is a subpackage of app or one of app's top-level modules
LAYERS: tuple[tuple[str, ...], ...] = (
    ("core",),
    ("config", "accel"),
    ("sim",),
    ("control",),
    ("operators",),
    ("devices",),
    ("vision",),
    ("video",),
    ("episode",),
    ("live",),
    ("viz",),
    ("lab",),
    ("experiments",),
    ("api",),
    ("cli", "client", "bridge", "pilot"),
)
LEVEL = {unit: i for i, units in enumerate(LAYERS) for unit in units}


def _unit(module: str) -> str:
    """``app.sim.world`` -> ``sim``; ``app.cli`` -> ``cli``."""
    return module.split(".")[1]


def _module_name(path: Path) -> str:
    rel = path.relative_to(APP.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST, *, top_level_only: bool) -> Iterator[tuple[int, str]]:
    """(line, imported module) for each ``app`` import, skipping ``if TYPE_CHECKING:`` blocks."""

    def visit(node: ast.AST, top: bool) -> Iterator[tuple[int, str]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                for sub in child.orelse:
                    yield from visit(sub, top)
                continue
            if isinstance(child, ast.Import):
                for alias in child.names:
                    if alias.name.startswith("app.") and (top or not top_level_only):
                        yield child.lineno, alias.name
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                mod = child.module
                if (mod == "app" or mod.startswith("app.")) and (top or not top_level_only):
                    if mod == "app":  # from app import accel
                        for alias in child.names:
                            yield child.lineno, f"app.{alias.name}"
                    else:
                        yield child.lineno, mod
            inner = isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            yield from visit(child, top and not inner)

    yield from visit(tree, True)


def _edges(*, top_level_only: bool) -> list[tuple[str, int, str]]:
    """(importing module, line, imported module) over every module of app."""
    out = []
    for path in sorted(APP.rglob("*.py")):
        name = _module_name(path)
        if name == "app":  # the package face: it only switches the compiled core on
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for line, target in _imports(tree, top_level_only=top_level_only):
            out.append((name, line, target))
    return out


def test_every_unit_of_app_has_a_layer() -> None:
    units = {_module_name(p).split(".")[1] for p in APP.rglob("*.py") if p.name != "__init__.py"}
    units |= {p.parent.name for p in APP.glob("*/__init__.py")}
    missing = sorted(u for u in units if u not in LEVEL and u != "static" and u != "data")
    assert not missing, f"add these to LAYERS in {__file__} (and docs/architecture.md): {missing}"


def test_no_package_imports_a_layer_above_it() -> None:
    upward = [
        f"{src} (line {line}) imports {dst}: {_unit(src)} is below {_unit(dst)}"
        for src, line, dst in _edges(top_level_only=False)
        if LEVEL[_unit(dst)] > LEVEL[_unit(src)]
    ]
    assert not upward, "imports that run up the layers:\n" + "\n".join(upward)


def test_core_imports_nothing_else_of_app() -> None:
    outside = [
        f"{src} (line {line}) imports {dst}"
        for src, line, dst in _edges(top_level_only=False)
        if _unit(src) == "core" and _unit(dst) != "core"
    ]
    assert not outside, "\n".join(outside)


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a closed path, or None (depth-first search)."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return [*stack[stack.index(m) :], m]
            if m not in state and (found := dfs(m)):
                return found
        stack.pop()
        state[n] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := dfs(node)):
            return found
    return None


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


@pytest.mark.parametrize("top_level_only", [True, False], ids=["module-level", "with-lazy"])
def test_no_cycle_between_packages(top_level_only: bool) -> None:
    graph: dict[str, set[str]] = {}
    where: dict[tuple[str, str], str] = {}
    for src, line, dst in _edges(top_level_only=top_level_only):
        a, b = _unit(src), _unit(dst)
        if a != b:
            graph.setdefault(a, set()).add(b)
            where.setdefault((a, b), f"{src}:{line} -> {dst}")
    cycle = _cycle(graph)
    assert cycle is None, "packages in a cycle: " + "; ".join(
        where[(a, b)] for a, b in itertools.pairwise(cycle)
    )


WEB_FRAMEWORK = ("fastapi", "starlette")


def _third_party(tree: ast.AST) -> Iterator[tuple[int, str]]:
    """(line, top-level package) of every absolute import, lazy ones too, not TYPE_CHECKING's."""
    for child in ast.iter_child_nodes(tree):
        if isinstance(child, ast.If) and _is_type_checking(child.test):
            for sub in child.orelse:
                yield from _third_party(sub)
            continue
        if isinstance(child, ast.Import):
            yield from ((child.lineno, a.name.split(".")[0]) for a in child.names)
        elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
            yield child.lineno, child.module.split(".")[0]
        yield from _third_party(child)


def test_only_the_web_layer_imports_the_web_framework() -> None:
    """Below app/api nothing knows of FastAPI: the study and the runtime work without a server."""
    found = [
        f"{_module_name(path)} (line {line}) imports {pkg}"
        for path in sorted(APP.rglob("*.py"))
        if _module_name(path) != "app" and LEVEL[_unit(_module_name(path))] < LEVEL["api"]
        for line, pkg in _third_party(ast.parse(path.read_text(encoding="utf-8")))
        if pkg in WEB_FRAMEWORK
    ]
    assert not found, "\n".join(found)
