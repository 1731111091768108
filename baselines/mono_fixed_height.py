"""Monocular visual odometry with a fixed camera height, in the style of VISO2-M.

Per frame pair (reference k, current i):

1. Shi-Tomasi corners in k, spread by bucketing, tracked to i with pyramidal LK and a
   forward-backward check (:mod:`baselines.common`).
2. Five-point essential matrix in RANSAC and pose recovery (``cv2.findEssentialMat``,
   ``cv2.recoverPose``) -> rotation and a unit translation (:func:`essential_step`).
3. The inliers are triangulated in camera k with that unit baseline; the points below the
   camera in the road region give the distance h of camera k from the road along the prior
   ground normal given by the pitch (VISO2-M's kernel-density mode; a RANSAC plane within a
   tilt of the prior on request), with the road module :mod:`hybrid_vo.road`; the
   metric scale is ``height / h`` (:func:`ground_plane_height`). VISO2-M used height
   1.7 m and pitch -0.03 rad on KITTI, the values the paper gave it (:data:`PAPER_CAMERA`,
   this module's defaults); ``hybrid-vo compare`` runs it with the road stream's camera
   instead unless told ``--baseline-camera paper``.

Near-stationary frames (median feature motion below a threshold) keep the reference frame and
report the reference pose, as libviso2's demo does when motion is too small; the next frame is
matched against the same reference. A failed frame (too few tracks, RANSAC or pose recovery
fails, no ground plane before any scale is known, an implausible step) gets identity motion, as
VISO2-M outputs on failure, and is flagged in ``info["status"]``; except after too few tracks,
the reference is kept for up to ``max_retry_frames`` so that the motion is not lost. When only the ground fit
fails, the rotation and direction are kept with the previous frame's scale (flagged
``no_ground``).

The paper ran VISO2-M at KITTI's full resolution (1242 x 376); the standalone command
defaults to the sequence's full resolution; ``compare`` may call it at any size. Pixel-valued
thresholds are given for 1242 pixels of width and scaled with the image.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from hybrid_vo.frontend.flow import to_grey
from baselines.common import (TrackingParams, detect_features, median_flow,
                              track_features)
from hybrid_vo.errors import InputError
from hybrid_vo import road
from hybrid_vo.geometry.two_view import essential_step, relative_from_essential, triangulate

# Frame status values reported in info["status"].
OK = "ok"
FIRST = "first"
STATIONARY = "stationary"
NO_GROUND = "no_ground"          # rotation and direction from E, scale of the previous frame
FEW_TRACKS = "few_tracks"        # failures below: identity motion, reference reset
ESSENTIAL_FAILED = "essential_failed"
NO_SCALE = "no_scale"            # no ground plane and no earlier scale to keep
IMPLAUSIBLE = "implausible_step"
FAILED = (FEW_TRACKS, ESSENTIAL_FAILED, NO_SCALE, IMPLAUSIBLE)
# the camera the paper ran VISO2-M with on KITTI: height above the road (m), pitch (rad)
PAPER_CAMERA = (1.7, -0.03)


@dataclass(frozen=True)
class MonoParams:
    """Settings of :func:`run_mono_fixed_height`. Pixel values are for 1242-pixel-wide images."""

    height: float = PAPER_CAMERA[0]   # camera height above the road (m)
    pitch: float = PAPER_CAMERA[1]    # camera pitch (rad), VISO2 convention (negative = down)
    ransac_thresh_px: float = 1.0     # Sampson-distance threshold of the five-point RANSAC
    ransac_prob: float = 0.999
    min_tracks: int = 40
    min_inliers: int = 25
    min_median_flow_px: float = 1.0   # below: near-stationary, keep the reference frame
    max_stationary_frames: int = 10   # re-anchor the reference after this many frames
    max_retry_frames: int = 2         # after a failure keep the reference this many frames
    min_parallax_deg: float = 0.25    # triangulated points with less parallax are ignored
    max_step_m: float = 5.0           # a larger metric step (180 km/h at 10 Hz) is implausible
    ground: "GroundParams" = field(default_factory=lambda: GroundParams())
    tracking: TrackingParams = TrackingParams()


@dataclass(frozen=True)
class GroundParams:
    """Ground-plane selection and RANSAC fit, in units of the unscaled reconstruction."""

    lateral_ratio: float = 3.0    # road region: |x| < lateral_ratio * (height below camera)
    depth_ratio: float = 25.0     # and z < depth_ratio * (height below camera)
    max_tilt_deg: float = 0.0     # plane normal within this angle of the pitch prior (0: fixed)
    inlier_rel: float = 0.03      # inlier distance / kernel width, fraction of the height
    min_points: int = 6
    iterations: int = 200
    seed: int = 0


def ground_normal_prior(pitch: float) -> np.ndarray:
    """Unit normal of the road pointing down, in camera coordinates (x right, y down, z
    forward), for a camera pitched by ``pitch`` (VISO2: n = (0, cos(-pitch), sin(-pitch)));
    :func:`hybrid_vo.road.normal_from_pitch`."""
    return road.normal_from_pitch(pitch)


def select_road_points(X: np.ndarray, normal: np.ndarray, params: GroundParams = GroundParams()
                       ) -> np.ndarray:
    """(N,) bool: points in front of and below the camera, inside the road region
    (:func:`hybrid_vo.road.select_road_points` with this baseline's box)."""
    return road.select_road_points(X, normal, params.lateral_ratio, params.depth_ratio)


def road_config(pitch: float, params: GroundParams) -> road.RoadConfig:
    """The :class:`hybrid_vo.road.RoadConfig` of this baseline's tilted-plane fit:
    its box, tilt, inlier band and RANSAC, without the pipeline's occlusion, coverage and
    planarity flags (VISO2-M has none)."""
    return road.RoadConfig(pitch_rad=pitch, lateral_ratio=params.lateral_ratio, min_depth_ratio=0.0,
                           depth_ratio=params.depth_ratio, max_tilt_deg=params.max_tilt_deg,
                           inlier_rel=params.inlier_rel, huber_rel=params.inlier_rel,
                           ransac_iters=params.iterations, seed=params.seed,
                           min_points=params.min_points, min_inliers=params.min_points,
                           min_inlier_fraction=0.0, min_coverage=0.0, max_bend_deg=90.0)


def ground_plane_height(X: np.ndarray, pitch: float = PAPER_CAMERA[1],
                        params: GroundParams = GroundParams(),
                        weights: np.ndarray | None = None) -> dict | None:
    """Distance of the camera (the origin of X) from the road plane, in X's units.

    X: (N, 3) triangulated points in the camera frame (any scale); weights (N,) optional
    (e.g. the triangulation parallax). With ``max_tilt_deg == 0`` (default) the normal is the
    pitch prior and the height is VISO2-M's kernel-density mode of the road candidates
    (:func:`select_road_points`, :func:`hybrid_vo.road.height_mode`). A tilt of the
    normal by 1 degree moves the height extrapolated from road points 15 m ahead by 15 %, so
    the default keeps the prior normal, as VISO2-M does. With ``max_tilt_deg > 0`` the plane
    is :func:`hybrid_vo.road.fit_road_plane` (RANSAC among normals within the tilt of
    the prior, Huber refinement).

    Returns None with too few candidates or inliers, else a dict with ``height`` (float),
    ``normal`` (3,), ``inliers`` (N,) bool and ``candidates`` (int).
    """
    X = np.asarray(X, float)
    prior = ground_normal_prior(pitch)
    cand = select_road_points(X, prior, params)
    idx = np.flatnonzero(cand)
    if len(idx) < params.min_points:
        return None
    if params.max_tilt_deg > 0:
        plane = road.fit_road_plane(X, prior, road_config(pitch, params), weights=weights)
        if not plane.ok:
            return None
        return {"height": float(plane.height), "normal": plane.normal, "inliers": plane.inliers,
                "candidates": int(plane.n_candidates)}
    wP = None if weights is None else np.asarray(weights, float)[idx]
    h0, band = road.height_mode(X[idx] @ prior, wP, params.inlier_rel)
    if band.sum() < params.min_points:
        return None
    inliers = np.zeros(len(X), bool)
    inliers[idx[band]] = True
    return {"height": float(h0), "normal": prior, "inliers": inliers, "candidates": int(len(idx))}


def check_sequence_images(seq, i: int, img: np.ndarray) -> None:
    """InputError unless frame i is (H, W, 3) uint8 at the intrinsics' size."""
    w, h = seq.intrinsics.size
    if img is None or img.ndim != 3 or img.shape[2] != 3:
        raise InputError(f"frame {i} of sequence {seq.name}: expected an (H, W, 3) image, "
                         f"got {None if img is None else img.shape}")
    if img.shape[:2] != (h, w):
        raise InputError(f"frame {i} of sequence {seq.name}: image is {img.shape[1]}x"
                         f"{img.shape[0]} but the intrinsics are for {w}x{h}")


@dataclass(frozen=True)
class _Step:
    """One frame's motion against the reference frame: status, the metric relative pose (None
    where there is none), its scale (m per unit baseline), the essential inliers and the ground
    points (None where not counted)."""

    status: str
    rel: np.ndarray | None = None
    scale: float = float("nan")
    inliers: int | None = None
    ground_points: int | None = None


def _metric_step(q0: np.ndarray, q1: np.ndarray, K: np.ndarray, p: MonoParams, thresh: float, gap: int,
                 last_speed: float | None) -> _Step:
    """The five-point motion of the tracks q0 -> q1 (gap frames apart), its length from the
    camera height over the triangulated ground (else the last speed, else none)."""
    est = essential_step(q0, q1, K, thresh, p.ransac_prob, p.min_inliers)
    if est is None:
        return _Step(ESSENTIAL_FAILED)
    n_in = int(est.inliers.sum())
    X, par = triangulate(q0[est.inliers], q1[est.inliers], K, est.R, est.t)
    keep = par >= p.min_parallax_deg
    ground = ground_plane_height(X[keep], p.pitch, p.ground, weights=par[keep])
    n_ground = None
    if ground is not None:
        scale, status, n_ground = p.height / ground["height"], OK, int(ground["inliers"].sum())
    elif last_speed is not None:
        scale, status = last_speed * gap, NO_GROUND
    else:
        return _Step(NO_SCALE, inliers=n_in)
    if scale > p.max_step_m * gap:
        return _Step(IMPLAUSIBLE, inliers=n_in, ground_points=n_ground)
    return _Step(status, relative_from_essential(est.R, est.t, scale), float(scale), n_in, n_ground)


def _check_run(seq, height: float) -> None:
    if len(seq) < 2:
        raise InputError(f"sequence {seq.name}: needs at least 2 frames, got {len(seq)}")
    if not height > 0:
        raise InputError(f"camera height must be positive, got {height}")


def run_mono_fixed_height(seq, height: float = PAPER_CAMERA[0], pitch: float = PAPER_CAMERA[1],
                          progress: bool = True, params: MonoParams | None = None
                          ) -> tuple[np.ndarray, dict]:
    """Fixed-camera-height monocular VO over a whole sequence.

    seq: a :class:`hybrid_vo.datasets.base.Sequence` (RGB uint8 frames, intrinsics).
    Returns (poses (N, 4, 4) T_world_cam with poses[0] = I, info) where info holds per-frame
    lists ``status`` (see the module constants), ``tracks``, ``inliers``, ``ground_points``,
    ``scale`` (metres per unit baseline, NaN where none) and ``median_flow_px``, plus
    ``n_failed`` and ``params``.
    """
    _check_run(seq, height)
    p = replace(params or MonoParams(), height=float(height), pitch=float(pitch))
    n, intr = len(seq), seq.intrinsics
    s = intr.width / 1242.0
    tp = p.tracking.for_width(intr.width)
    thresh = max(0.3, p.ransac_thresh_px * min(1.0, 2 * s))
    min_flow = max(0.3, p.min_median_flow_px * s)
    poses = np.tile(np.eye(4), (n, 1, 1))
    info = {k: [None] * n for k in ("status", "tracks", "inliers", "ground_points")}
    info["scale"], info["median_flow_px"] = [float("nan")] * n, [float("nan")] * n
    info["status"][0] = FIRST
    img0 = seq.image(0)
    check_sequence_images(seq, 0, img0)
    ref_i, ref_grey = 0, to_grey(img0)
    ref_pts = detect_features(ref_grey, tp)
    last_speed = None  # metres per frame of the last frame with a ground fit
    for i in _frames(n, progress, seq.name):
        img = seq.image(i)
        check_sequence_images(seq, i, img)
        grey = to_grey(img)
        pts1, ok = track_features(ref_grey, grey, ref_pts, tp)
        q0, q1 = ref_pts[ok], pts1[ok]
        flow = median_flow(q0, q1)
        info["tracks"][i], info["median_flow_px"][i] = int(ok.sum()), flow
        if len(q0) < p.min_tracks:
            step = _Step(FEW_TRACKS)
        elif flow < min_flow:
            step = _Step(STATIONARY)
            if i - ref_i < p.max_stationary_frames:
                poses[i], info["status"][i] = poses[ref_i], STATIONARY
                continue  # keep the reference frame and its features
        else:
            step = _metric_step(q0, q1, intr.K, p, thresh, i - ref_i, last_speed)
        _record(info, i, step)
        if step.status == OK:
            last_speed = step.scale / (i - ref_i)
        if step.rel is None and step.status in FAILED and step.status != FEW_TRACKS \
                and i - ref_i <= p.max_retry_frames:
            poses[i] = poses[ref_i]  # identity motion; retry the next frame against the
            continue                 # same reference, which then has more parallax
        poses[i] = poses[ref_i] @ (np.eye(4) if step.rel is None else step.rel)  # VISO2-M: identity on failure
        ref_i, ref_grey, ref_pts = i, grey, detect_features(grey, tp)
    info["n_failed"] = int(sum(st in FAILED for st in info["status"]))
    info["params"] = {"height": p.height, "pitch": p.pitch, "size": list(intr.size)}
    return poses, info


def _frames(n: int, progress: bool, name: str):
    """Frames 1..n-1, with a progress bar when asked."""
    if not progress:
        return range(1, n)
    from tqdm import tqdm

    return tqdm(range(1, n), desc=f"mono-fixed-height {name}", unit="frame")


def _record(info: dict, i: int, step: _Step) -> None:
    """Frame i's figures into the per-frame lists of ``info``."""
    info["status"][i] = step.status
    if step.inliers is not None:
        info["inliers"][i] = step.inliers
    if step.ground_points is not None:
        info["ground_points"][i] = step.ground_points
    if step.rel is not None:
        info["scale"][i] = step.scale


def main(argv: list[str] | None = None) -> int:
    from baselines.cli import run_baseline_cli

    return run_baseline_cli(
        argv, prog="python -m baselines.mono_fixed_height",
        description="Fixed-camera-height monocular VO (VISO2-M style) on one sequence.",
        method=lambda seq, args: run_mono_fixed_height(seq, height=args.height, pitch=args.pitch,
                                                       progress=not args.quiet),
        extra_args=lambda ap: (ap.add_argument("--height", type=float, default=PAPER_CAMERA[0],
                                               help="camera height above the road, metres (default: the paper's VISO2-M value)"),
                               ap.add_argument("--pitch", type=float, default=PAPER_CAMERA[1],
                                               help="camera pitch, radians (VISO2 convention; default: the paper's VISO2-M value)")),
        needs_stereo=False)


if __name__ == "__main__":
    raise SystemExit(main())
