"""Layering rules, checked on the source (ast, nothing imported).

- The subpackages (and top-level modules) of ``usdinteract`` import each other
  without cycles, counting imports inside functions too: a lazy import still
  ties the two packages together.
- The computation packages never import the I/O ones (``usd``, ``preview``):
  reading and writing stages is the API's job, e.g. ``api.connect``.
- No module imports another package's underscore names.
- ``cli.py`` goes through the API: of the project it imports only ``api`` and
  ``errors``.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "usdinteract"


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def is_package(path: Path) -> bool:
    return path.name == "__init__.py"


MODULES: dict[str, Path] = {module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def imports(path: Path) -> Iterator[tuple[str, str | None, int]]:
    """(imported module, imported name or None, line) for every import statement of a file, nested ones too.

    ``from X import a`` yields module ``X.a`` when that is a module of the
    project (a submodule import), else module ``X`` with name ``a``.
    """
    mod = module_name(path) if path.is_relative_to(PKG) else ""
    package = mod if is_package(path) else mod.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, None, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                src = ".".join(base + ([node.module] if node.module else []))
            else:
                src = node.module or ""
            for a in node.names:
                sub = f"{src}.{a.name}"
                if sub in MODULES:
                    yield sub, None, node.lineno
                else:
                    yield src, a.name, node.lineno


def unit_of(mod: str) -> str | None:
    """The layering unit of a project module: ``usdinteract.<subpackage or top-level module>``."""
    parts = mod.split(".")
    if parts[0] != "usdinteract" or len(parts) < 2:
        return None
    return ".".join(parts[:2])


def unit_graph() -> dict[str, dict[str, list[str]]]:
    """unit -> {imported unit: ["module:line", ...]} over every project module but the root ``__init__``."""
    graph: dict[str, dict[str, list[str]]] = {}
    for mod, path in MODULES.items():
        src = unit_of(mod)
        if src is None:
            continue
        graph.setdefault(src, {})
        for target, _, line in imports(path):
            dst = unit_of(target)
            where = f"{mod}:{line}"
            if dst is not None and dst != src and target != "usdinteract" and where not in graph[src].get(dst, []):
                graph[src].setdefault(dst, []).append(where)
    return graph


def find_cycle(graph: dict[str, dict[str, list[str]]]) -> list[str] | None:
    """One cycle of ``graph`` as a node list (first node repeated at the end), or None."""
    state: dict[str, int] = {}  # 1 on the DFS stack, 2 done
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, {})):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                found = visit(m)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def test_graph_helpers_find_a_cycle() -> None:
    assert find_cycle({"a": {"b": []}, "b": {"c": []}, "c": {}}) is None
    assert find_cycle({"a": {"b": []}, "b": {"c": []}, "c": {"a": []}}) == ["a", "b", "c", "a"]


def test_the_import_graph_sees_the_known_edges() -> None:
    graph = unit_graph()
    assert "usdinteract.usd" in graph["usdinteract.api"]
    assert "usdinteract.connect" in graph["usdinteract.usd"]  # connectivity_io reads into a ConnectivityTable


def test_no_import_cycle_between_subpackages() -> None:
    graph = unit_graph()
    cycle = find_cycle(graph)
    if cycle:
        steps = [f"{a} -> {b} ({', '.join(graph[a][b][:3])})" for a, b in zip(cycle, cycle[1:], strict=False)]
        raise AssertionError("import cycle between subpackages:\n  " + "\n  ".join(steps))


COMPUTATION = ("actions", "motion", "patches", "connect", "compose")
IO = ("usd", "preview")


def test_computation_packages_do_not_import_io_packages() -> None:
    graph = unit_graph()
    bad = [f"{src} -> {dst} ({', '.join(graph[src][dst][:3])})"
           for src in (f"usdinteract.{p}" for p in COMPUTATION)
           for dst in (f"usdinteract.{p}" for p in IO) if dst in graph.get(src, {})]
    assert not bad, "\n".join(bad)


def package_of(mod: str) -> str:
    """The package a project module belongs to (a package belongs to itself)."""
    path = MODULES.get(mod)
    return mod if path is not None and is_package(path) else mod.rpartition(".")[0]


def _private(part: str) -> bool:
    return part.startswith("_") and not part.startswith("__")


def test_no_module_imports_another_packages_underscore_names() -> None:
    files = [*MODULES.values(), *sorted((ROOT / "tests").glob("*.py")), *sorted((ROOT / "benchmarks").glob("*.py")),
             *sorted((ROOT / "examples").rglob("*.py"))]
    bad = []
    for path in files:
        own = package_of(module_name(path)) if path.is_relative_to(PKG) else None  # tests etc.: no package
        for target, name, line in imports(path):
            if unit_of(target) is None or package_of(target) == own:
                continue
            if any(_private(p) for p in [*target.split(".")[1:], *([name] if name else [])]):
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {target}{'.' + name if name else ''}")
    assert not bad, "private names imported across packages:\n  " + "\n  ".join(bad)


def test_cli_goes_through_the_api() -> None:
    allowed = {"usdinteract.api", "usdinteract.errors"}
    used = {(t, line) for t, _, line in imports(PKG / "cli.py") if unit_of(t) is not None}
    bad = sorted(f"cli.py:{line} imports {t}" for t, line in used if t not in allowed)
    assert not bad, "\n".join(bad)
