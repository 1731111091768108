"""Stereo pseudo ground truth: bundle-adjusted stereo odometry of a rectified clip.

Scores monocular methods on real drives that have no recorded poses (the KITTI raw drive
2011_09_26_drive_0001): both cameras at full resolution give metric, drift-limited poses that
the monocular methods, which read the left camera only, never see.

1. Feature tracks (:func:`stereo_tracks`): Shi-Tomasi corners tracked through the left images
   with pyramidal Lucas-Kanade and a forward-backward check, topped up every frame where the
   image has none; each observation is matched into the right image by the SGBM disparity
   (computed at full resolution) at its pixel.
2. Initial poses: the stereo PnP reference of :mod:`baselines.stereo_pnp`.
3. Bundle adjustment (:func:`bundle_adjust`): GTSAM Levenberg-Marquardt over every pose and
   landmark of the clip with one ``GenericStereoFactor3D`` per observation (Huber), the first
   pose fixed; observations whose residual stays above ``outlier_px`` are dropped and the
   problem solved again.

Poses are T_world_cam of the left camera with world = the clip's first frame
(docs/conventions.md).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from hybrid_vo.frontend.flow import to_grey
from baselines.common import TrackingParams, detect_features, track_features
from hybrid_vo.errors import InputError
from hybrid_vo.geometry.camera import backproject


@dataclass(frozen=True)
class StereoReferenceParams:
    """Settings of :func:`stereo_reference`; pixel values are for full-resolution KITTI."""

    tracking: TrackingParams = field(default_factory=lambda: TrackingParams(per_bucket=20))
    min_disparity_px: float = 1.0      # farther points (> f b / 1 px) carry no depth
    sigma_px: float = 0.5              # stereo observation noise (uL, uR, v)
    huber_k: float = 1.345             # Huber threshold in sigmas
    outlier_px: float = 2.0            # observations above this residual are dropped, then resolved
    min_track: int = 2                 # observations a landmark needs
    max_iterations: int = 50
    weak_link_m: float = 1.0           # the initial odometry as a weak prior (keeps every pose defined)
    weak_link_rad: float = 0.1


@dataclass
class StereoTracks:
    """Stereo observations of a clip: one row per (frame, landmark)."""

    frame: np.ndarray       # (M,) int frame position in the clip
    landmark: np.ndarray    # (M,) int landmark id
    uv_left: np.ndarray     # (M, 2) float pixel in the left image
    u_right: np.ndarray     # (M,) float column of the match in the right image

    def __len__(self) -> int:
        return len(self.frame)


def match_right(pts: np.ndarray, disparity: np.ndarray,
                params: StereoReferenceParams) -> tuple[np.ndarray, np.ndarray]:
    """Right-image columns (N,) of left pixels pts (N, 2) of a rectified pair from its SGBM
    ``disparity`` (H, W) at the nearest pixel, and (N,) bool where that disparity is valid.
    (SGBM's own sub-pixel disparity: an LK refinement along the scanline measured biased on
    real KITTI colour pairs.)"""
    h, w = disparity.shape
    u = np.clip(np.rint(pts[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.rint(pts[:, 1]).astype(int), 0, h - 1)
    d = disparity[v, u].astype(float)
    return pts[:, 0] - d, d >= params.min_disparity_px


def stereo_tracks(seq, params: StereoReferenceParams = StereoReferenceParams(),
                  progress: bool = False) -> StereoTracks:
    """Left-image feature tracks of ``seq`` with their right-image matches (see module doc)."""
    from baselines.stereo_pnp import sgbm_disparity

    tp = params.tracking.for_width(seq.intrinsics.width)
    s = seq.intrinsics.width / 1242.0
    frames = range(len(seq))
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, desc=f"stereo tracks {seq.name}", unit="frame")
    rows_f, rows_l, rows_uv, rows_ur = [], [], [], []
    prev = None
    pts = np.zeros((0, 2), np.float32)
    ids = np.zeros(0, int)
    next_id = 0
    for i in frames:
        left = to_grey(seq.image(i))
        right_rgb = seq.right_image(i)
        if right_rgb is None:
            raise InputError(f"sequence {seq.name}: frame {i} has no right image; the stereo "
                             "reference needs a rectified stereo pair for every frame")
        right = to_grey(right_rgb)
        if prev is not None and len(pts):
            pts, ok = track_features(prev, left, pts, tp)
            pts, ids = pts[ok], ids[ok]
        # top up where the image has no track
        mask = np.full(left.shape, 255, np.uint8)
        for p in pts:
            cv2.circle(mask, (int(p[0]), int(p[1])), int(max(2, tp.min_distance_px)), 0, -1)
        new = detect_features(left, tp, mask=mask)
        pts = np.concatenate([pts, new]).astype(np.float32)
        ids = np.concatenate([ids, np.arange(next_id, next_id + len(new))])
        next_id += len(new)
        disp = sgbm_disparity(left, right, max(16, 128 * s), 5 if s > 0.5 else 3)
        ur, ok = match_right(pts, disp, params)
        rows_f.append(np.full(int(ok.sum()), i))
        rows_l.append(ids[ok])
        rows_uv.append(pts[ok].astype(float))
        rows_ur.append(ur[ok])
        prev = left
    return StereoTracks(np.concatenate(rows_f), np.concatenate(rows_l),
                        np.concatenate(rows_uv), np.concatenate(rows_ur))


def bundle_adjust(tracks: StereoTracks, init_poses: np.ndarray, intrinsics, baseline: float,
                  params: StereoReferenceParams = StereoReferenceParams()) -> tuple[np.ndarray, dict]:
    """Stereo bundle adjustment of all poses (N, 4, 4) T_world_cam (the first held fixed) and
    the tracks' landmarks. Returns (poses (N, 4, 4), info with the observations used, the
    landmarks, the dropped outliers and the final RMS residual in pixels)."""
    import gtsam
    from gtsam.symbol_shorthand import L, X

    n = len(init_poses)
    fx, fy, cx, cy = intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy
    K = gtsam.Cal3_S2Stereo(fx, fy, 0.0, cx, cy, baseline)
    counts = np.bincount(tracks.landmark)
    use = counts[tracks.landmark] >= params.min_track
    keep = np.flatnonzero(use)

    weak = gtsam.noiseModel.Diagonal.Sigmas(np.array([params.weak_link_rad] * 3 + [params.weak_link_m] * 3))

    def solve(rows: np.ndarray, values: gtsam.Values) -> gtsam.Values:
        graph = gtsam.NonlinearFactorGraph()
        base = gtsam.noiseModel.Isotropic.Sigma(3, params.sigma_px)
        noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(params.huber_k), base)
        for r in rows:
            m = gtsam.StereoPoint2(tracks.uv_left[r, 0], tracks.u_right[r], tracks.uv_left[r, 1])
            graph.add(gtsam.GenericStereoFactor3D(m, noise, X(int(tracks.frame[r])),
                                                  L(int(tracks.landmark[r])), K))
        graph.add(gtsam.PriorFactorPose3(X(0), values.atPose3(X(0)), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
        # weak links along the initial odometry keep a frame without landmarks defined
        for k in range(n - 1):
            rel = np.linalg.inv(init_poses[k]) @ init_poses[k + 1]
            graph.add(gtsam.BetweenFactorPose3(X(k), X(k + 1), gtsam.Pose3(rel), weak))
        lm = gtsam.LevenbergMarquardtParams()
        lm.setMaxIterations(params.max_iterations)
        return gtsam.LevenbergMarquardtOptimizer(graph, values, lm).optimize()

    values = gtsam.Values()
    for k in range(n):
        values.insert(X(k), gtsam.Pose3(init_poses[k]))
    seen = set()
    for r in keep:
        j = int(tracks.landmark[r])
        if j in seen:
            continue
        seen.add(j)
        z = fx * baseline / max(tracks.uv_left[r, 0] - tracks.u_right[r], 1e-6)
        Xc = backproject(np.array([z]), intrinsics, tracks.uv_left[r][None])[0]
        Tw = init_poses[int(tracks.frame[r])]
        values.insert(L(j), gtsam.Point3(Tw[:3, :3] @ Xc + Tw[:3, 3]))
    result = solve(keep, values)
    resid = _residuals(tracks, keep, result, K)
    inl = keep[resid < params.outlier_px]
    result = solve(inl, _restrict(result, tracks, inl, n))
    resid_in = _residuals(tracks, inl, result, K)
    poses = np.stack([result.atPose3(X(k)).matrix() for k in range(n)])
    info = {"observations": int(len(inl)), "landmarks": int(len(np.unique(tracks.landmark[inl]))),
            "outliers_dropped": int(len(keep) - len(inl)),
            "rms_px": float(np.sqrt(np.mean(resid_in ** 2))) if len(inl) else float("nan"),
            "observations_per_frame_min": int(np.bincount(tracks.frame[inl], minlength=n).min())}
    return poses, info


def _residuals(tracks: StereoTracks, rows: np.ndarray, values, K) -> np.ndarray:
    """(len(rows),) stereo reprojection error norms (px) of observations at ``values``
    (infinite for a point behind its camera)."""
    from gtsam.symbol_shorthand import L, X

    frames, lms = tracks.frame[rows], tracks.landmark[rows]
    P = {int(k): values.atPose3(X(int(k))).matrix() for k in np.unique(frames)}
    Xw = {int(j): np.asarray(values.atPoint3(L(int(j)))) for j in np.unique(lms)}
    T = np.stack([P[int(k)] for k in frames])
    Xl = np.stack([Xw[int(j)] for j in lms])
    Xc = np.einsum("mji,mj->mi", T[:, :3, :3], Xl - T[:, :3, 3])      # R^T (X - t)
    z = Xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uL = K.fx() * Xc[:, 0] / z + K.px()
        uR = K.fx() * (Xc[:, 0] - K.baseline()) / z + K.px()
        v = K.fy() * Xc[:, 1] / z + K.py()
    err = np.sqrt((uL - tracks.uv_left[rows, 0]) ** 2 + (uR - tracks.u_right[rows]) ** 2
                  + (v - tracks.uv_left[rows, 1]) ** 2)
    return np.where(z > 0, err, np.inf)


def _restrict(values, tracks: StereoTracks, rows: np.ndarray, n: int):
    """The poses and the landmarks that ``rows`` still observe, from ``values``."""
    import gtsam
    from gtsam.symbol_shorthand import L, X

    out = gtsam.Values()
    for k in range(n):
        out.insert(X(k), values.atPose3(X(k)))
    for j in np.unique(tracks.landmark[rows]):
        out.insert(L(int(j)), values.atPoint3(L(int(j))))
    return out


def stereo_reference(seq, params: StereoReferenceParams = StereoReferenceParams(),
                     progress: bool = False) -> tuple[np.ndarray, dict]:
    """Bundle-adjusted stereo poses (N, 4, 4) T_world_cam of a rectified stereo ``seq`` (use it
    at full resolution) and an info dict. Raises InputError without a stereo rig."""
    from baselines.stereo_pnp import run_stereo_pnp

    rig = seq.stereo
    if rig is None or not rig.baseline > 0:
        raise InputError(f"sequence {seq.name} (camera {seq.camera}): the stereo reference needs "
                         "a rectified right camera with a positive baseline")
    if len(seq) < 2:
        raise InputError(f"sequence {seq.name}: the stereo reference needs at least 2 frames")
    init, init_info = run_stereo_pnp(seq, progress=progress)
    tracks = stereo_tracks(seq, params, progress=progress)
    poses, info = bundle_adjust(tracks, init, seq.intrinsics, rig.baseline, params)
    info["init_failed_pairs"] = init_info["n_failed"]
    info["size"] = list(seq.intrinsics.size)
    return poses, info
