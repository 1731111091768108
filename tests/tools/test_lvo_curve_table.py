"""tools/lvo_curve_table.py --by-steps: the training-length curve from report_lvo reports."""
import json
from pathlib import Path

import pytest

def _report(d: Path, **variants):
    d.mkdir(parents=True)
    res = {v: {"mean_of_sequences": {"t_rel": t, "r_rel": r}, "per_sequence": {}} for v, (t, r) in variants.items()}
    res["mean-motion"] = {"mean_of_sequences": {"t_rel": 99.0, "r_rel": 40.0}, "per_sequence": {}}
    (d / "report.json").write_text(json.dumps({"results": res}))


def test_steps_curve_rows_variants_and_filter(tmp_path, load_tool):
    _report(tmp_path / "a", **{"3d": (8.0, 5.0), "2d": (10.0, 4.0)})
    _report(tmp_path / "b", **{"3d": (6.0, 3.0), "2d": (9.0, 3.5)})
    out = tmp_path / "out"
    load_tool("lvo_curve_table").main(["--by-steps", "24000,14000", "--reports", str(tmp_path / "b"), f"{tmp_path / 'a'}=3d",
                  "--out", str(out)])
    rows = json.loads((out / "steps.json").read_text())
    assert [r["steps"] for r in rows] == [14000, 24000]           # sorted by steps
    assert rows[0] == {"steps": 14000, "3d_t_rel": 8.0, "3d_r_rel": 5.0}  # =3d dropped its 2D
    assert rows[1]["2d_t_rel"] == 9.0 and "mean-motion_t_rel" not in rows[1]
    assert (out / "steps.png").stat().st_size > 0
    with pytest.raises(SystemExit, match="one --reports folder per entry"):
        load_tool("lvo_curve_table").main(["--by-steps", "1,2", "--reports", str(tmp_path / "a"), "--out", str(out)])


def test_data_curve_rows_by_budget_then_pairs(tmp_path, load_tool):
    runs, reports = [], []
    for steps, pairs, t in ((4000, 5000, 9.0), (2000, 5000, 12.0), (2000, 2000, 15.0), (4000, 2000, 11.0)):
        run, rep = tmp_path / f"run_{steps}_{pairs}", tmp_path / f"rep_{steps}_{pairs}"
        run.mkdir()
        (run / "summary.json").write_text(json.dumps({"train_pairs": pairs, "steps": steps,
                                                      "val": {"rmse_z": 0.5, "rmse_rot_deg": 0.4}}))
        _report(rep, **{"3d": (t, t / 3)})
        runs.append(str(run))
        reports.append(str(rep))
    out = tmp_path / "out"
    load_tool("lvo_curve_table").main([*runs, "--reports", *reports, "--out", str(out)])
    rows = json.loads((out / "curve.json").read_text())
    assert [(r["steps"], r["train_pairs"]) for r in rows] == [(2000, 2000), (2000, 5000), (4000, 2000), (4000, 5000)]
    assert [r["t_rel"] for r in rows] == [15.0, 12.0, 11.0, 9.0]
    assert (out / "curve.png").stat().st_size > 0
    with pytest.raises(SystemExit, match="missing"):
        load_tool("lvo_curve_table").main([str(tmp_path / "nowhere"), "--out", str(out)])
