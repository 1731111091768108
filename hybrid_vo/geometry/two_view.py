"""Two-view geometry from matched pixels: the five-point essential matrix in RANSAC with pose
recovery, triangulation, and the metric relative pose of a scaled essential motion.

Pure maths (numpy + OpenCV). Convention of the essential step: X_1 = R @ X_0 + t (points of
camera 0 into camera 1), |t| = 1; :func:`relative_from_essential` turns it into DESIGN's
T_rel (camera 1 in camera 0). Used by the PnP stream's essential mode and by the
fixed-height monocular baseline.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hybrid_vo.geometry.se3 import invert


@dataclass(frozen=True)
class EssentialEstimate:
    """Motion from the five-point step: X_1 = R @ X_0 + t with |t| = 1, and which input
    matches are inliers (RANSAC and cheirality)."""

    R: np.ndarray        # (3, 3)
    t: np.ndarray        # (3,) unit
    inliers: np.ndarray  # (N,) bool


def essential_step(pts0: np.ndarray, pts1: np.ndarray, K: np.ndarray, thresh_px: float = 1.0,
                   prob: float = 0.999, min_inliers: int = 8) -> EssentialEstimate | None:
    """Five-point RANSAC and pose recovery on matches pts0 -> pts1 ((N, 2) pixels).

    Uses OpenCV's USAC (local optimisation and a final least-squares polish on the inliers;
    like libviso2, which re-estimates on all inliers), ten times more accurate in rotation
    than plain RANSAC on the synthetic test world.

    Returns None when RANSAC finds no model or fewer than ``min_inliers`` survive the
    cheirality check.
    """
    p0 = np.ascontiguousarray(pts0, dtype=np.float64).reshape(-1, 2)
    p1 = np.ascontiguousarray(pts1, dtype=np.float64).reshape(-1, 2)
    if len(p0) < max(5, min_inliers):
        return None
    E, mask = cv2.findEssentialMat(p0, p1, K, method=cv2.USAC_ACCURATE, prob=prob,
                                   threshold=thresh_px)
    if E is None or E.shape[0] < 3 or mask is None:
        return None
    E = E[:3]
    if int(mask.sum()) < min_inliers:
        return None
    n, R, t, mask2 = cv2.recoverPose(E, p0, p1, K, mask=mask.copy())
    inliers = mask2.ravel() > 0
    if n < min_inliers or inliers.sum() < min_inliers:
        return None
    t = t.ravel()
    return EssentialEstimate(R=R, t=t / np.linalg.norm(t), inliers=inliers)


def triangulate(pts0: np.ndarray, pts1: np.ndarray, K: np.ndarray, R: np.ndarray,
                t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate matches with camera 0 = K[I|0], camera 1 = K[R|t].

    Returns (X (N, 3) points in camera 0, parallax (N,) degrees between the two rays).
    """
    P0 = K @ np.hstack([np.eye(3), np.zeros((3, 1))])
    P1 = K @ np.hstack([R, np.asarray(t, float).reshape(3, 1)])
    Xh = cv2.triangulatePoints(P0, P1, np.asarray(pts0, float).T, np.asarray(pts1, float).T)
    with np.errstate(divide="ignore", invalid="ignore"):
        X = (Xh[:3] / Xh[3]).T
    c1 = -R.T @ np.asarray(t, float).reshape(3)  # centre of camera 1 in camera 0
    r0 = X
    r1 = X - c1
    with np.errstate(divide="ignore", invalid="ignore"):
        cosang = np.sum(r0 * r1, axis=1) / (np.linalg.norm(r0, axis=1) * np.linalg.norm(r1, axis=1))
    parallax = np.degrees(np.arccos(np.clip(np.nan_to_num(cosang, nan=1.0), -1.0, 1.0)))
    return X, parallax


def relative_from_essential(R: np.ndarray, t_unit: np.ndarray, scale: float) -> np.ndarray:
    """(X_1 = R X_0 + t) with metric |t| = scale -> T_rel (4, 4), camera 1 in camera 0."""
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = -R.T @ (np.asarray(t_unit, float).reshape(3) * scale)
    return T


def sampson_distance(T_rel: np.ndarray, uv0: np.ndarray, uv1: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N,) Sampson distance (px) of matches uv0 -> uv1 ((N, 2)) to the epipolar geometry of
    the relative pose T_rel (camera 1 in camera 0; only its rotation and direction matter)."""
    T10 = invert(T_rel)
    R, t = T10[:3, :3], T10[:3, 3]
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    Ki = np.linalg.inv(K)
    F = Ki.T @ tx @ R @ Ki
    x0 = np.column_stack([uv0, np.ones(len(uv0))])
    x1 = np.column_stack([uv1, np.ones(len(uv1))])
    Fx0 = x0 @ F.T
    Ftx1 = x1 @ F
    num = np.sum(x1 * Fx0, axis=1)
    den = Fx0[:, 0] ** 2 + Fx0[:, 1] ** 2 + Ftx1[:, 0] ** 2 + Ftx1[:, 1] ** 2
    return np.abs(num) / np.sqrt(np.maximum(den, 1e-18))
