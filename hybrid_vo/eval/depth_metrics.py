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


def confidence_report(true_rel: np.ndarray, pred_rel: np.ndarray, confidence: np.ndarray,
                      thresholds: tuple[float, ...] = (0.3, 0.5, 0.7)) -> dict:
    """How well a predicted per-pixel relative error sizes and ranks the true one.

    ``true_rel`` (N,) = |pred - gt| / gt of the scored pixels, ``pred_rel`` (N,) the network's
    expected relative error there, ``confidence`` (N,) in [0, 1] derived from it. Returns the
    mean of both errors, their Spearman rank correlation, and per threshold t the share of pixels
    with confidence >= t and the mean true error of those kept and of those dropped (None where
    a side is empty)."""
    t = np.asarray(true_rel, dtype=np.float64).ravel()
    e = np.asarray(pred_rel, dtype=np.float64).ravel()
    c = np.asarray(confidence, dtype=np.float64).ravel()
    if not (t.shape == e.shape == c.shape):
        raise InputError(f"confidence_report needs arrays of one length, got {t.shape}, {e.shape}, {c.shape}")
    if t.size < 2:
        return {"pixels": int(t.size), "mean_true_rel": None, "mean_pred_rel": None, "spearman": None, "kept": {}}

    from scipy.stats import spearmanr

    spearman = None
    if np.ptp(t) > 0 and np.ptp(e) > 0:   # a constant side has no ranking
        spearman = float(spearmanr(t, e).statistic)
    kept = {}
    for th in thresholds:
        m = c >= th
        kept[f"{th:g}"] = {"share": float(m.mean()),
                           "abs_rel_kept": float(t[m].mean()) if m.any() else None,
                           "abs_rel_dropped": float(t[~m].mean()) if (~m).any() else None}
    return {"pixels": int(t.size), "mean_true_rel": float(t.mean()), "mean_pred_rel": float(e.mean()),
            "spearman": spearman, "kept": kept}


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
