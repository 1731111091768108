"""Pieces both baselines share: sparse feature detection with bucketing, pyramidal
Lucas-Kanade tracking with a forward-backward check, and per-frame motion errors.

Pure functions on numpy arrays; no file I/O (the command-line part is in
:mod:`baselines.cli`).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np



@dataclass(frozen=True)
class TrackingParams:
    """Feature detection and tracking settings, in pixels of a 1242-pixel-wide image
    (KITTI's full resolution); :meth:`for_width` rescales the pixel-valued ones."""

    max_corners: int = 3000
    quality_level: float = 0.001
    min_distance_px: float = 8.0
    grid: tuple[int, int] = (12, 4)  # buckets (columns, rows)
    per_bucket: int = 25
    lk_window_px: int = 21
    lk_levels: int = 4
    fb_thresh_px: float = 1.0
    reference_width: int = 1242

    def for_width(self, width: int) -> "TrackingParams":
        s = width / self.reference_width
        win = max(9, int(round(self.lk_window_px * s)) | 1)
        levels = int(np.clip(round(self.lk_levels + np.log2(max(s, 1e-3))), 3, self.lk_levels))
        return TrackingParams(
            max_corners=self.max_corners,
            quality_level=self.quality_level,
            min_distance_px=max(2.0, self.min_distance_px * s),
            grid=self.grid,
            per_bucket=self.per_bucket,
            lk_window_px=win,
            lk_levels=levels,
            fb_thresh_px=max(0.5, self.fb_thresh_px * min(1.0, 2 * s)),
            reference_width=width,
        )


def bucket_points(pts: np.ndarray, size: tuple[int, int], grid: tuple[int, int],
                  per_bucket: int) -> np.ndarray:
    """Keep at most ``per_bucket`` points per cell of a ``grid`` = (cols, rows) over an image of
    ``size`` = (W, H), in the order given (best first). pts (N, 2) -> indices (M,) kept."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    if len(pts) == 0:
        return np.zeros(0, dtype=int)
    w, h = size
    gx, gy = grid
    cx = np.clip((pts[:, 0] * gx / w).astype(int), 0, gx - 1)
    cy = np.clip((pts[:, 1] * gy / h).astype(int), 0, gy - 1)
    cell = cy * gx + cx
    # rank of each point inside its cell, preserving input order
    order = np.argsort(cell, kind="stable")
    sorted_cells = cell[order]
    starts = np.searchsorted(sorted_cells, sorted_cells, side="left")
    rank = np.empty(len(pts), dtype=int)
    rank[order] = np.arange(len(pts)) - starts
    return np.flatnonzero(rank < per_bucket)


def detect_features(grey: np.ndarray, params: TrackingParams = TrackingParams(),
                    mask: np.ndarray | None = None) -> np.ndarray:
    """Shi-Tomasi corners spread over the image by bucketing. Returns (N, 2) float32 (u, v)."""
    h, w = grey.shape[:2]
    pts = cv2.goodFeaturesToTrack(grey, maxCorners=params.max_corners,
                                  qualityLevel=params.quality_level,
                                  minDistance=params.min_distance_px, mask=mask, blockSize=5)
    if pts is None:
        return np.zeros((0, 2), dtype=np.float32)
    pts = pts.reshape(-1, 2)
    keep = bucket_points(pts, (w, h), params.grid, params.per_bucket)
    return np.ascontiguousarray(pts[keep], dtype=np.float32)


def track_features(grey0: np.ndarray, grey1: np.ndarray, pts0: np.ndarray,
                   params: TrackingParams = TrackingParams()) -> tuple[np.ndarray, np.ndarray]:
    """Track pts0 (N, 2) from grey0 to grey1 with pyramidal LK, forward then backward.

    Returns (pts1 (N, 2) float32, ok (N,) bool): ok where both passes converged, the
    round trip returns within ``fb_thresh_px`` and pts1 lies inside the image.
    """
    pts0 = np.ascontiguousarray(np.asarray(pts0, dtype=np.float32).reshape(-1, 1, 2))
    n = len(pts0)
    if n == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    lk = dict(winSize=(params.lk_window_px, params.lk_window_px), maxLevel=params.lk_levels - 1,
              criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    pts1, st1, _ = cv2.calcOpticalFlowPyrLK(grey0, grey1, pts0, None, **lk)
    back, st0, _ = cv2.calcOpticalFlowPyrLK(grey1, grey0, pts1, None, **lk)
    pts1 = pts1.reshape(-1, 2)
    fb = np.linalg.norm(back.reshape(-1, 2) - pts0.reshape(-1, 2), axis=1)
    h, w = grey1.shape[:2]
    inside = (pts1[:, 0] >= 0) & (pts1[:, 0] <= w - 1) & (pts1[:, 1] >= 0) & (pts1[:, 1] <= h - 1)
    ok = (st1.ravel() == 1) & (st0.ravel() == 1) & (fb < params.fb_thresh_px) & inside
    return pts1, ok


def median_flow(pts0: np.ndarray, pts1: np.ndarray) -> float:
    """Median displacement (pixels) between matched points; 0 for no points."""
    if len(pts0) == 0:
        return 0.0
    return float(np.median(np.linalg.norm(np.asarray(pts1) - np.asarray(pts0), axis=1)))


def per_frame_errors(gt: np.ndarray, est: np.ndarray) -> dict[str, np.ndarray]:
    """Frame-to-frame errors of an estimated trajectory against ground truth.

    gt, est: (N, 4, 4) T_world_cam. Returns (N-1,) arrays:
      trans_err_m: |t_est - t_gt| of each relative motion (metres),
      rot_err_deg: angle of R_gt^T R_est (degrees),
      scale_ratio: |t_est| / |t_gt| (NaN where the ground-truth step is below 1 cm),
      gt_step_m, est_step_m: step lengths.
    """
    from hybrid_vo.geometry.se3 import relative_poses, rotation_angle

    rg = relative_poses(gt)
    re = relative_poses(est)
    tg, te = rg[:, :3, 3], re[:, :3, 3]
    ng, ne = np.linalg.norm(tg, axis=1), np.linalg.norm(te, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(ng > 0.01, ne / ng, np.nan)
    dR = np.swapaxes(rg[:, :3, :3], -1, -2) @ re[:, :3, :3]
    return {
        "trans_err_m": np.linalg.norm(te - tg, axis=1),
        "rot_err_deg": np.degrees(rotation_angle(dR)),
        "scale_ratio": ratio,
        "gt_step_m": ng,
        "est_step_m": ne,
    }


def summarize_errors(err: dict[str, np.ndarray]) -> dict[str, float]:
    """Scalar summary of :func:`per_frame_errors` (means, medians, relative errors)."""
    ratio = err["scale_ratio"][np.isfinite(err["scale_ratio"])]
    ng = err["gt_step_m"]
    moving = ng > 0.01
    rel = err["trans_err_m"][moving] / ng[moving] if moving.any() else np.array([np.nan])
    return {
        "n_frames": int(len(ng) + 1),
        "trans_err_mean_m": float(np.mean(err["trans_err_m"])),
        "trans_err_median_m": float(np.median(err["trans_err_m"])),
        "trans_err_rel_median": float(np.median(rel)),
        "rot_err_mean_deg": float(np.mean(err["rot_err_deg"])),
        "scale_ratio_median": float(np.median(ratio)) if len(ratio) else float("nan"),
        "scale_err_abs_median": float(np.median(np.abs(ratio - 1.0))) if len(ratio) else float("nan"),
        "path_length_gt_m": float(np.sum(ng)),
        "path_length_est_m": float(np.sum(err["est_step_m"])),
    }
