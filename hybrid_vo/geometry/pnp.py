"""The PnP/RANSAC odometry stream: relative pose k->k+1 from flow and metric depth of frame k.

Pure maths (numpy + OpenCV), no I/O. Correspondences are chosen once (grid-spread, forward-
backward checked, optionally LK-refined flow vectors) and solved by ``PnPConfig.method``:

- "pnp": the 3D points of frame k (metric depth, back-projected) and their flow targets in
  frame k+1 give a PnP problem; OpenCV's ``solvePnPRansac`` solves it, ``solvePnPRefineLM``
  refines it on the inliers. Depth errors bend rotation and direction as well as scale.
- "essential" (DF-VO style): the five-point essential matrix of the same matches (OpenCV USAC)
  gives rotation and translation direction from the flow alone; the metric length of the
  translation is a 1-D robust fit of the depth-lifted points' reprojection
  (:func:`fit_translation_scale`). Depth errors reach only the scale.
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

from dataclasses import dataclass, field

import cv2
import numpy as np

from hybrid_vo.geometry.camera import Intrinsics, backproject, project, projection_jacobian
from hybrid_vo.geometry.correspondences import (Correspondences, median_flow_magnitude,
                                                refine_with_warp, rigid_warp_jacobian,
                                                refine_with_klt, select_correspondences)
from hybrid_vo.geometry.pnp_covariance import essential_covariance, pose_covariance
from hybrid_vo.geometry.se3 import invert, make_pose, rotation_angle, so3_exp

FAILED_SIGMA = (1.0, 10.0)  # (rad, m) standard deviations of a failed estimate


@dataclass
class PnPConfig:
    """Settings of the PnP/RANSAC stream (pixels at the working image size)."""

    # "pnp": PnP on the depth-lifted points; "essential": rotation and direction from the
    # five-point essential matrix of the same correspondences, metric scale from the depth
    # (scale_fit below), so depth errors reach the scale only; "auto": essential, PnP where
    # the parallax is too small (turning on the spot, creeping) or the essential step fails,
    # or where PnP's rotation disagrees and explains the epipolar geometry as well
    method: str = "auto"
    essential_px: float = 0.5              # five-point RANSAC threshold (px)
    min_parallax_deg: float = 0.25         # median inlier parallax needed by the essential mode
    max_disagreement_deg: float = 1.0      # auto: essential vs PnP rotation beyond which they are checked
    point_depth_sigma: float = 0.3         # essential mode's covariance: relative depth prior per point
    # essential mode's scale: "reprojection" (1-D Gauss-Newton of the k+1 reprojection of the
    # depth-lifted points, weighted by their sensitivity) or "ratio" (median of depth over
    # triangulated depth on points of enough parallax; the threshold biases it up at stride 1)
    scale_fit: str = "reprojection"
    grid: tuple[int, int] = (16, 6)        # cells along u, v for spreading correspondences
    per_cell: int = 6                      # pixels kept per cell
    fb_thresh_px: float = 1.0              # forward-backward error limit
    min_depth: float = 1.0                 # m; nearer points are not trusted
    max_depth: float = 120.0               # m; farther points (and sky) are not used
    # learned depth with a confidence channel: pixels less confident than this lend no depth
    # (the essential mode keeps them for the rotation); 0 = every pixel's depth
    min_depth_confidence: float = 0.0
    ransac_px: float = 0.7                 # RANSAC inlier threshold (px; 1.0 lets biased tails in)
    ransac_iters: int = 200
    ransac_confidence: float = 0.999
    refine: str = "lm"                     # "lm" | "sqpnp" | "none"
    refit_rounds: int = 4                  # re-score all points and refit on the new inliers, at most this often
    klt_refine: bool = True                # refine chosen flow targets with LK (needs images)
    klt_fb_px: float = 0.3                 # LK forward-backward limit
    klt_win: int = 7                       # LK window (px); small: the road shears patches
    klt_levels: int = 2                    # LK pyramid levels above the image
    klt_symmetric: bool = False            # split the LK round-trip residual between tracks
    # after the first solve, polish the LK targets with each patch's deformation under that
    # motion (correspondences.refine_with_warp: LK models a translation only and misreads the
    # road's stretching patches) and solve again, kept unless looser than the first; the
    # fast preset turns it off (docs/decisions.md, "Figures behind the config")
    klt_warp: bool = True
    # with klt_warp, polish the stride-s skip factors too (most of the polish's rotation gain)
    klt_warp_skips: bool = True
    min_points: int = 20
    min_inliers: int = 15
    min_inlier_ratio: float = 0.25
    min_inlier_cells: int = 6              # inliers must cover at least this many grid cells
    stationary_px: float = 0.3             # median static flow below this: the car stands
    min_pixel_sigma: float = 0.3           # floor of the residual standard deviation (px)
    depth_scale_sigma: float = 0.03        # relative std of the depth's common scale error
    # variance multipliers of the reprojection covariance: flow errors are correlated across
    # pixels, so sigma^2 (J^T J)^-1 is over-confident; calibrated with SGBM depth on training
    # worlds (`hybrid-vo calibrate`: mean 3-dof NEES of each block = 3)
    cov_scale_rot: float = 4.7
    cov_scale_trans: float = 8.4
    # the same for the essential mode's covariance, calibrated with the shipped learned depth
    # on training worlds (`hybrid-vo calibrate --seqs 00,02 --seed 50`: median block NEES /
    # 2.366, the chi2(3) median); recalibrate whenever the depth weights change
    essential_cov_scale_rot: float = 1.08
    essential_cov_scale_trans: float = 1.52
    max_translation: float = 5.0           # m per frame; more is implausible for a car
    max_rotation: float = 0.35             # rad per frame
    max_translation_sigma: float = 1.0     # m; a looser solution is degenerate


@dataclass
class PnPResult:
    """One relative-pose estimate of the PnP stream.

    T_rel: (4,4) camera k+1 in camera k; cov: (6,6) (rotation, translation), frame of camera
    k; ok: usable as a factor; status: "ok", "stationary" or the reason of failure;
    n_points / n_inliers: correspondences used / RANSAC inliers; rms_px: inlier reprojection
    RMS; median_flow_px: median static flow magnitude.
    """

    T_rel: np.ndarray
    cov: np.ndarray
    ok: bool
    status: str
    n_points: int = 0
    n_inliers: int = 0
    rms_px: float = float("nan")
    median_flow_px: float = float("nan")
    extras: dict = field(default_factory=dict)


def failed(status: str, **kw) -> PnPResult:
    """An explicit failure: identity pose with an inflated covariance, ok=False."""
    sr, st = FAILED_SIGMA
    cov = np.diag([sr**2] * 3 + [st**2] * 3)
    return PnPResult(np.eye(4), cov, False, status, **kw)


def _check_inliers(inl: np.ndarray, n: int, cells: np.ndarray | None, cfg: PnPConfig) -> PnPResult | None:
    """The failure for too few inliers (count, ratio) or too little grid coverage, else None."""
    n_in = len(inl)
    if n_in < cfg.min_inliers or n_in < cfg.min_inlier_ratio * n:
        return failed("too_few_inliers", n_points=n, n_inliers=n_in)
    if cells is not None and len(np.unique(np.asarray(cells)[inl])) < cfg.min_inlier_cells:
        return failed("degenerate", n_points=n, n_inliers=n_in,
                      extras={"reason": "inliers cover too few grid cells"})
    return None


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
    inl = np.sort(inl.ravel())
    if cfg.refine not in ("lm", "sqpnp", "none"):
        raise ValueError(f"PnPConfig.refine must be lm, sqpnp or none, got {cfg.refine!r}")
    if cfg.refine != "none":
        # Refine on the inliers; then, refit_rounds times, re-score every point at the refined
        # pose and refit on the new set until it stops changing. Either way the pose, the
        # inlier set and the covariance built on it describe one least-squares estimate.
        rvec, tvec = _refine(obj[inl], img[inl], K, rvec, tvec, cfg.refine)
        for _ in range(cfg.refit_rounds):
            proj, _ = cv2.projectPoints(obj, rvec, tvec, K, None)
            res_all = np.linalg.norm(proj.reshape(-1, 2) - img.reshape(-1, 2), axis=1)
            new = np.flatnonzero(res_all < cfg.ransac_px)
            if len(new) < 4 or np.array_equal(new, inl):
                break
            inl = new
            rvec, tvec = _refine(obj[inl], img[inl], K, rvec, tvec, cfg.refine)
    n_in = len(inl)
    bad = _check_inliers(inl, n, cells, cfg)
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


def fit_translation_scale(X_k: np.ndarray, uv_k1: np.ndarray, R: np.ndarray, t_unit: np.ndarray,
                          intr: Intrinsics, s0: float, huber_px: float = 1.0, iters: int = 6
                          ) -> tuple[float, float]:
    """Metric length s of the translation given rotation and direction (X_1 = R X_0 + s t_unit)
    and depth-lifted points X_k (N, 3) of frame k with their pixels uv_k1 (N, 2) in k+1:
    Huber-weighted Gauss-Newton on the k+1 reprojection error from s0. Every point counts by
    how much its pixel moves with s (far and low-parallax points hardly do), so there is no
    parallax threshold to bias the scale. Returns (s, relative std of s)."""
    base = X_k @ R.T

    def residuals(sv):  # k+1 reprojection residuals (n, 2) of the points in front, their mask
        P1 = base + sv * t_unit
        ok = P1[:, 2] > 1e-3
        return P1[ok], ok, project(P1[ok], intr)[0] - uv_k1[ok]

    def costs(svs):  # (G,) Huber costs of the k+1 reprojection at lengths svs (points behind: huber_px)
        P1 = base[None] + np.asarray(svs, float)[:, None, None] * t_unit       # (G, N, 3)
        ok = P1[..., 2] > 1e-3
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = project(P1, intr)[0]
        e = np.where(ok, np.linalg.norm(uv - uv_k1[None], axis=-1), huber_px)
        return np.sum(np.where(e <= huber_px, 0.5 * e**2, huber_px * (e - 0.5 * huber_px)), axis=1)

    # a coarse log-spaced search around s0 first: Gauss-Newton alone can walk into the wrong
    # basin when a few near points dominate
    grid = float(s0) * np.exp(np.linspace(-1.0, 1.0, 41))
    s = float(grid[int(np.argmin(costs(grid)))])
    var = np.inf
    for _ in range(iters):
        P, ok, r = residuals(s)
        if ok.sum() < 6:
            return float(s0), 1.0
        J = projection_jacobian(P, intr) @ t_unit                             # d uv / d s, (n, 2)
        e = np.linalg.norm(r, axis=1)
        w = np.where(e <= huber_px, 1.0, huber_px / np.maximum(e, 1e-12))
        h = float(np.sum(w[:, None] * J * J))
        if h <= 1e-12:
            return float(s0), 1.0
        step = -float(np.sum(w[:, None] * J * r)) / h
        s = max(s + step, 1e-6)
        sigma2 = float(np.sum(w[:, None] * r * r)) / max(2 * len(r) - 1, 1)
        var = sigma2 / h
        if abs(step) < 1e-6 * max(s, 1e-3):
            break
    return s, float(np.sqrt(var)) / s


def solve_essential(uv_k: np.ndarray, uv_k1: np.ndarray, depth_k: np.ndarray, intr: Intrinsics,
                    cfg: PnPConfig | None = None, cells: np.ndarray | None = None) -> PnPResult:
    """Relative pose from the essential matrix of matches uv_k -> uv_k1 ((N, 2) px), with the
    metric scale from the depth of frame k at uv_k ((N,) m, NaN where none): the median over
    well-triangulated inliers of depth / triangulated depth (unit baseline), which with
    ``cfg.scale_fit == "reprojection"`` (default) only starts :func:`fit_translation_scale`.

    The covariance is that of the pose given the scaled triangulated points (the reprojection
    Jacobian with each point's depth marginalised, :func:`essential_covariance`) plus the
    scale term: the common depth-scale error (``depth_scale_sigma``) and the spread of the
    per-point ratios, times t t^T. Fails
    ("low_parallax", "too_few_inliers", "degenerate", "implausible") rather than guess.
    """
    from hybrid_vo.geometry.two_view import essential_step, relative_from_essential, triangulate

    cfg = cfg or PnPConfig()
    n = len(uv_k)
    if n < max(cfg.min_points, 8):
        return failed("too_few_points", n_points=n)
    est = essential_step(uv_k, uv_k1, intr.K, thresh_px=cfg.essential_px,
                         prob=cfg.ransac_confidence, min_inliers=cfg.min_inliers)
    if est is None:
        return failed("too_few_inliers", n_points=n)
    inl = np.flatnonzero(est.inliers)
    n_in = len(inl)
    bad = _check_inliers(inl, n, cells, cfg)
    if bad is not None:
        return bad
    X, parallax = triangulate(uv_k[inl], uv_k1[inl], intr.K, est.R, est.t)
    if not np.isfinite(parallax).any() or float(np.median(parallax)) < cfg.min_parallax_deg:
        return failed("low_parallax", n_points=n, n_inliers=n_in)
    d = np.asarray(depth_k, float)[inl]
    good = (np.isfinite(X).all(1) & (X[:, 2] > 0) & (parallax >= cfg.min_parallax_deg)
            & np.isfinite(d) & (d > 0))
    if good.sum() < cfg.min_inliers:
        return failed("low_parallax", n_points=n, n_inliers=n_in)
    log_ratio = np.log(d[good] / X[good, 2])
    med = float(np.median(log_ratio))
    scale = float(np.exp(med))
    spread = 1.4826 * float(np.median(np.abs(log_ratio - med))) / np.sqrt(good.sum())
    if cfg.scale_fit == "reprojection":
        dv = np.isfinite(d) & (d > 0)          # pixels without depth served E only
        scale, spread = fit_translation_scale(backproject(d[dv], intr, uv_k[inl][dv]), uv_k1[inl][dv],
                                              est.R, est.t, intr, scale, huber_px=cfg.essential_px * 2)
    elif cfg.scale_fit != "ratio":
        raise ValueError(f"PnPConfig.scale_fit must be reprojection or ratio, got {cfg.scale_fit!r}")
    T_rel = relative_from_essential(est.R, est.t, scale)
    t = T_rel[:3, 3]
    P1 = scale * X @ est.R.T + scale * est.t
    ok_pts = (P1[:, 2] > 1e-6) & (X[:, 2] > 1e-6)
    rays = X[ok_pts] / X[ok_pts, 2:3]
    scales = (cfg.essential_cov_scale_rot, cfg.essential_cov_scale_trans)
    cov = (essential_covariance(P1[ok_pts], rays, uv_k1[inl][ok_pts], T_rel, intr, cfg.point_depth_sigma,
                                cfg.min_pixel_sigma, scales, res_k=project(rays, intr)[0] - uv_k[inl][ok_pts])
           if ok_pts.sum() >= 6 else None)
    if cov is None:
        return failed("degenerate", n_points=n, n_inliers=n_in, extras={"reason": "singular J^T J"})
    cov[3:, 3:] += (cfg.depth_scale_sigma**2 + spread**2) * np.outer(t, t)
    extras = {"method": "essential", "scale": scale, "scale_spread": spread,
              "median_parallax_deg": float(np.median(parallax))}
    if not np.all(np.isfinite(cov)) or np.sqrt(np.max(np.diag(cov)[3:])) > cfg.max_translation_sigma:
        return failed("degenerate", n_points=n, n_inliers=n_in,
                      extras={**extras, "reason": "translation unobservable"})
    if np.linalg.norm(t) > cfg.max_translation or rotation_angle(T_rel[:3, :3]) > cfg.max_rotation:
        return failed("implausible", n_points=n, n_inliers=n_in, extras=extras)
    return PnPResult(T_rel, cov, True, "ok", n_points=n, n_inliers=n_in, extras=extras)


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


def perturb_pose(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """T perturbed in the frame-of-camera-k convention: R' = Exp(d_theta) R, t' = t + d_t,
    xi = (d_theta, d_t) (6,). Used to sample and to test covariances."""
    out = np.array(T, dtype=float)
    out[:3, :3] = so3_exp(xi[:3]) @ out[:3, :3]
    out[:3, 3] = out[:3, 3] + xi[3:]
    return out
