"""The synthetic worlds' camera rig: KITTI odometry sequence 00's calibration (full resolution
1241 x 376, scaled to any working size), cameras 2 and 3 at KITTI's x offsets from camera 0
(no y/z offsets), and the calib.txt it is written as."""
from __future__ import annotations

import numpy as np

from hybrid_vo.geometry.camera import Intrinsics

# KITTI sequence 00 calibration (full resolution 1241 x 376)
KITTI_FULL_SIZE = (1241, 376)


KITTI_FX, KITTI_CX, KITTI_CY = 718.856, 607.1928, 185.2157


# x offsets t_x = P[0,3] / fx of KITTI's rectified cameras (P_c = K [I | t_c])
CAMERA_TX = {0: 0.0, 1: -386.1448 / 718.856, 2: 45.38225 / 718.856, 3: -337.2877 / 718.856}


KITTI_TR = np.array([
    [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
    [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
    [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01]])


def kitti_intrinsics(size=(320, 96)):
    """KITTI cam2 intrinsics (sequence 00) scaled to ``size`` (W, H)."""
    full = Intrinsics(KITTI_FX, KITTI_FX, KITTI_CX, KITTI_CY, *KITTI_FULL_SIZE)
    return full if tuple(size) == KITTI_FULL_SIZE else full.scaled(int(size[0]), int(size[1]))


def T_cam0_cam(camera: int) -> np.ndarray:
    """Pose of rectified camera ``camera`` in camera 0 (a pure x translation, -t_x)."""
    T = np.eye(4)
    T[0, 3] = -CAMERA_TX[camera]
    return T


def calib_text(size) -> str:
    K = kitti_intrinsics(size).K
    lines = []
    for c in range(4):
        P = K @ np.hstack([np.eye(3), np.array([[CAMERA_TX[c]], [0.0], [0.0]])])
        lines.append(f"P{c}: " + " ".join(f"{x:.12e}" for x in P.ravel()))
    lines.append("Tr: " + " ".join(f"{x:.12e}" for x in KITTI_TR.ravel()))
    return "\n".join(lines) + "\n"
