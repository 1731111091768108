"""Stereo SGBM + PnP reference baseline (VISO2-S style)."""
from __future__ import annotations

import numpy as np
import pytest
from plane_world import PlaneWorldSequence, forward_poses, kitti_like_intrinsics

from baselines.common import per_frame_errors
from baselines.stereo_pnp import (FEW_POINTS, OK, StereoParams, lift_points, pnp_step,
                                  run_stereo_pnp, sgbm_disparity, stereo_depth)
from hybrid_vo.frontend.flow import to_grey
from hybrid_vo.errors import InputError
from hybrid_vo.geometry.se3 import make_pose, rot_y, rotation_angle


def test_pnp_step_recovers_pose_with_outliers():
    rng = np.random.default_rng(0)
    intr = kitti_like_intrinsics(621, 188)
    K = intr.K
    X0 = np.column_stack([rng.uniform(-8, 8, 300), rng.uniform(-2, 1.7, 300),
                          rng.uniform(4, 40, 300)])
    T_rel = make_pose(rot_y(0.03), [0.1, -0.02, 1.2])  # camera 1 in camera 0
    T10 = np.linalg.inv(T_rel)
    X1 = X0 @ T10[:3, :3].T + T10[:3, 3]
    uv1 = X1[:, :2] / X1[:, 2:] * [intr.fx, intr.fy] + [intr.cx, intr.cy]
    uv1 += rng.normal(0, 0.2, uv1.shape)
    uv1[:30] += rng.uniform(-30, 30, (30, 2))
    res = pnp_step(X0, uv1, K, StereoParams())
    assert res is not None
    T, inl = res
    assert np.linalg.norm(T[:3, 3] - T_rel[:3, 3]) < 0.01
    assert np.degrees(rotation_angle(T[:3, :3].T @ T_rel[:3, :3])) < 0.05
    assert inl[:30].mean() < 0.2 and inl[30:].mean() > 0.9
    assert pnp_step(X0[:5], uv1[:5], K) is None


def test_stereo_depth_of_the_road_matches_geometry(plane_world):
    intr = plane_world.intrinsics
    left, right = to_grey(plane_world.image(0)), to_grey(plane_world.right_image(0))
    disp = sgbm_disparity(left, right, 48, 5)
    assert disp.shape == left.shape and (disp > 0).mean() > 0.5
    depth = stereo_depth(left, right, intr, plane_world.stereo.baseline)
    # road rows near the bottom: depth along a row of the road plane, pitched camera
    v = np.arange(intr.height - 25, intr.height - 5)
    uv = np.column_stack([np.full(len(v), intr.cx), v]).astype(float)
    X, valid = lift_points(uv, depth, intr)
    assert valid.all()
    n = np.array([0.0, np.cos(0.03), np.sin(0.03)])  # the road normal of the test world
    np.testing.assert_allclose(X @ n, 1.7, rtol=0.03)


def test_recovers_motion_within_a_few_percent(plane_world):
    poses, info = run_stereo_pnp(plane_world, progress=False)
    assert all(s == OK for s in info["status"][1:]) and info["n_failed"] == 0
    err = per_frame_errors(plane_world.poses, poses)
    np.testing.assert_array_less(np.abs(err["scale_ratio"] - 1.0), 0.02)
    np.testing.assert_array_less(err["trans_err_m"], 0.03)
    np.testing.assert_array_less(err["rot_err_deg"], 0.05)


def test_needs_a_right_camera():
    seq = PlaneWorldSequence(forward_poses(3), kitti_like_intrinsics(), baseline=None)
    with pytest.raises(InputError, match="no stereo rig"):
        run_stereo_pnp(seq, progress=False)


def test_missing_right_image_is_input_error():
    seq = PlaneWorldSequence(forward_poses(3), kitti_like_intrinsics(), baseline=0.54)
    seq.right_image = lambda i: None
    with pytest.raises(InputError, match="no right image"):
        run_stereo_pnp(seq, progress=False)


def test_blank_frames_fail_with_identity_motion():
    seq = PlaneWorldSequence(forward_poses(3), kitti_like_intrinsics(), baseline=0.54, blank=True)
    poses, info = run_stereo_pnp(seq, progress=False)
    assert info["status"][1:] == [FEW_POINTS] * 2 and info["n_failed"] == 2
    np.testing.assert_allclose(poses, np.tile(np.eye(4), (3, 1, 1)))


def test_translation_refit_on_near_points():
    """With the rotation fixed, the translation is refitted on the near points only: a wrong
    starting translation is corrected and far points with biased depth cannot pull it."""
    from baselines.stereo_pnp import refine_translation_near

    rng = np.random.default_rng(3)
    intr = kitti_like_intrinsics(621, 188)
    K = intr.K
    X0 = np.column_stack([rng.uniform(-10, 10, 400), rng.uniform(-3, 1.7, 400),
                          np.concatenate([rng.uniform(5, 25, 100), rng.uniform(35, 60, 300)])])
    T_rel = make_pose(rot_y(0.01), [0.05, 0.0, 1.0])
    T10 = np.linalg.inv(T_rel)
    X1 = X0 @ T10[:3, :3].T + T10[:3, 3]
    uv1 = X1[:, :2] / X1[:, 2:] * [intr.fx, intr.fy] + [intr.cx, intr.cy]
    uv1 += rng.normal(0, 0.2, uv1.shape)
    X0_measured = X0.copy()
    X0_measured[100:] *= 1.3  # far stereo depth 30 % too deep
    start = T_rel.copy()
    start[:3, 3] += [0.1, -0.05, 0.15]
    near = X0_measured[:, 2] < 30.0
    T = refine_translation_near(start, X0_measured, uv1, K, near)
    assert np.linalg.norm(T[:3, 3] - T_rel[:3, 3]) < 0.01
    np.testing.assert_allclose(T[:3, :3], start[:3, :3])
    T_far = refine_translation_near(start, X0_measured, uv1, K, ~near)
    assert np.linalg.norm(T_far[:3, 3] - T_rel[:3, 3]) > 0.05  # the biased points would
