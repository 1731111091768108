"""The PnP/RANSAC odometry stream: relative pose k->k+1 from flow and metric depth of frame k.

Pure maths (numpy + OpenCV), no I/O. Correspondences are chosen once (grid-spread, forward-
backward checked, optionally LK-refined flow vectors) and solved by ``PnPConfig.method``:

- "pnp": the 3D points of frame k (metric depth, back-projected) and their flow targets in
  frame k+1 give a PnP problem; OpenCV's ``solvePnPRansac`` solves it, ``solvePnPRefineLM``
  refines it on the inliers. Depth errors bend rotation and direction as well as scale.
- "essential" (DF-VO style): the five-point essential matrix of the same matches (OpenCV USAC)
  gives rotation and translation direction from the flow alone; the metric length of the
  translation is a 1-D robust fit of the depth-lifted points' reprojection
  (:func:`~hybrid_vo.geometry.pnp_essential.fit_translation_scale`). Depth errors reach only the scale.
- "auto" (default): essential, and PnP where the essential step is ill posed (too little
  parallax: turning on the spot, creeping) or fails.

Conventions (docs/conventions.md):
- OpenCV returns T_{k+1<-k} (points of camera k into camera k+1); the result here is
  ``T_rel = inv(T_{k+1<-k}) = inv(T_k) @ T_{k+1}`` (camera k+1 in camera k).
- The covariance is 6x6 in GTSAM Pose3 order (rotation, translation) "in the frame of the first
  pose of the pair": the error (d_theta, d_t) with R_true = Exp(d_theta) @ R and
  t_true = t + d_t, both in camera-k axes. :func:`hybrid_vo.geometry.se3.cov_first_to_local`
  turns it into GTSAM's BetweenFactor tangent.

The covariance is sigma^2 (J^T J)^-1 of the reprojection residuals at the solution (sigma^2 the
inlier residual variance, floored; in the essential mode each point's depth is marginalised,
:func:`~hybrid_vo.geometry.pnp_covariance.essential_covariance`), times calibrated multipliers, plus the term a common depth-scale
error adds: the depth's scale error s moves the translation by (s - 1) t, so
``depth_scale_sigma^2 t t^T`` is added to the translation block.

Failure is explicit: ``ok`` is False with a ``status`` saying why ("too_few_points",
"too_few_inliers", "low_parallax", "degenerate", "implausible", "failed"), the pose is the identity and the
covariance is inflated (``FAILED_SIGMA``); callers drop such factors. A near-stationary car
(median flow below ``stationary_px`` and a PnP motion within noise of zero, or a failed PnP)
gives the identity with ok=True, status "stationary" and a covariance bounded by the motion
that could hide under that flow; slow but clearly measured motion keeps its PnP estimate.
"""
from __future__ import annotations

import cv2
import numpy as np

from hybrid_vo.geometry.camera import Intrinsics, backproject, project
from hybrid_vo.geometry.correspondences import (Correspondences, median_flow_magnitude,
                                                refine_with_warp, rigid_warp_jacobian,
                                                refine_with_klt, select_correspondences)
from hybrid_vo.geometry.pnp_covariance import pose_covariance
from hybrid_vo.geometry.pnp_essential import solve_essential
from hybrid_vo.geometry.pnp_types import PnPConfig, PnPResult, check_inliers, failed
from hybrid_vo.geometry.se3 import invert, make_pose, rotation_angle


