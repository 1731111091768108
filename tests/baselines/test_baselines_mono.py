"""Fixed-camera-height monocular baseline (VISO2-M style): its pieces and whole runs."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from plane_world import PlaneWorldSequence, Texture, forward_poses, kitti_like_intrinsics

from baselines.common import (TrackingParams, bucket_points, detect_features, per_frame_errors,
                              track_features)
from baselines.mono_fixed_height import (FEW_TRACKS, OK, STATIONARY, GroundParams,
                                         ground_normal_prior, ground_plane_height,
                                         run_mono_fixed_height)
from hybrid_vo.errors import InputError


def test_bucket_points_caps_each_cell_and_keeps_order():
    pts = np.array([[1, 1], [2, 2], [3, 3], [60, 1], [61, 2], [1, 60]], float)
    keep = bucket_points(pts, (100, 100), (2, 2), per_bucket=2)
    assert keep.tolist() == [0, 1, 3, 4, 5]


def _textured(h=120, w=160, seed=0):
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 1.5)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def test_track_features_recovers_a_known_shift():
    g0 = _textured()
    M = np.float32([[1, 0, 2.5], [0, 1, -1.25]])
    g1 = cv2.warpAffine(g0, M, (g0.shape[1], g0.shape[0]), flags=cv2.INTER_CUBIC)
    tp = TrackingParams().for_width(g0.shape[1])
    p0 = detect_features(g0, tp)
    p1, ok = track_features(g0, g1, p0, tp)
    inner = (p0[:, 0] > 10) & (p0[:, 0] < 140) & (p0[:, 1] > 10) & (p0[:, 1] < 110)
    assert ok[inner].mean() > 0.9
    d = (p1 - p0)[ok & inner]
    np.testing.assert_allclose(np.median(d, axis=0), [2.5, -1.25], atol=0.05)


@pytest.mark.parametrize("scale", [0.3, 1.0, 4.0])
def test_ground_plane_height_is_scale_free_and_ignores_objects(scale):
    rng = np.random.default_rng(2)
    pitch = -0.03
    n = ground_normal_prior(pitch)
    # road points 1.7 m along the normal, in the camera frame, with 1 % noise
    forward = np.array([0.0, -n[2], n[1]])  # along the road, perpendicular to n
    a = rng.uniform(-4, 4, 150)
    z = rng.uniform(4, 30, 150)
    road = 1.7 * n + np.outer(a, [1.0, 0, 0]) + np.outer(z, forward)
    road += rng.normal(0, 0.017, road.shape)
    car = np.column_stack([rng.uniform(-2, 2, 80), rng.uniform(0.3, 1.2, 80),
                           rng.uniform(8, 12, 80)])  # a car body above the road
    X = np.vstack([road, car]) * scale
    g = ground_plane_height(X, pitch)
    assert g is not None
    assert g["height"] == pytest.approx(1.7 * scale, rel=0.01)
    assert g["inliers"][:150].mean() > 0.8 and g["inliers"][150:].mean() < 0.05
    # a wrong pitch prior biases the height (VISO2-M's sensitivity): 0.03 rad -> > 8 %
    g0 = ground_plane_height(X, 0.0)
    assert abs(g0["height"] / (1.7 * scale) - 1) > 0.08
    # the RANSAC plane with a free tilt finds the true plane as well
    gt = ground_plane_height(X, 0.0, GroundParams(max_tilt_deg=4.0))
    assert gt["height"] == pytest.approx(1.7 * scale, rel=0.02)


def test_ground_plane_height_none_without_road_points():
    X = np.column_stack([np.zeros(20), -np.ones(20), np.linspace(5, 20, 20)])  # above camera
    assert ground_plane_height(X) is None


def test_recovers_forward_motion_and_scale_from_the_ground(plane_world):
    poses, info = run_mono_fixed_height(plane_world, height=1.7, pitch=-0.03, progress=False)
    assert poses.shape == (len(plane_world), 4, 4)
    np.testing.assert_allclose(poses[0], np.eye(4))
    assert all(s == OK for s in info["status"][1:])
    err = per_frame_errors(plane_world.poses, poses)
    np.testing.assert_array_less(np.abs(err["scale_ratio"] - 1.0), 0.05)
    np.testing.assert_array_less(err["rot_err_deg"], 0.1)
    rel = np.linalg.inv(poses[:-1]) @ poses[1:]
    gt = np.linalg.inv(plane_world.poses[:-1]) @ plane_world.poses[1:]
    cos = np.sum(rel[:, :3, 3] * gt[:, :3, 3], axis=1) / (
        np.linalg.norm(rel[:, :3, 3], axis=1) * np.linalg.norm(gt[:, :3, 3], axis=1))
    assert cos.min() > 0.999


def test_wrong_height_scales_the_trajectory(plane_world):
    poses, _ = run_mono_fixed_height(plane_world, height=3.4, pitch=-0.03, progress=False)
    err = per_frame_errors(plane_world.poses, poses)
    np.testing.assert_allclose(err["scale_ratio"], 2.0, rtol=0.05)


def test_stationary_frames_keep_the_reference_pose():
    intr = kitti_like_intrinsics()
    moving = forward_poses(3, step=1.0)
    road_poses = np.stack([moving[0], moving[0], moving[0], moving[1], moving[2]])
    seq = PlaneWorldSequence(road_poses, intr)
    poses, info = run_mono_fixed_height(seq, progress=False)
    assert info["status"][1:3] == [STATIONARY, STATIONARY]
    np.testing.assert_allclose(poses[1:3], np.tile(np.eye(4), (2, 1, 1)))
    assert info["status"][3] == OK  # matched against the kept reference (frame 0)
    err = per_frame_errors(seq.poses, poses)
    assert abs(err["scale_ratio"][2] - 1) < 0.05 and abs(err["scale_ratio"][3] - 1) < 0.05


def test_blank_frames_fail_with_identity_motion():
    seq = PlaneWorldSequence(forward_poses(4), kitti_like_intrinsics(), blank=True)
    poses, info = run_mono_fixed_height(seq, progress=False)
    assert info["status"][1:] == [FEW_TRACKS] * 3 and info["n_failed"] == 3
    np.testing.assert_allclose(poses, np.tile(np.eye(4), (4, 1, 1)))


def test_bad_input_raises_input_error():
    intr = kitti_like_intrinsics()
    with pytest.raises(InputError, match="at least 2 frames"):
        run_mono_fixed_height(PlaneWorldSequence(forward_poses(1), intr), progress=False)
    seq = PlaneWorldSequence(forward_poses(3), intr)
    seq.intrinsics = intr.scaled(320, 96)  # frames are rendered at another size
    seq._cache[(0, False)] = np.zeros((146, 480, 3), np.uint8)
    with pytest.raises(InputError, match="intrinsics are for 320x96"):
        run_mono_fixed_height(seq, progress=False)
    with pytest.raises(InputError, match="height"):
        run_mono_fixed_height(PlaneWorldSequence(forward_poses(3), intr), height=0.0,
                              progress=False)


def test_texture_is_deterministic():
    a, b = Texture(3), Texture(3)
    x = np.linspace(0, 5, 50)
    np.testing.assert_array_equal(a(x, x), b(x, x))
