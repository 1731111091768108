"""One odometry step: a frame pair (k, k+1) -> each stream's relative pose and covariance.

:class:`OdometryStep` owns the front end (flow, depth) and the estimators (PnP/RANSAC on the
flow and the learned depth, its stride-s skip factors, L-VO, the road stream) built from the
config. :meth:`OdometryStep.measure` runs one pair and returns a
:class:`~hybrid_vo.odometry.results.PairOutput`; it writes nothing shared (the road
trackers' state is its own: :meth:`~OdometryStep.state`). It knows nothing of reading frames,
checkpoints or fusion: the runner (:mod:`hybrid_vo.pipeline`) does those. The pair's stages run
on one schedule; PnP and its skip factors (OpenCV/NumPy) go to an executor, which runs them
inline (:class:`SerialExecutor`) or on a worker thread beside the networks, with the same
results.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.frontend.depth_source import drop_unconfident
from hybrid_vo.frontend.flow import flow_estimator_from_config, to_grey
from hybrid_vo.fusion.streams import stream_cov_scales
from hybrid_vo.geometry.pnp import estimate_relative_pose
from hybrid_vo.geometry.se3 import cov_local_to_first
from hybrid_vo.lvo.data import inverse_depth
from hybrid_vo.odometry.config import PipelineConfig
from hybrid_vo.odometry.results import PairOutput, Stopwatch
from hybrid_vo.road.measurement import road_measurement
from hybrid_vo.road.stream import make_road_stream
from hybrid_vo.streams import ALWAYS_STORED, PairMeasurement, Stream, skip_stream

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


class SerialExecutor:
    """An executor that runs each call at once, on the caller's thread (``run.parallel``
    off): the same schedule as the worker thread's, one stage after another."""

    def submit(self, fn, *args) -> Future:
        fut: Future = Future()
        fut.set_result(fn(*args))
        return fut

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        """Nothing runs in the background: nothing to wait for."""


def _timed(fn, *args):
    """(fn(*args), its seconds): a stage's own time, wherever it ran."""
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