def _refine(obj: np.ndarray, img: np.ndarray, K: np.ndarray, rvec: np.ndarray, tvec: np.ndarray,
            how: str) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV pose (rvec, tvec) of points obj (N,1,3) at pixels img (N,1,2) refined from the
    given one: Levenberg-Marquardt on the reprojection error ("lm") or SQPnP ("sqpnp")."""
    if how == "sqpnp":
        _, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_SQPNP)
        return rvec, tvec
    return cv2.solvePnPRefineLM(obj, img, K, None, rvec.copy(), tvec.copy())


def solve_pnp(points_k: np.ndarray, uv_k1: np.ndarray, intr: Intrinsics,
              cfg: PnPConfig | None = None, cells: np.ndarray | None = None) -> PnPResult:
    """Pose of camera k+1 from 3D points of camera k (N,3) and their pixels in k+1 (N,2).

    ``cells`` (N,) optional grid-cell ids of the points, for the inlier-coverage test.
    """
    cfg = cfg or PnPConfig()
    n = len(points_k)
    if n < max(cfg.min_points, 6):
        return failed("too_few_points", n_points=n)
    obj = np.ascontiguousarray(points_k, dtype=np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(uv_k1, dtype=np.float64).reshape(-1, 1, 2)
    K = intr.K
    try:
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            obj, img, K, None, iterationsCount=cfg.ransac_iters,
            reprojectionError=cfg.ransac_px, confidence=cfg.ransac_confidence,
            flags=cv2.SOLVEPNP_AP3P)  # minimal 4-point solver: fastest in RANSAC
    except cv2.error:
        return failed("failed", n_points=n)
    if not ok or inl is None or len(inl) < 4:
        return failed("too_few_inliers", n_points=n, n_inliers=0 if inl is None else len(inl))
    rvec, tvec, inl = _refit(obj, img, K, rvec, tvec, np.sort(inl.ravel()), cfg)
    n_in = len(inl)
    bad = check_inliers(inl, n, cells, cfg)
    if bad is not None:
        return bad

    R_k1k = cv2.Rodrigues(rvec)[0]
    T_k1k = make_pose(R_k1k, tvec.ravel())
    T_rel = invert(T_k1k)
    P1 = obj.reshape(-1, 3)[inl] @ R_k1k.T + tvec.reshape(1, 3)
    if np.any(P1[:, 2] <= 1e-6):
        return failed("degenerate", n_points=n, n_inliers=n_in,
                      extras={"reason": "inlier behind camera k+1"})
    res_px = project(P1, intr)[0] - img[inl].reshape(-1, 2)
    cov = pose_covariance(P1, res_px, T_rel, intr, cfg.min_pixel_sigma, (cfg.cov_scale_rot, cfg.cov_scale_trans))
    if cov is None:
        return failed("degenerate", n_points=n, n_inliers=n_in, extras={"reason": "singular J^T J"})
    t = T_rel[:3, 3]
    cov[3:, 3:] += cfg.depth_scale_sigma**2 * np.outer(t, t)
    rms = float(np.sqrt(np.mean(np.sum(res_px**2, axis=1))))
    if not np.all(np.isfinite(cov)) or np.sqrt(np.max(np.diag(cov)[3:])) > cfg.max_translation_sigma:
        return failed("degenerate", n_points=n, n_inliers=n_in, rms_px=rms,
                      extras={"reason": "translation unobservable"})
    if np.linalg.norm(t) > cfg.max_translation or rotation_angle(T_rel[:3, :3]) > cfg.max_rotation:
        return failed("implausible", n_points=n, n_inliers=n_in, rms_px=rms)
    return PnPResult(T_rel, cov, True, "ok", n_points=n, n_inliers=n_in, rms_px=rms)


def _refit(obj: np.ndarray, img: np.ndarray, K: np.ndarray, rvec: np.ndarray, tvec: np.ndarray,
           inl: np.ndarray, cfg: PnPConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RANSAC's pose refined on its inliers (``cfg.refine``); then, ``refit_rounds`` times, every
    point re-scored at the refined pose and the pose refitted on the new set until it stops
    changing, so the pose, the inlier set and the covariance built on it describe one
    least-squares estimate. Returns (rvec, tvec, inliers)."""
    if cfg.refine not in ("lm", "sqpnp", "none"):
        raise ValueError(f"PnPConfig.refine must be lm, sqpnp or none, got {cfg.refine!r}")
    if cfg.refine == "none":
        return rvec, tvec, inl
    rvec, tvec = _refine(obj[inl], img[inl], K, rvec, tvec, cfg.refine)
    for _ in range(cfg.refit_rounds):
        proj, _ = cv2.projectPoints(obj, rvec, tvec, K, None)
        res_all = np.linalg.norm(proj.reshape(-1, 2) - img.reshape(-1, 2), axis=1)
        new = np.flatnonzero(res_all < cfg.ransac_px)
        if len(new) < 4 or np.array_equal(new, inl):
            break
        inl = new
        rvec, tvec = _refine(obj[inl], img[inl], K, rvec, tvec, cfg.refine)
    return rvec, tvec, inl


