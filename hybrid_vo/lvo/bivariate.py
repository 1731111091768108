"""Bivariate Gaussian loss, inference and 6x6 pose covariance for L-VO (paper Sec. 3.5).

Translation head output t = (mu_x, mu_z, s_x, s_z, a, y) with s = log sigma (metres) and
rho = tanh(a). The negative log-likelihood of the ground truth (x, z) is evaluated in closed
form without forming Sigma:

    dx = (x - mu_x) / sigma_x,  dz = (z - mu_z) / sigma_z
    NLL = log(2 pi) + s_x + s_z + 1/2 log(1 - rho^2) + (dx^2 + dz^2 - 2 rho dx dz) / (2 (1 - rho^2))

with log(1 - tanh(a)^2) = -2 log cosh(a) = -2 (|a| + log1p(exp(-2|a|)) - log 2), stable for
any a. s is clamped to [LOG_SIGMA_MIN, LOG_SIGMA_MAX] (sigma in [5 mm, 20 m]) and |a| to
RHO_RAW_MAX (|rho| <= 0.987); inside those ranges sigma = exp(s) exactly. Training may raise
the lower bound for a warm-up (``log_sigma_min``): a Gaussian NLL whose sigma collapses on
easy samples early produces loss spikes of 1e3-1e4 on the next hard one.

Loss (mean over the batch; the paper writes sums -- same minimiser, batch-size free):
    NLL + lambda1 (y_p - y_gt)^2 + lambda2 ||e_p - e_gt||^2 (+ lambda3 ||W||^2)
with y in metres and Euler angles in degrees. lambda3 is applied as decoupled Adam weight
decay in training (``weight_decay``), or here via :func:`weight_l2`.

Covariances are 6x6 in GTSAM Pose3 tangent order (rotation, translation) at T_rel with
GTSAM's right perturbation T_rel * Exp(xi): the rotation block maps the (calibrated)
Euler-angle variances through the exact first-order Jacobian of R = Rz Ry Rx; the
translation block is R^T Sigma_t R with Sigma_t (frame k) = [[Sxz from the network, y]].
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from hybrid_vo.fusion.calibration import CHI2_MEDIAN
from hybrid_vo.geometry.se3 import rot_x, rot_y

LOG_SIGMA_MIN = math.log(5e-3)   # sigma >= 5 mm: no per-frame estimate is better than that
LOG_SIGMA_MAX = 3.0
RHO_RAW_MAX = 2.5  # |rho| <= tanh(2.5) = 0.987
LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class LossWeights:
    lambda_y: float = 100.0      # lambda1, on y in metres
    lambda_rot: float = 1.0      # lambda2, on Euler angles in degrees
    lambda_w: float = 0.0        # lambda3, explicit L2 on weights (0: use Adam weight decay)


def gaussian_params(trans: torch.Tensor, log_sigma_min: float | None = None) -> dict[str, torch.Tensor]:
    """Translation head (..., 6) -> dict of mu_x, mu_z, log_sx, log_sz, rho_raw, rho, y."""
    lo = LOG_SIGMA_MIN if log_sigma_min is None else max(LOG_SIGMA_MIN, float(log_sigma_min))
    log_sx = trans[..., 2].clamp(lo, LOG_SIGMA_MAX)
    log_sz = trans[..., 3].clamp(lo, LOG_SIGMA_MAX)
    a = trans[..., 4].clamp(-RHO_RAW_MAX, RHO_RAW_MAX)
    return {"mu_x": trans[..., 0], "mu_z": trans[..., 1], "log_sx": log_sx, "log_sz": log_sz,
            "rho_raw": a, "rho": torch.tanh(a), "y": trans[..., 5]}


def log_one_minus_tanh2(a: torch.Tensor) -> torch.Tensor:
    """log(1 - tanh(a)^2), stable for large |a|."""
    aa = a.abs()
    return -2.0 * (aa + torch.log1p(torch.exp(-2.0 * aa)) - math.log(2.0))


def bivariate_nll(trans: torch.Tensor, xz_gt: torch.Tensor,
                  log_sigma_min: float | None = None) -> torch.Tensor:
    """Per-sample NLL (...,) of ground truth (x, z) (..., 2) under the head's Gaussian."""
    p = gaussian_params(trans, log_sigma_min)
    dx = (xz_gt[..., 0] - p["mu_x"]) * torch.exp(-p["log_sx"])
    dz = (xz_gt[..., 1] - p["mu_z"]) * torch.exp(-p["log_sz"])
    rho = p["rho"]
    l1mr2 = log_one_minus_tanh2(p["rho_raw"])
    q = (dx * dx + dz * dz - 2.0 * rho * dx * dz) * torch.exp(-l1mr2)
    return LOG_2PI + p["log_sx"] + p["log_sz"] + 0.5 * l1mr2 + 0.5 * q


