"""hybrid_vo.mapping.build (the library behind ``hybrid-vo map``) on the analytic scene."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from hybrid_vo.io.depth_flow import write_depth_png
from hybrid_vo.datasets.factory import open_sequence
from hybrid_vo.errors import InputError
from hybrid_vo.mapping.build import fuse_sequence, map_config, map_sequence, write_map
from hybrid_vo.mapping.io import read_ply
from hybrid_vo.mapping.metrics import nearest_distances
from bt_reader import read_bt_counts
from map_scene import INTR, forward_poses, render_depth, surface_samples
from test_map_cli import make_scene_kitti, run

SIZE = (INTR.width, INTR.height)
FILES = ("map.bt", "map.ot", "map.ply", "mesh.ply", "occupied.ply", "preview.png", "preview_octomap.png",
         "map_stats.json")
VOLATILE = {"t_backproject", "t_occupancy", "t_tsdf", "rss"}   # per-frame timing and memory


def _stable(stats: dict) -> dict:
    return {**stats, "per_frame": [{k: v for k, v in f.items() if k not in VOLATILE} for f in stats["per_frame"]]}


def test_map_config_routes_options_to_all_three_parts():
    cfg = map_config(min_depth=1.5, max_depth=25.0, stride=2, resolution=0.3, occ_threshold=0.75,
                     voxel=0.1, min_views=2.0)
    assert (cfg.filter.min_depth, cfg.filter.max_depth, cfg.filter.stride) == (1.5, 25.0, 2)
    assert (cfg.occupancy.resolution, cfg.occupancy.occupancy_threshold) == (0.3, 0.75)
    assert (cfg.tsdf.voxel_size, cfg.tsdf.depth_min, cfg.tsdf.depth_max, cfg.tsdf.min_weight) == \
        (0.1, 1.5, 25.0, 2.0)


def test_map_sequence_writes_the_map_and_returns_its_stats(tmp_path):
    seq = open_sequence("03", root=make_scene_kitti(tmp_path / "kitti"), size=SIZE)
    out = tmp_path / "out"
    stats = map_sequence(seq, out, cfg=map_config(resolution=0.25, voxel=0.2), depth="gt", progress=False)
    for name in FILES:
        assert (out / name).is_file(), name
    assert stats == json.loads((out / "map_stats.json").read_text())
    assert (stats["sequence"], stats["depth"], stats["poses"], stats["frames"]) == ("03", "gt", "gt", [0, 3])
    occ, _ = read_ply(out / "occupied.ply")
    assert stats["occupied_voxels"] == len(occ) == read_bt_counts(out / "map.bt")["occupied"] > 50
    pts, _ = read_ply(out / "map.ply")
    assert stats["tsdf_points"] == len(pts) > 500
    assert np.median(nearest_distances(pts, surface_samples(0.05))) < 0.05
    assert len(stats["per_frame"]) == len(seq)
    # dense depth keeps the edge filter and the erosion
    assert stats["config"]["filter"]["erode_px"] == 1 and stats["config"]["filter"]["max_rel_gradient"] > 0


def test_a_map_along_the_fused_poses_takes_the_pipelines_adapted_depth(tmp_path, monkeypatch):
    """With --poses fused the pipeline may adapt the depth network to the sequence
    (depth.adapt); the map's learned depth then comes from those weights unless named."""
    import hybrid_vo.frontend.depth_source as depth_source
    import hybrid_vo.mapping.poses as poses_mod

    seq = open_sequence("03", root=make_scene_kitti(tmp_path / "kitti"), size=SIZE)
    out = tmp_path / "out"

    def fake_pipeline(spec, sequence, pipeline_dir):
        (pipeline_dir / "depth_adapt").mkdir(parents=True)
        (pipeline_dir / "depth_adapt" / "weights.pt").write_bytes(b"")
        return np.tile(np.eye(4), (len(sequence), 1, 1))

    seen = []

    class Stop(Exception):
        pass

    def fake_source(sequence, kind, weights, **kw):
        seen.append(weights)
        raise Stop

    monkeypatch.setattr(poses_mod, "resolve_poses", fake_pipeline)
    monkeypatch.setattr(depth_source, "DepthSource", fake_source)
    for weights, want in ((None, out / "pipeline" / "depth_adapt" / "weights.pt"), (tmp_path / "w.pt", tmp_path / "w.pt")):
        with pytest.raises(Stop):
            map_sequence(seq, out, depth="learned", depth_weights=weights, poses="fused", progress=False)
        assert seen[-1] == want
        shutil.rmtree(out / "pipeline")


def test_cli_and_library_build_the_same_map(tmp_path):
    root = make_scene_kitti(tmp_path / "kitti")
    opts = dict(resolution=0.25, voxel=0.2, min_views=2.0, occ_threshold=0.75)
    lib = map_sequence(open_sequence("03", root=root, size=SIZE), tmp_path / "lib", cfg=map_config(**opts),
                       depth="gt", progress=False)
    assert run("map", "--seq", "03", "--root", str(root), "--size", f"{SIZE[0]}x{SIZE[1]}", "--depth", "gt",
               "--out", str(tmp_path / "cli"), "--resolution", "0.25", "--voxel", "0.2", "--min-views", "2",
               "--occ-threshold", "0.75") == 0
    cli = json.loads((tmp_path / "cli" / "map_stats.json").read_text())
    assert _stable(cli) == _stable(lib)
    for name in ("occupied.ply", "map.bt"):
        assert (tmp_path / "cli" / name).read_bytes() == (tmp_path / "lib" / name).read_bytes(), name


def test_sparse_ground_truth_depth_turns_the_edge_filter_off(tmp_path):
    root = make_scene_kitti(tmp_path / "kitti", depth=False)
    keep = np.zeros((INTR.height, INTR.width), bool)
    # 25 % of the pixels valid (sparse: under 30 %), in one block so that the TSDF still has a
    # surface (Open3D cannot write an empty mesh)
    keep[:, : INTR.width // 4] = True
    for k, T in enumerate(forward_poses(4)):
        write_depth_png(root / "sequences" / "03" / "depth_2" / f"{k:06d}.png", render_depth(T) * keep)
    stats = map_sequence(open_sequence("03", root=root, size=SIZE), tmp_path / "out", depth="gt",
                         cfg=map_config(resolution=0.25, voxel=0.2, occ_threshold=0.75), progress=False)
    assert stats["config"]["filter"]["erode_px"] == 0 and stats["config"]["filter"]["max_rel_gradient"] == 0.0
    assert stats["occupied_voxels"] > 0  # erosion would have deleted every isolated pixel


def test_write_map_needs_both_maps(tmp_path):
    from dataclasses import replace

    seq = open_sequence("03", root=make_scene_kitti(tmp_path / "kitti"), size=SIZE)
    cfg = replace(map_config(resolution=0.25, voxel=0.2), use_tsdf=False)
    builder = fuse_sequence(seq, np.asarray(seq.poses), seq.depth, cfg, progress=False)
    assert builder.tsdf is None and len(builder.stats) == len(seq)
    with pytest.raises(InputError, match="use_tsdf"):
        write_map(builder, tmp_path, seq, np.asarray(seq.poses), seq_id="03", depth="gt", poses="gt")
