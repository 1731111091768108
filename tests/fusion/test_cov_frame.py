"""The L-VO covariance conversion the pipeline applies (GTSAM local tangent -> axes of the
first pose of the pair, ``cov_local_to_first``): Monte Carlo at a large rotation and GTSAM's
own adjoint."""
from __future__ import annotations

import gtsam
import numpy as np

from hybrid_vo.fusion.pose_graph import cov_first_to_local, cov_local_to_first
from hybrid_vo.geometry.se3 import pose_from_xyz_euler, so3_log

T = pose_from_xyz_euler(np.array([1.5, -0.3, 4.0]), np.array([0.4, 0.8, -0.3]))   # 46 deg yaw


def _anisotropic_cov(seed: int = 3) -> np.ndarray:
    """A correlated 6x6 covariance (rotation rad^2, translation m^2), stds 1e-3..3e-2."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((6, 6)))
    s = np.array([1e-3, 3e-3, 2e-3, 3e-2, 5e-3, 1.5e-2])
    return (Q * s) @ (Q * s).T


def test_local_to_first_matches_sampled_perturbations():
    """xi ~ N(0, C) in GTSAM's local tangent (T' = T Exp(xi)); the error in the first frame's
    axes is (Log(R' R^T), t' - t). Its sample covariance, whitened by cov_local_to_first, is
    I within 0.05 (sampling error ~0.02 at n = 20000); the transposed conversion and the
    untouched local covariance are far off."""
    rng = np.random.default_rng(0)
    C = _anisotropic_cov()
    n = 20000
    xi = rng.multivariate_normal(np.zeros(6), C, size=n)
    R, t = T[:3, :3], T[:3, 3]
    err = np.empty((n, 6))
    for i in range(n):
        Tp = T @ gtsam.Pose3.Expmap(xi[i]).matrix()
        err[i] = np.r_[so3_log(Tp[:3, :3] @ R.T), Tp[:3, 3] - t]
    S = np.cov(err.T)

    def off(model):
        L = np.linalg.cholesky(model)
        W = np.linalg.solve(L, np.linalg.solve(L, S).T)
        return np.abs(W - np.eye(6)).max()

    assert off(cov_local_to_first(T, C)) < 0.05
    Tt = T.copy()
    Tt[:3, :3] = R.T
    assert off(cov_local_to_first(Tt, C)) > 0.5          # R^T instead of R
    assert off(C) > 0.5                                  # no conversion


def test_local_to_first_against_gtsam_adjoint():
    """The first frame's axes with the error about the first pose's own origin: GTSAM's
    AdjointMap of the pure rotation (R, 0); equivalently Ad_T followed by moving the
    translation error from the world origin to t (d_t = eta_v + eta_w x t)."""
    C = _anisotropic_cov(5)
    R, t = T[:3, :3], T[:3, 3]
    Ad_R = gtsam.Pose3(gtsam.Rot3(R), np.zeros(3)).AdjointMap()
    np.testing.assert_allclose(cov_local_to_first(T, C), Ad_R @ C @ Ad_R.T, rtol=1e-10, atol=1e-14)
    Ad_T = gtsam.Pose3(T).AdjointMap()
    M = np.eye(6)
    M[3:, :3] = -np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])   # -[t]x
    np.testing.assert_allclose(cov_local_to_first(T, C), M @ Ad_T @ C @ Ad_T.T @ M.T,
                               rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(cov_first_to_local(T, cov_local_to_first(T, C)), C, rtol=1e-10, atol=1e-14)
