"""The odometry pipeline: a short runner over a small odometry step (as KISS-ICP's).

    cfg = load_config(PipelineConfig, "my.yaml")
    result = run_pipeline(seq, cfg, out_dir="runs/05")     # resumes from runs/05 when present
    result.trajectories["fused"]                             # (N, 4, 4) T_world_cam

Per frame pair k -> k+1 the runner reads frame k+1 (the frame after next is decoded on a
reader thread), and :meth:`~hybrid_vo.odometry.step.OdometryStep.measure` returns every
stream's measurement: the flow, the depth, the PnP/RANSAC estimate and its skip factors (on a
worker thread beside the networks with ``run.parallel``), the L-VO estimate and the road
stream's. Every stream stores T_rel (camera k+1 in camera k) and a 6x6 covariance in the frame
of camera k (docs/conventions.md) with an ok flag and a status. :class:`~hybrid_vo.fusion.streams.StreamFusion` fuses them in a GTSAM pose
graph, online (iSAM2) or at the end (batch); a pair no stream measured gets a
constant-velocity factor with an inflated covariance (said in ``notes``), never a silent pose.

Long runs are resumable: the per-pair results are written atomically to ``OUT/streams.npz``
every ``run.checkpoint_every`` pairs and when the run stops early; a rerun with the same out
dir, sequence and front-end settings continues where the last one stopped.
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

from hybrid_vo.config import validate
from hybrid_vo.datasets.checks import check_frame, check_sequence, is_duplicate
from hybrid_vo.frontend.depth_adapt_run import adapt_for_sequence
from hybrid_vo.fusion.streams import StreamFusion, dead_reckon, fuse
from hybrid_vo.odometry.config import (DepthConfig, FlowConfig, FusionConfig, LVOConfig,  # noqa: F401 (API)
                                       PipelineConfig, RunConfig)
from hybrid_vo.odometry.results import STAGES, PipelineResult, Stopwatch, StreamResults, method_fps, stage_medians_ms
from hybrid_vo.odometry.step import Frame, OdometryStep, SerialExecutor, adapted_blocks
from hybrid_vo.streams import ALL_STREAMS
from hybrid_vo.training.checkpoint import file_digest

log = logging.getLogger(__name__)
STATE_VERSION = 10  # bump when the per-frame computation changes: old checkpoints are refused


def run_pipeline(seq, cfg: PipelineConfig | None = None, out_dir: str | Path | None = None,
                 streams: tuple[str, ...] = ALL_STREAMS) -> PipelineResult:
    """Run the front end and the streams over ``seq``, fuse, and return all trajectories.

    streams: which streams to compute ("pnp", "lvo", "road"; the road stream needs PnP's
    motion, so it runs PnP too); out_dir: where the resumable checkpoint ``streams.npz``
    lives (None = no checkpoint).
    """
    return OdometryPipeline(seq, cfg, out_dir, streams).run()


class OdometryPipeline:
    """Reads frames, runs the step per pair, checkpoints, times named stages, fuses."""

    def __init__(self, seq, cfg: PipelineConfig | None = None, out_dir: str | Path | None = None,
                 streams: tuple[str, ...] = ALL_STREAMS):
        self.seq = seq
        self.cfg = validate(cfg or PipelineConfig())
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.ckpt = None if out_dir is None else self.out_dir / "streams.npz"
        self.adapt_summary: dict | None = None
        self.streams = tuple(streams)
        self.notes: list[str] = []
        self.n_pairs = len(seq) - 1
        self.T0 = seq.poses[0] if seq.poses is not None else None

    def run(self) -> PipelineResult:
        check_sequence(self.seq)
        adapted = self._adapt_depth(self.cfg)
        with compute_threads(self.cfg.run.torch_threads):
            step = OdometryStep(self.seq, self.cfg, self.streams, self.notes, adapted_depth=adapted)
            meta = run_meta(self.seq, step)
            res = self._open(step, meta)
            step.load_state(res.state)
            fusion = self._online_fusion(step, res)
            self._loop(step, res, fusion, meta)
        return self._finish(step, res, fusion)

    # -- set-up ----------------------------------------------------------------------------
    def _adapt_depth(self, cfg: PipelineConfig) -> tuple[tuple[int, str], ...] | None:
        """With depth.adapt: the learned depth adapted to this sequence first; the adapted
        weights as (first frame, path) blocks (in OUT/depth_adapt, reused on a resume; one
        block unless depth.adapt.window makes it online), else None."""
        acfg = cfg.depth.adapt
        if not acfg.enabled or cfg.depth.source != "learned" or self.seq.source not in acfg.sources:
            return None
        import tempfile

        out = self.out_dir
        if out is None:
            out = Path(tempfile.mkdtemp(prefix="hybrid-vo-adapt-"))
            self.notes.append(f"depth adapt: no output folder, adapted weights written to {out}")
        adapted = adapt_for_sequence(self.seq, cfg, out, self.notes)
        self.adapt_summary = adapted.summary(len(self.seq))
        return adapted_blocks(adapted.blocks)

    def _open(self, step: OdometryStep, meta: dict) -> StreamResults:
        """The checkpoint's results when there is one of this run, else empty ones."""
        if self.ckpt is not None and self.ckpt.is_file():
            res = StreamResults.load(self.ckpt, meta)
            if res.done < self.n_pairs:
                log.info(f"hybrid-vo: resuming {self.seq.name} from pair {res.done} of "
                         f"{self.n_pairs} ({self.ckpt})")
            return res
        return StreamResults.empty(self.n_pairs, step.names)

    def _fused_streams(self, step: OdometryStep) -> tuple[str, ...]:
        return tuple(s for s in self.cfg.fusion.streams if s in step.active)

    def _online_fusion(self, step: OdometryStep, res: StreamResults):
        """iSAM2: a StreamFusion holding the pairs already done (resume), else None."""
        if self.cfg.fusion.mode != "isam2":
            return None

        fcfg = dataclasses.replace(self.cfg.fusion, streams=self._fused_streams(step))
        fusion = StreamFusion(fcfg, step.scales, self.n_pairs, self.T0)
        if res.done > 0:
            fusion.add_pairs(res, res.done)
            fusion.graph.update()
        return fusion

    # -- the frame loop -----------------------------------------------------------------------
    def _loop(self, step: OdometryStep, res: StreamResults, fusion, meta: dict) -> None:
        """Pairs res.done .. n_pairs-1; every finished pair is saved when the loop stops early."""
        start = saved = res.done
        pairs = range(start, self.n_pairs)
        if self.cfg.run.progress and self.n_pairs - start > 1:
            from tqdm import tqdm

            pairs = tqdm(pairs, desc=f"pipeline {self.seq.name}", unit="frame", total=self.n_pairs,
                         initial=start, file=sys.stderr)
        parallel = self.cfg.run.parallel
        reader = FrameReader(self.seq, parallel, self.notes)
        executor = SerialExecutor()
        if parallel and step.run_pnp:  # PnP and its skip factors on a worker beside the networks
            from concurrent.futures import ThreadPoolExecutor

            executor = ThreadPoolExecutor(1, thread_name_prefix="hybrid-vo-geometry")
        history: dict[int, Frame] = {}  # frames the skip factors of the coming pairs start at
        fk = failure = None
        try:
            for k in pairs:
                fk = self._pair(k, fk, step, res, fusion, reader, executor, history)
                res.done = k + 1
                res.state = step.state()
                if self.ckpt is not None and (res.done % self.cfg.run.checkpoint_every == 0
                                              or res.done == self.n_pairs):
                    res.save(self.ckpt, meta)
                    saved = res.done
        except BaseException as exc:  # Ctrl-C or bad input mid-run: keep every finished pair
            failure = exc
            raise
        finally:
            for ex in (executor, reader.pool):  # the geometry worker finishes before any save
                if ex is not None:
                    ex.shutdown(wait=True, cancel_futures=True)
            if failure is not None:
                self._save_on_failure(res, meta, start, saved, failure)

    def _pair(self, k: int, fk: Frame | None, step: OdometryStep, res: StreamResults, fusion,
              reader: "FrameReader", executor, history: dict) -> Frame:
        """Pair k: read frame k+1, measure, store (and add to the online graph). Returns frame
        k+1 with its depth, frame k of the next pair."""
        sw = Stopwatch()
        if fk is None:
            fk = Frame(k, reader.first(k))
        fk1 = Frame(k + 1, reader.next(k + 1, fk.image, sw))
        sw.lap("read")
        past = self._past(k, step, res, history)
        moving = self.seq.moving_mask(k) if step.run_pnp else None
        sw.pause()
        out = step.measure(k, fk, fk1, past, moving, executor, last=k + 1 >= self.n_pairs)
        for stage, t in out.seconds.items():
            sw.add(stage, t)
        res.store(k, out)
        if step.strides:
            history[k], history[k + 1] = fk, fk1
            for old in [f for f in history if f < k + 2 - max(step.strides)]:
                del history[old]
        sw.pause()
        if fusion is not None:
            fusion.add_pair(res, k)
            fusion.add_skips(res, k)
            fusion.graph.update()
        sw.lap("fusion")
        res.times[k], res.wall[k] = sw.row(), sw.elapsed()
        return fk1

    def _past(self, k: int, step: OdometryStep, res: StreamResults, history: dict) -> dict[int, Frame]:
        """{stride: frame k+1-stride} for the skip factors ending at frame k+1 (the first pairs
        after a start or resume read theirs, with the road factor their pair applied)."""
        past = {}
        for stride in step.strides:
            i = k + 1 - stride
            if i >= 0:
                if i not in history:
                    img = self.seq.image(i)
                    history[i] = Frame(i, img, *step.depth.with_confidence(i, img))
                    if step.road is not None:
                        history[i].road_factor = float(res.aux["depth_factor"][i])
                past[stride] = history[i]
        return past

    def _save_on_failure(self, res: StreamResults, meta: dict, start: int, saved: int,
                         failure: BaseException) -> None:
        if self.ckpt is None:
            return
        if res.done > saved:
            try:
                res.save(self.ckpt, meta)
                saved = res.done
            except Exception:  # noqa: BLE001 - the original error is the one to report
                pass
        if saved > start:
            why = "interrupted" if isinstance(failure, KeyboardInterrupt) else f"stopped ({type(failure).__name__})"
            log.warning(f"hybrid-vo: {why} with {saved} of {self.n_pairs} pairs done; they are saved "
                        f"in {self.ckpt}: run the same command again to resume")

    # -- outputs -----------------------------------------------------------------------------
    def _finish(self, step: OdometryStep, res: StreamResults, fusion) -> PipelineResult:
        """Each stream dead-reckoned, the fused trajectory, marginals, notes, timings."""
        traj: dict[str, np.ndarray] = {}
        for s in step.active:  # a standstill the road skipped is no motion, not the last one
            still = (res.status[s] == "standstill") & ~res.ok[s]
            traj[s], n_fb = dead_reckon(res.T[s], res.ok[s], self.T0, still)
            if n_fb:
                failed = ~res.ok[s] & ~still
                counts = {st: int(np.sum(res.status[s][failed] == st)) for st in sorted(set(res.status[s][failed]))}
                self.notes.append(f"{s}: {n_fb} of {self.n_pairs} pairs failed {counts}; "
                                  "constant velocity used there"
                                  + (f" ({int(still.sum())} standstills held still)" if still.any() else ""))
        n_rig = int(np.sum(res.aux.get("road_rig_normal", 0)))
        if n_rig:
            self.notes.append(f"road: the rig's normal carried {n_rig} of {self.n_pairs} pairs (the road ahead "
                              f"left the rig's pitch by more than {step.road.cfg.rig_gate_rad:g} rad)")
        fused = self._fused_streams(step)
        marg, n_fb = None, 0
        fusion_check: dict = {}
        if fused:
            t0 = time.perf_counter()
            if fusion is not None:
                traj["fused"] = fusion.graph.update(extra_iterations=3)
                graph, n_fb = fusion.graph, fusion.fallbacks
            else:
                fcfg = dataclasses.replace(self.cfg.fusion, streams=fused)
                graph, n_fb = fuse(res, fcfg, self.T0, scales=step.scales, check=fusion_check)
                traj["fused"] = graph.optimize()
                if self.n_pairs:  # batch fusion's share of each pair
                    share = (time.perf_counter() - t0) / self.n_pairs
                    res.times[:, STAGES.index("fusion")] = share
                    res.wall = res.wall + share
            try:
                marg = graph.marginal_covariances()
            except RuntimeError as exc:  # indeterminate system: report, do not crash
                self.notes.append(f"marginals unavailable: {exc}")
            if n_fb:
                self.notes.append(f"fused: {n_fb} of {self.n_pairs} pairs had no stream measurement; "
                                  "constant-velocity factor with inflated covariance used")
            if len(fused) < len(self.cfg.fusion.streams):
                self.notes.append(f"fused uses only {', '.join(fused)}")
        fps = method_fps(res.times, step.active, bool(fused), res.wall)
        anchor = fusion_check.get("road_anchor")
        if anchor:
            self.notes.append(f"fused: the road anchor rescaled PnP on {anchor['rescaled_pairs']} of "
                              f"{self.n_pairs} pairs (median x{anchor['median_scale']:.2f}): its lengths "
                              "left the camera height's over the previous pairs")
        streams_checked = {s: c for s, c in fusion_check.items() if s != "road_anchor"}
        if streams_checked:
            n_inf = {s: c["inflated"] for s, c in streams_checked.items() if c["inflated"]}
            self.notes.append(f"fused: the consistency check inflated {n_inf or 'no'} factors")
        return PipelineResult(traj, res, stage_medians_ms(res.times), fps, marg, self.notes,
                              step.depth.kind, n_fb, step.scales, fusion_check, self.adapt_summary)


