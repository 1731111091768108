"""tools/report_hybrid.py --calibrate refuses the paper's test split, as ``hybrid-vo calibrate``."""
from __future__ import annotations


def test_calibrate_refuses_its_default_test_split(load_tool, tmp_path, capsys):
    """--seqs defaults to the test split (the report's worlds): --calibrate without training
    worlds exits 2 naming them, before any world is made."""
    tool = load_tool("report_hybrid")
    assert tool.main(["--calibrate", "--frames", "16", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "03, 04, 05, 06, 07, 10 belong to the test split" in err and "--allow-test-split" in err
    assert not (tmp_path / "o").exists()
