"""`python -m baselines.mono_fixed_height` / `baselines.stereo_pnp`: outputs and exit codes."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from baselines import mono_fixed_height, stereo_pnp


def test_mono_cli_writes_kitti_poses_and_reports(kitti_root, tmp_path, capsys):
    rc = mono_fixed_height.main(["--seq", "1", "--root", str(kitti_root), "--camera", "0",
                                 "--frames", "0:6", "--size", "621x188", "--out",
                                 str(tmp_path), "--quiet"])
    assert rc == 0
    rows = np.loadtxt(tmp_path / "01.txt")
    assert rows.shape == (6, 12)
    np.testing.assert_allclose(rows[0], np.eye(4)[:3].ravel())
    assert rows[-1, 11] > 2.0  # about 1 m per frame forward (z)
    info = json.loads((tmp_path / "01_info.json").read_text())
    assert info["report"]["size"] == [621, 188] and len(info["info"]["status"]) == 6
    out = capsys.readouterr().out
    assert "scale_ratio_median" in out


def test_stereo_cli(kitti_root, tmp_path):
    rc = stereo_pnp.main(["--seq", "01", "--root", str(kitti_root), "--camera", "0",
                          "--frames", "0:4", "--size", "621x188", "--out", str(tmp_path),
                          "--quiet"])
    assert rc == 0
    assert np.loadtxt(tmp_path / "01.txt").shape == (4, 12)


@pytest.mark.parametrize("args, message", [
    (["--seq", "01", "--frames", "5:2"], "range is empty"),
    (["--seq", "x1"], "--seq"),
    (["--seq", "01", "--size", "big"], "--size"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, args, message):
    rc = mono_fixed_height.main(args + ["--root", str(tmp_path), "--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_missing_root_and_camera_exit_2(kitti_root, tmp_path, capsys):
    assert mono_fixed_height.main(["--seq", "01", "--root", str(tmp_path / "nope"),
                                   "--out", str(tmp_path)]) == 2
    # sequence 02 of the clips has no grey cameras
    assert stereo_pnp.main(["--seq", "02", "--root", str(kitti_root), "--camera", "0",
                            "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(e.startswith("error:") for e in err)


def test_module_entry_point(kitti_root, tmp_path):
    r = subprocess.run([sys.executable, "-m", "baselines.mono_fixed_height", "--seq", "09",
                        "--root", str(kitti_root), "--frames", "0:3", "--size", "414x125",
                        "--out", str(tmp_path), "--quiet"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "09.txt").is_file()


def test_package_entry_point_dispatches(kitti_root, tmp_path, capsys):
    from baselines.__main__ import main

    assert main([]) == 2 and "usage" in capsys.readouterr().err
    assert main(["stereo", "--seq", "09", "--root", str(kitti_root), "--frames", "0:3",
                 "--size", "414x125", "--out", str(tmp_path), "--quiet"]) == 0
    assert (tmp_path / "09.txt").is_file()
