"""Stereo reference odometry (SGBM depth + PnP in RANSAC), an upper bound in the style of
VISO2-S.

Per frame pair (k, k+1): semi-global block matching on the rectified pair of k gives metric
depth ``z = f * b / disparity`` (:func:`stereo_depth`); corners in the left image of k
(bucketed) are tracked to the left image of k+1 with LK and a forward-backward check, lifted to
3D with k's depth, and k+1's pose comes from ``cv2.solvePnPRansac`` refined by Levenberg-
Marquardt on the inliers (:func:`pnp_step`); the translation is then refitted with the rotation
fixed on the inliers nearer than 55 baselines (30 m on KITTI), whose stereo depth is precise
(:func:`refine_translation_near`; on KITTI 01's highway this cuts the per-frame error from
8.8 % to 6.9 % of the step). Failures (too few 3D tracks or inliers) give
identity motion and are flagged in ``info["status"]``.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hybrid_vo.frontend.flow import to_grey
from baselines.common import TrackingParams, detect_features, track_features
from hybrid_vo.errors import InputError
from hybrid_vo.geometry.camera import Intrinsics, backproject

OK = "ok"
FIRST = "first"
FEW_POINTS = "few_points"
PNP_FAILED = "pnp_failed"
FAILED = (FEW_POINTS, PNP_FAILED)


@dataclass(frozen=True)
class StereoParams:
    """Settings of :func:`run_stereo_pnp`; pixel values are for 1242-pixel-wide images."""

    num_disparities: int = 128      # search range of SGBM at full width
    block_size: int = 5
    min_disparity_px: float = 1.0   # smaller disparities (far points) are not lifted
    max_depth_m: float = 60.0
    reproj_thresh_px: float = 1.5
    ransac_iterations: int = 300
    ransac_confidence: float = 0.999
    min_points: int = 20
    min_inliers: int = 15
    near_depth_baselines: float = 55.0  # translation refit on inliers nearer (30 m on KITTI)
    min_near_points: int = 15
    tracking: TrackingParams = TrackingParams()


def sgbm_disparity(left_grey: np.ndarray, right_grey: np.ndarray,
                   num_disparities: int = 128, block_size: int = 5) -> np.ndarray:
    """Disparity (H, W) float32 in pixels of the left image of a rectified pair (<= 0 invalid)."""
    nd = max(16, int(np.ceil(num_disparities / 16.0)) * 16)
    bs = max(3, int(block_size) | 1)
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=nd, blockSize=bs,
                                 P1=8 * bs * bs, P2=32 * bs * bs, disp12MaxDiff=1,
                                 uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
                                 preFilterCap=63, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    disp = sgbm.compute(left_grey, right_grey).astype(np.float32) / 16.0
    disp[disp <= 0] = 0.0
    return disp


def stereo_depth(left_grey: np.ndarray, right_grey: np.ndarray, intr: Intrinsics,
                 baseline: float, params: StereoParams = StereoParams()) -> np.ndarray:
    """Metric z-depth (H, W) float32 of the left image from SGBM (0 = invalid)."""
    s = intr.width / 1242.0
    disp = sgbm_disparity(left_grey, right_grey, max(16, params.num_disparities * s),
                          params.block_size if s > 0.5 else 3)
    valid = disp >= max(0.25, params.min_disparity_px * s)
    depth = np.zeros_like(disp)
    depth[valid] = intr.fx * baseline / disp[valid]
    depth[depth > params.max_depth_m] = 0.0
    return depth


def lift_points(pts: np.ndarray, depth: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """3D points (N, 3) in the camera frame for pixels pts (N, 2) from a depth map (nearest
    pixel), and (N,) bool where the depth was valid."""
    h, w = depth.shape
    u = np.clip(np.rint(pts[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.rint(pts[:, 1]).astype(int), 0, h - 1)
    z = depth[v, u].astype(float)
    valid = z > 0
    return backproject(z, intr, np.asarray(pts, float)), valid


def pnp_step(X0: np.ndarray, pts1: np.ndarray, K: np.ndarray,
             params: StereoParams = StereoParams(), reproj_thresh_px: float | None = None
             ) -> tuple[np.ndarray, np.ndarray] | None:
    """Pose of camera 1 from 3D points X0 (N, 3) in camera 0 seen at pixels pts1 (N, 2).

    Returns (T_rel (4, 4) = camera 1 in camera 0, inliers (N,) bool) or None on failure.
    """
    X0 = np.ascontiguousarray(X0, dtype=np.float64).reshape(-1, 3)
    p1 = np.ascontiguousarray(pts1, dtype=np.float64).reshape(-1, 2)
    if len(X0) < max(6, params.min_points):
        return None
    thr = params.reproj_thresh_px if reproj_thresh_px is None else reproj_thresh_px
    ok, rvec, tvec, inl = cv2.solvePnPRansac(
        X0, p1, K, None, iterationsCount=params.ransac_iterations, reprojectionError=thr,
        confidence=params.ransac_confidence, flags=cv2.SOLVEPNP_EPNP)
    if not ok or inl is None or len(inl) < params.min_inliers:
        return None
    idx = inl.ravel()
    rvec, tvec = cv2.solvePnPRefineLM(X0[idx], p1[idx], K, None, rvec, tvec)
    # re-select inliers at the refined pose
    proj, _ = cv2.projectPoints(X0, rvec, tvec, K, None)
    err = np.linalg.norm(proj.reshape(-1, 2) - p1, axis=1)
    inliers = err < thr
    if inliers.sum() < params.min_inliers:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(X0[inliers], p1[inliers], K, None, rvec, tvec)
    R, _ = cv2.Rodrigues(rvec)
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = -R.T @ tvec.ravel()
    return T, inliers


def refine_translation_near(T_rel: np.ndarray, X0: np.ndarray, pts1: np.ndarray, K: np.ndarray,
                            mask: np.ndarray, huber_px: float = 1.0) -> np.ndarray:
    """Refit the translation of T_rel (camera 1 in camera 0) on the points ``mask`` with the
    rotation fixed, minimising their Huber reprojection error in image 1.

    Stereo depth error grows with the square of depth, so far points (a highway) bias the
    translation of a joint fit; they still fix the rotation well. Returns the new (4, 4).
    """
    from scipy.optimize import least_squares

    R10 = T_rel[:3, :3].T
    t10 = -R10 @ T_rel[:3, 3]
    Xr = np.asarray(X0, float)[mask] @ R10.T
    uv = np.asarray(pts1, float)[mask]

    def residual(t):
        q = (Xr + t) @ K.T
        return (q[:, :2] / q[:, 2:] - uv).ravel()

    sol = least_squares(residual, t10, loss="huber", f_scale=huber_px)
    T = T_rel.copy()
    T[:3, 3] = -R10.T @ sol.x
    return T


def _check_stereo(seq):
    """The sequence's stereo rig; InputError without two frames, a rig or a positive baseline."""
    if len(seq) < 2:
        raise InputError(f"sequence {seq.name}: needs at least 2 frames, got {len(seq)}")
    rig = seq.stereo
    if rig is None:
        raise InputError(f"sequence {seq.name} (camera {seq.camera}) has no stereo rig: "
                         "the stereo baseline needs rectified right images")
    if not rig.baseline > 0:
        raise InputError(f"sequence {seq.name}: stereo baseline must be positive, "
                         f"got {rig.baseline}")
    return rig


