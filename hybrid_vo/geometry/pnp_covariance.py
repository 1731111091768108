"""The covariance of a two-view pose from its reprojection residuals: the PnP pose given the
points (:func:`pose_covariance`) and the essential-matrix pose with each point's depth
marginalised (:func:`essential_covariance`), both 6x6 in GTSAM Pose3 order (rotation,
translation) in the frame of the pair's first camera (docs/conventions.md), times calibrated
multipliers."""
from __future__ import annotations

import numpy as np

from hybrid_vo.geometry.camera import Intrinsics, project, projection_jacobian
from hybrid_vo.geometry.se3 import cov_local_to_first


def reprojection_jacobian(P1: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """(2N, 6) Jacobian of the pixel projections of points P1 (N,3) (in camera k+1) with
    respect to a right perturbation T_rel -> T_rel @ Exp(xi), xi = (omega, v).

    Then P1 -> Exp(-xi) P1 ~ P1 + [P1]x omega - v.
    """
    x, y, z = P1[:, 0], P1[:, 1], P1[:, 2]
    Jp = projection_jacobian(P1, intr)
    dP = np.zeros((len(P1), 3, 6))
    dP[:, 0, 1], dP[:, 0, 2] = -z, y        # [P1]x
    dP[:, 1, 0], dP[:, 1, 2] = z, -x
    dP[:, 2, 0], dP[:, 2, 1] = -y, x
    dP[:, :, 3:] = -np.eye(3)
    return np.einsum("nij,njk->nik", Jp, dP).reshape(-1, 6)


def scaled_covariance(T_rel: np.ndarray, info: np.ndarray, scale_rot: float, scale_trans: float
                  ) -> np.ndarray | None:
    """Covariance in the frame of camera k from the information matrix of a right
    perturbation of T_rel, times the (rotation, translation) variance multipliers; None when
    ``info`` is singular."""
    try:
        cov_local = np.linalg.inv(0.5 * (info + info.T))
    except np.linalg.LinAlgError:
        return None
    cov = cov_local_to_first(T_rel, 0.5 * (cov_local + cov_local.T))
    D = np.diag([np.sqrt(scale_rot)] * 3 + [np.sqrt(scale_trans)] * 3)
    return D @ cov @ D


def pose_covariance(P1: np.ndarray, residuals: np.ndarray, T_rel: np.ndarray, intr: Intrinsics,
                    min_pixel_sigma: float, scale: tuple[float, float]) -> np.ndarray | None:
    """6x6 covariance (frame of camera k) of the pose that maps the points P1 (N, 3, camera
    k+1 coordinates) to their pixels, with reprojection ``residuals`` (N, 2) px:
    sigma^2 (J^T J)^-1 with sigma^2 the residual variance (floored), times the calibrated
    multipliers ``scale`` (rotation, translation). None when J^T J is singular."""
    r = np.asarray(residuals, float).ravel()
    sigma2 = max(float(r @ r) / max(len(r) - 6, 1), min_pixel_sigma**2)
    J = reprojection_jacobian(P1, intr)
    return scaled_covariance(T_rel, J.T @ J / sigma2, *scale)


def essential_covariance(P1: np.ndarray, rays_k: np.ndarray, uv_k1: np.ndarray, T_rel: np.ndarray,
                         intr: Intrinsics, point_depth_sigma: float, min_pixel_sigma: float,
                         scale: tuple[float, float], res_k: np.ndarray | None = None
                         ) -> np.ndarray | None:
    """6x6 covariance (frame of camera k) of a two-view pose with uncertain point depths.

    P1: (N, 3) points in camera k+1; rays_k: (N, 3) their viewing rays in camera k (z = 1),
    so X_k = z * ray. Each point's depth z is a nuisance parameter with a prior of relative
    std ``point_depth_sigma`` (the depth map); it is marginalised out per point (Schur
    complement), which leaves rotation and direction to the flow and the scale to the depth
    priors. Residual variance from the k+1 reprojections (floored at ``min_pixel_sigma`` px);
    the calibrated multipliers ``scale`` (rotation, translation) applied. The model puts all pixel noise on frame k+1; triangulation splits it between
    the views, so the frame-k residuals ``res_k`` ((N, 2) px), when given, are added back.
    None when the information matrix is singular."""
    r = (project(P1, intr)[0] - uv_k1).ravel()
    n = len(P1)
    ss = float(r @ r) + (float(np.sum(np.square(res_k))) if res_k is not None else 0.0)
    sigma2 = max(ss / max(n - 5, 1), min_pixel_sigma**2)
    Jx = reprojection_jacobian(P1, intr).reshape(n, 2, 6)
    # d pixel / d z_i: the projection Jacobian times d P1 / d z = R_{k+1<-k} ray_i
    R_k1k = T_rel[:3, :3].T
    Jz = np.einsum("nij,nj->ni", projection_jacobian(P1, intr), rays_k @ R_k1k.T)   # (n, 2)
    zk = np.linalg.norm(P1 - T_rel[:3, :3].T @ (-T_rel[:3, 3]), axis=1) / np.linalg.norm(rays_k, axis=1)
    prior = 1.0 / np.maximum(point_depth_sigma * zk, 1e-6) ** 2       # info of each z_i
    A = np.einsum("nij,nik->jk", Jx, Jx) / sigma2
    b = np.einsum("nij,ni->nj", Jx, Jz) / sigma2                           # (n, 6)
    c = np.einsum("ni,ni->n", Jz, Jz) / sigma2 + prior
    info = A - np.einsum("nj,nk,n->jk", b, b, 1.0 / c)
    return scaled_covariance(T_rel, info, *scale)
