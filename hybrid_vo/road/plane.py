"""The road plane through 3D points (any unit): RANSAC near the tracked normal, a Huber
refinement, and the checks that flag a road that is not there.

1. Candidates: the points in front of and below the camera inside the scale-free road box
   (:func:`~hybrid_vo.road.region.select_road_points`).
2. 3-point RANSAC restricted to normals within ``max_tilt_deg`` of the tracked normal (a road,
   not a wall or a car's back), inliers within ``inlier_rel`` of the height (kerbs at 12 cm are
   7 % of 1.65 m), then Huber-weighted least squares of y' = c + a x' + b z' in the frame of the
   prior normal; the covariance of c gives the height's variance.
3. Flags: "too_few_points" (too few candidates), "occluded" (few inliers, a small inlier
   fraction or a small covered part of the region's grid), "not_planar" (the near and the far
   halves of the road bend by more than ``max_bend_deg``: a crest, a sag, a ramp).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.road.config import RoadConfig
from hybrid_vo.road.normal import angle_deg, normal_from_pitch, tangent_basis
from hybrid_vo.road.region import select_road_points


@dataclass(frozen=True)
class RoadPlane:
    """A fitted road plane n . X = height (n unit, pointing down) in the units of the points.

    inliers: (N,) bool over the input points (:func:`fit_road_homography`: all True, one per
    agreeing pixel, so ``n_inliers`` counts pixels); var_height: variance of ``height`` from the fit
    (units^2); residual_std: robust std of the inliers' distances; coverage: covered fraction
    of the region cells (NaN without cells); bend_deg: slope difference of the near and far
    halves (NaN when not tested); ok / status: see the module docstring."""

    normal: np.ndarray
    height: float
    var_height: float
    inliers: np.ndarray
    n_candidates: int
    residual_std: float
    coverage: float
    bend_deg: float
    ok: bool
    status: str

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))


def _huber_lsq(A: np.ndarray, y: np.ndarray, w: np.ndarray, k: float, iters: int = 6
               ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Huber-weighted least squares y ~ A p with prior weights w: (p, (A^T W A)^-1 scaled by the
    residual variance (the covariance of p), robust residual std, final weights)."""
    ww = w.copy()
    p = np.linalg.lstsq(A * np.sqrt(ww)[:, None], y * np.sqrt(ww), rcond=None)[0]
    for _ in range(iters):
        r = y - A @ p
        hub = np.where(np.abs(r) <= k, 1.0, k / np.maximum(np.abs(r), 1e-12))
        ww = w * hub
        p = np.linalg.lstsq(A * np.sqrt(ww)[:, None], y * np.sqrt(ww), rcond=None)[0]
    r = y - A @ p
    m = A.shape[1]
    sigma2 = float(np.sum(ww * r * r) / max(np.sum(ww) * (len(y) - m) / max(len(y), 1), 1e-12))
    try:
        cov = np.linalg.inv(A.T @ (A * ww[:, None])) * sigma2
    except np.linalg.LinAlgError:
        cov = np.full((m, m), np.inf)
    return p, cov, float(np.sqrt(sigma2)), ww


def _plane_from_coef(p: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, float]:
    """Plane y' = c + a x' + b z' in the frame B -> (unit normal in the camera frame, height)."""
    c, a, b = p
    nrm = np.sqrt(1.0 + a * a + b * b)
    n = np.array([-a, 1.0, -b]) @ B / nrm
    return n, float(c / nrm)


def robust_height(X: np.ndarray, normal: np.ndarray, weights: np.ndarray | None, huber: float
                  ) -> tuple[float, float, float]:
    """Huber location of the distances X . normal: (height, variance of it, residual std)."""
    d = np.asarray(X, float) @ normal
    w = np.ones(len(d)) if weights is None else np.asarray(weights, float)
    p, cov, std, _ = _huber_lsq(np.ones((len(d), 1)), d, w, huber * float(np.median(d)))
    return float(p[0]), float(cov[0, 0]), std


