"""The road stream: the metric length of each pair's translation from the camera height.

Per pair k -> k+1 the PnP stream's motion gives the rotation and the translation direction;
the road homography between the two images along the road normal tracked on the depth
(:class:`~hybrid_vo.road.stream.RoadStream`: a sweep of the metric step, then Gauss-Newton,
gated against the tracked speed) gives the metric length of the translation from the camera
height, independent of the learned depth's scale. (Triangulating the road's flow at 320x96
does not work: DIS misreads the road's 5-6 px motion by 1-3.5 px; docs/road.md.)

The factor's form: a relative pose (R_pnp, t_hat * scale) whose 6x6 covariance (frame of
camera k) is tight along the translation direction (the road's length variance) and loose in
every other direction (``loose_sigma_rot`` rad, ``loose_sigma_perp`` m). Its information
is then, to first order, that of the translation's length alone: the rotation and the
direction it shares with the PnP stream (the same essential matrix) are not counted twice. It
is chosen over a custom length factor because it is one more BetweenFactorPose3: batch and
iSAM2 fusion, robust kernels, marginals and NEES work unchanged.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hybrid_vo.road.config import RoadStreamConfig
from hybrid_vo.road.stream import RoadStream


@dataclass(frozen=True)
class RoadMeasurement:
    """T_rel (4, 4), cov (6, 6) (rotation first, frame of camera k), ok, status, and the cue's
    figures: scale (m, the translation's length), rel_std, n_inliers."""

    T_rel: np.ndarray
    cov: np.ndarray
    ok: bool
    status: str
    scale: float = float("nan")
    rel_std: float = float("inf")
    n_inliers: int = 0


def length_covariance(T_rel: np.ndarray, var_length: float, sigma_rot: float, sigma_perp: float) -> np.ndarray:
    """(6, 6) covariance, rotation first, frame of camera k: ``var_length`` (m^2) along the
    translation direction, ``sigma_perp`` (m) across it and ``sigma_rot`` (rad) on rotation."""
    t = T_rel[:3, 3]
    u = t / max(np.linalg.norm(t), 1e-12)
    C = np.zeros((6, 6))
    C[:3, :3] = np.eye(3) * sigma_rot**2
    C[3:, 3:] = var_length * np.outer(u, u) + sigma_perp**2 * (np.eye(3) - np.outer(u, u))
    return C


def road_measurement(road: RoadStream, img_k: np.ndarray, img_k1: np.ndarray, moving: np.ndarray | None,
                     T_pnp: np.ndarray, pnp_ok: bool, pnp_status: str, cfg: RoadStreamConfig) -> RoadMeasurement:
    """The road stream's measurement of one pair.

    road: the run's :class:`~hybrid_vo.road.stream.RoadStream` (the road homography between
    the two images along the normal tracked on the depth, with PnP's rotation and
    direction). Pairs PnP failed on, standstills and pairs too short
    to see the road move give ok False."""
    eye = np.eye(4)
    t = T_pnp[:3, 3]
    if not pnp_ok:
        return RoadMeasurement(eye, np.eye(6), False, "no_motion_estimate")
    if pnp_status == "stationary":
        return RoadMeasurement(eye, np.eye(6), False, "standstill")
    if np.linalg.norm(t) < cfg.min_pnp_translation:
        return RoadMeasurement(eye, np.eye(6), False, "too_short")
    rt = road.step_cue(img_k, img_k1, T_pnp, moving)
    if rt is None or not rt.ok:
        return RoadMeasurement(eye, np.eye(6), False, "no_road" if rt is None else rt.status,
                               n_inliers=0 if rt is None else rt.n_inliers)
    # the road's step against PnP's (whose depth the other road cue rescaled): a step far from
    # it is the homography locked on a wrong minimum (a repeated texture, a crest), which the
    # speed gate alone let through for 37 pairs at 1.74x on synthetic training world 02
    if abs(math.log(rt.scale / np.linalg.norm(t))) > cfg.max_log_disagreement:
        return RoadMeasurement(eye, np.eye(6), False, "disagrees_with_pnp", rt.scale, n_inliers=rt.n_inliers)
    rel = max(rt.rel_std, cfg.min_rel_std)
    T = T_pnp.copy()
    T[:3, 3] = t / np.linalg.norm(t) * rt.scale
    var_len = (rel * rt.scale) ** 2
    cov = length_covariance(T, var_len, cfg.loose_sigma_rot, cfg.loose_sigma_perp)
    ok = bool(np.isfinite(rt.scale) and math.isfinite(var_len) and rt.scale <= cfg.max_length)
    return RoadMeasurement(T, cov, ok, "ok" if ok else "implausible", rt.scale, rel, rt.n_inliers)


def length_nees(T_est: np.ndarray, cov: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """(M,) NEES of the translation length alone (1 dof: mean 1, median 0.455 when
    calibrated) of (M, 4, 4) estimates with (M, 6, 6) length covariances
    (:func:`length_covariance`) against the truth."""
    t = T_est[:, :3, 3]
    n = np.linalg.norm(t, axis=1)
    u = t / np.maximum(n, 1e-12)[:, None]
    var = np.einsum("mi,mij,mj->m", u, cov[:, 3:, 3:], u)
    return (n - np.linalg.norm(T_gt[:, :3, 3], axis=1)) ** 2 / var
