"""Where the road is (hybrid_vo.road.region): the region and the road points."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.geometry.camera import project
from hybrid_vo.geometry.se3 import so3_exp
from hybrid_vo.road import RoadConfig, RoadTracker, dense_road_matches, normal_from_pitch, points_from_two_view, road_region
from road_scenes import INTR, road_points


def test_two_view_points_give_the_metric_translation_length():
    rng = np.random.default_rng(11)
    n = normal_from_pitch(-0.01)
    road = road_points(rng, 500, n, noise=0.0, z=(5.0, 20.0), half_width=3.0)
    R = so3_exp(np.array([0.001, 0.01, -0.002]))       # X_1 = R X_0 + t
    t_metric = np.array([0.05, -0.02, 1.1])
    uv0, z0 = project(road, INTR)
    uv1, z1 = project(road @ R.T + t_metric, INTR)
    cfg = RoadConfig(pitch_rad=0.0)
    region = road_region(INTR, cfg)
    X, uv, w = points_from_two_view(uv0, uv1, R, t_metric / np.linalg.norm(t_metric), INTR, region)
    assert len(X) > 200 and np.all(region.cells_of(uv) >= 0)
    rs = RoadTracker(cfg).step(X, w, region.cells_of(uv), region.n_cells)
    assert rs.ok and rs.scale == pytest.approx(np.linalg.norm(t_metric), rel=1e-3)


def test_dense_road_matches_use_only_the_region_and_the_fb_check():
    cfg = RoadConfig(pitch_rad=0.0)
    region = road_region(INTR, cfg)
    flow = np.zeros((96, 320, 2), np.float32)
    flow[..., 1] = 2.0
    bw = -flow.copy()
    bw[60:, :160] = 0.0                     # the backward flow disagrees on the lower left
    c = dense_road_matches(flow, region, flow_bw=bw, stride=2)
    assert len(c) > 100
    assert np.all(region.mask[c.uv_k[:, 1].astype(int), c.uv_k[:, 0].astype(int)])
    assert not np.any((c.uv_k[:, 1] >= 62) & (c.uv_k[:, 0] < 158))
    np.testing.assert_allclose(c.uv_k1 - c.uv_k, np.tile([0.0, 2.0], (len(c), 1)))


def test_road_region_lies_below_the_horizon():
    cfg = RoadConfig(pitch_rad=0.0)
    region = road_region(INTR, cfg)
    rows = np.nonzero(region.mask.any(axis=1))[0]
    # the horizon of a level camera is row cy = 47; z < 12 h starts f / 12 = 15 rows below it
    assert rows.min() >= 47 + 183.0 / cfg.depth_ratio - 1 and rows.max() == 95
    assert region.n_cells >= 12 and region.cell[~region.mask].max() == -1