def height_mode(d: np.ndarray, weights: np.ndarray | None = None,
                sigma_rel: float = 0.03) -> tuple[float, np.ndarray]:
    """VISO2-M's height along a fixed normal: the mode of the heights below the camera ``d``
    (N,) by a Gaussian kernel density of width ``sigma_rel`` times their median, refined by the
    weighted mean of the heights within two kernel widths of the mode.

    Returns (height, band (N,) bool of the points used)."""
    d = np.asarray(d, float)
    w = np.ones_like(d) if weights is None else np.asarray(weights, float)
    sigma = sigma_rel * float(np.median(d))
    diff = d[:, None] - d[None, :]
    density = (np.exp(-0.5 * (diff / sigma) ** 2) * w[None, :]).sum(axis=1)
    mode = float(d[int(np.argmax(density))])
    band = np.abs(d - mode) < 2.0 * sigma
    return float(np.sum(w[band] * d[band]) / np.sum(w[band])), band


def fit_road_plane(X: np.ndarray, prior_normal: np.ndarray | None = None,
                   cfg: RoadConfig | None = None, weights: np.ndarray | None = None,
                   cells: np.ndarray | None = None, n_cells: int = 0) -> RoadPlane:
    """Robust road plane through camera-frame points X (N, 3), any unit.

    prior_normal: (3,) downward unit normal the plane must stay within ``cfg.max_tilt_deg`` of
    (the configured pitch when None); weights: (N,) relative inverse variances of the points'
    heights (None: equal); cells, n_cells: (N,) region-cell id of each point (-1 none) and the
    region's cell count, for the coverage test (skipped when None). See the module docstring.
    """
    cfg = cfg or RoadConfig()
    n0 = normal_from_pitch(cfg.pitch_rad) if prior_normal is None else np.asarray(prior_normal, float)
    n0 = n0 / np.linalg.norm(n0)
    X = np.asarray(X, float).reshape(-1, 3)
    w_all = np.ones(len(X)) if weights is None else np.asarray(weights, float).reshape(-1)
    if len(w_all) != len(X):
        raise ValueError(f"weights {w_all.shape} do not match {len(X)} points")
    plane = _fit_once(X, n0, cfg, w_all, cells, n_cells)
    if np.isfinite(plane.height) and plane.n_inliers and angle_deg(plane.normal, n0) > 0.25:
        # the road box was cut along the prior normal: select and fit again along the fitted one
        again = _fit_once(X, plane.normal, cfg, w_all, cells, n_cells)
        if again.n_inliers >= plane.n_inliers:
            return again
    return plane


def _fit_once(X: np.ndarray, n0: np.ndarray, cfg: RoadConfig, w_all: np.ndarray,
              cells: np.ndarray | None, n_cells: int) -> RoadPlane:
    """One selection and fit of :func:`fit_road_plane` around the normal n0: the candidates,
    RANSAC, the Huber refinement, then the occlusion and planarity checks."""
    cand = select_road_points(X, n0, cfg.lateral_ratio, cfg.depth_ratio, cfg.min_depth_ratio)
    cand &= np.isfinite(w_all) & (w_all > 0)
    idx = np.flatnonzero(cand)
    none = np.zeros(len(X), bool)
    nan = float("nan")
    if len(idx) < cfg.min_points:
        return RoadPlane(n0, nan, nan, none, int(len(idx)), nan, nan, nan, False, "too_few_points")
    P, w = X[idx], w_all[idx]
    M = len(P)
    n_b, h_b, inl = _ransac_plane(P, w, n0, cfg)
    n_b, h_b, inl, cov = _refine_plane(P, w, n0, n_b, h_b, inl, cfg)
    inliers = none.copy()
    inliers[idx[inl]] = True
    n_in = int(inl.sum())
    r_in = P[inl] @ n_b - h_b
    std = float(1.4826 * np.median(np.abs(r_in))) if n_in else nan
    if cov is None:  # no refinement: the height's variance from the inliers' spread
        var_h = std**2 / max(n_in, 1)
    else:
        var_h = float(cov[0, 0])
    coverage = nan
    if cells is not None and n_cells > 0:
        c = np.asarray(cells).reshape(-1)[idx[inl]]
        coverage = len(np.unique(c[c >= 0])) / n_cells
    if (n_in < cfg.min_inliers or n_in < cfg.min_inlier_fraction * M
            or (np.isfinite(coverage) and coverage < cfg.min_coverage)):
        return RoadPlane(n_b, h_b, nan, inliers, M, std, coverage, nan, False, "occluded")
    bend = _bend_deg(P, w, n_b, h_b, cfg)
    if bend > cfg.max_bend_deg:
        return RoadPlane(n_b, h_b, var_h, inliers, M, std, coverage, bend, False, "not_planar")
    return RoadPlane(n_b, h_b, var_h, inliers, M, std, coverage, bend, True, "ok")


