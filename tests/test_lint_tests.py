"""A lint of the test suite itself: assertions that cannot fail and tests that assert nothing.

Three patterns are flagged, each as ``file:line: message``:

- an ``assert_*`` call (``np.testing.assert_allclose`` and the like) as an operand of
  ``and`` / ``or``: it returns None, so what follows ``and`` never runs;
- ``assert (a, b)`` on a non-empty tuple, which is always true;
- a ``test_*`` function whose own body (with-blocks, loops and nested functions included;
  helper calls are not followed) has no ``assert`` statement, no ``pytest.raises`` /
  ``pytest.warns`` / ``pytest.approx`` / ``pytest.fail``, and no call whose name starts with
  ``assert`` / ``check`` / ``_assert`` / ``_check``.
"""
from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parent

# call names that count as an assertion inside a test function
ASSERTING_PREFIXES = ("assert", "check", "_assert", "_check")
# pytest helpers that fail the test or check a value
PYTEST_CHECKS = frozenset({"raises", "warns", "approx", "fail", "deprecated_call"})

# Test functions that legitimately assert through something the lint cannot see, as
# "path relative to tests/::function": why. Prefer naming the helper assert_*/check_*.
ALLOWLIST: dict[str, str] = {}


def call_name(node: ast.Call) -> str:
    """The called name: ``f`` for ``f(...)``, ``attr`` for ``a.b.attr(...)``, else ''."""
    func = node.func
    if isinstance(func, ast.Name):
        return func.id
    if isinstance(func, ast.Attribute):
        return func.attr
    return ""


def is_pytest_check(node: ast.AST) -> bool:
    """``pytest.raises`` / ``pytest.warns`` / ... (called or not, e.g. as a decorator arg)."""
    return (isinstance(node, ast.Attribute) and node.attr in PYTEST_CHECKS
            and isinstance(node.value, ast.Name) and node.value.id == "pytest")


def is_asserting(node: ast.AST) -> bool:
    """Whether one node asserts: an assert statement, a pytest check, an assert*/check* call."""
    if isinstance(node, ast.Assert) or is_pytest_check(node):
        return True
    return isinstance(node, ast.Call) and call_name(node).startswith(ASSERTING_PREFIXES)


def collected_tests(tree: ast.Module) -> list[ast.FunctionDef | ast.AsyncFunctionDef]:
    """The module's test* functions and methods of its classes (not nested ones)."""
    found = []
    for node in tree.body:
        members = node.body if isinstance(node, ast.ClassDef) else [node]
        found += [f for f in members if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
                  and f.name.startswith("test")]  # pytest's rule
    return found


def lint_source(source: str, filename: str) -> list[str]:
    """The problems found in one test module's source, as 'filename:line: message'."""
    tree = ast.parse(source, filename=filename)
    problems = []
    for node in ast.walk(tree):
        asserts = [call_name(v) for v in getattr(node, "values", ())
                   if isinstance(v, ast.Call) and call_name(v).startswith("assert_")]
        if isinstance(node, ast.BoolOp) and asserts:
            problems.append(f"{filename}:{node.lineno}: {', '.join(asserts)}(...) joined by "
                            f"'{type(node.op).__name__.lower()}' returns None, so what follows "
                            "never runs: make each its own assertion")
        if isinstance(node, ast.Assert) and isinstance(node.test, ast.Tuple) and node.test.elts:
            problems.append(f"{filename}:{node.lineno}: assert on a non-empty tuple is always true")
    for fn in collected_tests(tree):
        if f"{filename}::{fn.name}" in ALLOWLIST:
            continue
        if not any(is_asserting(n) for stmt in fn.body for n in ast.walk(stmt)):
            problems.append(f"{filename}:{fn.lineno}: {fn.name} asserts nothing (no assert, "
                            "pytest.raises/warns/approx or assert*/check* call)")
    return sorted(problems, key=lambda p: int(p.split(":")[1]))


def lint_tests(root: Path = TESTS) -> list[str]:
    """The problems in every tests/**/*.py, paths relative to ``root``."""
    return [p for path in sorted(root.rglob("*.py"))
            for p in lint_source(path.read_text(), path.relative_to(root).as_posix())]


def test_the_suite_has_no_vacuous_assertions():
    problems = lint_tests()
    assert not problems, "vacuous or missing assertions:\n" + "\n".join(problems)


def test_the_allowlist_names_existing_test_functions():
    """An allowlisted test that was renamed or removed leaves a stale entry: flag it."""
    for key in ALLOWLIST:
        path, name = key.split("::")
        tree = ast.parse((TESTS / path).read_text())
        assert name in {f.name for f in collected_tests(tree)}, f"stale allowlist entry {key}"


BROKEN = '''\
import numpy as np
import pytest


def test_and_joined():
    np.testing.assert_allclose(1, 1) and np.testing.assert_array_equal(2, 3)


def test_tuple():
    x = 1
    assert (x == 2, "x is two")


def test_nothing():
    with open(__file__) as f:
        for line in f:
            helper(line)


class TestThing:
    def test_method_without_assertion(self):
        pass
'''

CLEAN = '''\
import numpy as np
import pytest
from numpy.testing import assert_equal


def test_plain():
    with open(__file__):
        for _ in range(2):
            assert 1 and 2


def test_raises():
    with pytest.raises(ValueError):
        int("x")


def test_approx():
    x = 0.1 + 0.2 == pytest.approx(0.3) or None
    assert x


def test_helpers():
    check_thing(1)
    _assert_other(2)
    assert_equal(1, 1)


def test_nested():
    def inner():
        assert True
    inner()


def helper_not_a_test():
    pass


def test_ok_or():
    np.testing.assert_allclose(1, 1)
    assert np.all([1]) or False
'''


def test_the_lint_flags_each_broken_pattern_with_its_line():
    problems = lint_source(BROKEN, "sample.py")
    assert [p.split(":", 2)[1] for p in problems] == ["6", "11", "14", "21"]
    assert all(p.startswith("sample.py:") for p in problems)
    assert "assert_allclose, assert_array_equal(...) joined by 'and'" in problems[0]
    assert "non-empty tuple" in problems[1]
    assert "test_nothing asserts nothing" in problems[2]
    assert "test_method_without_assertion asserts nothing" in problems[3]


def test_the_lint_passes_honest_tests():
    assert lint_source(CLEAN, "clean.py") == []


def test_the_allowlist_exempts_by_path_and_name(monkeypatch):
    monkeypatch.setitem(ALLOWLIST, "sample.py::test_nothing", "asserts through a fixture")
    problems = lint_source(BROKEN, "sample.py")
    assert not any("test_nothing" in p for p in problems)
    assert any("test_method_without_assertion" in p for p in problems)
