"""``hybrid-vo eval``: table and JSON output, TUM input, plots, bad files -> exit 2."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cli_helpers import run
from hybrid_vo.io.poses import write_kitti_poses, write_tum_poses
from hybrid_vo.geometry.se3 import make_pose


def straight(n, step):
    return np.stack([make_pose(np.eye(3), [0.0, 0.0, step * k]) for k in range(n)])


@pytest.fixture()
def files(tmp_path):
    gt = straight(2000, 0.125)  # 250 m
    est = gt.copy()
    est[:, :3, 3] *= 1.02
    write_kitti_poses(tmp_path / "gt.txt", gt)
    write_kitti_poses(tmp_path / "est.txt", est)
    return tmp_path


def test_json(files, capsys):
    code, out, err = run(["eval", "--gt", str(files / "gt.txt"), "--est", str(files / "est.txt"),
                          "--align", "sim3", "--json"], capsys)
    assert code == 0
    r = json.loads(out)
    assert r["segments"] > 0 and r["t_rel"] == pytest.approx(2.0, abs=0.01) and r["r_rel"] == 0.0
    assert r["align"] == "sim3" and r["ate"] == pytest.approx(0.0, abs=1e-6)
    assert r["drift"]["trans_pct"] == pytest.approx(2.0) and r["rpe"]["pairs"] == 1999
    assert r["scale_error"]["mean_abs_pct"] == pytest.approx(2.0)
    assert {b["length_m"] for b in r["by_length"]} == {100.0, 200.0}


def test_table_and_plot(files, capsys):
    png = files / "plots" / "traj.png"
    code, out, err = run(["eval", "--gt", str(files / "gt.txt"), "--est", str(files / "est.txt"),
                          "--plot", str(png)], capsys)
    assert code == 0 and "t_rel [%]" in out and "2.00" in out and "ATE (se3)" in out
    assert png.read_bytes()[:4] == b"\x89PNG"
    import matplotlib.colors as mcolors
    import matplotlib.image as mimage

    blue = np.asarray(mcolors.to_rgb("tab:blue"))      # the first method's colour
    for f in (png, files / "plots" / "traj_errors.png"):
        img = mimage.imread(str(f))[..., :3]
        assert np.mean(np.all(np.abs(img - blue) < 0.06, axis=-1)) > 5e-4, f   # the estimate is drawn


def test_short_run_has_null_metric_and_tum_input(tmp_path, capsys):
    gt = straight(30, 1.0)
    write_kitti_poses(tmp_path / "gt.txt", gt)
    write_tum_poses(tmp_path / "est.tum", np.arange(30) * 0.1, gt)
    code, out, _ = run(["eval", "--gt", str(tmp_path / "gt.txt"), "--est", str(tmp_path / "est.tum"),
                        "--json", "--align", "none"], capsys)
    r = json.loads(out)
    assert code == 0 and r["segments"] == 0 and r["t_rel"] is None and r["r_rel"] is None
    assert r["ate"] == pytest.approx(0.0, abs=1e-6) and r["drift"]["trans_m"] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("bad,msg", [
    ("1 0 0 0 0 1 0 0 0 0 1\n", "line 1: expected 12 numbers"),
    ("", "no poses"),
    (None, "not found"),
])
def test_bad_files_exit_2_with_one_line(files, capsys, bad, msg):
    p = files / "bad.txt"
    if bad is not None:
        p.write_text(bad)
    code, out, err = run(["eval", "--gt", str(files / "gt.txt"), "--est", str(p)], capsys)
    assert code == 2 and msg in err and str(p) in err and len(err.strip().splitlines()) == 1


def test_count_mismatch_and_bad_align(files, capsys):
    write_kitti_poses(files / "short.txt", straight(10, 1.0))
    code, _, err = run(["eval", "--gt", str(files / "gt.txt"), "--est", str(files / "short.txt")], capsys)
    assert code == 2 and "10 poses but the ground truth" in err
    code, _, err = run(["eval", "--gt", str(files / "gt.txt"), "--est", str(files / "est.txt"),
                        "--align", "affine"], capsys)
    assert code == 2 and "--align must be one of" in err


def test_console_script(files):
    exe = Path(sys.executable).with_name("hybrid-vo")
    if not exe.exists():
        pytest.skip("console script not installed")
    p = subprocess.run([str(exe), "eval", "--gt", str(files / "gt.txt"), "--est", str(files / "nope.txt"), "--json"],
                       capture_output=True, text=True, timeout=120, env={**os.environ, "MPLBACKEND": "Agg"})
    assert p.returncode == 2 and "not found" in p.stderr


def test_folders_of_sequences(tmp_path, capsys):
    (tmp_path / "gt").mkdir()
    (tmp_path / "est").mkdir()
    for name, n, s in (("00", 2000, 1.02), ("01", 4000, 1.04)):
        g = straight(n, 0.125)
        e = g.copy()
        e[:, :3, 3] *= s
        write_kitti_poses(tmp_path / "gt" / f"{name}.txt", g)
        write_kitti_poses(tmp_path / "est" / f"{name}.txt", e)
    code, out, _ = run(["eval", "--gt", str(tmp_path / "gt"), "--est", str(tmp_path / "est"), "--json"], capsys)
    r = json.loads(out)
    assert code == 0 and set(r["sequences"]) == {"00", "01"}
    a, b = r["sequences"]["00"], r["sequences"]["01"]
    assert r["segments"] == a["segments"] + b["segments"]
    assert r["t_rel_mean_of_sequences"] == pytest.approx((a["t_rel"] + b["t_rel"]) / 2)
    assert a["t_rel"] < r["t_rel"] < b["t_rel"] and r["t_rel"] > r["t_rel_mean_of_sequences"]
    code, out, _ = run(["eval", "--gt", str(tmp_path / "gt"), "--est", str(tmp_path / "est")], capsys)
    assert code == 0 and "pooled" in out and "mean" in out


def test_frames_selects_the_clip_of_the_ground_truth(files, capsys):
    from hybrid_vo.io.poses import read_kitti_poses

    est = read_kitti_poses(files / "est.txt")[500:1500]
    write_kitti_poses(files / "clip.txt", est)
    code, out, _ = run(["eval", "--gt", str(files / "gt.txt"), "--est", str(files / "clip.txt"),
                        "--frames", "500:1500", "--json"], capsys)
    r = json.loads(out)
    assert code == 0 and r["frames"] == 1000 and r["t_rel"] == pytest.approx(2.0, abs=0.01)
    code, _, err = run(["eval", "--gt", str(files / "gt.txt"), "--est", str(files / "clip.txt"),
                        "--frames", "500:9000"], capsys)
    assert code == 2 and "only 2000 poses" in err