def stationary_result(median_flow_px: float, median_depth: float, intr: Intrinsics,
                      cfg: PnPConfig) -> PnPResult:
    """Identity motion with the covariance of the largest motion hidden under the
    stationarity threshold: rotation ~ thresh / f rad, translation ~ thresh * depth / f m."""
    f = 0.5 * (intr.fx + intr.fy)
    sr = cfg.stationary_px / f
    st = cfg.stationary_px * max(median_depth, 1.0) / f
    cov = np.diag([sr**2] * 3 + [st**2] * 3)
    return PnPResult(np.eye(4), cov, True, "stationary", median_flow_px=median_flow_px)


def estimate_relative_pose(flow: np.ndarray, depth_k: np.ndarray, intr: Intrinsics, *,
                           flow_bw: np.ndarray | None = None,
                           moving_mask: np.ndarray | None = None,
                           cfg: PnPConfig | None = None,
                           grey_k: np.ndarray | None = None,
                           grey_k1: np.ndarray | None = None) -> PnPResult:
    """The PnP stream for one frame pair.

    flow: (H, W, 2) flow k->k+1 (px); depth_k: (H, W) metric depth of frame k (m, 0 invalid);
    flow_bw: (H, W, 2) flow k+1->k for the forward-backward check (recommended);
    moving_mask: (H, W) bool of moving-object pixels in frame k; grey_k, grey_k1: (H, W)
    uint8 images, when given (and ``cfg.klt_refine``) the chosen targets are refined with
    Lucas-Kanade. Returns a :class:`PnPResult`.
    """
    cfg = cfg or PnPConfig()
    depth_k = np.asarray(depth_k, dtype=np.float32)
    if depth_k.shape != (intr.height, intr.width):
        raise ValueError(f"depth {depth_k.shape} does not match intrinsics "
                         f"{intr.width}x{intr.height}")
    static = np.isfinite(depth_k) & (depth_k > cfg.min_depth) & (depth_k < cfg.max_depth)
    if moving_mask is not None:
        static &= ~np.asarray(moving_mask, dtype=bool)
    sub = (slice(None, None, 2), slice(None, None, 2))  # every 4th pixel is plenty for a median
    med_flow = median_flow_magnitude(flow[sub], static[sub] if static.any() else None)
    med_depth = float(np.median(depth_k[static])) if static.any() else 10.0
    corr = select_correspondences(flow, depth_k, flow_bw=flow_bw, moving_mask=moving_mask,
                                  grid=cfg.grid, per_cell=cfg.per_cell,
                                  fb_thresh=cfg.fb_thresh_px, min_depth=cfg.min_depth,
                                  max_depth=cfg.max_depth, keep_no_depth=cfg.method != "pnp")
    klt = cfg.klt_refine and grey_k is not None and grey_k1 is not None
    if klt:
        corr = refine_with_klt(corr, grey_k, grey_k1, win=cfg.klt_win, levels=cfg.klt_levels,
                               fb_px=cfg.klt_fb_px, symmetric=cfg.klt_symmetric)
    res = solve_from_correspondences(corr, intr, cfg)
    if klt and cfg.klt_warp and res.ok:
        jac = rigid_warp_jacobian(corr.uv_k, depth_k, intr, res.T_rel)
        polished = solve_from_correspondences(
            refine_with_warp(corr, grey_k, grey_k1, jac, win=cfg.klt_win), intr, cfg)
        # the polished solve replaces the first unless it is looser: on weakly textured pairs
        # a few moved targets can swing the essential mode's scale (KITTI 01 pair 28: 1.125
        # of the length against 0.935, rotation std 0.090 deg against 0.016)
        if polished.ok and np.trace(polished.cov[:3, :3]) <= 1.5 * np.trace(res.cov[:3, :3]) \
                and np.trace(polished.cov[3:, 3:]) <= 1.5 * np.trace(res.cov[3:, 3:]):
            res = polished
    if np.isfinite(med_flow) and med_flow < cfg.stationary_px:
        # Slow or standing: PnP is still well posed (unlike the essential matrix), so keep a
        # PnP motion that is clearly non-zero; snap to "stationary" when it is within noise
        # of zero or when PnP failed.
        t = np.linalg.norm(res.T_rel[:3, 3])
        sig_t = float(np.sqrt(np.trace(res.cov[3:, 3:])))
        if not res.ok or t < max(2.0 * sig_t, 0.01):
            stat = stationary_result(med_flow, med_depth, intr, cfg)
            stat.n_points, stat.n_inliers = res.n_points, res.n_inliers
            return stat
    res.median_flow_px = med_flow
    return res


