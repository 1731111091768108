"""Every command's --help renders its text as written (no markup turning "A:B:" into an emoji)."""
from __future__ import annotations

import pytest

from hybrid_vo.cli import main


@pytest.mark.parametrize("cmd", [["eval"], ["compare"], ["map"], ["depth"], ["synth"], ["train", "depth"]])
def test_help_is_plain_text(cmd, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*cmd, "--help"])
    out = capsys.readouterr().out
    assert exc.value.code == 0
    assert "🅱" not in out and all(ord(c) < 0x2500 for c in out), out


def test_eval_help_keeps_the_frames_text(capsys):
    with pytest.raises(SystemExit):
        main(["eval", "--help"])
    assert "A:B: score ground-truth frames A..B-1" in " ".join(capsys.readouterr().out.split())
