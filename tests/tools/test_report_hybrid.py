"""tools/report_hybrid.py --calibrate refuses the paper's test split, as ``hybrid-vo calibrate``."""
from __future__ import annotations


def test_calibrate_refuses_its_default_test_split(load_tool, tmp_path, capsys):
    """--seqs defaults to the test split (the report's worlds): --calibrate without training
    worlds exits 2 naming them, before any world is made."""
    tool = load_tool("report_hybrid")
    assert tool.main(["--calibrate", "--frames", "16", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "03, 04, 05, 06, 07, 10 belong to the test split" in err and "--allow-test-split" in err
    assert not (tmp_path / "o").exists()


def test_the_report_names_the_baselines_camera(load_tool):
    tool = load_tool("report_hybrid")
    cam = {"height_m": 1.65, "pitch_rad": 0.0, "from": "road"}
    rows = {s: {"path_length_m": 120.0, "methods": {"baseline": {"t_rel": t, "r_rel": 1.0, "camera": cam},
                                                    "fused": {"t_rel": 2.0, "r_rel": 0.5}}}
            for s, t in (("03", 4.0), ("04", 6.0))}
    text, agg = tool.format_report(rows, ["baseline", "fused"])
    assert "baseline: the road stream's camera, height 1.65 m, pitch 0.000 rad" in text
    assert text.count("baseline: the") == 1 and agg["mean"]["baseline"]["t_rel"] == 5.0
    rows["04"]["methods"]["baseline"]["camera"] = {"height_m": 1.7, "pitch_rad": -0.03, "from": "paper"}
    assert tool.baseline_notes(rows) == ["baseline: the paper's VISO2-M camera, height 1.70 m, pitch -0.030 rad",
                                         "baseline: the road stream's camera, height 1.65 m, pitch 0.000 rad"]


def test_trajectory_worlds_follow_the_pose_file_and_stop_at_its_end(load_tool, tmp_path, monkeypatch):
    """--trajectories lays world SEQ along DIR/SEQ.txt: its ground truth is that trajectory
    (relative to its first pose), cut to the file's length; a missing file exits 2."""
    import numpy as np

    from hybrid_vo.datasets.poses import write_kitti_poses

    monkeypatch.setenv("HYBRID_VO_CACHE", str(tmp_path / "cache"))
    tool = load_tool("report_hybrid")
    T = np.tile(np.eye(4), (5, 1, 1))
    T[:, 2, 3] = 1.2 * np.arange(5)          # straight ahead, 1.2 m a frame
    T[:, 0, 3] = 0.1 * np.arange(5) ** 2     # drifting right
    write_kitti_poses(tmp_path / "05.txt", T)
    seq = tool.open_world("05", 50, size=(64, 32), seed=7, trajectories=tmp_path)
    assert len(seq) == 5
    P = np.asarray(seq.poses)
    steps = np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1)
    np.testing.assert_allclose(steps, np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1), rtol=1e-6)
    assert tool.main(["--seqs", "04", "--trajectories", str(tmp_path), "--frames", "5",
                      "--out", str(tmp_path / "o")]) == 2
