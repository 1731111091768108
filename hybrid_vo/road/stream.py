"""Both road cues of a sequence, one call per pair: :class:`RoadStream`.

Per pair the road homography between the two images gives the metric length of the
translation (along the prior normal, the normal tracked on the learned depth, or the road's own
filtered normal; ``RoadConfig.normal_from``), and the learned depth's road plane gives the factor
that makes that depth metric. :func:`make_road_stream` builds the stream of a run from its
:class:`~hybrid_vo.road.config.RoadStreamConfig` and data source.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from hybrid_vo.config import validate
from hybrid_vo.errors import InputError
from hybrid_vo.geometry.camera import Intrinsics
from hybrid_vo.road.config import RoadConfig, RoadStreamConfig, road_camera
from hybrid_vo.road.homography import fit_road_homography
from hybrid_vo.road.normal import normal_from_pitch, tilt_of
from hybrid_vo.road.region import points_from_depth, road_region
from hybrid_vo.road.tracking import RoadNormalFilter, RoadScale, RoadTracker, two_view_tracker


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
        validate(self.cfg, "road.fit")
        self.region = road_region(self.intr, self.cfg)
        self.depth_tracker = RoadTracker(self.cfg, track_height=True)
        self.two_view_tracker = two_view_tracker(self.cfg)
        self.normal_filter = RoadNormalFilter(self.cfg) if self.cfg.normal_from == "homography" else None
        self.rig_tilts: list[list[float]] = []   # (pitch, roll) of the tracked normal, last rig_window frames
        self.rig_used = False                     # the last step_cue took the rig's normal

    def state_dict(self) -> dict:
        """The stream's state, JSON-able: its trackers, the rig's recent tilts and, with
        ``normal_from = "homography"``, its normal filter."""
        st = {"depth": self.depth_tracker.state_dict(), "two_view": self.two_view_tracker.state_dict(),
              "rig_tilts": [[float(a), float(b)] for a, b in self.rig_tilts]}
        if self.normal_filter is not None:
            st["normal_filter"] = self.normal_filter.state_dict()
        return st

    def load_state_dict(self, state: dict) -> None:
        """Put a :meth:`state_dict` back; a state saved with another ``normal_from`` is refused
        (the resumed run would not be the uninterrupted one)."""
        if (self.normal_filter is not None) != ("normal_filter" in state):
            raise InputError("the checkpoint's road state was saved with another road.fit.normal_from; "
                             "resume with the run's own config.yaml")
        self.depth_tracker.load_state_dict(state["depth"])
        self.two_view_tracker.load_state_dict(state["two_view"])
        self.rig_tilts = [[float(a), float(b)] for a, b in state["rig_tilts"]]
        if self.normal_filter is not None:
            self.normal_filter.load_state_dict(state["normal_filter"])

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


def make_road_stream(intr: Intrinsics, source: str, cfg: RoadStreamConfig,
                     rig_pitch_rad: float | None = None) -> RoadStream:
    """The :class:`RoadStream` of a run: the fit settings of ``cfg`` with the camera height and
    pitch of the data ``source`` (or of the sequence's own rig, :func:`road_camera`)."""
    h, pitch = road_camera(source, cfg.camera_height_m, cfg.pitch_rad, rig_pitch_rad)
    return RoadStream(intr, dataclasses.replace(cfg.fit, camera_height_m=h, pitch_rad=pitch))


def road_depth_factors(depths: Iterable[np.ndarray], intr: Intrinsics, source: str,
                       cfg: RoadStreamConfig | None = None) -> np.ndarray:
    """(N,) the road depth factor a pipeline run applies to each of the frames ``depths``
    (an iterable of (H, W) learned metric depth, 0 = invalid, in order): the learned depth's
    road plane tracked frame by frame (no moving mask), 1 before the tracker accepts a frame.
    cfg: default the pipeline's."""
    road = make_road_stream(intr, source, cfg or RoadStreamConfig())
    out = []
    for d in depths:
        road.depth_cue(np.asarray(d, dtype=np.float32))
        out.append(road.depth_factor())
    return np.asarray(out, dtype=np.float64)
