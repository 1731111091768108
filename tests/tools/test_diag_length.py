"""tools/diag_length.py: t_rel split into step length and heading."""
import json

import numpy as np
import pytest

from hybrid_vo.datasets.poses import write_kitti_poses
from hybrid_vo.geometry.se3 import accumulate, pose_from_xyz_euler


def _drive(n=400, yaw_rate=0.004):
    """A 400 m curving drive, 1 m a frame."""
    return accumulate(np.stack([pose_from_xyz_euler(np.array([0.0, 0.0, 1.0]),
                                                    np.array([0.0, yaw_rate, 0.0])) for _ in range(n - 1)]))


def _rel(P):
    return np.stack([np.linalg.inv(a) @ b for a, b in zip(P[:-1], P[1:])])


def test_a_short_scale_is_all_length_and_a_yaw_bias_is_all_rotation(load_tool):
    tool = load_tool("diag_length")
    gt = _drive()
    short = _rel(gt)
    short[:, :3, 3] *= 0.9
    r = tool.decompose(gt, accumulate(short))
    assert r["length_ratio"] == pytest.approx(0.9)
    assert r["t_rel"] == pytest.approx(10.0, abs=0.5)
    assert r["t_rel_true_lengths"] < 1e-6 and r["t_rel_one_scale"] < 1e-6
    assert r["t_rel_true_rotations"] == pytest.approx(r["t_rel"], abs=0.5)   # the steps stay short
    turned = _rel(gt) @ pose_from_xyz_euler(np.zeros(3), np.array([0.0, 0.002, 0.0]))
    r = tool.decompose(gt, accumulate(turned))
    assert r["length_ratio"] == pytest.approx(1.0) and r["t_rel"] > 3.0
    assert r["t_rel_true_rotations"] < 1e-6
    assert r["t_rel_true_lengths"] == pytest.approx(r["t_rel"], rel=1e-6)


def test_cli_reads_a_report_folder(tmp_path, load_tool, capsys):
    gt = _drive()
    short = _rel(gt)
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