def _left_right(seq, i: int) -> tuple[np.ndarray, np.ndarray]:
    """Frame i's left and right images, grey; InputError for a missing or mis-sized right one."""
    from baselines.mono_fixed_height import check_sequence_images

    left = seq.image(i)
    check_sequence_images(seq, i, left)
    right = seq.right_image(i)
    if right is None:
        raise InputError(f"sequence {seq.name}: frame {i} has no right image "
                         f"(camera {seq.stereo.right_camera})")
    if right.shape != left.shape:
        raise InputError(f"sequence {seq.name}: right image of frame {i} is "
                         f"{right.shape[1]}x{right.shape[0]}, left is "
                         f"{left.shape[1]}x{left.shape[0]}")
    return to_grey(left), to_grey(right)


def run_stereo_pnp(seq, progress: bool = True, params: StereoParams | None = None
                   ) -> tuple[np.ndarray, dict]:
    """Stereo PnP odometry over a sequence with a rectified right camera.

    Returns (poses (N, 4, 4) T_world_cam with poses[0] = I, info) where info holds per-frame
    lists ``status``, ``points`` (tracked with valid depth), ``inliers``, plus ``n_failed``.
    Raises InputError when the sequence has no stereo rig or right images.
    """
    p = params or StereoParams()
    n = len(seq)
    rig = _check_stereo(seq)
    intr = seq.intrinsics
    K = intr.K
    s = intr.width / 1242.0
    tp = p.tracking.for_width(intr.width)
    thr = max(0.5, p.reproj_thresh_px * min(1.0, 2 * s))
    poses = np.tile(np.eye(4), (n, 1, 1))
    info = {"status": [FIRST] + [None] * (n - 1), "points": [None] * n, "inliers": [None] * n}
    grey0, right0 = _left_right(seq, 0)
    frames = range(1, n)
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, desc=f"stereo-pnp {seq.name}", unit="frame")
    for i in frames:
        grey1, right1 = _left_right(seq, i)
        depth0 = stereo_depth(grey0, right0, intr, rig.baseline, p)
        pts0 = detect_features(grey0, tp)
        pts1, ok = track_features(grey0, grey1, pts0, tp)
        X0, valid = lift_points(pts0, depth0, intr)
        use = ok & valid
        info["points"][i] = int(use.sum())
        res = pnp_step(X0[use], pts1[use], K, p, thr) if use.sum() >= p.min_points else None
        if use.sum() < p.min_points:
            status, rel = FEW_POINTS, np.eye(4)
        elif res is None:
            status, rel = PNP_FAILED, np.eye(4)
        else:
            rel, inl = res
            status = OK
            info["inliers"][i] = int(inl.sum())
            near = inl & (X0[use][:, 2] < p.near_depth_baselines * rig.baseline)
            if near.sum() >= p.min_near_points:
                rel = refine_translation_near(rel, X0[use], pts1[use], K, near, thr)
        info["status"][i] = status
        poses[i] = poses[i - 1] @ rel
        grey0, right0 = grey1, right1
    info["n_failed"] = int(sum(st in FAILED for st in info["status"]))
    info["params"] = {"baseline": rig.baseline, "size": list(intr.size)}
    return poses, info


def main(argv: list[str] | None = None) -> int:
    from baselines.cli import run_baseline_cli

    return run_baseline_cli(
        argv, prog="python -m baselines.stereo_pnp",
        description="Stereo reference VO (SGBM depth + PnP RANSAC, VISO2-S style) on one sequence.",
        method=lambda seq, args: run_stereo_pnp(seq, progress=not args.quiet),
        needs_stereo=True)


if __name__ == "__main__":
    raise SystemExit(main())
