"""hybrid_vo.eval.length_heading (``hybrid-vo eval lengths``): t_rel split into step length and
heading, per report folder; a folder without worlds exits 2 naming it."""
import json

import numpy as np
import pytest

from cli_helpers import run
from hybrid_vo.io.poses import write_kitti_poses
from hybrid_vo.errors import InputError
from hybrid_vo.eval.length_heading import format_lengths, length_heading_report, worlds_of
from hybrid_vo.geometry.se3 import accumulate, make_pose, relative_poses


def _drive(n=400):
    """A 400 m straight drive, 1 m a frame."""
    return accumulate(np.repeat(make_pose(np.eye(3), np.array([0.0, 0.0, 1.0]))[None], n - 1, 0))


def _report_folder(root):
    """Worlds 05 and 06 with gt/ and a pnp/ whose every step is 5 % short."""
    gt = _drive()
    short = relative_poses(gt)
    short[:, :3, 3] *= 0.95
    for world in ("05", "06"):
        (root / world / "gt").mkdir(parents=True)
        (root / world / "pnp").mkdir()
        write_kitti_poses(root / world / "gt" / f"{world}.txt", gt)
        write_kitti_poses(root / world / "pnp" / f"{world}.txt", accumulate(short))


def test_cli_reads_a_report_folder(tmp_path, capsys):
    _report_folder(tmp_path)
    code, stdout, err = run(["eval", "lengths", str(tmp_path), "--methods", "pnp,lvo",
                             "--json", str(tmp_path / "d.json")], capsys)
    assert code == 0, err
    out = json.loads((tmp_path / "d.json").read_text())
    assert set(out) == {"pnp"} and set(out["pnp"]["worlds"]) == {"05", "06"}
    assert out["pnp"]["mean"]["length_ratio"] == pytest.approx(0.95)
    assert "| pnp | mean |" in stdout
    code, _, err = run(["eval", "lengths", str(tmp_path / "none")], capsys)
    assert code == 2 and "none: no world folder with gt/ poses" in err and len(err.strip().splitlines()) == 1


def test_true_lengths_repair_what_one_scale_repairs_and_the_table_has_a_row_a_world(tmp_path):
    """Every step 5 % short and straight: one scale a world and the true lengths both repair
    it all; a world folder itself is read as one world."""
    _report_folder(tmp_path)
    rep = length_heading_report(tmp_path, ["pnp"])
    mean = rep["pnp"]["mean"]
    assert mean["t_rel"] == pytest.approx(5.0, rel=2e-2)
    assert mean["t_rel_true_lengths"] == pytest.approx(0.0, abs=1e-3)
    assert mean["t_rel_one_scale"] == pytest.approx(0.0, abs=1e-3)
    text = format_lengths(rep)
    assert [ln.split(" | ")[1] for ln in text.splitlines()[2:]] == ["05", "06", "mean"]
    assert set(worlds_of(tmp_path / "05")) == {"05"}


def test_bad_methods_exit_2_naming_the_option(tmp_path, capsys):
    _report_folder(tmp_path)
    code, _, err = run(["eval", "lengths", str(tmp_path), "--methods", "pnp,fusd"], capsys)
    assert code == 2 and "--methods" in err and "fusd" in err
    with pytest.raises(InputError, match="no world folder"):
        worlds_of(tmp_path / "05" / "pnp")
