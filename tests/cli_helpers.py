"""Running the command line inside a test: ``run(argv, capsys) -> (exit code, stdout, stderr)``."""
from __future__ import annotations

import pytest

from hybrid_vo.cli import main


def run(argv, capsys):
    """``hybrid-vo ARGV`` in this process: its exit status and what it printed."""
    with pytest.raises(SystemExit) as ei:
        main(argv)
    out = capsys.readouterr()
    return ei.value.code or 0, out.out, out.err
