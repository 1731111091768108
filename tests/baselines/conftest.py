"""Fixtures of the baseline tests: the plane world of :mod:`plane_world`."""
from __future__ import annotations

import pytest
from plane_world import PlaneWorldSequence, forward_poses, kitti_like_intrinsics


@pytest.fixture(scope="module")
def plane_world():
    """Six frames, 1 m forward per frame, gently turning, pitched camera, stereo 0.54 m."""
    return PlaneWorldSequence(forward_poses(6, step=1.0, yaw_per_frame=0.01),
                              kitti_like_intrinsics(), baseline=0.54)
