"""``hybrid-vo tune fusion`` (hybrid_vo.eval.fusion_sweep): a 2x2 grid on one short training
world (its best row is the table's lowest score, printed as YAML for --config); the test split
is refused before any world is made; bad grids exit 2 naming the option."""
from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from cli_helpers import run
from hybrid_vo.io.poses import write_kitti_poses


def _trajectory(folder, n=40):
    """World 00 along a gentle left curve, 3 m a frame: 117 m, one KITTI 100 m segment."""
    yaw = np.radians(0.5) * np.arange(n)
    step = np.stack([-np.sin(yaw), np.zeros(n), np.cos(yaw)], axis=1) * 3.0
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, 3] = np.cumsum(step, axis=0) - step[0]
    c, s = np.cos(yaw), np.sin(yaw)
    T[:, 0, 0], T[:, 0, 2], T[:, 2, 0], T[:, 2, 2] = c, -s, s, c
    folder.mkdir()
    write_kitti_poses(folder / "00.txt", T)
    return folder


def test_a_2x2_grid_on_one_world_picks_the_lowest_score(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("HYBRID_VO_CACHE", str(tmp_path / "cache"))
    cfg = tmp_path / "gt.yaml"
    cfg.write_text("depth:\n  source: gt\n")
    out = tmp_path / "sweep"
    code, stdout, err = run(["tune", "fusion", "--seqs", "0", "--frames", "40", "--preset", "fast",
                             "--config", str(cfg), "--trajectories", str(_trajectory(tmp_path / "poses")),
                             "--pnp-trans", "1,4", "--road-trans", "3,30", "--lvo-rot", "1", "--lvo-trans", "1",
                             "--lvo-align", "none", "--out", str(out)], capsys)
    assert code == 0, err
    res = json.loads((out / "sweep.json").read_text())
    assert res["sequences"] == ["00"] and len(res["rows"]) == 4
    assert {(r["pnp_trans"], r["road_trans"]) for r in res["rows"]} == {(1, 3), (1, 30), (4, 3), (4, 30)}
    assert res["best"] == min(res["rows"], key=lambda r: r["score"])
    assert all(r["score"] == pytest.approx(r["t_rel"] + r["r_rel"]) for r in res["rows"])
    assert set(res["single_streams"]["00"]) == {"pnp", "road"}
    md = (out / "sweep.md").read_text().splitlines()
    assert len(md) == 2 + 4 + 2 and md[2].endswith(f"| {res['best']['t_rel']:.2f} | {res['best']['r_rel']:.2f} |")
    fusion = yaml.safe_load(stdout[stdout.index("fusion:"):])["fusion"]
    assert fusion["pnp_cov_scale"] == [1, res["best"]["pnp_trans"]]
    assert fusion["road_cov_scale"][1] == res["best"]["road_trans"]
    assert "00: streams ready (depth gt)" in err
    # 20 frames of it are 57 m: no KITTI segment to score, refused before the streams run
    code, _, err = run(["tune", "fusion", "--seqs", "00", "--frames", "20", "--trajectories", str(tmp_path / "poses"),
                        "--out", str(tmp_path / "short")], capsys)
    assert code == 2 and "--frames 20: world 00 covers 57 m, no segment" in err and not (tmp_path / "short").exists()


@pytest.mark.parametrize("seqs, named", [("5", "05"), ("00,10,3", "03, 10")])
def test_the_test_split_is_refused(tmp_path, capsys, seqs, named):
    code, out, err = run(["tune", "fusion", "--seqs", seqs, "--frames", "20", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and out == "", err
    assert f"{named} belong to the test split" in err and "--allow-test-split" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "o").exists()


@pytest.mark.parametrize("args, needle", [(["--lvo-trans", "3,x"], "--lvo-trans"), (["--lvo-rot", ""], "--lvo-rot"),
                                          (["--lvo-align", "scale,tilt"], "--lvo-align"),
                                          (["--seqs", "00,b2"], "--seqs"), (["--frames", "1"], "--frames")])
def test_bad_input_exits_2_naming_it(tmp_path, capsys, args, needle):
    code, _, err = run(["tune", "fusion", "--seqs", "00", "--out", str(tmp_path / "o"), *args], capsys)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()
