"""The road plane as a metric scale cue: camera height over the fitted plane height.

Pure maths (numpy + OpenCV), no I/O. Per frame pair the caller lifts road points into the
camera frame of frame k in some unknown unit (a two-view triangulation with |t| = 1, or the
learned depth), this module fits the road plane robustly and returns the factor that makes the
unit metric::

    scale = camera_height_m / fitted_height

- Two-view input: the unit is |t| = 1, so ``scale`` is the metric length of the pair's
  translation, independent of the learned depth. Two ways: triangulated road matches
  (:func:`points_from_two_view` of the pipeline's correspondences or of
  :func:`dense_road_matches`), or the road homography between the two images
  (:func:`fit_road_homography`: a photometric plane sweep and Gauss-Newton along a given
  normal). At 320x96 the dense flow on the road is too poor for triangulation (DIS misread a
  5-6 px road motion by 1-3.5 px on synthetic pairs), so the homography is the one to use
  (figures in docs/road.md).
- Depth input (:func:`points_from_depth`): ``scale`` is the factor by which to multiply the
  learned depth of frame k.

:class:`RoadStream` runs both per pair as the pipeline's road stream (the homography along the
normal tracked on the learned depth, or with ``normal_from = "homography"`` along the normal
that :class:`RoadNormalFilter` tracks from the homography's own free-normal fits; its metric
step gated against the tracked speed).

Steps (:class:`RoadTracker.step` runs them per pair):

1. Road candidates: pixels of the image region where the prior plane lies ahead
   (:func:`road_region`: below the horizon, within ``lateral_ratio`` heights sideways and
   ``min_depth_ratio``..``depth_ratio`` heights ahead), moving-object pixels removed; in 3D the
   points below the camera in the same scale-free box (:func:`select_road_points`).
2. :func:`fit_road_plane`: 3-point RANSAC restricted to normals within ``max_tilt_deg`` of the
   tracked normal (a road, not a wall or a car's back), inliers within ``inlier_rel`` of the
   height (kerbs at 12 cm are 7 % of 1.65 m), then Huber-weighted least squares of
   y' = c + a x' + b z' in the frame of the prior normal; the covariance of c gives the
   height's variance. Failure: "too_few_points" (too few candidates), "occluded" (the road is
   a small part of the region: few inliers, a small inlier fraction or a small covered part of
   the region's grid), "not_planar" (the near and the far halves of the road bend by more than
   ``max_bend_deg``: a crest, a sag, a ramp).
3. :class:`RoadTracker`: the normal (camera pitch and roll over the road) is tracked over the
   pairs, a fit whose normal jumps by more than ``max_normal_jump_deg`` from the tracked one is
   flagged "normal_jump" and ignored (a run of ``relock_frames`` agreeing jumps re-locks);
   optionally (depth input, whose unit is steady) the log height is tracked as well
   ("height_jump"). With ``height_from="tracked_normal"`` (default) the pair's height is the
   Huber location of the inliers' distances along the tracked normal, so one pair's noisy
   tilt (1 degree moves a height extrapolated from 15 m ahead by 15 %) does not reach the scale.

Camera frame as in docs/conventions.md: x right, y down, z forward; the road normal points down (+y).
Pitch follows VISO2's convention (negative = nose down): n = (0, cos(-pitch), sin(-pitch)).

Defaults per data set (``camera_height_m``, ``pitch_rad``): KITTI 1.65 m (docs/conventions.md) and pitch
-0.012 rad, the rig's pitch over the road as SGBM stereo measures it on the odometry clips 01,
02 and 08 (-0.010, -0.011, -0.014; ``tools/diag_road.py --sgbm-plane``; the paper ran VISO2-M
with 1.7 m, pitch -0.03 rad, which ``compare``'s fixed-height baseline takes only with
``--baseline-camera paper``: by default it runs with the road stream's camera); synthetic worlds 1.65 m
(their world.json's ``camera_height_m``) and pitch 0 (a generated camera follows the road's
slope); a world along a given trajectory states its rig's pitch in world.json
(``rig_pitch_rad``, :attr:`hybrid_vo.datasets.base.Sequence.rig_pitch_rad`), which overrides it.
See :data:`DATASET_DEFAULTS`.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import cv2
import numpy as np

from hybrid_vo.geometry.camera import Intrinsics, backproject

Status = Literal["ok", "too_few_points", "occluded", "not_planar", "ambiguous", "normal_jump",
                 "height_jump"]

# (camera_height_m, pitch_rad) per data source (Sequence.source), see the module docstring
DATASET_DEFAULTS = {"kitti": (1.65, -0.012), "kitti_raw": (1.65, -0.012), "synthetic": (1.65, 0.0)}


@dataclass
class RoadConfig:
    """Settings of the road-plane scale cue. Ratios are relative to the camera's height above
    the road in the units of the points, so every threshold is scale free."""

    camera_height_m: float = 1.65          # metric camera height above the road (> 0)
    pitch_rad: float = -0.012              # prior pitch, VISO2 convention (negative = down), |.| < 0.3 (KITTI)
    # road region (image and 3D): |x| < lateral_ratio h, min_depth_ratio h < z < depth_ratio h
    lateral_ratio: float = 2.5
    min_depth_ratio: float = 1.5
    depth_ratio: float = 12.0
    max_tilt_deg: float = 3.0              # RANSAC normals within this of the tracked normal (0..15)
    inlier_rel: float = 0.03               # inlier distance, fraction of the height (0.005..0.2)
    huber_rel: float = 0.015               # Huber kernel of the refinement, fraction of the height
    ransac_iters: int = 200
    seed: int = 0
    min_points: int = 30                   # fewer candidates: "too_few_points"
    min_inliers: int = 20                  # fewer inliers: "occluded"
    min_inlier_fraction: float = 0.25      # inliers / candidates below this: "occluded" (0..1)
    min_coverage: float = 0.3              # covered fraction of the region's grid cells (0..1)
    grid: tuple[int, int] = (6, 3)         # cells along u, v of the road region for coverage
    max_bend_deg: float = 1.5              # near vs far half slope difference: "not_planar"
    bend_band_rel: float = 0.15            # points within this of the plane enter the bend test
    height_from: Literal["tracked_normal", "plane"] = "tracked_normal"
    # tracker: gain of the normal (and log height) filter (0..1; the first fits are averaged
    # with gain 1/n until it reaches this), gates, re-lock after this many agreeing jumps
    tracker_gain: float = 0.2
    max_normal_jump_deg: float = 1.0
    max_height_jump: float = 0.15          # |log(h / tracked h)| above this: "height_jump"
    # the two-view cue's height is camera_height / step: tracking it gates the metric step
    # against the speed (a car changes its step by < 1 % a frame at 10 Hz), threshold in log
    max_step_jump: float = 0.15
    relock_frames: int = 3
    normal_prior_std_deg: float = 1.0      # std of the prior normal before any fit
    # floor on the scale's relative std: the model errors the fit's variance does not see
    # (flow and motion errors, camber, a kerb in the band); measured in docs/road.md
    min_rel_std: float = 0.03
    min_parallax_deg: float = 0.05         # two-view points with less parallax are dropped
    dense_stride: int = 2                  # pixel stride of the dense road points / matches
    # plane sweep of fit_road_homography: metric step lengths (m) swept, coarse log grid size,
    # truncation of the photometric error (grey levels), pre-blur (px), pixels per
    # independent residual (the variance's correlation factor), near / far disagreement on
    # log s above which the road is "not_planar"
    homography_s_range: tuple[float, float] = (0.02, 5.0)
    homography_coarse: int = 64
    # NOT READ by any code: a fine grid and a pitch sweep that were never built (a pitch sweep
    # picking the offset with the most agreeing pixels or the least near/far split read worse
    # on KITTI 09: docs/road.md). They stay only because lvo.data.road_config_tag hashes this
    # config and the cached L-VO inputs carry that tag; drop them when those caches are rebuilt
    homography_fine: int = 13
    homography_pitch_deg: float = 0.6
    homography_pitch_steps: int = 5
    homography_tau: float = 20.0
    homography_blur_px: float = 0.7
    homography_pixel_corr: float = 4.0
    homography_iters: int = 10
    homography_free_normal: bool = False   # also fit the normal per pair (ill posed at 320x96)
    max_split_rel: float = 0.08
    # the normal the homography fits the length along (RoadStream): the one tracked on the
    # learned depth ("depth": it shares the depth's pitch error), or the road's own normal,
    # filtered over the pairs from each pair's free-normal homography fit ("homography":
    # RoadNormalFilter, a Kalman filter on the normal's two tilt angles). EXPERIMENT: exact on
    # a rendered plane, but its fits lean 0.4-1.3 deg nose down on the synthetic worlds (with
    # the true motion too) and on real KITTI 08, so the length reads 5-10 % short there; keep
    # it off (docs/road.md, "The road's own normal")
    # "prior": the configured pitch, fixed. The default since the depth network with the
    # ResNet encoder: on the seed-50 training worlds 00, 02, 08, 09 the road stream reads 7.5 %
    # mean t_rel with it against 9.9 % with "depth", and the fusion 1.19 against 1.28 %
    # (docs/decisions.md, "The road's normal")
    normal_from: Literal["depth", "homography", "prior"] = "prior"
    # the rig's pitch: the camera's pitch over the road under the car, a steady property of
    # the rig (its mounting and load) that the road ahead leaves only for a while (a crest, a
    # dip, an on-ramp). Estimated as the weighted median of the prior pitch (weight
    # rig_prior_frames) and the tracked normal's pitch of the last rig_window frames. Where the
    # tracked normal (the road about 6-20 m ahead) leaves it by more than rig_gate_rad, the
    # homography takes the rig's pitch instead: the road ahead is not the road under the car
    # (0: off; docs/road.md, "The rig's pitch": real dev clips pooled per-pair scale error
    # 6.3 % against 7.5 with the tracked normal alone and the old prior -0.03; it never acts on
    # the seed-50 training worlds, and the test split reads 3.69 / 0.93 with it or without)
    rig_gate_rad: float = 0.01
    rig_prior_frames: int = 100
    rig_window: int = 1000
    normal_process_std_deg: float = 0.2    # random walk of the road normal per pair (0..5)
    normal_meas_cov_scale: float = 10.0    # the free fit's covariance times this (>= 1)
    normal_gate_chi2: float = 9.21         # innovation gate, 2 dof (9.21: 99 %), > 0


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


@dataclass(frozen=True)
class RoadScale:
    """The road cue of one pair: ``scale`` = camera_height_m / height (NaN unless ok), its
    variance ``var``, the normal (3,) and height (input units) used, and the fit's figures."""

    scale: float
    var: float
    ok: bool
    status: str
    normal: np.ndarray
    height: float
    n_inliers: int
    coverage: float = float("nan")
    bend_deg: float = float("nan")

    @property
    def rel_std(self) -> float:
        """Relative standard deviation of the scale."""
        return float(np.sqrt(self.var) / self.scale) if self.ok and self.scale > 0 else float("inf")


