"""Covariance calibration: normalised estimation error squared (NEES) of relative poses.

For a calibrated 6-dof estimator the mean NEES is 6 (chi^2 with 6 degrees of freedom);
larger means over-confident covariances, smaller under-confident. Errors and covariances are
in the frame of the first pose of each pair (docs/conventions.md):
e = (Log(R_gt R_est^T), t_gt - t_est).
"""
from __future__ import annotations

import numpy as np

from hybrid_vo.geometry.se3 import so3_log


def relative_pose_error(T_est: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """(M, 6) errors (d_theta, d_t) of relative poses (M, 4, 4) against ground truth."""
    T_est = np.asarray(T_est, dtype=float).reshape(-1, 4, 4)
    T_gt = np.asarray(T_gt, dtype=float).reshape(-1, 4, 4)
    out = np.empty((len(T_est), 6))
    for m, (Te, Tg) in enumerate(zip(T_est, T_gt)):
        out[m, :3] = so3_log(Tg[:3, :3] @ Te[:3, :3].T)
        out[m, 3:] = Tg[:3, 3] - Te[:3, 3]
    return out


def nees(T_est: np.ndarray, cov: np.ndarray, T_gt: np.ndarray,
         dims: slice | list[int] | None = None) -> np.ndarray:
    """(M,) NEES e^T Sigma^-1 e of each estimate; ``dims`` restricts to a block (e.g.
    slice(3, 6) for translation only, then the calibrated mean is 3)."""
    e = relative_pose_error(T_est, T_gt)
    cov = np.asarray(cov, dtype=float).reshape(-1, 6, 6)
    if dims is not None:
        idx = np.arange(6)[dims]
        e = e[:, idx]
        cov = cov[:, idx][:, :, idx]
    return np.einsum("mi,mi->m", e, np.linalg.solve(cov, e[..., None])[..., 0])


def mean_nees(T_est: np.ndarray, cov: np.ndarray, T_gt: np.ndarray,
              mask: np.ndarray | None = None) -> float:
    """Mean NEES over the estimates selected by ``mask`` (all when None); NaN when none."""
    v = nees(T_est, cov, T_gt)
    if mask is not None:
        v = v[np.asarray(mask, dtype=bool)]
    return float(np.mean(v)) if v.size else float("nan")
