"""Covariance calibration of odometry streams from their NEES against ground truth (pure maths).

A stream reports relative poses T (M, 4, 4) with covariances C (M, 6, 6) (GTSAM order:
rotation, then translation, in the first pose's axes). Against ground-truth relative poses
its NEES per 3-dof block (rotation, translation) should follow chi^2(3): mean 3, median
2.366. NEES scales inversely with the variance, so a block's variance multiplier is
mean NEES / 3 (errors near Gaussian) or, when a few gross failures rule the mean (left to
the graph's robust kernel), median NEES / 2.366.
"""
from __future__ import annotations

import numpy as np

from hybrid_vo.fusion.nees import nees

CHI2_3_MEAN = 3.0
# medians of chi^2 with 1, 2 and 3 degrees of freedom: what a calibrated NEES (or squared
# normalised error) stays below half the time
CHI2_MEDIAN = {1: 0.454936, 2: 1.386294, 3: 2.366}
CHI2_3_MEDIAN = CHI2_MEDIAN[3]
BLOCKS = {"rot": slice(0, 3), "trans": slice(3, 6)}


def gt_relative(P_gt: np.ndarray, stride: int = 1) -> np.ndarray:
    """(N - stride, 4, 4) ground-truth motions inv(P_i) @ P_{i+stride} of poses (N, 4, 4)."""
    P = np.asarray(P_gt, dtype=float)
    if stride < 1 or len(P) <= stride:
        raise ValueError(f"stride {stride} needs more than {stride} poses, got {len(P)}")
    return np.linalg.solve(P[:-stride], P[stride:])


def block_nees(T_est: np.ndarray, cov: np.ndarray, T_gt: np.ndarray, ok: np.ndarray | None = None) -> dict:
    """{"rot": (K,), "trans": (K,)} NEES of the rotation and translation blocks of the
    accepted estimates (``ok`` (M,) bool, default all)."""
    T_est, cov, T_gt = (np.asarray(a, dtype=float) for a in (T_est, cov, T_gt))
    if not (len(T_est) == len(cov) == len(T_gt)):
        raise ValueError(f"{len(T_est)} estimates, {len(cov)} covariances, {len(T_gt)} ground-truth poses")
    sel = np.ones(len(T_est), bool) if ok is None else np.asarray(ok, dtype=bool)
    if not sel.any():
        return {k: np.zeros(0) for k in BLOCKS}
    return {k: nees(T_est[sel], cov[sel], T_gt[sel], dims=d) for k, d in BLOCKS.items()}


def multiplier(values: np.ndarray, robust: bool) -> float:
    """Variance multiplier that calibrates a 3-dof block with these NEES values: median / 2.366
    (``robust``) or mean / 3; NaN when there are none."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return float("nan")
    return float(np.median(v) / CHI2_3_MEDIAN if robust else np.mean(v) / CHI2_3_MEAN)


def calibrate_strides(nees_by_stride: dict[int, dict[str, list[np.ndarray]]], robust: bool) -> dict:
    """Multipliers from pooled block NEES per stride ({stride: {"rot": [arrays], "trans": [...]}},
    stride 1 = consecutive frames, which must be present).

    Returns {"rot", "trans": stride 1's multipliers, "skip_cov_scale": the next stride's
    multiplier relative to stride 1's (mean over both blocks; absent with one stride),
    "mean", "median": {stride: {block: pooled statistic}}, "pairs": {stride: count},
    "statistic": "median" | "mean"}."""
    if 1 not in nees_by_stride:
        raise ValueError("stride 1 is needed")
    pooled = {s: {k: np.concatenate([np.asarray(a, float) for a in d[k]]) if d[k] else np.zeros(0)
                  for k in BLOCKS} for s, d in nees_by_stride.items()}
    stat = (lambda v: float(np.median(v))) if robust else (lambda v: float(np.mean(v)))
    summary = {s: {k: (stat(v) if v.size else float("nan")) for k, v in d.items()} for s, d in pooled.items()}
    res = {"rot": multiplier(pooled[1]["rot"], robust), "trans": multiplier(pooled[1]["trans"], robust),
           "statistic": "median" if robust else "mean",
           "mean": {s: {k: float(np.mean(v)) if v.size else float("nan") for k, v in d.items()} for s, d in pooled.items()},
           "median": {s: {k: float(np.median(v)) if v.size else float("nan") for k, v in d.items()} for s, d in pooled.items()},
           "pairs": {s: int(d["rot"].size) for s, d in pooled.items()}}
    skips = sorted(s for s in pooled if s >= 2)
    if skips:
        s2 = skips[0]
        res["skip_cov_scale"] = 0.5 * (summary[s2]["rot"] / summary[1]["rot"] + summary[s2]["trans"] / summary[1]["trans"])
    return res