def solve_from_correspondences(corr: Correspondences, intr: Intrinsics,
                               cfg: PnPConfig | None = None) -> PnPResult:
    """Solve the pair from the chosen pixels of frame k by ``cfg.method``: the essential
    matrix with depth scale, PnP on the back-projected pixels, or (auto) the first where it
    is well posed and PnP otherwise."""
    cfg = cfg or PnPConfig()
    if cfg.method not in ("pnp", "essential", "auto"):
        raise ValueError(f"PnPConfig.method must be pnp, essential or auto, got {cfg.method!r}")
    if len(corr) == 0:
        return failed("too_few_points")
    gx, gy = cfg.grid
    cells = (np.minimum((corr.uv_k[:, 0] * gx / intr.width).astype(int), gx - 1)
             + gx * np.minimum((corr.uv_k[:, 1] * gy / intr.height).astype(int), gy - 1))
    ess = None
    if cfg.method != "pnp":
        ess = solve_essential(corr.uv_k, corr.uv_k1, corr.depth, intr, cfg, cells=cells)
        if cfg.method == "essential":
            return ess
    has_d = np.isfinite(corr.depth)       # the essential mode also took pixels without depth
    pts = backproject(corr.depth[has_d], intr, corr.uv_k[has_d])
    res = solve_pnp(pts, corr.uv_k1[has_d], intr, cfg, cells=cells[has_d])
    res.extras.setdefault("method", "pnp")
    if ess is None or not ess.ok:
        return res
    if not res.ok:
        return ess
    # Both solved. The five-point step has ambiguous solutions on near-planar scenes (road and
    # facades), which the depth resolves: where the two rotations disagree and the PnP pose
    # explains the matches' epipolar geometry about as well, the essential pick was the wrong
    # twin; otherwise the essential pose stands (PnP carries the depth's errors).
    dis = np.degrees(rotation_angle(ess.T_rel[:3, :3].T @ res.T_rel[:3, :3]))
    if dis > cfg.max_disagreement_deg:
        from hybrid_vo.geometry.two_view import sampson_distance

        n_in = lambda T: int(np.sum(sampson_distance(T, corr.uv_k, corr.uv_k1, intr.K) < cfg.essential_px))
        if n_in(res.T_rel) >= 0.8 * n_in(ess.T_rel):
            res.extras["reason"] = f"essential disagreed by {dis:.2f} deg (ambiguous)"
            return res
    return ess


