"""Back-projection with skew and the depth filters used before mapping."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.errors import InputError
from hybrid_vo.geometry.camera import Intrinsics, project
from hybrid_vo.geometry.se3 import make_pose, rot_y
from hybrid_vo.mapping.points import DepthFilter, frame_points, valid_depth_mask, voxel_downsample

SKEWED = Intrinsics(fx=100.0, fy=90.0, cx=31.5, cy=15.5, width=64, height=32, skew=7.0)


def test_frame_points_with_skew_reproject_to_their_pixels():
    rng = np.random.default_rng(1)
    depth = rng.uniform(3.0, 9.0, (32, 64)).astype(np.float32)
    T = make_pose(rot_y(0.3), [1.0, -0.5, 2.0])
    fp = frame_points(depth, SKEWED, T, filt=DepthFilter(max_rel_gradient=0, erode_px=0))
    assert fp.mask.all() and len(fp.points) == 64 * 32
    cam = (fp.points - T[:3, 3]) @ T[:3, :3]           # world -> camera
    uv, z = project(cam, SKEWED)
    v, u = np.nonzero(fp.mask)
    np.testing.assert_allclose(uv, np.stack([u, v], -1), atol=1e-9)
    np.testing.assert_allclose(z, depth[v, u], rtol=1e-6)
    np.testing.assert_allclose(fp.origin, T[:3, 3])
    # ignoring the skew would put the points elsewhere: the skew term matters here
    no_skew = Intrinsics(100.0, 90.0, 31.5, 15.5, 64, 32, 0.0)
    fp0 = frame_points(depth, no_skew, T, filt=DepthFilter(max_rel_gradient=0, erode_px=0))
    assert np.abs(fp0.points - fp.points).max() > 0.1


def test_depth_edges_far_points_and_invalid_pixels_are_filtered():
    depth = np.full((32, 64), 5.0, np.float32)
    depth[:, 40:] = 20.0          # a depth edge at column 40
    depth[5:8, 5:8] = 0.0         # a hole (sky / invalid)
    depth[20:24, 10:14] = 55.0    # beyond the range limit
    m = valid_depth_mask(depth, DepthFilter(max_depth=40.0, max_rel_gradient=0.1, erode_px=1))
    assert not m[:, 39].any() and not m[:, 40].any()     # both sides of the edge
    assert m[10:30, 20:38].all() and m[10:30, 42:62].all()
    assert not m[4:9, 4:9].any()                         # the hole and its eroded rim
    assert not m[20:24, 10:14].any()                     # too far
    assert not m[0].any() and not m[:, 0].any()          # the image border
    # a smooth ramp (a road seen at a slant) is kept
    ramp = np.tile(np.linspace(4.0, 8.0, 64, dtype=np.float32), (32, 1))
    assert valid_depth_mask(ramp, DepthFilter(erode_px=0)).all()


def test_confidence_stride_and_bad_input():
    depth = np.full((32, 64), 5.0, np.float32)
    conf = np.ones_like(depth)
    conf[:, :32] = 0.1
    m = valid_depth_mask(depth, DepthFilter(erode_px=0, min_confidence=0.5), conf)
    assert not m[:, :32].any() and m[:, 32:].all()
    m = valid_depth_mask(depth, DepthFilter(erode_px=0, stride=4))
    assert m.sum() == (32 // 4) * (64 // 4)
    nan = depth.copy()
    nan[3, 3] = np.nan
    assert not valid_depth_mask(nan, DepthFilter(erode_px=0))[3, 3]
    with pytest.raises(InputError):
        frame_points(depth[:10], SKEWED, np.eye(4))
    with pytest.raises(InputError):
        DepthFilter(min_depth=5.0, max_depth=1.0)


def test_voxel_downsample_averages_per_voxel():
    pts = np.array([[0.01, 0.01, 0.01], [0.03, 0.03, 0.03], [1.01, 0.0, 0.0]])
    cols = np.array([[0, 0, 0], [100, 200, 50], [10, 10, 10]], np.uint8)
    p, c = voxel_downsample(pts, cols, 0.1)
    order = np.argsort(p[:, 0])
    np.testing.assert_allclose(p[order][0], [0.02, 0.02, 0.02])
    assert c[order][0].tolist() == [50, 100, 25]
    assert len(p) == 2
