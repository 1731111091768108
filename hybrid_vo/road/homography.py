"""The road plane from the images themselves: the metric length of a pair's translation for
which the road's homography maps frame k+1 onto frame k.

With the pair's rotation R and translation direction t (the essential motion, |t| = 1) and the
road normal n, the homography of the road is H = K (R + s t n^T / camera_height_m) K^-1; a
photometric sweep over s on a log grid, then Gauss-Newton from its best length, gives s (in
metres, since the camera height is). Independent of the learned depth's scale and of the dense
flow's bias on the poorly textured road (at 320x96 DIS misreads the road's 5-6 px motion by
1-3.5 px, so triangulating the road's flow does not work; docs/road.md).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import cv2
import numpy as np

from hybrid_vo.geometry.camera import Intrinsics
from hybrid_vo.geometry.correspondences import sample_bilinear
from hybrid_vo.road.config import RoadConfig
from hybrid_vo.road.normal import normal_from_pitch
from hybrid_vo.road.plane import RoadPlane
from hybrid_vo.road.region import RoadRegion

if TYPE_CHECKING:
    from hybrid_vo.road.tracking import RoadNormalFilter


def plane_homography(K: np.ndarray, R: np.ndarray, t: np.ndarray, normal: np.ndarray,
                     height: float) -> np.ndarray:
    """(3, 3) homography x_{k+1} ~ H x_k of the plane normal . X = height of camera k under the
    motion X_1 = R X_0 + t: H = K (R + t n^T / height) K^-1."""
    return K @ (np.asarray(R, float) + np.outer(t, normal) / height) @ np.linalg.inv(K)


def _warp_costs(g0, g1, K, R, t_unit, normal, cam_h, scales, mask, tau):
    """Mean truncated squared photometric error over ``mask`` of g1 warped into frame k by the
    plane homography at each metric length in ``scales``: (costs (S,), valid counts (S,)).
    Only the mask's bounding box is warped (cv2.warpPerspective, inverse map)."""
    vs, us = np.nonzero(mask)
    v0, v1, u0, u1 = int(vs.min()), int(vs.max()) + 1, int(us.min()), int(us.max()) + 1
    shift = np.array([[1.0, 0.0, u0], [0.0, 1.0, v0], [0.0, 0.0, 1.0]])  # box pixel -> image pixel
    m, ref = mask[v0:v1, u0:u1], g0[v0:v1, u0:u1][mask[v0:v1, u0:u1]]
    costs, counts = np.empty(len(scales)), np.empty(len(scales), int)
    for j, s in enumerate(scales):
        Hm = plane_homography(K, R, s * t_unit, normal, cam_h) @ shift
        warped = cv2.warpPerspective(g1, Hm, (u1 - u0, v1 - v0), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
        r2 = (warped[m] - ref) ** 2
        ok = np.isfinite(r2)
        counts[j] = n = int(ok.sum())
        costs[j] = float(np.minimum(r2[ok], tau * tau).sum()) / max(n, 1)
    return costs, counts


def fit_road_homography(img_k: np.ndarray, img_k1: np.ndarray, R: np.ndarray, t_unit: np.ndarray,
                        intr: Intrinsics, region: RoadRegion, normal: np.ndarray | None = None,
                        cfg: RoadConfig | None = None, moving_mask: np.ndarray | None = None,
                        normal_filter: "RoadNormalFilter | None" = None) -> RoadPlane:
    """The road plane from the images themselves: the metric translation length s for which
    the road's homography H = K (R + s t_unit n^T / camera_height_m) K^-1 best maps frame k+1
    onto frame k over the road region (plane sweep: a coarse log grid of s, then Gauss-Newton
    on the photometric residuals from the best one). Independent of the learned depth and of
    the dense flow's bias on the poorly textured road.

    img_k, img_k1: (H, W) or (H, W, 3) uint8; R, t_unit: the essential motion X_1 = R X_0 + t
    (|t_unit| = 1); normal: tracked road normal (prior pitch when None). Returns a
    :class:`RoadPlane` in units of |t| = 1 (height = camera_height_m / s; its var_height from
    the cost's curvature), with ``inliers`` empty and ``n_candidates`` / ``n_inliers`` counted in
    pixels. Status: "too_few_points" (few region pixels), "occluded" (few pixels agree at the
    optimum, or few cells covered), "ambiguous" (no minimum inside the sweep: the road is
    textureless or the motion too small), "not_planar" (the near and far halves of the region
    disagree on s by more than ``max_split_rel``).

    normal_filter: a :class:`RoadNormalFilter` whose normal replaces ``normal``; a pair that
    passes every check also fits its normal freely (Gauss-Newton on all of m = s n / h from the
    fixed-normal optimum), the filter takes that fit (or gates it out), and the length is fitted
    again along the filter's updated normal."""
    cfg = cfg or RoadConfig()
    if normal_filter is not None:
        normal = normal_filter.normal
    n0 = normal_from_pitch(cfg.pitch_rad) if normal is None else np.asarray(normal, float)
    t = np.asarray(t_unit, float).reshape(3)
    t = t / np.linalg.norm(t)
    g0, g1 = _blurred_grey(img_k, cfg.homography_blur_px), _blurred_grey(img_k1, cfg.homography_blur_px)
    mask = region.mask.copy()
    if moving_mask is not None:
        mask &= ~np.asarray(moving_mask, bool)
    n_pix = int(mask.sum())
    if n_pix < cfg.min_points:
        return _homography_plane("too_few_points", n0, n_pix)
    s0 = _sweep_length(g0, g1, intr.K, R, t, n0, mask, cfg)
    if s0 is None:
        return _homography_plane("ambiguous", n0, n_pix)
    fit = _homography_gauss_newton(g0, g1, intr.K, R, t, n0, mask, s0, cfg)
    plane = _plane_of_fit(fit, n0, mask, region, cfg)
    if normal_filter is None or not plane.ok:
        return plane
    s1 = cfg.camera_height_m / plane.height
    free = _homography_gauss_newton(g0, g1, intr.K, R, t, n0, mask, s1,
                                    replace(cfg, homography_free_normal=True))
    if isinstance(free, str) or not normal_filter.update(free.m, free.cov_m * cfg.normal_meas_cov_scale):
        return plane
    n1 = normal_filter.normal
    return _plane_of_fit(_homography_gauss_newton(g0, g1, intr.K, R, t, n1, mask, s1, cfg), n1, mask,
                         region, cfg)


def _homography_plane(status: str, n: np.ndarray, n_pix: int, h: float = float("nan"),
                      var: float = float("nan"), n_in: int = 0, cov: float = float("nan"),
                      split: float = float("nan"), ok: bool = False) -> RoadPlane:
    """A :class:`RoadPlane` of :func:`fit_road_homography` (``inliers`` holds a pixel count)."""
    return RoadPlane(n, h, var, np.ones(n_in, bool), n_pix, float("nan"), cov, split, ok, status)


def _plane_of_fit(fit, n0: np.ndarray, mask: np.ndarray, region: RoadRegion, cfg: RoadConfig) -> RoadPlane:
    """The checked :class:`RoadPlane` of one :func:`_homography_gauss_newton` result along ``n0``."""
    n_pix = int(mask.sum())
    if isinstance(fit, str):
        return _homography_plane(fit, n0, n_pix)
    m, cam_h = fit.m, cfg.camera_height_m
    s_star = float(np.linalg.norm(m) * cam_h)
    n_b = m / np.linalg.norm(m)
    if n_b @ n0 < np.cos(np.radians(cfg.max_tilt_deg)) or not np.isfinite(s_star):
        return _homography_plane("ambiguous", n0, n_pix)
    h = cam_h / s_star
    var_h = h * h * float(n_b @ fit.cov_m @ n_b) / float(m @ m)                   # var of log s
    split = _half_split(fit, mask)
    inl_mask = np.zeros(mask.shape, bool)
    inl_mask[fit.vv[fit.valid], fit.uu[fit.valid]] = np.abs(fit.rv) < cfg.homography_tau
    n_in = int(inl_mask.sum())
    coverage = float("nan")
    if region.n_cells > 0:
        cc = region.cell[inl_mask]
        coverage = len(np.unique(cc[cc >= 0])) / region.n_cells
    if n_in < cfg.min_inliers or n_in < cfg.min_inlier_fraction * n_pix \
            or (np.isfinite(coverage) and coverage < cfg.min_coverage):
        return _homography_plane("occluded", n_b, n_pix, h, var_h, n_in, coverage)
    if split > cfg.max_split_rel:
        return _homography_plane("not_planar", n_b, n_pix, h, var_h, n_in, coverage, split)
    return _homography_plane("ok", n_b, n_pix, h, var_h, n_in, coverage, split, ok=True)


def _blurred_grey(im: np.ndarray, blur_px: float) -> np.ndarray:
    """(H, W[, 3]) uint8 -> (H, W) float32 grey, Gaussian-blurred by ``blur_px``."""
    im = np.asarray(im)
    if im.ndim == 3:
        im = cv2.cvtColor(im, cv2.COLOR_RGB2GRAY)
    return cv2.GaussianBlur(im.astype(np.float32), (0, 0), blur_px)


def _sweep_length(g0, g1, K, R, t, n0, mask, cfg: RoadConfig) -> float | None:
    """The plane sweep: the metric length (m) of the coarse log grid with the least truncated
    photometric cost over ``mask`` (lengths seeing fewer than ``min_points`` pixels are out);
    None when the minimum is on the grid's edge or nowhere (no minimum inside the sweep)."""
    coarse = np.exp(np.linspace(np.log(cfg.homography_s_range[0]), np.log(cfg.homography_s_range[1]),
                                cfg.homography_coarse))
    c, cnt = _warp_costs(g0, g1, K, R, t, n0, cfg.camera_height_m, coarse, mask, cfg.homography_tau)
    c = np.where(cnt >= cfg.min_points, c, np.inf)
    i = int(np.argmin(c))
    if not np.isfinite(c[i]) or i == 0 or i == len(c) - 1:
        return None
    return coarse[i]


@dataclass
class _HomographyFit:
    """The Gauss-Newton state of :func:`fit_road_homography` at its last iteration: m = s n /
    camera_height (3,) and its covariance (3, 3); the region pixels vv, uu (P,), their rays xt
    (P, 3), which are valid (P,) bool; for the valid ones the residuals rv, Huber weights w and
    alpha = grad I . dq/ds."""

    m: np.ndarray
    cov_m: np.ndarray
    vv: np.ndarray
    uu: np.ndarray
    xt: np.ndarray
    valid: np.ndarray
    rv: np.ndarray
    w: np.ndarray
    alpha: np.ndarray


def _homography_gauss_newton(g0, g1, K, R, t, n0, mask, s0: float, cfg: RoadConfig):
    """Gauss-Newton on m = s n / camera_height (H = K (R + t m^T) K^-1) from the length s0
    along n0, Huber-weighted photometric residuals over ``mask``; the length only unless
    ``homography_free_normal``. Returns a :class:`_HomographyFit`, or the status
    ("too_few_points", "ambiguous") that ends the fit."""
    tau = cfg.homography_tau
    m = s0 * n0 / cfg.camera_height_m
    vv, uu = np.nonzero(mask)
    xt = np.linalg.solve(K, np.stack([uu, vv, np.ones_like(uu)]).astype(float)).T     # (P, 3)
    gx1 = cv2.Sobel(g1, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy1 = cv2.Sobel(g1, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    Kt = K @ t
    Rx = xt @ (K @ R).T                                                            # K R x~, (P, 3)
    g0v = g0[vv, uu]
    cov_m = None
    for _ in range(cfg.homography_iters):
        kp = Rx + np.outer(xt @ m, Kt)                                             # K p, (P, 3)
        front = kp[:, 2] > 1e-6
        q = kp[:, :2] / np.where(front, kp[:, 2], 1.0)[:, None]
        # any number of region pixels (a 1 x P remap map fails past 32767: full size)
        samp = [sample_bilinear(im, q[:, 0], q[:, 1], border=cv2.BORDER_CONSTANT,
                                border_value=np.nan)[:, 0] for im in (g1, gx1, gy1)]
        r = samp[0] - g0v
        valid = front & np.isfinite(r)
        if valid.sum() < cfg.min_points:
            return "too_few_points"
        c = kp[valid, 2]
        dq = np.stack([(Kt[0] - q[valid, 0] * Kt[2]) / c, (Kt[1] - q[valid, 1] * Kt[2]) / c], axis=1)
        alpha = samp[1][valid] * dq[:, 0] + samp[2][valid] * dq[:, 1]
        J = alpha[:, None] * xt[valid]                                             # dr / dm
        rv = r[valid]
        w = np.where(np.abs(rv) <= tau, 1.0, tau / np.maximum(np.abs(rv), 1e-9))
        if not cfg.homography_free_normal:   # the length only, along the given normal
            J = (alpha[:, None] * xt[valid]) @ n0[:, None]
        A = J.T @ (J * w[:, None])
        try:
            dm = -np.linalg.solve(A, J.T @ (w * rv))
        except np.linalg.LinAlgError:
            return "ambiguous"
        m = m + (dm if cfg.homography_free_normal else dm[0] * n0)
        sigma2 = float(np.sum(w * rv * rv) / max(np.sum(w) - 3, 1.0))
        cov_m = sigma2 * cfg.homography_pixel_corr * np.linalg.inv(A)
        if not cfg.homography_free_normal:
            cov_m = cov_m[0, 0] * np.outer(n0, n0)
        if np.linalg.norm(dm) < 1e-4 * np.linalg.norm(m):
            break
    return _HomographyFit(m, cov_m, vv, uu, xt, valid, rv, w, alpha)


def _half_split(fit: _HomographyFit, mask: np.ndarray) -> float:
    """Planarity of the homography fit: |log(s_near / s_far)| of the lengths the near and the
    far half of the region (rows below / above the median row of ``mask``) each ask for, one
    Gauss-Newton step from the joint fit with the normal fixed; inf when one is not positive."""
    vmed = np.median(np.nonzero(mask)[0])
    rows = np.arange(mask.shape[0])[:, None]
    halves = (mask & (rows > vmed), mask & (rows <= vmed))             # near, far
    vv, uu, valid = fit.vv, fit.uu, fit.valid
    mh = fit.m / np.linalg.norm(fit.m)
    s_half = []
    for hm in halves:   # the length each half of the region asks for, normal fixed
        idx = np.flatnonzero(valid)[hm[vv[valid], uu[valid]]]
        sel = np.isin(np.flatnonzero(valid), idx)
        Jm = (fit.alpha[sel, None] * fit.xt[valid][sel]) @ mh
        ww = fit.w[sel]
        den = float(np.sum(ww * Jm * Jm))
        s_half.append(np.linalg.norm(fit.m) - float(np.sum(ww * Jm * fit.rv[sel])) / den if den > 0 else np.nan)
    return float(abs(np.log(s_half[0] / s_half[1]))) if np.all(np.array(s_half) > 0) else float("inf")
