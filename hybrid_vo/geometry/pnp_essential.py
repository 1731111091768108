"""The essential-matrix mode of the PnP stream (DF-VO style): rotation and translation
direction from the five-point essential matrix of the flow's matches, the metric length of the
translation from the depth-lifted points' reprojection (a 1-D robust fit), so depth errors reach
only the scale."""
from __future__ import annotations

import numpy as np

from hybrid_vo.geometry.camera import Intrinsics, backproject, project, projection_jacobian
from hybrid_vo.geometry.pnp_covariance import essential_covariance
from hybrid_vo.geometry.pnp_types import PnPConfig, PnPResult, check_inliers, failed
from hybrid_vo.geometry.se3 import rotation_angle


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
    bad = check_inliers(inl, n, cells, cfg)
    if bad is not None:
        return bad
    X, parallax = triangulate(uv_k[inl], uv_k1[inl], intr.K, est.R, est.t)
    if not np.isfinite(parallax).any() or float(np.median(parallax)) < cfg.min_parallax_deg:
        return failed("low_parallax", n_points=n, n_inliers=n_in)
    fit = _depth_scale(X, parallax, np.asarray(depth_k, float)[inl], uv_k[inl], uv_k1[inl], est, intr, cfg)
    if fit is None:
        return failed("low_parallax", n_points=n, n_inliers=n_in)
    scale, spread = fit
    T_rel = relative_from_essential(est.R, est.t, scale)
    t = T_rel[:3, 3]
    cov = _point_covariance(X, scale, est, uv_k[inl], uv_k1[inl], T_rel, intr, cfg)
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


def _depth_scale(X: np.ndarray, parallax: np.ndarray, d: np.ndarray, uv_k: np.ndarray, uv_k1: np.ndarray,
                 est, intr: Intrinsics, cfg: PnPConfig) -> tuple[float, float] | None:
    """(scale, its relative spread) of the unit-baseline triangulation X (M, 3) from the depth d
    (M,) m of frame k at the inliers uv_k: the median depth ratio of the well-triangulated
    points, refined by :func:`fit_translation_scale` with ``scale_fit`` "reprojection"; None
    with fewer than ``min_inliers`` such points."""
    good = (np.isfinite(X).all(1) & (X[:, 2] > 0) & (parallax >= cfg.min_parallax_deg)
            & np.isfinite(d) & (d > 0))
    if good.sum() < cfg.min_inliers:
        return None
    log_ratio = np.log(d[good] / X[good, 2])
    med = float(np.median(log_ratio))
    scale = float(np.exp(med))
    spread = 1.4826 * float(np.median(np.abs(log_ratio - med))) / np.sqrt(good.sum())
    if cfg.scale_fit == "reprojection":
        dv = np.isfinite(d) & (d > 0)          # pixels without depth served E only
        scale, spread = fit_translation_scale(backproject(d[dv], intr, uv_k[dv]), uv_k1[dv],
                                              est.R, est.t, intr, scale, huber_px=cfg.essential_px * 2)
    elif cfg.scale_fit != "ratio":
        raise ValueError(f"PnPConfig.scale_fit must be reprojection or ratio, got {cfg.scale_fit!r}")
    return scale, spread


def _point_covariance(X: np.ndarray, scale: float, est, uv_k: np.ndarray, uv_k1: np.ndarray,
                      T_rel: np.ndarray, intr: Intrinsics, cfg: PnPConfig) -> np.ndarray | None:
    """The pose covariance given the scaled triangulated points, each point's depth marginalised
    (:func:`~hybrid_vo.geometry.pnp_covariance.essential_covariance`); None with fewer than 6
    points in front of both cameras or a singular information matrix."""
    P1 = scale * X @ est.R.T + scale * est.t
    ok_pts = (P1[:, 2] > 1e-6) & (X[:, 2] > 1e-6)
    if ok_pts.sum() < 6:
        return None
    rays = X[ok_pts] / X[ok_pts, 2:3]
    scales = (cfg.essential_cov_scale_rot, cfg.essential_cov_scale_trans)
    return essential_covariance(P1[ok_pts], rays, uv_k1[ok_pts], T_rel, intr, cfg.point_depth_sigma,
                                cfg.min_pixel_sigma, scales, res_k=project(rays, intr)[0] - uv_k[ok_pts])

