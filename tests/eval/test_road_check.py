"""hybrid_vo.eval.road_check (``hybrid-vo eval road``) on an analytic street (flat road, camera 1.65 m
above it)."""
import numpy as np
import pytest

from test_pipeline_scene import CAM_H, StreetSequence

from cli_helpers import run
from hybrid_vo.eval.road_check import check_road, format_road_check
from hybrid_vo.road import RoadConfig


def test_sgbm_plane_reads_the_street_and_the_homography_along_each_pitch():
    cfg = RoadConfig(camera_height_m=CAM_H, pitch_rad=0.0)
    r = check_road(StreetSequence(5), cfg, [0.0, -0.03])
    assert len(r["frames"]) == 5 and len(r["pairs"]) == 4
    for f in r["frames"]:   # SGBM stereo sees the level road at the camera height
        assert f["status"] == "ok"
        assert f["height"] == pytest.approx(CAM_H, rel=0.03)
        assert abs(f["pitch"]) < 0.01 and f["bend_deg"] < 1.0
    for p in r["pairs"]:    # the true motion along the true normal gives the true length
        assert p["prior"] == pytest.approx(1.0, abs=0.01)
        assert p["pitch +0.000"] == pytest.approx(1.0, abs=0.01)
        assert p["sgbm"] == pytest.approx(1.0, abs=0.04)
        # a normal pitched 0.03 rad nose down shortens every step (the KITTI 09 mechanism)
        assert 0.8 < p["pitch -0.030"] < 0.92
        # the stereo motion (SGBM + PnP) agrees with the street's ground truth: the check that
        # finds a clip whose poses are off (KITTI 08's direction)
        assert p["stereo_len_ratio"] == pytest.approx(1.0, abs=0.05)
        assert p["stereo_dir_deg"] < 2.0 and p["stereo_rot_deg"] < 0.2
    for f in r["frames"]:   # the learned depth's tracked road, for comparison with SGBM's
        assert np.isfinite(f["learned_tracked_pitch"])
    text = format_road_check("street", r, cfg)
    assert "SGBM road plane in 5" in text and "over 4 of 4 moving pairs" in text


@pytest.mark.parametrize("args, message", [
    (["--pitches", "a,b"], "--pitches expects a comma list"),
    (["--set", "no_such_field=1"], "no_such_field"),
    (["--clips", "13"], "13"),
])
def test_eval_road_refuses_bad_options(args, message, capsys, tmp_path):
    code, _, err = run(["eval", "road", "--data", str(tmp_path), "--out", str(tmp_path / "o"), *args], capsys)
    assert code == 2 and message in err
