"""The package's import graph: no cycles between packages or between modules.

Every ``import`` / ``from ... import`` of a ``hybrid_vo`` module counts, at the top of a module or
inside a function (a function-level import is a dependency all the same). A package is
``hybrid_vo.<name>``; the top-level modules (``hybrid_vo.pipeline``, ``hybrid_vo.config``, ...) are
each their own node.
"""
from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "hybrid_vo"


def _modules() -> dict[str, Path]:
    out = {}
    for p in PACKAGE.rglob("*.py"):
        parts = p.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def _imports(path: Path, name: str, modules: dict) -> set[str]:
    """The hybrid_vo modules ``path`` imports (``from pkg import submodule`` names the submodule)."""
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for a in node.names:
                out.add(f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod)
    return {m for m in out if m in modules and m != name}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan), each sorted."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def _graphs():
    modules = _modules()
    mod_graph = {m: _imports(p, m, modules) for m, p in modules.items()}

    def node(m):
        parts = m.split(".")
        return ".".join(parts[:2])

    pkg_graph: dict[str, set[str]] = {}
    for m, deps in mod_graph.items():
        pkg_graph.setdefault(node(m), set()).update(node(d) for d in deps if node(d) != node(m))
    return mod_graph, pkg_graph


def test_the_graph_reader_sees_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_between_modules():
    mod_graph, _ = _graphs()
    assert len(mod_graph) > 100                      # the reader found the package
    assert _cycles(mod_graph) == []


def test_no_import_cycle_between_packages():
    _, pkg_graph = _graphs()
    assert "hybrid_vo.road" in pkg_graph and "hybrid_vo.odometry" in pkg_graph["hybrid_vo.pipeline"]
    # the layers: file formats know nothing of datasets, and the synthetic world writes them
    # without the datasets that read them back (datasets.factory opens the synthetic world)
    assert "hybrid_vo.synth" in pkg_graph["hybrid_vo.datasets"]
    assert not pkg_graph["hybrid_vo.io"] - {"hybrid_vo.errors"}
    assert _cycles(pkg_graph) == []
