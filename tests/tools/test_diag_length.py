"""tools/diag_length.py: t_rel split into step length and heading, per report folder."""
import json

import numpy as np
import pytest

from hybrid_vo.io.poses import write_kitti_poses
from hybrid_vo.geometry.se3 import accumulate, make_pose, relative_poses


def _drive(n=400):
    """A 400 m straight drive, 1 m a frame."""
    return accumulate(np.repeat(make_pose(np.eye(3), np.array([0.0, 0.0, 1.0]))[None], n - 1, 0))


def test_cli_reads_a_report_folder(tmp_path, load_tool, capsys):
    gt = _drive()
    short = relative_poses(gt)
    short[:, :3, 3] *= 0.95
    for world in ("05", "06"):
        (tmp_path / world / "gt").mkdir(parents=True)
        (tmp_path / world / "pnp").mkdir()
        write_kitti_poses(tmp_path / world / "gt" / f"{world}.txt", gt)
        write_kitti_poses(tmp_path / world / "pnp" / f"{world}.txt", accumulate(short))
    assert load_tool("diag_length").main([str(tmp_path), "--methods", "pnp,lvo", "--json", str(tmp_path / "d.json")]) == 0
    out = json.loads((tmp_path / "d.json").read_text())
    assert set(out) == {"pnp"} and set(out["pnp"]["worlds"]) == {"05", "06"}
    assert out["pnp"]["mean"]["length_ratio"] == pytest.approx(0.95)
    assert "| pnp | mean |" in capsys.readouterr().out
    assert load_tool("diag_length").main([str(tmp_path / "none")]) == 2
