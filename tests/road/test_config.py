"""The road settings (hybrid_vo.road.config): out-of-range values are refused, by name."""
from __future__ import annotations

import pytest

from hybrid_vo.config import from_dict
from hybrid_vo.errors import InputError
from hybrid_vo.odometry.config import PipelineConfig
from hybrid_vo.road import DATASET_DEFAULTS, RoadConfig, RoadTracker, road_camera

BAD = [("camera_height_m", 0.0), ("inlier_rel", 0.5), ("height_from", "mean"), ("tracker_gain", 0.0),
       ("depth_ratio", 1.0), ("normal_from", "stereo"), ("normal_meas_cov_scale", 0.5),
       ("normal_gate_chi2", 0.0), ("homography_s_range", [3.0, 1.0]), ("grid", [6, 0]),
       ("homography_blur_px", 0.0), ("pitch_rad", -0.4)]


@pytest.mark.parametrize("key,value", BAD)
def test_bad_settings_are_refused_when_loaded(key, value):
    with pytest.raises(InputError, match=rf"road\.fit.*{key}"):
        from_dict(PipelineConfig, {"road": {"fit": {key: value}}})


@pytest.mark.parametrize("key,value", [(k, v) for k, v in BAD if k not in ("height_from", "normal_from")])
def test_bad_settings_are_refused_when_built_in_python(key, value):
    value = tuple(value) if isinstance(value, list) else value
    with pytest.raises(ValueError, match=key):
        RoadTracker(RoadConfig(**{key: value}))


def test_the_defaults_load_and_a_dead_setting_is_unknown():
    cfg = from_dict(PipelineConfig, {"road": {"fit": {"max_tilt_deg": 5.0}}})
    assert cfg.road.fit.max_tilt_deg == 5.0 and cfg.road.fit.inlier_rel == RoadConfig().inlier_rel
    with pytest.raises(InputError, match="unknown key"):
        from_dict(PipelineConfig, {"road": {"fit": {"homography_fine": 13}}})


@pytest.mark.parametrize("source,height,pitch,rig,expect", [
    ("kitti", -1.0, None, None, DATASET_DEFAULTS["kitti"]),
    ("synthetic", -1.0, None, -0.02, (1.65, -0.02)),       # a world's own rig pitch
    ("synthetic", 1.5, 0.01, -0.02, (1.5, 0.01)),           # the config wins
    ("unknown", -1.0, None, None, DATASET_DEFAULTS["kitti"])])
def test_road_camera_takes_the_config_then_the_rig_then_the_source(source, height, pitch, rig, expect):
    assert road_camera(source, height, pitch, rig) == pytest.approx(expect)
