"""The command line stays instant and the tests stay clean: ``import hybrid_vo.cli`` (what
``hybrid-vo --help`` runs) imports no heavy library, every command is listed, and no test
imports tools/ or patches sys.path (tests/ is on the path through pyproject's pythonpath)."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "numpy", "cv2", "matplotlib", "open3d", "gtsam", "scipy")


def test_cli_import_loads_no_heavy_library():
    code = ("import sys, hybrid_vo.cli; "
            f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == ""


def test_help_lists_the_commands(capsys):
    from hybrid_vo.cli import main

    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for cmd in ("compare", "eval", "report", "calibrate", "synth", "depth", "map", "train"):
        assert re.search(rf"^\s+{cmd}\s", out, re.M), cmd
    with pytest.raises(SystemExit):
        main(["eval", "--help"])
    out = capsys.readouterr().out
    assert re.search(r"^\s+depth\s", out, re.M) and re.search(r"^\s+flow\s", out, re.M)


def test_no_test_imports_tools_or_patches_sys_path():
    pattern = re.compile(r"^\s*(from tools[. ]|import tools\b)|sys\.path\.(insert|append)", re.M)
    bad = [str(p.relative_to(TESTS)) for p in TESTS.rglob("*.py") if pattern.search(p.read_text())]
    assert bad == []
