"""``hybrid-vo eval lvo-curve`` (hybrid_vo.eval.lvo_curve): the learning curve from train lvo
summaries and eval lvo reports, and the training-length curve (--by-steps)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli_helpers import run
from hybrid_vo.errors import InputError
from hybrid_vo.eval.lvo_curve import data_curve, steps_curve


def _report(d: Path, **variants):
    d.mkdir(parents=True)
    res = {v: {"mean_of_sequences": {"t_rel": t, "r_rel": r}, "per_sequence": {}} for v, (t, r) in variants.items()}
    res["mean-motion"] = {"mean_of_sequences": {"t_rel": 99.0, "r_rel": 40.0}, "per_sequence": {}}
    (d / "report.json").write_text(json.dumps({"results": res}))


def test_steps_curve_rows_variants_and_filter(tmp_path):
    _report(tmp_path / "a", **{"3d": (8.0, 5.0), "2d": (10.0, 4.0)})
    _report(tmp_path / "b", **{"3d": (6.0, 3.0), "2d": (9.0, 3.5)})
    out = tmp_path / "out"
    steps_curve([24000, 14000], [str(tmp_path / "b"), f"{tmp_path / 'a'}=3d"], out)
    rows = json.loads((out / "steps.json").read_text())
    assert [r["steps"] for r in rows] == [14000, 24000]           # sorted by steps
    assert rows[0] == {"steps": 14000, "3d_t_rel": 8.0, "3d_r_rel": 5.0}  # =3d dropped its 2D
    assert rows[1]["2d_t_rel"] == 9.0 and "mean-motion_t_rel" not in rows[1]
    assert (out / "steps.png").stat().st_size > 0
    with pytest.raises(InputError, match="one --reports folder per entry"):
        steps_curve([1, 2], [str(tmp_path / "a")], out)


def test_data_curve_rows_by_budget_then_pairs(tmp_path):
    runs, reports = [], []
    for steps, pairs, t in ((4000, 5000, 9.0), (2000, 5000, 12.0), (2000, 2000, 15.0), (4000, 2000, 11.0)):
        run_dir, rep = tmp_path / f"run_{steps}_{pairs}", tmp_path / f"rep_{steps}_{pairs}"
        run_dir.mkdir()
        (run_dir / "summary.json").write_text(json.dumps({"train_pairs": pairs, "steps": steps,
                                                          "val": {"rmse_z": 0.5, "rmse_rot_deg": 0.4}}))
        _report(rep, **{"3d": (t, t / 3)})
        runs.append(run_dir)
        reports.append(rep)
    out = tmp_path / "out"
    data_curve(runs, reports, out)
    rows = json.loads((out / "curve.json").read_text())
    assert [(r["steps"], r["train_pairs"]) for r in rows] == [(2000, 2000), (2000, 5000), (4000, 2000), (4000, 5000)]
    assert [r["t_rel"] for r in rows] == [15.0, 12.0, 11.0, 9.0]
    assert (out / "curve.png").stat().st_size > 0
    with pytest.raises(InputError, match="missing"):
        data_curve([tmp_path / "nowhere"], None, out)


def test_the_command_prints_the_table(tmp_path, capsys):
    _report(tmp_path / "a", **{"3d": (8.0, 5.0)})
    _report(tmp_path / "b", **{"3d": (6.0, 3.0)})
    code, out, err = run(["eval", "lvo-curve", "--by-steps", "2000,1000", "--reports", str(tmp_path / "a"),
                          "--reports", str(tmp_path / "b"), "--out", str(tmp_path / "o")], capsys)
    assert code == 0, err
    assert out.splitlines()[2:] == ["| 1000 | 6.00 / 3.00 |", "| 2000 | 8.00 / 5.00 |"]
    assert (tmp_path / "o" / "steps.md").read_text() == out


@pytest.mark.parametrize("argv, named", [
    (["--by-steps", "1,2", "--reports", "a"], "--reports"), (["--by-steps", "1,x", "--reports", "a"], "--by-steps"),
    ([], "run folders"), (["nowhere_run"], "nowhere_run/summary.json"),
])
def test_a_bad_argument_exits_2_naming_it(argv, named, tmp_path, capsys):
    code, _, err = run(["eval", "lvo-curve", *argv, "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and named in err and len(err.strip().splitlines()) == 1, err
