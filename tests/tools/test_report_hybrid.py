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


def test_the_report_names_the_baselines_camera(load_tool):
    tool = load_tool("report_hybrid")
    cam = {"height_m": 1.65, "pitch_rad": 0.0, "from": "road"}
    rows = {s: {"path_length_m": 120.0, "methods": {"baseline": {"t_rel": t, "r_rel": 1.0, "camera": cam},
                                                    "fused": {"t_rel": 2.0, "r_rel": 0.5}}}
            for s, t in (("03", 4.0), ("04", 6.0))}
    text, agg = tool.format_report(rows, ["baseline", "fused"])
    assert "baseline: the road stream's camera, height 1.65 m, pitch 0.000 rad" in text
    assert text.count("baseline: the") == 1 and agg["mean"]["baseline"]["t_rel"] == 5.0
    rows["04"]["methods"]["baseline"]["camera"] = {"height_m": 1.7, "pitch_rad": -0.03, "from": "paper"}
    assert tool.baseline_notes(rows) == ["baseline: the paper's VISO2-M camera, height 1.70 m, pitch -0.030 rad",
                                         "baseline: the road stream's camera, height 1.65 m, pitch 0.000 rad"]