# -- the runner's parts -------------------------------------------------------------------------
class FrameReader:
    """The sequence's images in order, each checked (:func:`check_frame`); with ``parallel``
    the frame after next is decoded on a reader thread meanwhile (KITTI: a 1241x376 PNG and
    its resize). A frame with the previous frame's exact pixels is a standstill (noted once
    per run of duplicates), not an error."""

    def __init__(self, seq, parallel: bool, notes: list):
        self.seq, self.notes = seq, notes
        self.pool = self.pending = None
        self._dup_run = False
        if parallel:
            from concurrent.futures import ThreadPoolExecutor

            self.pool = ThreadPoolExecutor(1, thread_name_prefix="hybrid-vo-reader")

    def _timed(self, i: int) -> tuple[np.ndarray, float]:
        t = time.perf_counter()
        return self.seq.image(i), time.perf_counter() - t

    def first(self, k: int) -> np.ndarray:
        """Frame k, where the loop starts (and, on a resume, checked against frame k-1)."""
        img = self.seq.image(k)
        self._check(k, img, self.seq.image(k - 1) if k > 0 else None)
        return img

    def next(self, i: int, prev: np.ndarray, sw: Stopwatch) -> np.ndarray:
        """Frame i (the one after ``prev``); its decode time, not the wait for the reader
        thread, is booked to ``sw``'s "read" stage."""
        if self.pending is not None:
            tw = time.perf_counter()
            img, t_read = self.pending.result()
            sw.add("read", t_read - (time.perf_counter() - tw))
        else:
            img = self.seq.image(i)
        n = len(self.seq)
        self.pending = self.pool.submit(self._timed, i + 1) if self.pool is not None and i + 1 < n else None
        self._check(i, img, prev)
        return img

    def _check(self, i: int, img: np.ndarray, prev: np.ndarray | None) -> None:
        check_frame(self.seq, i, img)
        dup = is_duplicate(img, prev)
        if dup and not self._dup_run:
            ids = self.seq.frame_ids
            msg = (f"sequence {self.seq.name} frame {int(ids[i])} is a duplicate of frame "
                   f"{int(ids[i - 1])} (identical pixels): a standstill")
            log.warning(f"hybrid-vo: {msg}")
            self.notes.append(msg)
        self._dup_run = dup


