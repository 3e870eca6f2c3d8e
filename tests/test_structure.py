"""The house rules of the code, read from the source with ``ast`` (nothing is imported or run):

- no import circle between the library's modules (every import counts, also one inside a function);
- the layers keep their direction: the real capture pipeline never imports the simulator or the synthetic
  data, the metrics never import the fitting, the model imports nothing of the packages built on it;
- no module of ``goatlab/`` or ``ui/`` over 700 lines and no class over 300, except where the README says why;
- every package of the tree is one that ``pyproject.toml`` installs.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MAX_MODULE_LINES = 700
MAX_CLASS_LINES = 300
# Modules or classes allowed past the limits, with the reason the README's layout section gives.
OVERSIZE: dict[str, str] = {}


def module_names(top: Path, package: str) -> dict[str, Path]:
    """Every module under ``top`` by its dotted name (a package by its own name)."""
    names = {}
    for path in sorted(top.rglob("*.py")):
        parts = [package, *path.relative_to(top).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts.pop()
        names[".".join(parts)] = path
    return names


def imported(name: str, path: Path) -> Iterator[str]:
    """The dotted names ``path`` (the module ``name``) imports, also from inside functions; for
    ``from a import b`` both ``a`` and ``a.b``."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            yield module
            yield from (f"{module}.{a.name}" for a in node.names)


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the library modules it imports (itself left out)."""
    return {name: {m for m in imported(name, path) if m in modules and m != name} for name, path in modules.items()}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, edges = work[-1]
            for nxt in edges:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph[nxt]))))
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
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


def test_the_circle_finder_finds_a_circle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert circles(graph) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_in_the_library() -> None:
    found = circles(import_graph(module_names(REPO / "goatlab", "goatlab")))
    assert not found, "import circles: " + "; ".join(" <-> ".join(c) for c in found)


# A package and the packages it must never import (at any depth, also inside a function).
FORBIDDEN = {
    "goatlab.capture": ("goatlab.capture.sim", "goatlab.synth"),
    "goatlab.eval": ("goatlab.fit",),
    "goatlab.model": ("goatlab.template", "goatlab.fit", "goatlab.capture", "goatlab.measure", "goatlab.synth"),
}


def test_layers_import_downward_only() -> None:
    graph = import_graph(module_names(REPO / "goatlab", "goatlab"))
    wrong = [f"{m} imports {dep}" for package, banned in FORBIDDEN.items() for m, deps in graph.items()
             if (m == package or m.startswith(package + ".")) and not m.startswith(banned)
             for dep in deps if dep.startswith(banned)]  # fmt: skip
    assert not wrong, "; ".join(wrong)


def sizes() -> Iterator[tuple[str, int, int]]:
    """(where, lines, limit) of every module and class of goatlab/ and ui/."""
    for top in ("goatlab", "ui"):
        for path in sorted((REPO / top).rglob("*.py")):
            text = path.read_text()
            rel = str(path.relative_to(REPO))
            yield rel, len(text.splitlines()), MAX_MODULE_LINES
            for node in ast.walk(ast.parse(text, rel)):
                if isinstance(node, ast.ClassDef):
                    yield f"{rel}:{node.name}", node.end_lineno - node.lineno + 1, MAX_CLASS_LINES


def test_no_module_or_class_past_its_size() -> None:
    over = [f"{where} ({lines} lines, limit {limit})" for where, lines, limit in sizes()
            if lines > limit and where not in OVERSIZE]  # fmt: skip
    assert not over, "too large: " + ", ".join(over)


def test_every_package_is_installed() -> None:
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    config = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    dirs = {"goatlab": "goatlab", **{k: v for k, v in config.get("package-dir", {}).items()}}
    found = set()
    for package, folder in dirs.items():
        for init in (REPO / folder).rglob("__init__.py"):
            found.add(".".join([package, *init.parent.relative_to(REPO / folder).parts]))
    assert found <= listed, f"packages missing from pyproject.toml: {sorted(found - listed)}"
