"""Open3D TSDF fusion: surfaces near the true geometry, skew handling, outlier removal."""
from __future__ import annotations

import numpy as np

from hybrid_vo.geometry.camera import Intrinsics
from hybrid_vo.mapping.metrics import nearest_distances
from hybrid_vo.mapping.tsdf import TSDFConfig, TSDFMap, remove_skew, statistical_outlier_filter
from map_scene import GROUND_Y, INTR, forward_poses, render_depth, surface_samples

CFG = TSDFConfig(voxel_size=0.1, trunc_voxels=4.0, min_weight=1.0, initial_blocks=500)


def test_tsdf_points_lie_on_a_known_plane():
    intr = Intrinsics(120.0, 120.0, 47.5, 23.5, 96, 48)
    m = TSDFMap(CFG)
    for k in range(4):
        T = np.eye(4)
        T[0, 3] = 0.2 * k
        m.integrate(np.full((48, 96), 6.0, np.float32), intr, T)
    pts, cols = m.extract_points(min_weight=2.0)
    assert len(pts) > 200 and cols.shape == pts.shape
    assert np.median(np.abs(pts[:, 2] - 6.0)) < 0.02
    assert np.abs(pts[:, 2] - 6.0).max() < CFG.voxel_size


def test_tsdf_of_the_scene_is_accurate_and_min_weight_needs_several_views():
    m = TSDFMap(CFG)
    poses = forward_poses(5)
    for T in poses:
        m.integrate(render_depth(T), INTR, T)
    pts, _ = m.extract_points()
    ref = surface_samples(0.05)
    d = nearest_distances(pts, ref)
    assert np.median(d) < 0.03 and np.mean(d < 0.2) > 0.97
    # points seen by only one frame are not in a min_weight=5 surface
    few, _ = m.extract_points(min_weight=5.0)
    assert 0 < len(few) < len(pts)


def test_skewed_camera_is_resampled_to_the_same_surface():
    skewed = Intrinsics(120.0, 120.0, 47.5, 23.5, 96, 48, skew=15.0)
    T = forward_poses(1)[0]
    depth = render_depth(T, skewed)       # what a skewed camera sees
    d0, _, intr0 = remove_skew(depth, None, skewed)
    assert intr0.skew == 0.0
    straight = render_depth(T, intr0)      # the skew-free camera's own rendering
    both = (d0 > 0) & (straight > 0)
    assert both.mean() > 0.6
    assert np.median(np.abs(d0[both] - straight[both])) < 1e-3
    m = TSDFMap(CFG)
    m.integrate(depth, skewed, T)
    pts, _ = m.extract_points(remove_outliers=False)
    assert np.median(nearest_distances(pts, surface_samples(0.05))) < 0.03


def test_statistical_outlier_filter_removes_isolated_points():
    rng = np.random.default_rng(0)
    g = np.stack(np.meshgrid(np.arange(30) * 0.05, np.arange(30) * 0.05), -1).reshape(-1, 2)
    plane = np.c_[g, np.full(len(g), GROUND_Y)]
    far = rng.uniform(5, 10, (10, 3))
    pts, cols = statistical_outlier_filter(np.vstack([plane, far]), np.zeros((len(plane) + 10, 3)), 10, 2.0)
    assert len(pts) >= len(plane) - 5 and nearest_distances(far, pts).min() > 1.0


def test_a_frame_without_valid_depth_is_skipped_not_an_error():
    """A frame whose depth is all invalid (sky, a blank sensor frame) integrates nothing;
    Open3D's "No block is touched" must not stop the map."""
    poses = forward_poses(3)
    tsdf = TSDFMap(TSDFConfig(voxel_size=0.2))
    tsdf.integrate(np.zeros((INTR.height, INTR.width), np.float32), INTR, poses[0])
    tsdf.integrate(render_depth(poses[1]), INTR, poses[1])
    assert tsdf.n_frames == 2 and len(tsdf.extract_mesh(1.0).vertices) > 0