@contextlib.contextmanager
def compute_threads(n: int):
    """torch's intra-op threads and the BLAS / OpenMP pools (numpy's, OpenCV's OpenMP) set to
    ``n`` inside the block and restored after it (0 = left as they are). The networks run on
    this thread while the geometry worker's numpy runs beside them: on 2 cores, BLAS's own
    threads on top oversubscribe (synthetic 05: 14 frames/s against 21 with one BLAS thread)."""
    if n <= 0:
        yield
        return
    import torch
    from threadpoolctl import threadpool_limits

    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        with threadpool_limits(limits=n, user_api="blas"):
            yield
    finally:
        torch.set_num_threads(old)


def _weights_digests(cfg: PipelineConfig, depth_kind: str, lvo_on: bool,
                     adapted_depth: tuple[tuple[int, str], ...] | None = None) -> dict:
    """Digests of the network weights in use, so that retrained (shipped) weights never
    resume from results of the old ones."""
    out = {}
    if depth_kind == "learned":
        from hybrid_vo.frontend.depth import DEFAULT_WEIGHTS

        out["depth"] = file_digest(cfg.depth.weights or DEFAULT_WEIGHTS)
        if adapted_depth:
            out["adapted_depth"] = ",".join(f"{first}:{file_digest(w)}" for first, w in adapted_depth)
    if lvo_on:
        from hybrid_vo.lvo.predictor import SHIPPED

        out["lvo"] = file_digest(cfg.lvo.weights or SHIPPED.get(cfg.lvo.variant, ""))
    if cfg.flow.name == "learned":
        from hybrid_vo.frontend.flow_net import DEFAULT_FLOW_WEIGHTS

        out["flow"] = file_digest(cfg.flow.weights or DEFAULT_FLOW_WEIGHTS)
    return out


