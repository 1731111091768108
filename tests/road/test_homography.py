"""The road homography (hybrid_vo.road.homography): the metric step from two images."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.geometry.se3 import so3_exp
from hybrid_vo.road import RoadConfig, RoadTracker, fit_road_homography, normal_from_pitch, road_region
from road_scenes import INTR, render_road, pose


@pytest.mark.parametrize("step", [0.4, 1.0])
def test_homography_recovers_the_metric_step(step):
    pitch = -0.02
    n = normal_from_pitch(pitch)
    # camera 0 pitched: its world road normal is n (camera frame of frame 0 = world)
    T0 = np.eye(4)
    R_rel = so3_exp(np.array([0.0, 0.01, 0.0]))          # turning slightly
    T1 = pose(R_rel, np.array([0.02, 0.0, step]))          # camera 1 in camera 0
    img0 = render_road(T0, n)
    img1 = render_road(T1, n)
    R = R_rel.T                                             # X_1 = R X_0 + t
    t = -R_rel.T @ T1[:3, 3]
    cfg = RoadConfig(pitch_rad=pitch)
    region = road_region(INTR, cfg)
    plane = fit_road_homography(img0, img1, R, t / np.linalg.norm(t), INTR, region, n, cfg)
    assert plane.ok, plane.status
    s = cfg.camera_height_m / plane.height
    assert s == pytest.approx(np.linalg.norm(t), rel=0.01)
    rs = RoadTracker(cfg).update(plane, gate_normal=False)
    assert rs.ok and rs.scale == pytest.approx(np.linalg.norm(t), rel=0.01)
    assert rs.rel_std >= cfg.min_rel_std - 1e-9


def test_homography_flags_a_van_filling_the_lower_image():
    n = normal_from_pitch(0.0)
    T1 = pose(np.eye(3), np.array([0.0, 0.0, 0.8]))
    img0 = render_road(np.eye(4), n, box_z=5.0)
    img1 = render_road(T1, n, box_z=5.8)        # the van drives as fast: it stays 5 m ahead
    cfg = RoadConfig(pitch_rad=0.0)
    region = road_region(INTR, cfg)
    clear = fit_road_homography(render_road(np.eye(4), n), render_road(T1, n), np.eye(3),
                                np.array([0.0, 0.0, -1.0]), INTR, region, n, cfg)
    assert clear.ok and cfg.camera_height_m / clear.height == pytest.approx(0.8, rel=0.01)
    plane = fit_road_homography(img0, img1, np.eye(3), np.array([0.0, 0.0, -1.0]), INTR, region, n, cfg)
    assert not plane.ok and plane.status in ("occluded", "not_planar", "ambiguous")


def test_homography_normal_filter_finds_a_pitch_the_prior_misses():
    """The camera pitched 1.5 deg nose down against the road, the prior level: along the prior
    normal the homography misreads the step by several per cent; the filter of its own
    free-normal fits finds the pitch over a few pairs and the step with it."""
    from hybrid_vo.road import RoadNormalFilter, tangent_basis

    n = normal_from_pitch(np.radians(-1.5))               # road normal in camera 0 (= world)
    fwd = tangent_basis(n)[2]                                    # along the road
    step = 0.9
    frames = [render_road(pose(np.eye(3), k * step * fwd), n) for k in range(7)]
    R, t = np.eye(3), -fwd                                # X_1 = X_0 - step fwd
    cfg = RoadConfig(pitch_rad=0.0)
    region = road_region(INTR, cfg)
    prior = fit_road_homography(frames[0], frames[1], R, t, INTR, region, None, cfg)
    assert prior.ok
    prior_err = abs(cfg.camera_height_m / prior.height / step - 1)
    assert prior_err > 0.04
    f = RoadNormalFilter(cfg)
    for k in range(6):
        f.predict()
        plane = fit_road_homography(frames[k], frames[k + 1], R, t, INTR, region, None, cfg, normal_filter=f)
        assert plane.ok, plane.status
    assert abs(np.degrees(f.pitch) + 1.5) < 0.4
    assert abs(cfg.camera_height_m / plane.height / step - 1) < 0.4 * prior_err
    assert f.n_updates == 6
