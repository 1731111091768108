"""The road plane through 3D points (hybrid_vo.road.plane): the fit and its failure flags."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.road import RoadConfig, RoadTracker, angle_deg, fit_road_plane, normal_from_pitch, points_from_depth, road_region
from road_scenes import H_CAM, INTR, road_points, clutter, plane_depth


@pytest.mark.parametrize("unit", [0.2, 1.0, 7.0])
@pytest.mark.parametrize("pitch", [0.0, -0.03, 0.02])
def test_fit_recovers_the_plane_among_walls_cars_kerbs_and_noise(unit, pitch):
    rng = np.random.default_rng(3)
    n_true = normal_from_pitch(pitch, roll=0.004)
    road = road_points(rng, 400, n_true)
    X = np.vstack([road, clutter(rng)]) * unit
    # the prior is the configured pitch of another camera: 1 degree off
    cfg = RoadConfig(pitch_rad=pitch + np.radians(1.0))
    plane = fit_road_plane(X, None, cfg)
    assert plane.ok and plane.status == "ok"
    assert plane.height == pytest.approx(H_CAM * unit, rel=0.005)
    assert angle_deg(plane.normal, n_true) < 0.1
    assert plane.inliers[:400].mean() > 0.97 and plane.inliers[400:].mean() < 0.05
    # the fit's standard deviation matches the noise: 1 cm on 400 points spread over 15 m
    assert 0.0005 < np.sqrt(plane.var_height) / unit < 0.005


def test_fit_without_road_points_fails():
    X = np.column_stack([np.zeros(50), -np.ones(50), np.linspace(5, 20, 50)])  # above the camera
    plane = fit_road_plane(X, None, RoadConfig())
    assert not plane.ok and plane.status == "too_few_points"


def test_occluded_road_a_box_filling_the_lower_image():
    cfg = RoadConfig(pitch_rad=0.0)
    n = normal_from_pitch(0.0)
    depth = plane_depth(n)
    region = road_region(INTR, cfg)
    X, uv = points_from_depth(depth, INTR, region)
    clear = fit_road_plane(X, n, cfg, cells=region.cells_of(uv), n_cells=region.n_cells)
    assert clear.ok and clear.height == pytest.approx(H_CAM, rel=1e-3) and clear.coverage == 1.0
    # a van's back 4 m ahead fills the image below row 52 and most of the road region
    box = depth.copy()
    box[52:, 40:280] = 4.0
    X, uv = points_from_depth(box, INTR, region)
    occ = fit_road_plane(X, n, cfg, cells=region.cells_of(uv), n_cells=region.n_cells)
    assert not occ.ok and occ.status == "occluded"
    tr = RoadTracker(cfg, track_height=True)
    assert tr.step(X, None, region.cells_of(uv), region.n_cells).status == "occluded"


def test_crest_is_not_planar_and_flat_road_is():
    rng = np.random.default_rng(5)
    n = normal_from_pitch(0.0)
    cfg = RoadConfig(pitch_rad=0.0)
    road = road_points(rng, 600, n, noise=0.005)
    assert fit_road_plane(road, n, cfg).ok
    # a crest 9 m ahead: beyond it the road falls away by 3 degrees (y grows: down)
    crest = road.copy()
    beyond = crest[:, 2] > 9.0
    crest[beyond, 1] += np.tan(np.radians(3.0)) * (crest[beyond, 2] - 9.0)
    plane = fit_road_plane(crest, n, cfg)
    assert not plane.ok and plane.status == "not_planar" and plane.bend_deg > cfg.max_bend_deg
