"""The PnP stream's settings (:class:`PnPConfig`), its result (:class:`PnPResult`) and the
explicit failure every solver returns (:func:`failed`): identity pose, inflated covariance,
``ok`` False and a status saying why."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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


def check_inliers(inl: np.ndarray, n: int, cells: np.ndarray | None, cfg: PnPConfig) -> PnPResult | None:
    """The failure for too few inliers (count, ratio) or too little grid coverage, else None."""
    n_in = len(inl)
    if n_in < cfg.min_inliers or n_in < cfg.min_inlier_ratio * n:
        return failed("too_few_inliers", n_points=n, n_inliers=n_in)
    if cells is not None and len(np.unique(np.asarray(cells)[inl])) < cfg.min_inlier_cells:
        return failed("degenerate", n_points=n, n_inliers=n_in,
                      extras={"reason": "inliers cover too few grid cells"})
    return None
