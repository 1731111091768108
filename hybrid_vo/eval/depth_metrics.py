"""Depth and optical-flow error metrics (pure maths).

Depth: the standard single-image depth metrics of Eigen et al. (2014) as used on KITTI —
abs_rel, sq_rel, rmse, rmse_log, and the accuracies delta < 1.25, 1.25^2, 1.25^3 — over the
pixels where the ground truth is valid (> 0) and within [min_depth, max_depth]; predictions
are clipped to that range. ``median_scaling`` rescales the prediction by
median(gt) / median(pred) first (the monocular convention). Flow: end-point error and the
KITTI-2015 outlier rate (EPE > 3 px and > 5 % of the true magnitude).
"""
from __future__ import annotations

import numpy as np

from hybrid_vo.errors import InputError


def depth_errors(pred: np.ndarray, gt: np.ndarray, min_depth: float = 1e-3, max_depth: float = 80.0,
                 median_scaling: bool = False, mask: np.ndarray | None = None) -> dict:
    """Metrics of predicted metric depth (H, W) against ground truth (H, W), 0 = invalid.

    Returns {abs_rel, sq_rel, rmse (m), rmse_log, a1, a2, a3, n (pixels scored), scale}.
    The values are None when no pixel is valid.
    """
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape:
        raise InputError(f"predicted depth is {pred.shape}, ground truth is {gt.shape}")
    valid = np.isfinite(gt) & (gt > min_depth) & (gt < max_depth) & np.isfinite(pred)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    n = int(valid.sum())
    keys = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
    if n == 0:
        return {**{k: None for k in keys}, "n": 0, "scale": None}
    g, p = gt[valid], pred[valid]
    scale = 1.0
    if median_scaling:
        mp = float(np.median(p))
        scale = float(np.median(g)) / mp if mp > 0 else 1.0
        p = p * scale
    p = np.clip(p, min_depth, max_depth)
    thresh = np.maximum(g / p, p / g)
    return {
        "abs_rel": float(np.mean(np.abs(g - p) / g)),
        "sq_rel": float(np.mean((g - p) ** 2 / g)),
        "rmse": float(np.sqrt(np.mean((g - p) ** 2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(g) - np.log(p)) ** 2))),
        "a1": float(np.mean(thresh < 1.25)),
        "a2": float(np.mean(thresh < 1.25**2)),
        "a3": float(np.mean(thresh < 1.25**3)),
        "n": n,
        "scale": scale,
    }


def flow_errors(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None) -> dict:
    """End-point error of flow (H, W, 2) against ground truth (H, W, 2) in pixels.

    Returns {epe (mean px), epe_median, outliers (fraction with EPE > 3 px and > 5 % of |gt|),
    n}; None values when no pixel is valid (mask False or non-finite ground truth).
    """
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape or pred.ndim != 3 or pred.shape[2] != 2:
        raise InputError(f"flow shapes must be equal (H, W, 2), got {pred.shape} and {gt.shape}")
    valid = np.all(np.isfinite(gt), axis=2) & np.all(np.isfinite(pred), axis=2)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    n = int(valid.sum())
    if n == 0:
        return {"epe": None, "epe_median": None, "outliers": None, "n": 0}
    epe = np.linalg.norm(pred - gt, axis=2)[valid]
    mag = np.linalg.norm(gt, axis=2)[valid]
    return {"epe": float(epe.mean()), "epe_median": float(np.median(epe)),
            "outliers": float(np.mean((epe > 3.0) & (epe > 0.05 * mag))), "n": n}