def weight_l2(model: torch.nn.Module) -> torch.Tensor:
    """Sum of squared weights (biases excluded), the paper's ||W||^2 term."""
    return sum((p * p).sum() for n, p in model.named_parameters() if p.ndim > 1)


def lvo_loss(trans: torch.Tensor, rot_deg: torch.Tensor, t_gt: torch.Tensor,
             euler_gt_rad: torch.Tensor, weights: LossWeights = LossWeights(),
             model: torch.nn.Module | None = None, log_sigma_min: float | None = None
             ) -> tuple[torch.Tensor, dict[str, float]]:
    """Total loss and its parts.

    trans (B, 6), rot_deg (B, 3) network outputs; t_gt (B, 3) translation (x, y, z) m;
    euler_gt_rad (B, 3) (e_z, e_y, e_x) radians.
    """
    nll = bivariate_nll(trans, t_gt[:, [0, 2]], log_sigma_min).mean()
    l_y = (trans[:, 5] - t_gt[:, 1]).square().mean()
    l_rot = (rot_deg - torch.rad2deg(euler_gt_rad)).square().sum(dim=1).mean()
    total = nll + weights.lambda_y * l_y + weights.lambda_rot * l_rot
    if weights.lambda_w > 0 and model is not None:
        total = total + weights.lambda_w * weight_l2(model)
    return total, {"nll": nll.item(), "l2_y": l_y.item(), "l2_rot_deg2": l_rot.item()}


# ---------------------------------------------------------------------------------------
# inference (numpy, float64)

def xz_covariance(trans: np.ndarray) -> np.ndarray:
    """Translation head (..., 6) -> Sigma_xz (..., 2, 2) in m^2."""
    p = gaussian_params(torch.as_tensor(np.asarray(trans, dtype=np.float64)))
    sx, sz, rho = (np.exp(p["log_sx"].numpy()), np.exp(p["log_sz"].numpy()), p["rho"].numpy())
    S = np.empty(sx.shape + (2, 2))
    S[..., 0, 0] = sx * sx
    S[..., 1, 1] = sz * sz
    S[..., 0, 1] = S[..., 1, 0] = rho * sx * sz
    return S


def xz_mean(trans: np.ndarray, mode: str = "closed", n_samples: int = 10000,
            rng: np.random.Generator | None = None) -> np.ndarray:
    """Point estimate of (x, z) (..., 2): the closed-form mean mu, or (``mode="sample"``)
    the mean of ``n_samples`` draws from N(mu, Sigma) as the paper does."""
    trans = np.asarray(trans, dtype=np.float64)
    mu = trans[..., :2].copy()
    if mode == "closed":
        return mu
    if mode != "sample":
        raise ValueError(f"mode must be 'closed' or 'sample', got {mode!r}")
    rng = rng or np.random.default_rng(0)
    L = np.linalg.cholesky(xz_covariance(trans))              # (..., 2, 2)
    eps = rng.standard_normal(trans.shape[:-1] + (n_samples, 2))
    samples = mu[..., None, :] + np.einsum("...ij,...nj->...ni", L, eps)
    return samples.mean(axis=-2)


def euler_right_jacobian(e: np.ndarray) -> np.ndarray:
    """(3, 3) J with R(e + de) ~= R(e) Exp(J de), e = (e_z, e_y, e_x), R = Rz Ry Rx."""
    _, ey, ex = np.asarray(e, dtype=float)
    Rx, Ry = rot_x(ex), rot_y(ey)
    return np.stack([Rx.T @ Ry.T @ np.array([0.0, 0.0, 1.0]),
                     Rx.T @ np.array([0.0, 1.0, 0.0]),
                     np.array([1.0, 0.0, 0.0])], axis=1)


