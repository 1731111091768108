"""``hybrid-vo eval synthetic`` (hybrid_vo.eval.synthetic_benchmark): the table, its goals and
the baseline's camera; worlds along a pose file; bad input exits 2."""
from __future__ import annotations

import json

import numpy as np

from hybrid_vo.eval.synthetic_benchmark import baseline_notes, format_synthetic


def _rows():
    cam = {"height_m": 1.65, "pitch_rad": 0.0, "from": "road"}
    return {s: {"path_length_m": 120.0, "methods": {"baseline": {"t_rel": t, "r_rel": 1.0, "camera": cam},
                                                    "pnp": {"t_rel": p, "r_rel": 1.2, "nees": 7.0, "nees_median": 5.0},
                                                    "road": {"t_rel": r, "r_rel": 2.0},
                                                    "fused": {"t_rel": 2.0, "r_rel": 0.5}}}
            for s, t, p, r in (("03", 4.0, 3.0, 2.5), ("04", 6.0, 2.5, 1.5))}


def test_the_table_names_the_baselines_camera_and_the_means():
    rows = _rows()
    text, agg = format_synthetic(rows, ["baseline", "pnp", "road", "fused"])
    assert "baseline: the road stream's camera, height 1.65 m, pitch 0.000 rad" in text
    assert text.count("baseline: the") == 1 and agg["mean"]["baseline"]["t_rel"] == 5.0
    assert agg["mean_nees"]["pnp"] == 7.0 and agg["median_nees"]["pnp"] == 5.0
    rows["04"]["methods"]["baseline"]["camera"] = {"height_m": 1.7, "pitch_rad": -0.03, "from": "paper"}
    assert baseline_notes(rows) == ["baseline: the paper's VISO2-M camera, height 1.70 m, pitch -0.030 rad",
                                    "baseline: the road stream's camera, height 1.65 m, pitch 0.000 rad"]


def test_the_goals_compare_fused_with_every_single_stream_the_road_included():
    _, agg = format_synthetic(_rows(), ["pnp", "road", "fused"])
    # 03: fused 2.0 below PnP 3.0 and road 2.5; 04: the road's 1.5 beats it
    assert agg["goals"]["fused_at_or_below_best_single_per_sequence"] == {"03": True, "04": False}
    assert agg["goals"]["fused_mean_t_rel_below_2"] is False and agg["goals"]["fused_mean_r_rel_below_1"] is True


def test_worlds_follow_the_pose_file_and_a_missing_one_exits_2(tmp_path, monkeypatch, capsys):
    """--trajectories lays world SEQ along DIR/SEQ.txt: its ground truth is that trajectory,
    cut to the file's length; a world without its file is refused before any run."""
    from cli_helpers import run
    from hybrid_vo.datasets.factory import open_tuning_world
    from hybrid_vo.io.poses import write_kitti_poses

    monkeypatch.setenv("HYBRID_VO_CACHE", str(tmp_path / "cache"))
    T = np.tile(np.eye(4), (5, 1, 1))
    T[:, 2, 3] = 1.2 * np.arange(5)          # straight ahead, 1.2 m a frame
    T[:, 0, 3] = 0.1 * np.arange(5) ** 2     # drifting right
    write_kitti_poses(tmp_path / "05.txt", T)
    seq = open_tuning_world("05", 50, size=(64, 32), seed=7, trajectories=tmp_path)
    assert len(seq) == 5
    P = np.asarray(seq.poses)
    steps = np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1)
    np.testing.assert_allclose(steps, np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1), rtol=1e-6)
    code, _, err = run(["eval", "synthetic", "--seqs", "04", "--trajectories", str(tmp_path),
                        "--frames", "5", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "no trajectory for world 04" in err
    assert not (tmp_path / "o" / "report.json").exists()


def test_a_short_run_writes_its_report(tmp_path, monkeypatch, capsys):
    from cli_helpers import run

    monkeypatch.setenv("HYBRID_VO_CACHE", str(tmp_path / "cache"))
    code, out, err = run(["eval", "synthetic", "--seqs", "5", "--frames", "12", "--methods", "pnp,fused",
                          "--out", str(tmp_path / "o"), "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["sequences"]["05"]["frames"] == [0, 11]
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert list(rep["sequences"]) == ["05"] and (tmp_path / "o" / "05" / "summary.json").is_file()
    assert (tmp_path / "o" / "report.md").read_text().startswith("| seq | m | pnp t_rel | fused t_rel |")
