"""SE(3) and Euler-angle helpers on numpy arrays (float64).

Conventions (docs/conventions.md): poses are T_world_cam (4x4); the relative motion from
frame k to k+1 is ``T_rel = inv(T_k) @ T_{k+1}``; Euler angles are (e_z, e_y, e_x) with
``R = Rz(e_z) @ Ry(e_y) @ Rx(e_x)``; 6-vectors and 6x6 covariances use GTSAM's Pose3 tangent
order (rotation first, then translation).
"""
from __future__ import annotations

import numpy as np


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(3,3) rotation and (3,) translation -> (4,4) homogeneous transform."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (..., 4, 4), using R^T rather than a general inverse."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def relative(T_a: np.ndarray, T_b: np.ndarray) -> np.ndarray:
    """Motion of b expressed in a: inv(T_a) @ T_b. Works on (...,4,4)."""
    return invert(T_a) @ T_b


def relative_poses(poses: np.ndarray) -> np.ndarray:
    """(N,4,4) absolute poses -> (N-1,4,4) consecutive relative motions inv(T_k) @ T_{k+1}."""
    poses = np.asarray(poses, dtype=float)
    return invert(poses[:-1]) @ poses[1:]


def accumulate(rel: np.ndarray, T0: np.ndarray | None = None) -> np.ndarray:
    """(N-1,4,4) relative motions -> (N,4,4) absolute poses starting at T0 (identity)."""
    rel = np.asarray(rel, dtype=float)
    out = np.empty((len(rel) + 1, 4, 4))
    out[0] = np.eye(4) if T0 is None else T0
    for k, T in enumerate(rel):
        out[k + 1] = out[k] @ T
    return out


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_zyx_to_matrix(e: np.ndarray) -> np.ndarray:
    """Euler angles (..., 3) = (e_z, e_y, e_x) in radians -> rotation (..., 3, 3),
    R = Rz(e_z) @ Ry(e_y) @ Rx(e_x)."""
    e = np.asarray(e, dtype=float)
    ez, ey, ex = e[..., 0], e[..., 1], e[..., 2]
    cz, sz = np.cos(ez), np.sin(ez)
    cy, sy = np.cos(ey), np.sin(ey)
    cx, sx = np.cos(ex), np.sin(ex)
    R = np.empty(e.shape[:-1] + (3, 3))
    R[..., 0, 0] = cz * cy
    R[..., 0, 1] = cz * sy * sx - sz * cx
    R[..., 0, 2] = cz * sy * cx + sz * sx
    R[..., 1, 0] = sz * cy
    R[..., 1, 1] = sz * sy * sx + cz * cx
    R[..., 1, 2] = sz * sy * cx - cz * sx
    R[..., 2, 0] = -sy
    R[..., 2, 1] = cy * sx
    R[..., 2, 2] = cy * cx
    return R


def matrix_to_euler_zyx(R: np.ndarray) -> np.ndarray:
    """Rotation (..., 3, 3) -> Euler angles (..., 3) = (e_z, e_y, e_x), inverse of
    :func:`euler_zyx_to_matrix` for |e_y| < pi/2."""
    R = np.asarray(R, dtype=float)
    ey = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    ez = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    ex = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    return np.stack([ez, ey, ex], axis=-1)


def pose_from_xyz_euler(t: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Translation (..., 3) and Euler (e_z, e_y, e_x) (..., 3) -> (..., 4, 4)."""
    t = np.asarray(t, dtype=float)
    R = euler_zyx_to_matrix(e)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Angle (radians) of rotation matrices (..., 3, 3), as the KITTI devkit computes it:
    acos(max(min((trace - 1) / 2, 1), -1))."""
    R = np.asarray(R, dtype=float)
    d = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    return np.arccos(np.clip(d, -1.0, 1.0))


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation (3,3) -> axis-angle vector (3,) (the SO(3) logarithm)."""
    R = np.asarray(R, dtype=float)
    angle = float(rotation_angle(R))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-8:
        return 0.5 * w
    if np.pi - angle < 1e-6:
        # near pi: axis from the diagonal of (R + I) / 2
        A = 0.5 * (R + np.eye(3))
        axis = np.sqrt(np.clip(np.diag(A), 0.0, None))
        i = int(np.argmax(axis))
        axis = A[:, i] / max(np.sqrt(A[i, i]), 1e-12)
        return angle * axis / np.linalg.norm(axis)
    return angle / (2.0 * np.sin(angle)) * w


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3,) -> rotation (3,3) (Rodrigues)."""
    w = np.asarray(w, dtype=float).reshape(3)
    theta = np.linalg.norm(w)
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-8:
        return np.eye(3) + K
    K /= theta
    return np.eye(3) + np.sin(theta) * K + (1.0 - np.cos(theta)) * (K @ K)


def conjugate(T: np.ndarray, T_a_b: np.ndarray) -> np.ndarray:
    """Re-express poses of frame a as poses of rigidly attached frame b.

    Given T_world_a (..., 4, 4) and the fixed T_a_b, returns
    inv(T_a_b) @ T_world_a @ T_a_b, i.e. poses of b relative to the first b frame when
    T_world_a is relative to the first a frame (how KITTI cam0 poses become cam2 poses).
    """
    return invert(T_a_b) @ np.asarray(T, dtype=float) @ T_a_b


def adjoint(T: np.ndarray) -> np.ndarray:
    """6x6 adjoint of a pose in GTSAM's (rotation, translation) tangent order."""
    R = T[:3, :3]
    t = T[:3, 3]
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[3:, 3:] = R
    A[3:, :3] = tx @ R
    return A


def _rot_block(R: np.ndarray) -> np.ndarray:
    B = np.zeros((6, 6))
    B[:3, :3] = R
    B[3:, 3:] = R
    return B


def cov_first_to_local(T_rel: np.ndarray, cov_first: np.ndarray) -> np.ndarray:
    """(6, 6) covariance of a relative pose in the frame of the pair's first pose (d_theta, d_t
    in its axes, rotation first) -> GTSAM's BetweenFactor tangent (a right perturbation of
    T_rel: omega = R^T d_theta, v = R^T d_t)."""
    B = _rot_block(np.asarray(T_rel)[:3, :3].T)
    return B @ np.asarray(cov_first) @ B.T


def cov_local_to_first(T_rel: np.ndarray, cov_local: np.ndarray) -> np.ndarray:
    """Inverse of :func:`cov_first_to_local`."""
    B = _rot_block(np.asarray(T_rel)[:3, :3])
    return B @ np.asarray(cov_local) @ B.T


def perturb_pose(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """T perturbed in the frame-of-camera-k convention: R' = Exp(d_theta) R, t' = t + d_t,
    xi = (d_theta, d_t) (6,). Used to sample and to test covariances."""
    out = np.array(T, dtype=float)
    out[:3, :3] = so3_exp(xi[:3]) @ out[:3, :3]
    out[:3, 3] = out[:3, 3] + xi[3:]
    return out
