"""Stereo pseudo ground truth: tracks with right-image matches and their bundle adjustment."""
from __future__ import annotations

import numpy as np
import pytest
from plane_world import PlaneWorldSequence, forward_poses, kitti_like_intrinsics, pixel_depth

from hybrid_vo.errors import InputError
from hybrid_vo.eval.real_benchmark import pair_scale_errors
from hybrid_vo.eval.stereo_reference import StereoReferenceParams, bundle_adjust, stereo_reference, stereo_tracks


@pytest.fixture(scope="module")
def world():
    """Six frames, 1 m forward per frame, gently turning, stereo 0.54 m (exact poses)."""
    return PlaneWorldSequence(forward_poses(6, step=1.0, yaw_per_frame=0.01), kitti_like_intrinsics(), baseline=0.54)


def test_right_matches_sit_at_the_true_disparity(world):
    tr = stereo_tracks(world)
    assert len(tr) > 1000 and set(np.unique(tr.frame)) == set(range(len(world)))
    K, b = world.intrinsics, world.stereo.baseline
    z = np.concatenate([pixel_depth(world._poses[i], K, tr.uv_left[tr.frame == i]) for i in range(len(world))])
    order = np.concatenate([np.flatnonzero(tr.frame == i) for i in range(len(world))])
    err = (tr.uv_left[order, 0] - tr.u_right[order]) - K.fx * b / z
    assert np.median(np.abs(err)) < 0.15 and np.mean(np.abs(err) < 0.5) > 0.95 and abs(np.mean(err)) < 0.05


def test_bundle_adjustment_recovers_the_motion(world):
    gt = np.linalg.inv(world.poses[0]) @ world.poses
    poses, info = stereo_reference(world)
    assert np.abs(pair_scale_errors(gt, poses)).max() < 0.01
    assert np.linalg.norm(poses[-1, :3, 3] - gt[-1, :3, 3]) < 0.03
    assert info["rms_px"] < 1.0 and info["observations_per_frame_min"] > 100


def test_bundle_adjustment_repairs_a_bad_start(world):
    gt = np.linalg.inv(world.poses[0]) @ world.poses
    start = gt.copy()
    start[1:, :3, 3] *= 1.2          # 20 % too long
    poses, _ = bundle_adjust(stereo_tracks(world), start, world.intrinsics, world.stereo.baseline,
                             StereoReferenceParams())
    assert np.abs(pair_scale_errors(gt, poses)).max() < 0.01


def test_refuses_a_monocular_sequence():
    class Mono(PlaneWorldSequence):
        @property
        def stereo(self):
            return None

    seq = Mono(forward_poses(3), kitti_like_intrinsics())
    with pytest.raises(InputError, match="right camera"):
        stereo_reference(seq)
