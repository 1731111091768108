"""Sizes a reader can hold: no module of the package over 400 lines, no function of the package
or the baselines over 60 lines (decorators, signature and docstring included)."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 60


def _long_functions(path: Path, limit: int) -> list[str]:
    """'name (N lines)' of every function of ``path`` longer than ``limit`` lines, at its line."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            if n > limit:
                out.append(f"{path.name}:{node.lineno} {node.name} ({n} lines)")
    return out


def test_the_reader_counts_a_long_function(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(70))
    (tmp_path / "m.py").write_text(f"def f():\n{body}\n\n\ndef g():\n    return 1\n")
    assert _long_functions(tmp_path / "m.py", 60) == ["m.py:1 f (71 lines)"]


def test_no_module_of_the_package_is_over_400_lines():
    files = sorted((ROOT / "hybrid_vo").rglob("*.py"))
    assert len(files) > 100
    long = [f"{p.relative_to(ROOT)} ({n} lines)" for p in files
            if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES]
    assert long == []


def test_no_function_of_the_package_or_the_baselines_is_over_60_lines():
    files = sorted((ROOT / "hybrid_vo").rglob("*.py")) + sorted((ROOT / "baselines").rglob("*.py"))
    long = [f"{p.parent.relative_to(ROOT)}/{s}" for p in files for s in _long_functions(p, MAX_FUNCTION_LINES)]
    assert long == []
