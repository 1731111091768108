"""tools/diag_road.py --sgbm-plane on an analytic street (flat road, camera 1.65 m above it)."""
import numpy as np
import pytest

from test_pipeline_scene import CAM_H, StreetSequence

from hybrid_vo.road import RoadConfig


def test_sgbm_plane_reads_the_street_and_the_homography_along_each_pitch(load_tool):
    tool = load_tool("diag_road")
    r = tool.sgbm_plane_clip(StreetSequence(5), RoadConfig(camera_height_m=CAM_H, pitch_rad=0.0), [0.0, -0.03])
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
