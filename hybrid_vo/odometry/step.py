"""One odometry step: a frame pair (k, k+1) -> each stream's relative pose and covariance.

:class:`OdometryStep` owns the front end (flow, depth) and the estimators (PnP/RANSAC on the
flow and the learned depth, its stride-s skip factors, L-VO) built from the config, and writes
pair k's measurements into a :class:`~hybrid_vo.odometry.results.StreamResults`. It knows
nothing of reading frames, threads, checkpoints or fusion: the runner
(:mod:`hybrid_vo.pipeline`) does those. :meth:`pnp_pair` and :meth:`skip_pairs` (OpenCV/NumPy)
touch entries disjoint from :meth:`lvo_pair`'s (torch) and :meth:`road_pair`'s, so the runner
runs them on a worker beside those; :meth:`geometry` is the serial composition.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from hybrid_vo.frontend.depth_source import drop_unconfident
from hybrid_vo.odometry.config import STREAMS, PipelineConfig
from hybrid_vo.odometry.results import skip_stream
from hybrid_vo.road.measurement import road_measurement
from hybrid_vo.road.stream import make_road_stream

log = logging.getLogger(__name__)


@dataclass
class Frame:
    """A frame of the sequence: its index in the clip, image (H, W, 3) uint8, metric depth
    (H, W) float32 m (None until computed) and the depth's confidence (H, W) in [0, 1] (None
    where the source gives none)."""

    index: int
    image: np.ndarray
    depth: np.ndarray | None = None
    confidence: np.ndarray | None = None
    road_factor: float | None = None   # the road's depth factor of this frame (None: not yet)

    def metric_depth(self) -> np.ndarray:
        """The depth times its road factor (as computed when no factor applies)."""
        return self.depth if not self.road_factor or self.road_factor == 1.0 else self.depth * np.float32(self.road_factor)


def inverse_depth(d: np.ndarray) -> np.ndarray:
    """(H, W) 1 / depth, 0 where the depth is invalid (the association layer's input)."""
    out = np.zeros_like(d, dtype=np.float32)
    ok = np.isfinite(d) & (d > 0)
    out[ok] = 1.0 / d[ok]
    return out


def adapted_blocks(adapted) -> tuple[tuple[int, str], ...] | None:
    """Adapted depth weights as (first frame index, weights path) blocks: one path is one block
    from frame 0; None stays None (no adaptation)."""
    if adapted is None:
        return None
    if isinstance(adapted, (str, Path)):
        return ((0, str(adapted)),)
    return tuple((int(first), str(w)) for first, w in adapted)


def load_lvo(cfg, notes: list):
    """The L-VO predictor of an LVOConfig, or None (with a note) when it is disabled or not
    shipped."""
    from hybrid_vo.errors import InputError

    if not cfg.enabled:
        return None
    try:
        from hybrid_vo.lvo.predictor import load_lvo_predictor

        return load_lvo_predictor(cfg.weights or None, variant=cfg.variant, backend=cfg.backend)
    except (ImportError, InputError, FileNotFoundError) as exc:
        msg = f"L-VO not available ({type(exc).__name__}: {exc}); the lvo stream is skipped"
        log.warning(f"hybrid-vo: {msg}")
        notes.append(msg)
        return None


class OdometryStep:
    """The per-pair estimators of ``streams`` ("pnp", "lvo") over sequence ``seq``.

    After construction: ``cfg`` is the config as run (PnP's depth-scale sigma set by the
    depth source), ``depth`` the :class:`~hybrid_vo.frontend.depth_source.DepthSource`,
    ``lvo`` the predictor or None, ``strides`` the skip strides, ``names`` the stream names
    of the results, ``active`` the streams that run.
    """

    def __init__(self, seq, cfg: PipelineConfig, streams=STREAMS, notes: list | None = None,
                 adapted_depth: str | Sequence[tuple[int, str]] | None = None):
        from hybrid_vo.frontend.depth_source import DepthSource
        from hybrid_vo.frontend.flow import flow_estimator_from_config
        from hybrid_vo.fusion.streams import stream_cov_scales

        notes = [] if notes is None else notes
        self.seq = seq
        self.flow_est = flow_estimator_from_config(cfg.flow)
        # with depth.adapt the network adapted to this sequence (``adapted_depth``: its weights,
        # or (first frame, weights) blocks of the online mode) feeds PnP and the road; L-VO
        # reads the depth it was trained on unless lvo.depth says otherwise
        self.adapted_depth = adapted_blocks(adapted_depth)
        self.depth = self._depth_source(seq, cfg, notes)
        sigma = {"learned": cfg.depth.scale_sigma_learned, "sgbm": cfg.depth.scale_sigma_sgbm,
                 "gt": cfg.depth.scale_sigma_gt}[self.depth.kind]
        self.cfg = dataclasses.replace(cfg, pnp=dataclasses.replace(cfg.pnp, depth_scale_sigma=sigma))
        # the skip factors' PnP settings: the stream's, without the warp polish unless asked
        self.skip_pnp_cfg = (self.cfg.pnp if cfg.pnp.klt_warp_skips
                             else dataclasses.replace(self.cfg.pnp, klt_warp=False))
        self.scales = stream_cov_scales(cfg.fusion, self.depth.kind, cfg.pnp.method)
        self.lvo = load_lvo(cfg.lvo, notes) if "lvo" in streams else None
        self.lvo_depth = (DepthSource.from_config(seq, cfg.depth, notes)
                          if self.lvo is not None and adapted_depth is not None and cfg.lvo.depth == "unadapted"
                          else None)
        self._lvo_last: tuple[int, np.ndarray] | None = None
        self.run_pnp = "pnp" in streams or "road" in streams  # the road stream needs PnP's motion
        self.road = None
        if "road" in streams and cfg.road.enabled:
            self.road = make_road_stream(seq.intrinsics, seq.source, cfg.road, seq.rig_pitch_rad)
        self.strides = sorted({int(x) for x in cfg.skip_strides}) if self.run_pnp else []
        road = ("road",) if self.road is not None else ()
        self.names = STREAMS + road + tuple(skip_stream(s) for s in self.strides)
        on = {"pnp": self.run_pnp, "lvo": self.lvo is not None, "road": bool(road)}
        self.active = [s for s in ("pnp", "lvo", "road") if on[s]]

    def flow(self, img_a: np.ndarray, img_b: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Flow a -> b (H, W, 2) px, and b -> a for the forward-backward check (None when
        flow.backward is off)."""
        fw = self.flow_est(img_a, img_b)
        return fw, (self.flow_est(img_b, img_a) if self.cfg.flow.backward else None)

    def geometry(self, res, k: int, fk: Frame, fk1: Frame, flow, flow_bw, moving,
                 past: dict[int, Frame]) -> tuple[float, float, float]:
        """The PnP estimate of pair k, the road stream's on it, and the skip factors i -> k+1
        (``past``: {stride: frame i}), one after another; writes only those entries of
        ``res`` (and the road tracker's state). Returns their seconds (pnp, skip, road)."""
        t0 = time.perf_counter()
        if self.road is not None and fk.road_factor is None:  # the runner gives it first
            self.road_depth(res, k, fk, moving)
        t_road = time.perf_counter() - t0
        p, t_pnp = self.pnp_pair(res, k, fk, fk1, flow, flow_bw, moving)
        t1 = time.perf_counter()
        if self.road is not None:
            self.road_pair(res, k, fk, fk1, moving, p)
        t_road += time.perf_counter() - t1
        return t_pnp, self.skip_pairs(res, k, fk1, past), t_road

    def pnp_pair(self, res, k: int, fk: Frame, fk1: Frame, flow, flow_bw, moving):
        """The PnP estimate of pair k on frame k's metric depth (its road factor set); writes
        only the "pnp" entry k of ``res``. Returns (the PnPResult or None when PnP does not
        run, seconds)."""
        from hybrid_vo.frontend.flow import to_grey
        from hybrid_vo.geometry.pnp import estimate_relative_pose

        t0 = time.perf_counter()
        if not self.run_pnp:
            return None, 0.0
        depth = drop_unconfident(fk.metric_depth(), fk.confidence, self.cfg.pnp.min_depth_confidence)
        p = estimate_relative_pose(flow, depth, self.seq.intrinsics, flow_bw=flow_bw,
                                   moving_mask=moving, cfg=self.cfg.pnp,
                                   grey_k=to_grey(fk.image), grey_k1=to_grey(fk1.image))
        res.set("pnp", k, p.T_rel, p.cov, p.ok, p.status)
        return p, time.perf_counter() - t0

    def skip_pairs(self, res, k: int, fk1: Frame, past: dict[int, Frame]) -> float:
        """The skip factors i -> k+1 of pair k (``past``: {stride: frame i}); writes only their
        entries of ``res`` and reads nothing the road stream or :meth:`pnp_pair` of pair k
        writes, so it may run beside them. Returns its seconds."""
        from hybrid_vo.frontend.flow import to_grey
        from hybrid_vo.geometry.pnp import estimate_relative_pose

        t0 = time.perf_counter()
        grey_k1 = to_grey(fk1.image) if past else None
        for stride, fi in past.items():
            f_s, b_s = self.flow(fi.image, fk1.image)
            if self.road is not None and fi.road_factor is None:  # read again after a resume
                fi.road_factor = float(res.aux["depth_factor"][fi.index])
            depth = drop_unconfident(fi.metric_depth(), fi.confidence, self.cfg.pnp.min_depth_confidence)
            p = estimate_relative_pose(f_s, depth, self.seq.intrinsics, flow_bw=b_s,
                                       cfg=self.skip_pnp_cfg, grey_k=to_grey(fi.image), grey_k1=grey_k1)
            res.set(skip_stream(stride), k + 1 - stride, p.T_rel,
                    p.cov * (self.cfg.skip_cov_scale if p.ok else 1.0), p.ok, p.status)
        return time.perf_counter() - t0

    def _depth_source(self, seq, cfg: PipelineConfig, notes: list):
        """The configured depth source, with the adapted weights (per block) where given."""
        from hybrid_vo.frontend.depth_source import BlockDepthSource, DepthSource

        if self.adapted_depth is None:
            return DepthSource.from_config(seq, cfg.depth, notes)
        blocks = [(first, DepthSource.from_config(seq, dataclasses.replace(cfg.depth, weights=w), notes))
                  for first, w in self.adapted_depth]
        return blocks[0][1] if len(blocks) == 1 else BlockDepthSource(blocks)

    def lvo_depths(self, fk: Frame, fk1: Frame) -> tuple[np.ndarray, np.ndarray]:
        """The depths of pair k as L-VO was trained on them: the depth source's (with depth.adapt
        the unadapted network's, unless lvo.depth is "adapted"), or (a checkpoint trained on
        road-rescaled depth) both times frame k's road factor."""
        d0, d1 = (fk.depth, fk1.depth) if self.lvo_depth is None else (self._unadapted(fk), self._unadapted(fk1))
        f = fk.road_factor
        if getattr(self.lvo, "depth_input", "raw") == "road" and f and f != 1.0:
            return d0 * np.float32(f), d1 * np.float32(f)
        return d0, d1

    def _unadapted(self, fr: Frame) -> np.ndarray:
        """Frame ``fr``'s depth from the unadapted network (L-VO's input; the last one kept,
        frame k+1 of a pair is frame k of the next)."""
        if self._lvo_last is None or self._lvo_last[0] != fr.index:
            self._lvo_last = (fr.index, self.lvo_depth(fr.index, fr.image))
        return self._lvo_last[1]

    def lvo_pair(self, res, k: int, flow: np.ndarray, depth_k: np.ndarray, depth_k1: np.ndarray) -> None:
        """L-VO's estimate of pair k from the flow and both inverse depths. The predictor
        gives GTSAM's local tangent; streams store the frame of camera k."""
        from hybrid_vo.fusion.pose_graph import cov_local_to_first

        T, cov = self.lvo.predict(flow, inverse_depth(depth_k), inverse_depth(depth_k1))
        ok = bool(np.all(np.isfinite(T)) and np.all(np.isfinite(cov)))
        if ok:
            res.set("lvo", k, T, cov_local_to_first(T, cov), True, "ok")
        else:
            res.set("lvo", k, np.eye(4), np.eye(6), False, "non_finite")

    def road_depth(self, res, k: int, fk: Frame, moving) -> None:
        """Frame k's road depth factor (road.rescale_depth with learned depth; else 1): the
        learned depth's road plane is fitted and tracked, and the tracked height gives the
        factor (the last tracked one where this frame's road is flagged, 1 before any)."""
        for name in ("depth_factor", "road_depth_factor"):  # as applied; as tracked
            if name not in res.aux:
                res.aux[name] = np.ones(res.n_pairs + 1)
        self.road.depth_cue(drop_unconfident(fk.depth, fk.confidence, self.cfg.road.min_depth_confidence), moving)
        rescale = self.cfg.road.rescale_depth and self.depth.kind == "learned"
        res.aux["road_depth_factor"][k] = self.road.depth_factor()
        fk.road_factor = float(res.aux["road_depth_factor"][k]) if rescale else 1.0
        res.aux["depth_factor"][k] = fk.road_factor

    def road_pair(self, res, k: int, fk: Frame, fk1: Frame, moving, pnp) -> None:
        """The road stream's measurement of pair k on the PnP result ``pnp``."""
        self.road.rig_used = False
        m = road_measurement(self.road, fk.image, fk1.image, moving, pnp.T_rel, pnp.ok,
                             pnp.status, self.cfg.road)
        res.set("road", k, m.T_rel, m.cov, m.ok, m.status)
        if "road_rig_normal" not in res.aux:  # 1: the homography took the rig's normal
            res.aux["road_rig_normal"] = np.zeros(res.n_pairs + 1)
        res.aux["road_rig_normal"][k] = float(self.road.rig_used)
        # the homography's length wherever it measured one, also where the stream refused the
        # pair for disagreeing with PnP (the fusion's road anchor reads it: fusion.road_anchor_*)
        if "road_length" not in res.aux:
            res.aux["road_length"] = np.full(res.n_pairs + 1, np.nan)
        res.aux["road_length"][k] = m.scale if (m.ok or m.status == "disagrees_with_pnp") else np.nan

    def save_state(self, res) -> None:
        """Estimator state into ``res.state`` (the road trackers), once a pair is done: a
        checkpoint holds the state of its last finished pair, so a resumed run repeats
        nothing the trackers have seen."""
        if self.road is not None:
            res.state["road"] = self.road.state_dict()

    def restore(self, res) -> None:
        """Estimator state of a resumed run (the road trackers as of the last pair done)."""
        if self.road is not None and "road" in res.state:
            self.road.load_state_dict(res.state["road"])