def _ransac_plane(P: np.ndarray, w: np.ndarray, n0: np.ndarray, cfg: RoadConfig
                  ) -> tuple[np.ndarray, float, np.ndarray]:
    """RANSAC over 3-point planes of P (M, 3) near the prior normal n0 (and the prior plane
    itself), scored by the weight w (M,) of their inliers: (normal, height, inliers (M,))."""
    M = len(P)
    rng = np.random.default_rng(cfg.seed)
    s = rng.integers(0, M, size=(cfg.ransac_iters, 3))
    A, Bp, C = P[s[:, 0]], P[s[:, 1]], P[s[:, 2]]
    nh = np.cross(Bp - A, C - A)
    nn = np.linalg.norm(nh, axis=1)
    good = nn > 1e-12
    nh = nh[good] / nn[good, None]
    nh *= np.sign(nh @ n0)[:, None]
    hh = np.sum(nh * A[good], axis=1)
    keep = (nh @ n0 >= np.cos(np.radians(cfg.max_tilt_deg))) & (hh > 0)
    nh, hh = nh[keep], hh[keep]
    d0 = P @ n0
    nh = np.vstack([n0[None], nh])                                     # the prior plane too
    hh = np.r_[np.median(d0), hh]
    res = np.abs(P @ nh.T - hh[None])                                   # (M, hyp)
    score = (w[:, None] * (res < cfg.inlier_rel * hh[None])).sum(axis=0)
    best = int(np.argmax(score))
    n_b, h_b = nh[best], float(hh[best])
    return n_b, h_b, res[:, best] < cfg.inlier_rel * h_b


def _refine_plane(P: np.ndarray, w: np.ndarray, n0: np.ndarray, n_b: np.ndarray, h_b: float,
                  inl: np.ndarray, cfg: RoadConfig):
    """Huber least squares of y' = c + a x' + b z' (frame of n0) on the inliers, re-scored up
    to 3 times: (normal, height, inliers (M,), covariance (3, 3) of (c, a, b) or None when no
    refinement was kept)."""
    B = tangent_basis(n0)
    Q = P @ B.T
    cov = None
    for _ in range(3):
        if inl.sum() < max(cfg.min_inliers, 3):
            break
        Am = np.column_stack([np.ones(int(inl.sum())), Q[inl, 0], Q[inl, 2]])
        p, cov_p, std, _ = _huber_lsq(Am, Q[inl, 1], w[inl], cfg.huber_rel * h_b)
        n_r, h_r = _plane_from_coef(p, B)
        if not (h_r > 0 and n_r @ n0 >= np.cos(np.radians(cfg.max_tilt_deg))):
            break
        n_b, h_b, cov = n_r, h_r, cov_p
        new = np.abs(P @ n_b - h_b) < cfg.inlier_rel * h_b
        if np.array_equal(new, inl):
            break
        inl = new
    return n_b, h_b, inl, cov


def _bend_deg(P: np.ndarray, w: np.ndarray, n_b: np.ndarray, h_b: float, cfg: RoadConfig) -> float:
    """Planarity: the slope difference (deg) of the near and the far half of the road band
    (points within ``bend_band_rel`` of the plane), fitted apart; NaN with too few points."""
    band = np.abs(P @ n_b - h_b) < cfg.bend_band_rel * h_b
    if band.sum() < 2 * cfg.min_inliers:
        return float("nan")
    Qb = P[band] @ tangent_basis(n_b).T
    zmed = np.median(Qb[:, 2])
    slopes = []
    for half in (Qb[:, 2] <= zmed, Qb[:, 2] > zmed):
        Am = np.column_stack([np.ones(int(half.sum())), Qb[half, 0], Qb[half, 2]])
        p, _, _, _ = _huber_lsq(Am, Qb[half, 1], w[band][half], cfg.huber_rel * h_b)
        slopes.append(np.degrees(np.arctan(p[2])))
    return abs(slopes[1] - slopes[0])