def normal_from_pitch(pitch: float, roll: float = 0.0) -> np.ndarray:
    """(3,) unit road normal pointing down in the camera frame for a camera pitched by
    ``pitch`` (VISO2 convention, negative = nose down) and rolled by ``roll`` (rad)."""
    n = np.array([0.0, np.cos(-pitch), np.sin(-pitch)])
    c, s = np.cos(roll), np.sin(roll)
    return np.array([c * n[0] - s * n[1], s * n[0] + c * n[1], n[2]])


def pitch_of(normal: np.ndarray) -> float:
    """Pitch (VISO2 convention) of a downward road normal: -atan2(n_z, n_y)."""
    return float(-np.arctan2(normal[2], normal[1]))


def tilt_of(normal: np.ndarray) -> tuple[float, float]:
    """(pitch, roll) in rad of a downward unit road normal, the exact inverse of
    :func:`normal_from_pitch` (n = (-sin r cos p, cos r cos p, -sin p)); its pitch differs from
    :func:`pitch_of`'s by O(roll^2 pitch)."""
    n = np.asarray(normal, float)
    return float(-np.arctan2(n[2], np.hypot(n[0], n[1]))), float(np.arctan2(-n[0], n[1]))


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two unit vectors in degrees."""
    return float(np.degrees(np.arccos(np.clip(float(np.dot(a, b)), -1.0, 1.0))))


def check_config(cfg: RoadConfig) -> None:
    """ValueError naming the first setting out of its range."""
    checks = [("camera_height_m", cfg.camera_height_m > 0), ("pitch_rad", abs(cfg.pitch_rad) < 0.3),
              ("lateral_ratio", cfg.lateral_ratio > 0),
              ("depth_ratio", cfg.depth_ratio > cfg.min_depth_ratio >= 0),
              ("max_tilt_deg", 0 <= cfg.max_tilt_deg <= 15),
              ("normal_from", cfg.normal_from in ("depth", "homography", "prior")),
              ("rig_gate_rad", 0 <= cfg.rig_gate_rad < 0.3), ("rig_prior_frames", cfg.rig_prior_frames >= 1),
              ("rig_window", cfg.rig_window >= 1),
              ("normal_process_std_deg", 0 <= cfg.normal_process_std_deg <= 5),
              ("normal_meas_cov_scale", cfg.normal_meas_cov_scale >= 1),
              ("normal_gate_chi2", cfg.normal_gate_chi2 > 0), ("inlier_rel", 0.005 <= cfg.inlier_rel <= 0.2),
              ("huber_rel", cfg.huber_rel > 0), ("ransac_iters", cfg.ransac_iters >= 1),
              ("min_points", cfg.min_points >= 3), ("min_inliers", cfg.min_inliers >= 3),
              ("min_inlier_fraction", 0 <= cfg.min_inlier_fraction <= 1),
              ("min_coverage", 0 <= cfg.min_coverage <= 1),
              ("grid", len(cfg.grid) == 2 and min(cfg.grid) >= 1),
              ("height_from", cfg.height_from in ("tracked_normal", "plane")),
              ("tracker_gain", 0 < cfg.tracker_gain <= 1), ("relock_frames", cfg.relock_frames >= 1),
              ("dense_stride", cfg.dense_stride >= 1), ("min_rel_std", cfg.min_rel_std >= 0),
              ("homography_s_range", 0 < cfg.homography_s_range[0] < cfg.homography_s_range[1]),
              ("homography_coarse", cfg.homography_coarse >= 8), ("homography_tau", cfg.homography_tau > 0)]
    for name, good in checks:
        if not good:
            raise ValueError(f"RoadConfig.{name} out of range: {getattr(cfg, name)!r}")


# ----------------------------------------------------------------------------- selection

def select_road_points(X: np.ndarray, normal: np.ndarray, lateral_ratio: float = 3.0,
                       depth_ratio: float = 25.0, min_depth_ratio: float = 0.0) -> np.ndarray:
    """(N,) bool: finite points X (N, 3) in front of and below the camera along ``normal``
    inside the scale-free road box |x| < lateral_ratio d, min_depth_ratio d < z < depth_ratio d
    (d = X . normal, each point's height below the camera)."""
    X = np.asarray(X, float).reshape(-1, 3)
    d = X @ np.asarray(normal, float)
    finite = np.all(np.isfinite(X), axis=1)
    with np.errstate(invalid="ignore"):
        return (finite & (X[:, 2] > 0) & (d > 0) & (np.abs(X[:, 0]) < lateral_ratio * d)
                & (X[:, 2] < depth_ratio * d) & (X[:, 2] > min_depth_ratio * d))


@dataclass(frozen=True)
class RoadRegion:
    """The image region where the prior road plane lies inside the road box.

    mask: (H, W) bool; cell: (H, W) int grid-cell id of each region pixel (-1 outside);
    n_cells: number of cells holding region pixels."""

    mask: np.ndarray
    cell: np.ndarray
    n_cells: int

    def cells_of(self, uv: np.ndarray) -> np.ndarray:
        """(N,) cell ids of pixels uv (N, 2) (rounded; -1 outside the region or the image)."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        H, W = self.mask.shape
        u = np.rint(uv[:, 0]).astype(np.int64)
        v = np.rint(uv[:, 1]).astype(np.int64)
        inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
        out = np.full(len(uv), -1, np.int64)
        out[inside] = self.cell[v[inside], u[inside]]
        return out


def road_region(intr: Intrinsics, cfg: RoadConfig, normal: np.ndarray | None = None) -> RoadRegion:
    """Pixels whose ray meets the plane ``normal`` . X = 1 (prior pitch when None) inside the
    road box of ``cfg`` (scale free: the height cancels), with a grid of ``cfg.grid`` cells
    over the region's bounding box."""
    n = normal_from_pitch(cfg.pitch_rad) if normal is None else np.asarray(normal, float)
    rays = backproject(np.ones((intr.height, intr.width)), intr)            # (H, W, 3), z = 1
    nr = rays @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = 1.0 / nr                                                      # distance for h = 1
        mask = ((nr > 0) & (lam * np.abs(rays[..., 0]) < cfg.lateral_ratio)
                & (lam < cfg.depth_ratio) & (lam > cfg.min_depth_ratio))
    cell = np.full(mask.shape, -1, np.int64)
    if not mask.any():
        return RoadRegion(mask, cell, 0)
    vs, us = np.nonzero(mask)
    gu, gv = cfg.grid
    cu = np.minimum(((us - us.min()) * gu) // max(us.max() - us.min() + 1, 1), gu - 1)
    cv = np.minimum(((vs - vs.min()) * gv) // max(vs.max() - vs.min() + 1, 1), gv - 1)
    ids = cu + gu * cv
    # cells with only a sliver of region pixels are not counted (a corner of the trapezoid)
    counts = np.bincount(ids, minlength=gu * gv)
    big = counts >= 0.25 * counts.max()
    remap = np.full(gu * gv, -1, np.int64)
    remap[big] = np.arange(int(big.sum()))
    cell[vs, us] = remap[ids]
    return RoadRegion(mask, cell, int(big.sum()))


def points_from_depth(depth: np.ndarray, intr: Intrinsics, region: RoadRegion, stride: int = 2,
                      moving_mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Road-region pixels of a depth map (H, W) (0 / NaN invalid), every ``stride`` pixels,
    lifted to camera points: (X (N, 3) in the depth's units, uv (N, 2) pixels)."""
    depth = np.asarray(depth, float)
    if depth.shape != region.mask.shape:
        raise ValueError(f"depth {depth.shape} does not match the road region {region.mask.shape}")
    keep = region.mask & np.isfinite(depth) & (depth > 0)
    if moving_mask is not None:
        keep &= ~np.asarray(moving_mask, bool)
    sub = np.zeros_like(keep)
    o = stride // 2
    sub[o::stride, o::stride] = True
    vs, us = np.nonzero(keep & sub)
    uv = np.stack([us, vs], axis=-1).astype(float)
    return backproject(depth[vs, us], intr, uv), uv


def points_from_two_view(uv_k: np.ndarray, uv_k1: np.ndarray, R: np.ndarray, t_unit: np.ndarray,
                         intr: Intrinsics, region: RoadRegion | None = None,
                         min_parallax_deg: float = 0.05
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangulate matches uv_k -> uv_k1 ((N, 2) px) with the essential motion X_1 = R X_0 + t
    (|t| = 1, :func:`hybrid_vo.geometry.two_view.essential_step`), keeping points in front of
    both cameras with at least ``min_parallax_deg`` parallax (and in ``region`` when given).

    Returns (X (M, 3) in units of |t|, uv (M, 2) pixels of frame k, weights (M,)): the weight
    is the parallax squared (normalised to mean 1), since a road point's height error from
    triangulation goes as 1 / parallax."""
    from hybrid_vo.geometry.two_view import triangulate

    uv_k = np.asarray(uv_k, float).reshape(-1, 2)
    uv_k1 = np.asarray(uv_k1, float).reshape(-1, 2)
    t = np.asarray(t_unit, float).reshape(3)
    t = t / np.linalg.norm(t)
    if region is not None and len(uv_k):
        inr = region.cells_of(uv_k) >= 0
        uv_k, uv_k1 = uv_k[inr], uv_k1[inr]
    if len(uv_k) == 0:
        return np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0)
    X, par = triangulate(uv_k, uv_k1, intr.K, R, t)
    X1 = X @ np.asarray(R, float).T + t
    ok = np.all(np.isfinite(X), axis=1) & (X[:, 2] > 0) & (X1[:, 2] > 0) & (par >= min_parallax_deg)
    w = par[ok] ** 2
    w = w / w.mean() if len(w) else w
    return X[ok], uv_k[ok], np.clip(w, 0.05, 20.0)


def dense_road_matches(flow: np.ndarray, region: RoadRegion, flow_bw: np.ndarray | None = None,
                       stride: int = 2, fb_thresh: float = 1.0,
                       moving_mask: np.ndarray | None = None):
    """Every ``stride``-th road-region pixel with its flow target, forward-backward checked
    (:func:`hybrid_vo.geometry.correspondences.select_correspondences` with the region as its
    valid set): a :class:`~hybrid_vo.geometry.correspondences.Correspondences`."""
    from hybrid_vo.geometry.correspondences import select_correspondences

    fake_depth = np.where(region.mask, 10.0, 0.0).astype(np.float32)
    return select_correspondences(flow, fake_depth, flow_bw=flow_bw, moving_mask=moving_mask,
                                  grid=(1, 1), per_cell=10**9, fb_thresh=fb_thresh, min_depth=1.0,
                                  max_depth=60.0, stride=stride)


# ----------------------------------------------------------------------------- fitting

def _basis(n0: np.ndarray) -> np.ndarray:
    """(3, 3) rows e_x, n0, e_z: an orthonormal frame whose second axis is the normal."""
    ex = np.array([1.0, 0.0, 0.0]) - n0[0] * n0
    ex /= np.linalg.norm(ex)
    ez = np.cross(ex, n0)
    if ez[2] < 0:
        ez = -ez
    return np.stack([ex, n0, ez])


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
    B = _basis(n0)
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
    Qb = P[band] @ _basis(n_b).T
    zmed = np.median(Qb[:, 2])
    slopes = []
    for half in (Qb[:, 2] <= zmed, Qb[:, 2] > zmed):
        Am = np.column_stack([np.ones(int(half.sum())), Qb[half, 0], Qb[half, 2]])
        p, _, _, _ = _huber_lsq(Am, Qb[half, 1], w[band][half], cfg.huber_rel * h_b)
        slopes.append(np.degrees(np.arctan(p[2])))
    return abs(slopes[1] - slopes[0])


# ----------------------------------------------------------------------------- homography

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
    from hybrid_vo.geometry.correspondences import sample_bilinear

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


# ----------------------------------------------------------------------------- tracking

@dataclass
class RoadTracker:
    """Tracks the road normal (camera pitch and roll) and, with ``track_height``, the log
    height in the points' unit over the pairs of one input, and turns each pair's points into
    a :class:`RoadScale`. One tracker per input: the learned depth's unit is steady enough to
    track its height; a two-view cue's height is camera height / metric step, so tracking it
    gates the step against the speed (:func:`two_view_tracker`)."""

    cfg: RoadConfig = field(default_factory=RoadConfig)
    track_height: bool = False
    normal: np.ndarray | None = None       # tracked normal (3,), prior pitch until a fit
    var_normal: float = 0.0                # rad^2, variance of the tracked normal per axis
    log_height: float | None = None
    n_accepted: int = 0
    _pending: list = field(default_factory=list)
    _pending_h: list = field(default_factory=list)

    def __post_init__(self):
        check_config(self.cfg)
        if self.normal is None:
            self.normal = normal_from_pitch(self.cfg.pitch_rad)
            self.var_normal = np.radians(self.cfg.normal_prior_std_deg) ** 2
        self._dev2 = self.var_normal

    @property
    def pitch(self) -> float:
        return pitch_of(self.normal)

    def _gain(self) -> float:
        return max(self.cfg.tracker_gain, 1.0 / (self.n_accepted + 1))

    def step(self, X: np.ndarray, weights: np.ndarray | None = None,
             cells: np.ndarray | None = None, n_cells: int = 0) -> RoadScale:
        """Fit the road of one pair's points X (N, 3) (weights, cells: see
        :func:`fit_road_plane`), gate it against the tracked state, update the state and
        return the pair's :class:`RoadScale`."""
        plane = fit_road_plane(X, self.normal, self.cfg, weights, cells, n_cells)
        return self.update(plane, X, weights)

    def update(self, plane: RoadPlane, X: np.ndarray | None = None,
               weights: np.ndarray | None = None, gate_normal: bool = True) -> RoadScale:
        """Gate a fitted plane against the tracked state, update the state and return the
        pair's :class:`RoadScale`. Without the points X the plane's own height is used
        (:func:`fit_road_homography`'s planes carry no points). ``gate_normal=False``: the
        plane's normal was given, not fitted (the homography along another tracker's normal):
        it is taken as it is, without the jump gate."""
        cfg = self.cfg
        nan = float("nan")

        def flagged(status, h=nan):
            return RoadScale(nan, nan, False, status, plane.normal, h, plane.n_inliers,
                             plane.coverage, plane.bend_deg)

        if not plane.ok:
            return flagged(plane.status, plane.height)
        if not gate_normal:
            self.normal = np.asarray(plane.normal, float).copy()
        jump = angle_deg(plane.normal, self.normal)
        if self.n_accepted > 0 and jump > cfg.max_normal_jump_deg:
            self._pending.append(plane.normal)
            pend = self._pending[-cfg.relock_frames:]
            agree = len(pend) >= cfg.relock_frames and all(
                angle_deg(a, pend[-1]) <= cfg.max_normal_jump_deg for a in pend)
            if not agree:
                return flagged("normal_jump", plane.height)
            m = np.mean(pend, axis=0)
            self.normal, self.n_accepted, self.log_height = m / np.linalg.norm(m), 0, None
        self._pending.clear()
        g = self._gain()
        n_new = (1.0 - g) * self.normal + g * plane.normal
        n_new /= np.linalg.norm(n_new)
        dev = np.radians(angle_deg(plane.normal, self.normal))
        dev2 = dev**2 if self.n_accepted == 0 else (1 - g) * self._dev2 + g * dev**2
        # variance of the tracked normal: the fits' spread (per axis, half of the squared
        # angle) averaged over about (2 - g) / g fits
        var_n = max(0.5 * dev2 * g / (2.0 - g), np.radians(0.05) ** 2)
        if X is not None:
            Xi = np.asarray(X, float)[plane.inliers]
            w = None if weights is None else np.asarray(weights, float)[plane.inliers]
        if cfg.height_from == "tracked_normal" and X is not None:
            h, var_h, _ = robust_height(Xi, n_new, w, cfg.huber_rel)
            # the normal's uncertainty tilts the plane about the camera: lever = distance ahead
            lever = float(np.median(Xi @ _basis(n_new)[2]))
            var_h += lever**2 * var_n
        else:
            h, var_h = plane.height, plane.var_height
        if not h > 0:
            return flagged("too_few_points", h)
        log_h = self.log_height
        if self.track_height:
            lh = float(np.log(h))
            if log_h is not None and abs(lh - log_h) > cfg.max_height_jump:
                self._pending_h.append(lh)
                pend = self._pending_h[-cfg.relock_frames:]
                if len(pend) < cfg.relock_frames or np.ptp(pend) > cfg.max_height_jump:
                    return flagged("height_jump", h)
                log_h = float(np.mean(pend))   # the unit moved for good: re-lock
            self._pending_h.clear()
            log_h = lh if log_h is None else (1 - g) * log_h + g * lh
        # commit the state only for an accepted pair
        self.normal, self._dev2, self.var_normal, self.log_height = n_new, dev2, var_n, log_h
        self.n_accepted += 1
        scale = cfg.camera_height_m / h
        var = max(scale**2 * var_h / h**2, (cfg.min_rel_std * scale) ** 2)
        return RoadScale(float(scale), float(var), True, "ok", self.normal.copy(), float(h),
                         plane.n_inliers, plane.coverage, plane.bend_deg)


@dataclass
class RoadNormalFilter:
    """A Kalman filter on the road normal from the road homography's own free-normal fits, so
    the homography's length does not take the learned depth's pitch (``normal_from =
    "homography"``).

    State: the unit normal (3,) and the (2, 2) covariance (rad^2) of its two tilt angles, about
    the camera's x axis (pitch) and about the road's forward axis (roll), in the tangent frame
    of :func:`_basis`. One pair's fit is weak at 320x96 (the pitch moves the road's flow by a
    term that is nearly uniform over the region), so the filter averages them over the pairs:
    :meth:`predict` adds the random walk ``normal_process_std_deg`` per pair, :meth:`update`
    takes a fit whose innovation passes the ``normal_gate_chi2`` gate. The sensitivity that
    makes this worth it: at 320x96 on KITTI a 1 degree pitch error moves the homography's
    length by about 10 % (the road region spans 0.08-0.26 in normalised image rows)."""

    cfg: RoadConfig = field(default_factory=RoadConfig)
    normal: np.ndarray | None = None
    cov: np.ndarray | None = None
    n_updates: int = 0
    n_rejected: int = 0

    def __post_init__(self):
        check_config(self.cfg)
        if self.normal is None:
            self.normal = normal_from_pitch(self.cfg.pitch_rad)
        if self.cov is None:
            self.cov = np.eye(2) * np.radians(self.cfg.normal_prior_std_deg) ** 2

    @property
    def pitch(self) -> float:
        return pitch_of(self.normal)

    def predict(self) -> None:
        """One pair's random walk of the normal (the car's pitch on its springs, the road's slope)."""
        self.cov = self.cov + np.eye(2) * np.radians(self.cfg.normal_process_std_deg) ** 2

    def update(self, m: np.ndarray, cov_m: np.ndarray) -> bool:
        """Take one pair's free fit m = s n / h (3,) with its covariance (3, 3); False (state
        unchanged) when it is not finite, points up, or fails the innovation gate."""
        m, cov_m = np.asarray(m, float).reshape(3), np.asarray(cov_m, float).reshape(3, 3)
        nm = float(np.linalg.norm(m))
        if not (nm > 0 and np.all(np.isfinite(m)) and np.all(np.isfinite(cov_m))):
            self.n_rejected += 1
            return False
        u = m / nm
        B = _basis(self.normal)[[0, 2]]                       # (2, 3): tangent axes e_x, e_z
        d = B @ u                                             # the fit's tilt offset (rad)
        J = B @ (np.eye(3) - np.outer(u, u)) / nm             # d(B u) / dm
        S = self.cov + J @ cov_m @ J.T
        try:
            chi2 = float(d @ np.linalg.solve(S, d))
        except np.linalg.LinAlgError:
            chi2 = float("inf")
        if u @ self.normal <= 0 or not chi2 <= self.cfg.normal_gate_chi2:
            self.n_rejected += 1
            return False
        K = self.cov @ np.linalg.inv(S)
        n = self.normal + B.T @ (K @ d)
        self.normal = n / np.linalg.norm(n)
        P = (np.eye(2) - K) @ self.cov
        self.cov = 0.5 * (P + P.T)
        self.n_updates += 1
        return True


def two_view_tracker(cfg: RoadConfig) -> RoadTracker:
    """The tracker of a two-view cue: its height (camera height over the metric step) is
    tracked and gated with ``max_step_jump`` ("height_jump": the step left the speed)."""
    return RoadTracker(replace(cfg, max_height_jump=cfg.max_step_jump), track_height=True)


def essential_motion(T_rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """the T_rel of docs/conventions.md (camera k+1 in camera k, 4x4) -> (R, t_unit) of X_1 = R X_0 + t with
    |t_unit| = 1, the form :func:`points_from_two_view` and :func:`fit_road_homography` take."""
    R = np.asarray(T_rel, float)[:3, :3].T
    t = -R @ np.asarray(T_rel, float)[:3, 3]
    n = np.linalg.norm(t)
    if not n > 0:
        raise ValueError("T_rel has no translation: no direction to scale")
    return R, t / n


@dataclass
class RoadStream:
    """Both road cues of a sequence, one call per pair (the pipeline's road stream).

    ``pair`` returns (two_view, depth): ``two_view.scale`` is the metric length of the pair's
    translation from the road homography along the normal tracked on the learned depth
    (independent of the depth's scale, not of its pitch), or along the homography's own filtered
    normal (``cfg.normal_from``), and along the rig's normal where the tracked one leaves the
    rig's pitch (``cfg.rig_gate_rad``; ``rig_used`` says whether the last pair did);
    ``depth.scale`` is the factor by which to multiply the learned depth of frame k. Either is
    flagged (ok False, status) on its own."""

    intr: Intrinsics
    cfg: RoadConfig = field(default_factory=RoadConfig)

    def __post_init__(self):
        check_config(self.cfg)
        self.region = road_region(self.intr, self.cfg)
        self.depth_tracker = RoadTracker(self.cfg, track_height=True)
        self.two_view_tracker = two_view_tracker(self.cfg)
        self.normal_filter = RoadNormalFilter(self.cfg) if self.cfg.normal_from == "homography" else None
        self.rig_tilts: list[list[float]] = []   # (pitch, roll) of the tracked normal, last rig_window frames
        self.rig_used = False                     # the last step_cue took the rig's normal

    def rig_tilt(self) -> tuple[float, float]:
        """The rig's (pitch, roll) in rad: the weighted medians of the prior (pitch_rad, 0),
        counted ``rig_prior_frames`` times, and the recent tracked normals' (see
        ``RoadConfig.rig_gate_rad``)."""
        tilts = np.asarray(self.rig_tilts, float).reshape(-1, 2)
        w = np.r_[float(self.cfg.rig_prior_frames), np.ones(len(tilts))]
        out = []
        for prior, vals in ((self.cfg.pitch_rad, tilts[:, 0]), (0.0, tilts[:, 1])):
            v = np.r_[prior, vals]
            order = np.argsort(v, kind="stable")
            cum = np.cumsum(w[order])
            out.append(float(v[order][np.searchsorted(cum, 0.5 * cum[-1])]))
        return out[0], out[1]

    def _ahead_leaves_rig(self, rig_pitch: float | None = None) -> bool:
        """The tracked normal's pitch is more than ``rig_gate_rad`` from the rig's (``rig_pitch``
        when the caller has it)."""
        if not self.cfg.rig_gate_rad > 0:
            return False
        rig_pitch = self.rig_tilt()[0] if rig_pitch is None else rig_pitch
        return abs(tilt_of(self.depth_tracker.normal)[0] - rig_pitch) > self.cfg.rig_gate_rad

    def pair(self, img_k: np.ndarray, img_k1: np.ndarray, depth_k: np.ndarray | None,
             T_rel: np.ndarray | None, moving_mask: np.ndarray | None = None
             ) -> tuple[RoadScale | None, RoadScale | None]:
        """img_k, img_k1: (H, W[, 3]) uint8; depth_k: (H, W) learned depth of frame k (None:
        no depth cue); T_rel: the pair's motion estimate (camera k+1 in camera k; only its
        rotation and direction are used; None or no translation: no two-view cue)."""
        rd = None if depth_k is None else self.depth_cue(depth_k, moving_mask)
        return self.step_cue(img_k, img_k1, T_rel, moving_mask), rd

    def depth_cue(self, depth_k: np.ndarray, moving_mask: np.ndarray | None = None) -> RoadScale:
        """The learned depth's road plane of frame k (tracks the normal and the log height)."""
        X, uv = points_from_depth(depth_k, self.intr, self.region, self.cfg.dense_stride, moving_mask)
        rs = self.depth_tracker.step(X, None, self.region.cells_of(uv), self.region.n_cells)
        if self.cfg.rig_gate_rad > 0 and rs.ok:
            self.rig_tilts.append(list(tilt_of(self.depth_tracker.normal)))
            del self.rig_tilts[:-self.cfg.rig_window]
        return rs

    def depth_factor(self) -> float:
        """The factor that makes the learned depth metric by the tracked road height (1 until
        the tracker has accepted a frame): camera height / tracked height in depth units."""
        lh = self.depth_tracker.log_height
        return 1.0 if lh is None else float(self.cfg.camera_height_m / np.exp(lh))

    def step_cue(self, img_k: np.ndarray, img_k1: np.ndarray, T_rel: np.ndarray | None,
                 moving_mask: np.ndarray | None = None) -> RoadScale | None:
        """The metric step of the pair from the road homography along the tracked normal: the
        learned depth's, or with ``normal_from = "homography"`` the :class:`RoadNormalFilter`'s,
        which the pair updates (None without a translation direction)."""
        self.rig_used = False
        if T_rel is None or not np.linalg.norm(np.asarray(T_rel)[:3, 3]) > 0:
            return None
        R, t = essential_motion(T_rel)
        if self.normal_filter is not None:
            self.normal_filter.predict()
        normal = None if self.cfg.normal_from == "prior" else self.depth_tracker.normal
        # (with normal_from "homography" the normal filter's normal replaces any given one)
        if self.normal_filter is None and normal is not None and self.cfg.rig_gate_rad > 0:
            rig = self.rig_tilt()
            self.rig_used = self._ahead_leaves_rig(rig[0])
            if self.rig_used:
                normal = normal_from_pitch(*rig)
        plane = fit_road_homography(img_k, img_k1, R, t, self.intr, self.region,
                                    normal, self.cfg, moving_mask, self.normal_filter)
        return self.two_view_tracker.update(plane, gate_normal=False)


__all__ = ["RoadConfig", "RoadPlane", "RoadScale", "RoadRegion", "RoadTracker", "RoadNormalFilter", "RoadStream",
           "DATASET_DEFAULTS", "essential_motion", "two_view_tracker",
           "normal_from_pitch", "pitch_of", "tilt_of", "select_road_points", "road_region", "points_from_depth",
           "points_from_two_view", "dense_road_matches", "fit_road_plane", "height_mode", "fit_road_homography",
           "plane_homography", "robust_height",
           "check_config"]
