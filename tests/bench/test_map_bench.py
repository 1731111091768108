"""hybrid_vo.bench.map (``hybrid-vo bench map``): every fusion is timed per frame, the
fusions alone build only their own map, and the command writes its JSON and plot."""
from __future__ import annotations

import json

import pytest

from cli_helpers import run


def test_bench_map_times_each_fusion_alone_and_together(capsys, tmp_path):
    pytest.importorskip("open3d")
    code, stdout, _ = run(["bench", "map", "--frames", "0:3", "--fusions", "map,octomap,tsdf",
                           "--out", str(tmp_path)], capsys)
    assert code == 0
    res = json.loads((tmp_path / "bench_map.json").read_text())["results"]
    assert (tmp_path / "bench_map.png").stat().st_size > 0
    for kind, r in res.items():
        assert r["frames"] == 3 and len(r["per_frame_s"]) == 3 and r["frames_per_s"] > 0, kind
    # each fusion alone builds its own map only; the whole map builds both, the same ones
    assert res["octomap"]["tsdf_points"] == 0 and res["tsdf"]["occupied_voxels"] == 0
    assert res["map"]["occupied_voxels"] == res["octomap"]["occupied_voxels"] > 100
    assert res["map"]["tsdf_points"] == res["tsdf"]["tsdf_points"] > 100
    assert stdout.count("frames/s") == 3


@pytest.mark.parametrize("args, message", [(["--fusions", "voxels"], "--fusions takes"),
                                           (["--depth", "lidar"], "--depth takes")])
def test_bench_map_refuses_bad_options(args, message, capsys, tmp_path):
    code, _, err = run(["bench", "map", "--out", str(tmp_path), *args], capsys)
    assert code == 2 and message in err
