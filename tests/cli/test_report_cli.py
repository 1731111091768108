"""``hybrid-vo report``: a table of compare runs (exit 0, files written), bad input exit 2."""
from __future__ import annotations

import csv
import io
import json

import pytest

from cli_helpers import run


def _runs(tmp_path):
    for seq, t in (("03", 2.0), ("04", 4.0)):
        d = tmp_path / "runs" / seq
        d.mkdir(parents=True)
        (d / "summary.json").write_text(json.dumps({
            "sequence": seq, "frames": [0, 99], "source": "synthetic", "path_length_m": 120.0,
            "methods": {"pnp": {"t_rel": t, "r_rel": 1.0, "ate": 0.5, "fps": 20.0},
                        "fused": {"t_rel": t / 2, "r_rel": 0.5, "ate": 0.25, "fps": 18.0}}}))
    return tmp_path / "runs"


def test_report_prints_table_and_writes_files(tmp_path, capsys):
    out = tmp_path / "rep"
    code, text, err = run(["report", str(_runs(tmp_path)), "--out", str(out)], capsys)
    assert code == 0, err
    assert "| 03 | 03 | 120 | 2.00 | 1.00 |" in text and "| mean | - | - | 3.00 | **1.50** |" in text
    assert {p.name for p in out.iterdir()} == {"report.md", "report.csv", "report.json", "report.png"}
    assert (out / "report.png").read_bytes()[:4] == b"\x89PNG"
    assert json.loads((out / "report.json").read_text())["mean"]["fused"]["ate"] == pytest.approx(0.25)


def test_report_csv_with_chosen_methods_and_metrics(tmp_path, capsys):
    code, text, _ = run(["report", str(_runs(tmp_path)), "--csv", "--methods", "fused", "--metrics", "t_rel"], capsys)
    assert code == 0
    rows = list(csv.DictReader(io.StringIO(text)))
    assert [(r["run"], r["method"], float(r["t_rel"])) for r in rows] == [
        ("03", "fused", 1.0), ("04", "fused", 2.0), ("mean", "fused", 1.5)]


@pytest.mark.parametrize("extra, needle", [(["--metrics", "speed"], "--metrics"),
                                           (["--methods", "road"], "--methods")])
def test_report_bad_options_exit_2(tmp_path, capsys, extra, needle):
    code, _, err = run(["report", str(_runs(tmp_path)), *extra], capsys)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1


def test_report_bad_file_exit_2_naming_it(tmp_path, capsys):
    bad = tmp_path / "summary.json"
    bad.write_text('{"sequence": "05"}')
    code, _, err = run(["report", str(bad)], capsys)
    assert code == 2 and str(bad) in err and "'methods'" in err and len(err.strip().splitlines()) == 1
    code, _, err = run(["report", str(tmp_path / "missing")], capsys)
    assert code == 2 and "missing" in err
