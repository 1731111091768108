"""The road stream: the metric length of each pair's translation from the camera height.

Per pair k -> k+1 the PnP stream's motion gives the rotation and the translation direction;
the road homography between the two images along the road normal tracked on the depth
(:class:`~hybrid_vo.geometry.road.RoadStream`: a sweep of the metric step, then Gauss-Newton,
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


def road_camera(source: str, camera_height_m: float, pitch_rad: float | None,
                rig_pitch_rad: float | None = None) -> tuple[float, float]:
    """(camera height m, prior pitch rad) for a data source: the configured values where they
    are set (height > 0, pitch not None), else the sequence's own rig pitch ``rig_pitch_rad``
    (:attr:`hybrid_vo.datasets.base.Sequence.rig_pitch_rad`: a synthetic world's, from its
    world.json) where it has one, else the source's defaults
    (:data:`hybrid_vo.geometry.road.DATASET_DEFAULTS`)."""
    from hybrid_vo.geometry.road import DATASET_DEFAULTS

    h0, p0 = DATASET_DEFAULTS.get(source, DATASET_DEFAULTS["kitti"])
    if rig_pitch_rad is not None:
        p0 = float(rig_pitch_rad)
    return (camera_height_m if camera_height_m > 0 else h0), (p0 if pitch_rad is None else pitch_rad)


def make_road_stream(intr, source: str, cfg, rig_pitch_rad: float | None = None):
    """The :class:`~hybrid_vo.geometry.road.RoadStream` of a run: the fit settings of the
    RoadStreamConfig ``cfg`` with the camera height and pitch of the data ``source`` (or of
    the sequence's own rig, :func:`road_camera`)."""
    import dataclasses

    from hybrid_vo.geometry.road import RoadStream

    h, pitch = road_camera(source, cfg.camera_height_m, cfg.pitch_rad, rig_pitch_rad)
    return RoadStream(intr, dataclasses.replace(cfg.fit, camera_height_m=h, pitch_rad=pitch))


def road_depth_factors(depths, intr, source: str, cfg=None) -> np.ndarray:
    """(N,) the road depth factor a pipeline run applies to each of the frames ``depths``
    (an iterable of (H, W) learned metric depth, 0 = invalid, in order): the learned depth's
    road plane tracked frame by frame (no moving mask), 1 before the tracker accepts a frame.
    cfg: RoadStreamConfig (default the pipeline's)."""
    if cfg is None:
        from hybrid_vo.odometry.config import RoadStreamConfig

        cfg = RoadStreamConfig()
    road = make_road_stream(intr, source, cfg)
    out = []
    for d in depths:
        road.depth_cue(np.asarray(d, dtype=np.float32))
        out.append(road.depth_factor())
    return np.asarray(out, dtype=np.float64)


def length_covariance(T_rel: np.ndarray, var_length: float, sigma_rot: float, sigma_perp: float) -> np.ndarray:
    """(6, 6) covariance, rotation first, frame of camera k: ``var_length`` (m^2) along the
    translation direction, ``sigma_perp`` (m) across it and ``sigma_rot`` (rad) on rotation."""
    t = T_rel[:3, 3]
    u = t / max(np.linalg.norm(t), 1e-12)
    C = np.zeros((6, 6))
    C[:3, :3] = np.eye(3) * sigma_rot**2
    C[3:, 3:] = var_length * np.outer(u, u) + sigma_perp**2 * (np.eye(3) - np.outer(u, u))
    return C


def road_measurement(road, img_k: np.ndarray, img_k1: np.ndarray, moving, T_pnp: np.ndarray,
                     pnp_ok: bool, pnp_status: str, cfg) -> RoadMeasurement:
    """The road stream's measurement of one pair.

    road: the run's :class:`~hybrid_vo.geometry.road.RoadStream` (the road homography between
    the two images along the normal tracked on the depth, with PnP's rotation and
    direction); cfg: RoadStreamConfig. Pairs PnP failed on, standstills and pairs too short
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


_TRACKER_FIELDS = ("normal", "var_normal", "log_height", "n_accepted", "_pending", "_pending_h", "_dev2")
_FILTER_FIELDS = ("normal", "cov", "n_updates", "n_rejected")


def tracker_state(tracker) -> dict:
    """JSON-able state of a RoadTracker or a RoadNormalFilter (saved with the checkpoint, so a
    resumed run goes on exactly as an uninterrupted one)."""
    def js(v):
        if isinstance(v, np.ndarray):
            return v.tolist()
        if isinstance(v, list):
            return [js(x) for x in v]
        return None if v is None else float(v) if not isinstance(v, int) else v
    return {f: js(getattr(tracker, f)) for f in _fields_of(tracker)}


def restore_tracker(tracker, state: dict) -> None:
    """Put a :func:`tracker_state` back into ``tracker``."""
    for f in _fields_of(tracker):
        v = state[f]
        if f in ("normal", "cov"):
            v = np.asarray(v, float)
        elif f in ("_pending",):
            v = [np.asarray(x, float) for x in v]
        elif f in ("n_accepted", "n_updates", "n_rejected"):
            v = int(v)
        setattr(tracker, f, v)


def road_state(road) -> dict:
    """The checkpoint state of a :class:`~hybrid_vo.geometry.road.RoadStream`: its trackers and,
    with ``normal_from = "homography"``, its normal filter."""
    st = {"depth": tracker_state(road.depth_tracker), "two_view": tracker_state(road.two_view_tracker),
          "rig_tilts": [[float(a), float(b)] for a, b in road.rig_tilts]}
    if road.normal_filter is not None:
        st["normal_filter"] = tracker_state(road.normal_filter)
    return st


def restore_road(road, state: dict) -> None:
    """Put a :func:`road_state` back into ``road``; a state saved with another ``normal_from``
    is refused (the resumed run would not be the uninterrupted one)."""
    from hybrid_vo.errors import InputError

    if (road.normal_filter is not None) != ("normal_filter" in state):
        raise InputError("the checkpoint's road state was saved with another road.fit.normal_from; "
                         "resume with the run's own config.yaml")
    restore_tracker(road.depth_tracker, state["depth"])
    road.rig_tilts = [[float(a), float(b)] for a, b in state["rig_tilts"]]
    restore_tracker(road.two_view_tracker, state["two_view"])
    if road.normal_filter is not None:
        restore_tracker(road.normal_filter, state["normal_filter"])


def _fields_of(obj) -> tuple:
    from hybrid_vo.geometry.road import RoadNormalFilter

    return _FILTER_FIELDS if isinstance(obj, RoadNormalFilter) else _TRACKER_FIELDS


def length_nees(T_est: np.ndarray, cov: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """(M,) NEES of the translation length alone (1 dof: mean 1, median 0.455 when
    calibrated) of (M, 4, 4) estimates with (M, 6, 6) length covariances
    (:func:`length_covariance`) against the truth."""
    t = T_est[:, :3, 3]
    n = np.linalg.norm(t, axis=1)
    u = t / np.maximum(n, 1e-12)[:, None]
    var = np.einsum("mi,mij,mj->m", u, cov[:, 3:, 3:], u)
    return (n - np.linalg.norm(T_gt[:, :3, 3], axis=1)) ** 2 / var
