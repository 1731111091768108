"""Trajectory metrics beyond the KITTI segments: ATE with alignment, RPE per frame pair, the
per-frame scale error of the translation magnitude, and end-point drift. Pure maths.

All poses are (N, 4, 4) T_world_cam with frame k of ``est`` matching frame k of ``gt``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.geometry.se3 import relative_poses, rotation_angle

ALIGNMENTS = ("none", "scale", "se3", "sim3")


def _check_pair(gt: np.ndarray, est: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    gt = np.asarray(gt, dtype=np.float64)
    est = np.asarray(est, dtype=np.float64)
    for what, P in (("ground-truth", gt), ("estimated", est)):
        if P.ndim != 3 or P.shape[1:] != (4, 4):
            raise InputError(f"{what} poses must have shape (N, 4, 4), got {P.shape}")
        if not np.all(np.isfinite(P)):
            raise InputError(f"{what} poses hold NaN or infinite values")
    if len(gt) != len(est):
        raise InputError(f"the estimate has {len(est)} poses but the ground truth has {len(gt)}")
    if len(gt) == 0:
        raise InputError("no poses to evaluate")
    return gt, est


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity (Umeyama 1991) with dst ~ s R src + t.

    src, dst: (N, 3). Returns (s, R (3, 3), t (3,)); s = 1 unless ``with_scale``.
    Degenerate inputs (fewer than 2 distinct points) give the pure translation.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    var_s = float(np.mean(np.sum(xs**2, axis=1)))
    if var_s < 1e-18:
        return 1.0, np.eye(3), mu_d - mu_s
    cov = xd.T @ xs / len(src)
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    s = float(np.trace(np.diag(D) @ S) / var_s) if with_scale else 1.0
    t = mu_d - s * R @ mu_s
    return s, R, t


def align_trajectory(gt: np.ndarray, est: np.ndarray, align: str = "se3") -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """Align est to gt by its positions.

    align: "none"; "scale" (scale only, about the common origin, least squares);
    "se3" (rotation + translation); "sim3" (rotation + translation + scale).
    Returns (aligned est (N, 4, 4), s, R, t) with aligned = [s R R_k | s R t_k + t].
    """
    if align not in ALIGNMENTS:
        raise InputError(f"align must be one of {', '.join(ALIGNMENTS)}, got {align!r}")
    gt, est = _check_pair(gt, est)
    p_est, p_gt = est[:, :3, 3], gt[:, :3, 3]
    if align == "none":
        s, R, t = 1.0, np.eye(3), np.zeros(3)
    elif align == "scale":
        den = float(np.sum(p_est * p_est))
        s = float(np.sum(p_est * p_gt) / den) if den > 1e-18 else 1.0
        R, t = np.eye(3), np.zeros(3)
    else:
        s, R, t = umeyama(p_est, p_gt, with_scale=(align == "sim3"))
    out = est.copy()
    out[:, :3, :3] = R @ est[:, :3, :3]
    out[:, :3, 3] = s * p_est @ R.T + t
    return out, s, R, t


@dataclass(frozen=True)
class ATEResult:
    """Absolute trajectory error of the positions after alignment (metres).

    errors: (N,) per-frame position error; scale, R, t: the alignment applied;
    aligned: (N, 4, 4) aligned estimate.
    """

    align: str
    rmse: float
    mean: float
    median: float
    max: float
    errors: np.ndarray
    scale: float
    R: np.ndarray
    t: np.ndarray
    aligned: np.ndarray

    def to_dict(self) -> dict:
        return {"align": self.align, "rmse": self.rmse, "mean": self.mean, "median": self.median,
                "max": self.max, "scale": self.scale}


def ate(gt: np.ndarray, est: np.ndarray, align: str = "se3") -> ATEResult:
    """ATE: RMSE of ||p_gt - p_aligned|| over frames, after ``align`` (none/scale/se3/sim3)."""
    aligned, s, R, t = align_trajectory(gt, est, align)
    e = np.linalg.norm(np.asarray(gt, float)[:, :3, 3] - aligned[:, :3, 3], axis=1)
    return ATEResult(align, float(np.sqrt(np.mean(e**2))), float(e.mean()), float(np.median(e)),
                     float(e.max()), e, s, R, t, aligned)


@dataclass(frozen=True)
class RPEResult:
    """Relative pose error per frame pair (k, k + delta).

    trans: (M,) metres, norm of the residual translation of inv(rel_est) @ rel_gt;
    rot: (M,) degrees, its rotation angle.
    """

    delta: int
    trans: np.ndarray
    rot: np.ndarray

    @property
    def trans_rmse(self) -> float:
        return float(np.sqrt(np.mean(self.trans**2))) if len(self.trans) else float("nan")

    @property
    def rot_rmse(self) -> float:
        return float(np.sqrt(np.mean(self.rot**2))) if len(self.rot) else float("nan")

    def to_dict(self) -> dict:
        n = len(self.trans)
        return {"delta": self.delta, "pairs": n,
                "trans_rmse_m": self.trans_rmse if n else None,
                "trans_mean_m": float(self.trans.mean()) if n else None,
                "rot_rmse_deg": self.rot_rmse if n else None,
                "rot_mean_deg": float(self.rot.mean()) if n else None}


def rpe(gt: np.ndarray, est: np.ndarray, delta: int = 1) -> RPEResult:
    """RPE over frame pairs (k, k + delta): E_k = inv(inv(est_k) est_{k+d}) @ inv(gt_k) gt_{k+d}."""
    gt, est = _check_pair(gt, est)
    if delta < 1:
        raise InputError(f"delta must be at least 1, got {delta}")
    if len(gt) <= delta:
        z = np.zeros(0)
        return RPEResult(delta, z, z)
    inv = np.linalg.inv
    rel_gt = inv(gt[:-delta]) @ gt[delta:]
    rel_est = inv(est[:-delta]) @ est[delta:]
    E = inv(rel_est) @ rel_gt
    return RPEResult(delta, np.linalg.norm(E[:, :3, 3], axis=1), np.degrees(rotation_angle(E[:, :3, :3])))


@dataclass(frozen=True)
class ScaleErrors:
    """Per-step scale error of the translation magnitude, |t_est| / |t_gt| - 1.

    ratio_minus_one: (N-1,) values, NaN at near-stationary steps (|t_gt| < min_step);
    valid: (N-1,) bool.
    """

    ratio_minus_one: np.ndarray
    valid: np.ndarray

    @property
    def mean_abs(self) -> float | None:
        v = self.ratio_minus_one[self.valid]
        return float(np.mean(np.abs(v))) if len(v) else None

    @property
    def median(self) -> float | None:
        v = self.ratio_minus_one[self.valid]
        return float(np.median(v)) if len(v) else None

    def to_dict(self) -> dict:
        return {"mean_abs_pct": None if self.mean_abs is None else 100 * self.mean_abs,
                "median_pct": None if self.median is None else 100 * self.median,
                "steps": int(self.valid.sum())}


def scale_errors(gt: np.ndarray, est: np.ndarray, min_step: float = 0.05) -> ScaleErrors:
    """|t_est| / |t_gt| - 1 of each frame-to-frame translation; steps where the ground truth
    moves less than ``min_step`` metres are ignored (the ratio is meaningless there)."""
    gt, est = _check_pair(gt, est)
    if len(gt) < 2:
        return step_scale_errors(np.zeros((0, 4, 4)), np.zeros((0, 4, 4)), min_step)
    return step_scale_errors(relative_poses(gt), relative_poses(est), min_step)


def step_scale_errors(rel_gt: np.ndarray, rel_est: np.ndarray, min_step: float = 0.05) -> ScaleErrors:
    """:func:`scale_errors` of relative poses (M, 4, 4) themselves (a stream's own per-pair
    measurements, not a trajectory chained from them)."""
    n_gt = np.linalg.norm(np.asarray(rel_gt, float)[:, :3, 3], axis=1)
    n_est = np.linalg.norm(np.asarray(rel_est, float)[:, :3, 3], axis=1)
    valid = n_gt >= min_step
    r = np.full(len(n_gt), np.nan)
    r[valid] = n_est[valid] / n_gt[valid] - 1.0
    return ScaleErrors(r, valid)


def path_length(poses: np.ndarray) -> float:
    """Length (m) of the path through the positions of (N, 4, 4) poses."""
    t = np.asarray(poses, dtype=np.float64)[:, :3, 3]
    return float(np.sum(np.linalg.norm(np.diff(t, axis=0), axis=1)))


@dataclass(frozen=True)
class Drift:
    """End-point drift of a run (both trajectories re-based to their first pose).

    trans_m: end-point position error; trans_pct: that in % of the ground-truth path length
    (None for a run that does not move); rot_deg: end-point rotation error; length_m: path.
    """

    trans_m: float
    trans_pct: float | None
    rot_deg: float
    length_m: float

    def to_dict(self) -> dict:
        return {"trans_m": self.trans_m, "trans_pct": self.trans_pct, "rot_deg": self.rot_deg,
                "length_m": self.length_m}


def drift(gt: np.ndarray, est: np.ndarray) -> Drift:
    """End-point error of est against gt after putting both at the same first pose: the
    figure for runs shorter than the 100 m the KITTI metric needs."""
    gt, est = _check_pair(gt, est)
    inv = np.linalg.inv
    g = inv(gt[0]) @ gt[-1]
    e = inv(est[0]) @ est[-1]
    E = inv(e) @ g
    L = path_length(gt)
    tm = float(np.linalg.norm(g[:3, 3] - e[:3, 3]))
    return Drift(tm, 100.0 * tm / L if L > 1e-9 else None, float(np.degrees(rotation_angle(E[:3, :3]))), L)


def per_frame_errors(gt: np.ndarray, est: np.ndarray, min_step: float = 0.05) -> dict:
    """The errors of a run too short for the KITTI metric, per frame pair and over the run:
    translation error |t_est - t_gt| (m, mean and median), relative scale error
    | |t_est| / |t_gt| - 1 | (%, steps of at least ``min_step`` m), rotation error (deg), the
    ground-truth path length and the end-point :func:`drift`."""
    gt, est = _check_pair(gt, est)
    rg, re = relative_poses(gt), relative_poses(est)
    t_err = np.linalg.norm(rg[:, :3, 3] - re[:, :3, 3], axis=1)
    r_err = np.degrees(rotation_angle(np.swapaxes(re[:, :3, :3], 1, 2) @ rg[:, :3, :3]))
    s = scale_errors(gt, est, min_step)
    scale = np.abs(s.ratio_minus_one[s.valid])
    d = drift(gt, est)

    def stat(f, v):
        return float(f(v)) if len(v) else float("nan")

    return {"trans_err_m": stat(np.mean, t_err), "trans_err_median_m": stat(np.median, t_err),
            "scale_err_pct": 100 * stat(np.mean, scale), "scale_err_median_pct": 100 * stat(np.median, scale),
            "rot_err_deg": stat(np.mean, r_err), "path_length_m": float(np.sum(np.linalg.norm(rg[:, :3, 3], axis=1))),
            "drift_t_m": d.trans_m, "drift_t_pct": float("nan") if d.trans_pct is None else d.trans_pct,
            "drift_r_deg": d.rot_deg}