class OdometryStep:
    """The per-pair estimators of ``streams`` (:class:`~hybrid_vo.streams.Stream`
    names) over sequence ``seq``.

    After construction: ``cfg`` is the config as run (PnP's depth-scale sigma set by the
    depth source), ``depth`` the :class:`~hybrid_vo.frontend.depth_source.DepthSource`,
    ``lvo`` the predictor or None, ``strides`` the skip strides, ``names`` the stream names
    of the results, ``active`` the streams that run.
    """

    def __init__(self, seq, cfg: PipelineConfig, streams=ALWAYS_STORED, notes: list | None = None,
                 adapted_depth: str | Sequence[tuple[int, str]] | None = None):
        from hybrid_vo.frontend.depth_source import DepthSource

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
        self.lvo = load_lvo(cfg.lvo, notes) if Stream.LVO in streams else None
        self.lvo_depth = (DepthSource.from_config(seq, cfg.depth, notes)
                          if self.lvo is not None and adapted_depth is not None and cfg.lvo.depth == "unadapted"
                          else None)
        self._lvo_last: tuple[int, np.ndarray] | None = None
        self.run_pnp = Stream.PNP in streams or Stream.ROAD in streams  # the road needs PnP's motion
        self.road = None
        if Stream.ROAD in streams and cfg.road.enabled:
            self.road = make_road_stream(seq.intrinsics, seq.source, cfg.road, seq.rig_pitch_rad)
        self.strides = sorted({int(x) for x in cfg.skip_strides}) if self.run_pnp else []
        road = (Stream.ROAD.value,) if self.road is not None else ()
        self.names = ALWAYS_STORED + road + tuple(skip_stream(s) for s in self.strides)
        on = {Stream.PNP: self.run_pnp, Stream.LVO: self.lvo is not None, Stream.ROAD: bool(road)}
        self.active = [s.value for s in Stream if on[s]]

    def flow(self, img_a: np.ndarray, img_b: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Flow a -> b (H, W, 2) px, and b -> a for the forward-backward check (None when
        flow.backward is off)."""
        fw = self.flow_est(img_a, img_b)
        return fw, (self.flow_est(img_b, img_a) if self.cfg.flow.backward else None)

    def measure(self, k: int, fk: Frame, fk1: Frame, past: dict[int, Frame], moving: np.ndarray | None,
                executor, last: bool = False) -> PairOutput:
        """Every stream's measurement of pair k (frames ``fk``, ``fk1``; ``past``: {stride:
        frame k+1-stride} for the skip factors; ``moving``: the moving-object mask of frame k or
        None). The schedule: flow; frame k's depth (when not yet computed) and road depth factor;
        PnP and the skip factors on ``executor``; frame k+1's depth (unless ``last`` and no L-VO)
        and L-VO here; the road stream on PnP's motion. Sets the frames' depth, confidence and
        road factor (frame k+1 is frame k of the next pair)."""
        out, sw = PairOutput(), Stopwatch()
        flow, flow_bw = self.flow(fk.image, fk1.image)
        sw.lap("flow")
        if fk.depth is None:
            fk.depth, fk.confidence = self.depth.with_confidence(k, fk.image)
        sw.lap("depth")
        if self.road is not None:  # frame k's road depth factor, before PnP and L-VO take it
            fk.road_factor, out.aux["road_depth_factor"] = self.road_depth_factor(fk, moving)
            out.aux["depth_factor"] = fk.road_factor
            sw.lap("road")
        pnp = executor.submit(_timed, self.pnp, fk, fk1, flow, flow_bw, moving) if self.run_pnp else None
        skips = executor.submit(_timed, self.skips, fk1, past) if past else None
        sw.pause()  # (inline, their own clocks book them below)
        if self.lvo is not None or not last:
            fk1.depth, fk1.confidence = self.depth.with_confidence(k + 1, fk1.image)
        sw.lap("depth")
        if self.lvo is not None:
            out.measurements[Stream.LVO.value] = self.lvo_measure(flow, *self.lvo_depths(fk, fk1))
        sw.lap("lvo")
        if pnp is not None:
            m_pnp, t_pnp = pnp.result()
            sw.pause()
            sw.add("pnp", t_pnp)
            out.measurements[Stream.PNP.value] = m_pnp
            if self.road is not None:  # the road stream on PnP's motion
                m_road, rig_used = self.road_measure(fk, fk1, moving, m_pnp)
                out.measurements[Stream.ROAD.value] = m_road
                out.aux["road_rig_normal"] = float(rig_used)
                # the homography's length wherever it measured one, also where the stream refused
                # the pair for disagreeing with PnP (the fusion's road anchor reads it)
                keep = m_road.ok or m_road.status == "disagrees_with_pnp"
                out.aux["road_length"] = m_road.scale if keep else np.nan
                sw.lap("road")
        if skips is not None:
            m_skips, t_skip = skips.result()
            sw.pause()
            sw.add("skip", t_skip)
            out.measurements.update(m_skips)
        out.seconds = sw.seconds
        return out

    def pnp(self, fk: Frame, fk1: Frame, flow, flow_bw, moving) -> PairMeasurement:
        """The PnP estimate of pair k on frame k's metric depth (its road factor set)."""
        depth = drop_unconfident(fk.metric_depth(), fk.confidence, self.cfg.pnp.min_depth_confidence)
        p = estimate_relative_pose(flow, depth, self.seq.intrinsics, flow_bw=flow_bw,
                                   moving_mask=moving, cfg=self.cfg.pnp,
                                   grey_k=to_grey(fk.image), grey_k1=to_grey(fk1.image))
        return PairMeasurement(p.T_rel, p.cov, p.ok, p.status)

    def skips(self, fk1: Frame, past: dict[int, Frame]) -> dict[str, PairMeasurement]:
        """The skip factors i -> k+1 (``past``: {stride: frame i}, each with its road factor
        set), {skip stream name: measurement}; reads nothing the road stream or :meth:`pnp` of
        pair k writes, so it may run beside them."""
        out = {}
        grey_k1 = to_grey(fk1.image)
        for stride, fi in past.items():
            f_s, b_s = self.flow(fi.image, fk1.image)
            depth = drop_unconfident(fi.metric_depth(), fi.confidence, self.cfg.pnp.min_depth_confidence)
            p = estimate_relative_pose(f_s, depth, self.seq.intrinsics, flow_bw=b_s,
                                       cfg=self.skip_pnp_cfg, grey_k=to_grey(fi.image), grey_k1=grey_k1)
            out[skip_stream(stride)] = PairMeasurement(
                p.T_rel, p.cov * (self.cfg.skip_cov_scale if p.ok else 1.0), p.ok, p.status)
        return out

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

    def lvo_measure(self, flow: np.ndarray, depth_k: np.ndarray, depth_k1: np.ndarray) -> PairMeasurement:
        """L-VO's estimate of a pair from the flow and both depths. The predictor gives GTSAM's
        local tangent; streams store the frame of camera k."""
        T, cov = self.lvo.predict(flow, inverse_depth(depth_k), inverse_depth(depth_k1))
        if not (np.all(np.isfinite(T)) and np.all(np.isfinite(cov))):
            return PairMeasurement.failed("non_finite")
        return PairMeasurement(T, cov_local_to_first(T, cov), True, "ok")

    def road_depth_factor(self, fk: Frame, moving) -> tuple[float, float]:
        """Frame k's road depth factor (applied, tracked): the learned depth's road plane is
        fitted and tracked, and the tracked height gives the factor (the last tracked one where
        this frame's road is flagged, 1 before any); it is applied (road.rescale_depth, learned
        depth), else 1."""
        self.road.depth_cue(drop_unconfident(fk.depth, fk.confidence, self.cfg.road.min_depth_confidence), moving)
        tracked = float(self.road.depth_factor())
        rescale = self.cfg.road.rescale_depth and self.depth.kind == "learned"
        return (tracked if rescale else 1.0), tracked

    def road_measure(self, fk: Frame, fk1: Frame, moving, pnp: PairMeasurement):
        """The road stream's measurement of pair k on PnP's: (a
        :class:`~hybrid_vo.road.measurement.RoadMeasurement`, whether the homography took the
        rig's normal)."""
        self.road.rig_used = False
        m = road_measurement(self.road, fk.image, fk1.image, moving, pnp.T_rel, pnp.ok, pnp.status,
                             self.cfg.road)
        return m, self.road.rig_used

    def state(self) -> dict:
        """The estimators' state (the road trackers), JSON-able: saved with a pair's results, so
        that a resumed run repeats nothing the trackers have seen."""
        return {} if self.road is None else {"road": self.road.state_dict()}

    def load_state(self, state: dict) -> None:
        """The estimators' state of a resumed run (:meth:`state` as of its last pair)."""
        if self.road is not None and "road" in state:
            self.road.load_state_dict(state["road"])
