"""``hybrid-vo map`` end to end on a tiny KITTI-layout copy of the analytic scene, and its errors."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from hybrid_vo.cli import main
from hybrid_vo.io.depth_flow import write_depth_png
from hybrid_vo.io.poses import write_kitti_poses
from hybrid_vo.mapping.io import read_octree, read_ply
from hybrid_vo.mapping.metrics import nearest_distances
from bt_reader import read_bt_counts
from map_scene import INTR, forward_poses, render_depth, surface_samples

N = 4


def _P(tx: float) -> str:
    P = np.array([[INTR.fx, 0, INTR.cx, INTR.fx * tx], [0, INTR.fy, INTR.cy, 0], [0, 0, 1, 0]])
    return " ".join(f"{v:.12e}" for v in P.ravel())


def make_scene_kitti(root: Path, depth: bool = True) -> Path:
    d = root / "sequences" / "03"
    rng = np.random.default_rng(0)
    poses = forward_poses(N)
    for c in (2, 3):
        (d / f"image_{c}").mkdir(parents=True, exist_ok=True)
        for k in range(N):
            img = rng.integers(0, 255, (INTR.height, INTR.width, 3), dtype=np.uint8)
            cv2.imwrite(str(d / f"image_{c}" / f"{k:06d}.png"), img)
    (d / "calib.txt").write_text("".join(f"P{c}: {_P(tx)}\n" for c, tx in
                                         enumerate((0.0, -0.5, 0.0, -0.5))))
    write_kitti_poses(root / "poses" / "03.txt", poses)
    if depth:
        for k, T in enumerate(poses):
            write_depth_png(d / "depth_2" / f"{k:06d}.png", render_depth(T))
    return root


def run(*args) -> int:
    try:
        main(list(args))
    except SystemExit as e:
        return int(e.code or 0)
    return 0


def test_map_command_writes_octree_ply_and_preview(tmp_path):
    root = make_scene_kitti(tmp_path / "kitti")
    out = tmp_path / "out"
    rc = run("map", "--seq", "03", "--root", str(root), "--size", f"{INTR.width}x{INTR.height}",
             "--depth", "gt", "--poses", "gt", "--out", str(out), "--resolution", "0.25", "--voxel", "0.2")
    assert rc == 0
    for name in ("map.bt", "map.ot", "map.ply", "mesh.ply", "occupied.ply", "preview.png", "map_stats.json"):
        assert (out / name).is_file(), name
    tree = read_octree(out / "map.bt")
    assert tree.getResolution() == pytest.approx(0.25) and tree.getNumLeafNodes() > 100
    # issue 14.1: map.bt, occupied.ply and map_stats.json report the same occupied voxels
    # (threshold 0.9: voxels seen by 2 of the 4 frames are above 0.5 but not occupied)
    stats = json.loads((out / "map_stats.json").read_text())
    occ, _ = read_ply(out / "occupied.ply")
    assert stats["occupied_voxels"] == len(occ) > 50
    assert read_bt_counts(out / "map.bt")["occupied"] == len(occ)
    pts, cols = read_ply(out / "map.ply")
    assert len(pts) > 500 and cols is not None
    assert np.median(nearest_distances(pts, surface_samples(0.05))) < 0.05


def test_map_command_without_window_writes_the_same_map(tmp_path):
    """A 4-frame clip fits in one window: --no-window (one tree, one grid) gives the same files'
    counts as the default."""
    root = make_scene_kitti(tmp_path / "kitti")
    counts = []
    for flag in ("--window", "--no-window"):
        out = tmp_path / flag.strip("-")
        assert run("map", "--seq", "03", "--root", str(root), "--size", f"{INTR.width}x{INTR.height}",
                   "--depth", "gt", "--poses", "gt", "--out", str(out), "--resolution", "0.25",
                   "--voxel", "0.2", flag, "--window-margin", "5") == 0
        stats = json.loads((out / "map_stats.json").read_text())
        assert stats["config"]["occupancy"]["window"] == (flag == "--window") == stats["config"]["tsdf"]["window"]
        counts.append((stats["occupied_voxels"], read_bt_counts(out / "map.bt")["occupied"], stats["tsdf_points"]))
    assert counts[0] == counts[1] and counts[0][0] > 50


def test_map_command_refuses_bad_input(tmp_path, capsys):
    root = make_scene_kitti(tmp_path / "kitti", depth=False)
    base = ("map", "--seq", "03", "--root", str(root), "--size", f"{INTR.width}x{INTR.height}",
            "--out", str(tmp_path / "o"))
    assert run(*base, "--depth", "gt") == 2                        # no ground-truth depth here
    assert "ground-truth depth" in capsys.readouterr().err
    assert run(*base, "--depth", "magic") == 2
    assert run(*base, "--depth", "sgbm", "--frames", "3:1") == 2
    bad = tmp_path / "short.txt"
    write_kitti_poses(bad, forward_poses(2))
    assert run(*base, "--depth", "sgbm", "--poses", str(bad)) == 2
    assert "pose file has 2 poses" in capsys.readouterr().err
    assert run("map", "--seq", "03", "--root", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")) == 2


def test_map_options_default_to_the_map_config():
    """The command's defaults are written out (the CLI imports no numpy) and must be the
    config's."""
    import inspect

    from hybrid_vo.cli.map import map_command
    from hybrid_vo.mapping.consistency import ConsistencyConfig
    from hybrid_vo.mapping.points import DepthFilter

    opts = {k: p.default.default for k, p in inspect.signature(map_command).parameters.items()}
    assert opts["consistency"] == ConsistencyConfig().neighbours
    assert opts["consistency_tol"] == ConsistencyConfig().rel_tol
    assert opts["min_confidence"] == DepthFilter().min_confidence
