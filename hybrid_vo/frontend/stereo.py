"""Stereo depth from a rectified pair with OpenCV semi-global block matching (SGBM).

The reference (and optional teacher) for the learned depth network where right images exist.
"""
from __future__ import annotations

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.frontend.flow import to_grey
from hybrid_vo.geometry.camera import Intrinsics


def sgbm_disparity(left: np.ndarray, right: np.ndarray, num_disparities: int | None = None,
                   block_size: int = 5) -> np.ndarray:
    """Left-image disparity (H, W) float32 in pixels (<= 0 invalid) of a rectified pair.

    num_disparities defaults to width / 4.8 rounded up to 16 (64 at 320 px, ~256 at 1242 px:
    down to ~1.5 m with the KITTI rig).
    """
    import cv2

    if left.shape[:2] != right.shape[:2]:
        raise InputError(f"sgbm: left and right differ in size: {left.shape[:2]} vs {right.shape[:2]}")
    h, w = left.shape[:2]
    if num_disparities is None:
        num_disparities = int(np.ceil(w / 4.8 / 16.0) * 16)
    num_disparities = max(16, int(num_disparities) // 16 * 16)
    bs = int(block_size) | 1
    sgbm = cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=num_disparities, blockSize=bs,
        P1=8 * bs * bs, P2=32 * bs * bs, disp12MaxDiff=1, uniquenessRatio=10,
        speckleWindowSize=50 if w < 640 else 100, speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    disp = sgbm.compute(to_grey(left), to_grey(right)).astype(np.float32) / 16.0
    return disp


def sgbm_depth(left: np.ndarray, right: np.ndarray, intrinsics: Intrinsics, baseline: float,
               num_disparities: int | None = None, block_size: int = 5,
               max_depth: float = 80.0) -> np.ndarray:
    """Metric z-depth (H, W) float32 of the left image, 0 = invalid.

    depth = fx * baseline / disparity; disparities <= 0.5 px, left-border pixels that cannot
    be matched and depths beyond ``max_depth`` metres are invalid (0).
    """
    if baseline <= 0:
        raise InputError(f"sgbm_depth: baseline must be positive metres, got {baseline}")
    if (left.shape[1], left.shape[0]) != intrinsics.size:
        raise InputError(f"sgbm_depth: image is {left.shape[1]}x{left.shape[0]} but the intrinsics "
                         f"are for {intrinsics.width}x{intrinsics.height}")
    disp = sgbm_disparity(left, right, num_disparities, block_size)
    depth = np.zeros_like(disp)
    ok = disp > 0.5
    depth[ok] = intrinsics.fx * baseline / disp[ok]
    depth[depth > max_depth] = 0.0
    return depth.astype(np.float32)