def run_meta(seq, step: OdometryStep) -> dict:
    """What a checkpoint must match to be resumed: the clip and a digest of every setting and
    weights file that changes a stream's per-pair results."""
    cfg, depth_kind, lvo_on = step.cfg, step.depth.kind, step.lvo is not None
    front = {"flow": dataclasses.asdict(cfg.flow), "depth": dataclasses.asdict(cfg.depth),
             "depth_kind": depth_kind, "pnp": dataclasses.asdict(cfg.pnp),
             "lvo": dataclasses.asdict(cfg.lvo), "lvo_on": lvo_on,
             "road": dataclasses.asdict(cfg.road) if step.road is not None else None,
             # the camera height and pitch as resolved for this data source (DATASET_DEFAULTS)
             "road_camera": ([step.road.cfg.camera_height_m, step.road.cfg.pitch_rad]
                             if step.road is not None else None),
             "weights": _weights_digests(cfg, depth_kind, lvo_on, step.adapted_depth),
             "skip_strides": [int(x) for x in cfg.skip_strides],
             "skip_cov_scale": cfg.skip_cov_scale}
    h = hashlib.sha1(json.dumps(front, sort_keys=True, default=str).encode()).hexdigest()[:12]
    return {"sequence": seq.name, "camera": int(seq.camera), "source": seq.source,
            "size": list(seq.size), "frames": [int(seq.frame_ids[0]), int(seq.frame_ids[-1])],
            "n_pairs": len(seq) - 1, "front_end": h, "version": STATE_VERSION}