@dataclass
class Calibration:
    """Variances calibrated on validation residuals (see :func:`calibrate`).

    var_y: m^2; var_euler: (3,) rad^2 for (e_z, e_y, e_x); sxz_scale: factor on the
    network's Sigma_xz so its 2-dof NEES averages 2 on validation.
    """

    var_y: float = 1e-4
    var_euler: tuple[float, float, float] = (1e-6, 1e-6, 1e-6)
    sxz_scale: float = 1.0

    def to_dict(self) -> dict:
        return {"var_y": float(self.var_y), "var_euler": [float(v) for v in self.var_euler],
                "sxz_scale": float(self.sxz_scale)}

    @classmethod
    def from_dict(cls, d: dict) -> "Calibration":
        return cls(float(d["var_y"]), tuple(float(v) for v in d["var_euler"]), float(d["sxz_scale"]))


def pose_covariance(trans: np.ndarray, euler_rad: np.ndarray, R_rel: np.ndarray,
                    calib: Calibration) -> np.ndarray:
    """6x6 covariance (rotation, translation) of one prediction in GTSAM Pose3 order.

    trans: (6,) translation head; euler_rad: (3,) predicted (e_z, e_y, e_x); R_rel: (3, 3)
    the predicted rotation. Rotation and translation errors are taken as uncorrelated.
    """
    S_t = np.zeros((3, 3))
    Sxz = xz_covariance(trans) * calib.sxz_scale
    S_t[np.ix_([0, 2], [0, 2])] = Sxz
    S_t[1, 1] = calib.var_y
    J = euler_right_jacobian(euler_rad)
    cov = np.zeros((6, 6))
    cov[:3, :3] = J @ np.diag(calib.var_euler) @ J.T
    cov[3:, 3:] = R_rel.T @ S_t @ R_rel
    return 0.5 * (cov + cov.T)


def calibrate(trans: np.ndarray, euler_pred_rad: np.ndarray, t_gt: np.ndarray,
              euler_gt_rad: np.ndarray, floor: float = 1e-10, statistic: str = "mean") -> Calibration:
    """Calibration from validation predictions: (N, 6), (N, 3) vs (N, 3) t, (N, 3) Euler.

    statistic "mean": var_y and var_euler are the mean squared residuals and sxz_scale makes
    the mean 2-dof NEES of (x, z) under the predicted Sigma_xz equal to 2. "median": the
    medians are matched instead (median squared residual / the chi2(1) median, median NEES /
    the chi2(2) median), so a few gross errors (which the fusion's robust kernel handles) do
    not inflate every pair's covariance.
    """
    if statistic not in ("mean", "median"):
        raise ValueError(f"calibrate: statistic must be mean or median, got {statistic!r}")
    trans = np.asarray(trans, dtype=np.float64)
    r_y = trans[:, 5] - t_gt[:, 1]
    r_e = np.asarray(euler_pred_rad) - np.asarray(euler_gt_rad)
    nees_xz = xz_nees(trans, t_gt[:, [0, 2]])
    if statistic == "mean":
        var_y, var_e, sxz = np.mean(r_y ** 2), np.mean(r_e ** 2, axis=0), np.mean(nees_xz) / 2.0
    else:
        var_y = np.median(r_y ** 2) / CHI2_MEDIAN[1]
        var_e = np.median(r_e ** 2, axis=0) / CHI2_MEDIAN[1]
        sxz = np.median(nees_xz) / CHI2_MEDIAN[2]
    return Calibration(var_y=max(float(var_y), floor), var_euler=tuple(max(float(v), floor) for v in var_e),
                       sxz_scale=max(float(sxz), 1e-6))


def xz_nees(trans: np.ndarray, xz_gt: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """(N,) normalised estimation error squared of (x, z) under scale * Sigma_xz."""
    S = xz_covariance(trans) * scale
    r = np.asarray(xz_gt) - np.asarray(trans)[..., :2]
    return np.einsum("ni,nij,nj->n", r, np.linalg.inv(S), r)


def pose_error_tangent(T_est: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """xi (6,) with T_gt = T_est * Exp(xi), (rotation, translation) as GTSAM's Pose3.Logmap."""
    import gtsam

    return np.asarray(gtsam.Pose3.Logmap(gtsam.Pose3(np.linalg.inv(T_est) @ T_gt)))


def nees(T_est: np.ndarray, covs: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """(N,) 6-dof NEES of relative poses (N, 4, 4) with covariances (N, 6, 6)."""
    out = np.empty(len(T_est))
    for i in range(len(T_est)):
        xi = pose_error_tangent(T_est[i], T_gt[i])
        out[i] = xi @ np.linalg.solve(covs[i], xi)
    return out
