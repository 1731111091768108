"""Settings of the road cue (:class:`RoadConfig`: the plane fit, the homography, the trackers)
and of the pipeline's road stream (:class:`RoadStreamConfig`), with each data source's camera.

Every bound is a :func:`hybrid_vo.config.field` bound, checked when a config is loaded or
:func:`hybrid_vo.config.validate`-d (the road objects validate theirs when built). Why the
defaults are what they are: docs/decisions.md and docs/road.md.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Optional

from hybrid_vo.config import field

Status = Literal["ok", "too_few_points", "occluded", "not_planar", "ambiguous", "normal_jump",
                 "height_jump"]

# (camera_height_m, pitch_rad) per data source (Sequence.source): KITTI's camera is 1.65 m over
# the road and the rig's pitch over it -0.012 rad (SGBM stereo on the odometry clips 01, 02, 08:
# -0.010, -0.011, -0.014); a generated synthetic camera follows the road's slope (pitch 0), and a
# world along a given trajectory states its rig's pitch in world.json, which overrides this
DATASET_DEFAULTS = {"kitti": (1.65, -0.012), "kitti_raw": (1.65, -0.012), "synthetic": (1.65, 0.0)}


@dataclass
class RoadConfig:
    """Settings of the road-plane scale cue. Ratios are relative to the camera's height above
    the road in the units of the points, so every threshold is scale free."""

    camera_height_m: float = field(1.65, gt=0.0)   # metric camera height above the road
    pitch_rad: float = field(-0.012, gt=-0.3, lt=0.3)   # prior pitch, VISO2 convention (negative = down)
    # road region (image and 3D): |x| < lateral_ratio h, min_depth_ratio h < z < depth_ratio h
    lateral_ratio: float = field(2.5, gt=0.0)
    min_depth_ratio: float = field(1.5, ge=0.0)
    depth_ratio: float = field(12.0, gt=0.0)       # and > min_depth_ratio
    max_tilt_deg: float = field(3.0, ge=0.0, le=15.0)   # RANSAC normals within this of the tracked normal
    inlier_rel: float = field(0.03, ge=0.005, le=0.2)   # inlier distance, fraction of the height
    huber_rel: float = field(0.015, gt=0.0)        # Huber kernel of the refinement, fraction of the height
    ransac_iters: int = field(200, ge=1)
    seed: int = 0
    min_points: int = field(30, ge=3)              # fewer candidates: "too_few_points"
    min_inliers: int = field(20, ge=3)             # fewer inliers: "occluded"
    min_inlier_fraction: float = field(0.25, ge=0.0, le=1.0)   # inliers / candidates below this: "occluded"
    min_coverage: float = field(0.3, ge=0.0, le=1.0)   # covered fraction of the region's grid cells
    grid: tuple[int, int] = field((6, 3), ge=1)    # cells along u, v of the road region for coverage
    max_bend_deg: float = field(1.5, gt=0.0)       # near vs far half slope difference: "not_planar"
    bend_band_rel: float = field(0.15, gt=0.0)     # points within this of the plane enter the bend test
    height_from: Literal["tracked_normal", "plane"] = "tracked_normal"
    # tracker: gain of the normal (and log height) filter (the first fits are averaged with gain
    # 1/n until it reaches this), gates, re-lock after this many agreeing jumps
    tracker_gain: float = field(0.2, gt=0.0, le=1.0)
    max_normal_jump_deg: float = field(1.0, gt=0.0)
    max_height_jump: float = field(0.15, gt=0.0)   # |log(h / tracked h)| above this: "height_jump"
    # the two-view cue's height is camera_height / step: tracking it gates the metric step
    # against the speed (a car changes its step by < 1 % a frame at 10 Hz), threshold in log
    max_step_jump: float = field(0.15, gt=0.0)
    relock_frames: int = field(3, ge=1)
    normal_prior_std_deg: float = field(1.0, ge=0.0)   # std of the prior normal before any fit
    # floor on the scale's relative std: the model errors the fit's variance does not see
    # (flow and motion errors, camber, a kerb in the band)
    min_rel_std: float = field(0.03, ge=0.0)
    min_parallax_deg: float = field(0.05, ge=0.0)  # two-view points with less parallax are dropped
    dense_stride: int = field(2, ge=1)             # pixel stride of the dense road points / matches
    # the homography's plane sweep: metric step lengths (m) swept on a log grid of
    # homography_coarse lengths, truncation of the photometric error (grey levels), pre-blur
    # (px), pixels per independent residual (the variance's correlation factor), Gauss-Newton
    # iterations, near / far disagreement on log s above which the road is "not_planar"
    homography_s_range: tuple[float, float] = field((0.02, 5.0), gt=0.0)   # increasing
    homography_coarse: int = field(64, ge=8)
    homography_tau: float = field(20.0, gt=0.0)
    homography_blur_px: float = field(0.7, gt=0.0)
    homography_pixel_corr: float = field(4.0, gt=0.0)
    homography_iters: int = field(10, ge=1)
    homography_free_normal: bool = False   # also fit the normal per pair (ill posed at 320x96)
    max_split_rel: float = field(0.08, gt=0.0)
    # the normal the homography fits the length along (RoadStream): "prior", the configured
    # pitch, fixed; "depth", the one tracked on the learned depth (it shares the depth's pitch
    # error); "homography", the road's own normal filtered over the pairs from each pair's
    # free-normal fit (RoadNormalFilter; its fits lean nose down at 320x96, an experiment)
    normal_from: Literal["depth", "homography", "prior"] = "prior"
    # the rig's pitch: the camera's pitch over the road under the car, a steady property of the
    # rig that the road ahead leaves only for a while (a crest, a dip, an on-ramp); the weighted
    # median of the prior pitch (weight rig_prior_frames) and the tracked normal's pitch of the
    # last rig_window frames. Where the tracked normal leaves it by more than rig_gate_rad, the
    # homography takes the rig's pitch instead (0: off)
    rig_gate_rad: float = field(0.01, ge=0.0, lt=0.3)
    rig_prior_frames: int = field(100, ge=1)
    rig_window: int = field(1000, ge=1)
    normal_process_std_deg: float = field(0.2, ge=0.0, le=5.0)   # random walk of the road normal per pair
    normal_meas_cov_scale: float = field(10.0, ge=1.0)   # the free fit's covariance times this
    normal_gate_chi2: float = field(9.21, gt=0.0)  # innovation gate, 2 dof (9.21: 99 %)

    def __post_init__(self):
        if not self.depth_ratio > self.min_depth_ratio:
            raise ValueError(f"depth_ratio ({self.depth_ratio}) must exceed min_depth_ratio "
                             f"({self.min_depth_ratio})")
        lo, hi = self.homography_s_range
        if not lo < hi:
            raise ValueError(f"homography_s_range must be increasing, got {self.homography_s_range!r}")


@dataclass
class RoadStreamConfig:
    """The road stream (:mod:`hybrid_vo.road.measurement`): the translation's metric length from
    the camera height over the road plane, with the PnP stream's rotation and direction."""

    enabled: bool = True
    # metric camera height above the road; -1 = the data source's (DATASET_DEFAULTS)
    camera_height_m: float = field(-1.0, gt=0.0, allow=(-1.0,))
    # prior camera pitch (rad, negative = nose down); None = the data source's (DATASET_DEFAULTS)
    pitch_rad: Optional[float] = None
    min_rel_std: float = field(0.03, gt=0.0)   # floor of the length's relative std (model errors the fit does not see)
    loose_sigma_rot: float = field(1.0, gt=0.0)   # rad: the factor says nothing of rotation
    loose_sigma_perp: float = field(1.0, gt=0.0)  # m: nor of the direction
    min_pnp_translation: float = field(0.05, ge=0.0)  # m: shorter pairs do not move the road enough
    max_length: float = field(5.0, gt=0.0)     # m per frame; more is implausible
    # |log(road step / PnP step)| above this refuses the road's step ("disagrees_with_pnp",
    # PnP on the road-rescaled depth): a homography locked on a wrong minimum. 0.3 = +35 % /
    # -26 % (how it was chosen: docs/decisions.md, "Figures behind the config")
    max_log_disagreement: float = field(0.3, gt=0.0)
    # multiply the learned depth of each frame by the road's factor (camera height over the
    # tracked road height in the depth's units) before PnP takes its scale from it (and the
    # skip factors); the last tracked factor where a frame's road is flagged, 1 before any.
    # L-VO reads the depth it was trained on (lvo.depth)
    rescale_depth: bool = True
    # learned depth with a confidence channel: road pixels less confident than this are left
    # out of the depth's road-plane fit; 0 = every road pixel
    min_depth_confidence: float = field(0.0, ge=0.0, le=1.0)
    fit: RoadConfig = field(default_factory=RoadConfig)  # plane fit and tracker (height/pitch set above)


def road_camera(source: str, camera_height_m: float, pitch_rad: float | None,
                rig_pitch_rad: float | None = None) -> tuple[float, float]:
    """(camera height m, prior pitch rad) for a data source: the configured values where they
    are set (height > 0, pitch not None), else the sequence's own rig pitch ``rig_pitch_rad``
    (:attr:`hybrid_vo.datasets.base.Sequence.rig_pitch_rad`: a synthetic world's, from its
    world.json) where it has one, else the source's defaults (:data:`DATASET_DEFAULTS`)."""
    h0, p0 = DATASET_DEFAULTS.get(source, DATASET_DEFAULTS["kitti"])
    if rig_pitch_rad is not None:
        p0 = float(rig_pitch_rad)
    return (camera_height_m if camera_height_m > 0 else h0), (p0 if pitch_rad is None else pitch_rad)
