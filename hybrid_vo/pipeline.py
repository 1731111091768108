"""The frame loop: Sequence -> front end (flow, depth) -> L-VO and PnP streams -> fusion.

    cfg = load_config(PipelineConfig, "my.yaml")
    result = run_pipeline(seq, cfg, out_dir="runs/05")     # resumes from runs/05 when present
    result.trajectories["fused"]                             # (N, 4, 4) T_world_cam

Per frame pair k -> k+1 the loop computes the forward and backward flow, the metric depth of
frame k+1 (frame k's is kept from the previous step), the PnP/RANSAC estimate
(:mod:`hybrid_vo.geometry.pnp`, on a worker thread beside the networks with
``run.parallel``) and the L-VO estimate (:mod:`hybrid_vo.lvo.predictor`). Every
stream stores T_rel (camera k+1 in camera k) and a 6x6 covariance in the frame of camera k
(../shared/DESIGN.md) with an ok flag and a status. The streams are fused in a GTSAM pose graph
(:class:`hybrid_vo.fusion.PoseGraph`); a pair that no stream measured gets a
constant-velocity factor with an inflated covariance (said in ``notes``), never a silent pose.

Long runs are resumable: the per-frame stream results are written atomically to
``OUT/streams.npz`` every ``run.checkpoint_every`` pairs; a rerun with the same out dir,
sequence and front-end settings continues where the last one stopped.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybrid_vo.datasets.base import Sequence
from hybrid_vo.errors import InputError
from hybrid_vo.geometry.pnp import PnPConfig, estimate_relative_pose
from hybrid_vo.geometry.se3 import accumulate, invert

STAGES = ("read", "flow", "depth", "pnp", "skip", "lvo", "fusion")  # skip: stride-s PnP (flow + PnP)
STREAMS = ("pnp", "lvo")
STATE_VERSION = 7  # bump when the per-frame computation changes: old checkpoints are refused


# -- configuration -----------------------------------------------------------------------
@dataclass
class FlowConfig:
    name: str = "dis"              # "dis" | "learned"
    preset: str = "fast"           # DIS preset
    backward: bool = True          # also compute k+1 -> k flow for the forward-backward check


@dataclass
class DepthConfig:
    source: str = "learned"        # "learned" | "sgbm" | "gt" (ground truth, diagnostics)
    weights: str = ""              # learned depth checkpoint; "" = the shipped one
    fallback: str = "sgbm"         # when the learned model is missing: "sgbm" | "none"
    # learned depth beyond this is treated as invalid: the network saturates near its range
    # end (100 m) on sky and distant facades, and such points made PnP see no translation
    learned_max_depth: float = 50.0
    # relative std of the per-frame common depth-scale error, by source (the PnP covariance's
    # depth term); learned: std of the per-frame scale ratio of the essential-mode PnP stream
    # on synthetic training worlds 00 and 02 (0.110, 0.066; 300 frames each)
    scale_sigma_learned: float = 0.09
    scale_sigma_sgbm: float = 0.03
    scale_sigma_gt: float = 0.005


@dataclass
class LVOConfig:
    enabled: bool = True
    weights: str = ""              # "" = shipped lvo_<variant>.pt
    variant: str = "3d"


@dataclass
class FusionConfig:
    streams: tuple[str, ...] = ("pnp", "lvo")
    robust: str = "huber"          # "none" | "huber" | "cauchy"
    mode: str = "batch"            # "batch" (LM at the end) | "isam2" (online)
    fallback_sigma_rot: float = 0.05   # rad, constant-velocity factor where no stream measured
    fallback_sigma_trans: float = 1.0  # m
    # (rotation, translation) variance multipliers applied when a stream enters the graph
    # (and in its reported NEES). pnp: -1 = by depth source and PnP mode: 1 for the essential
    # and auto modes (PnPConfig.essential_cov_scale_* are calibrated with learned depth) and
    # for SGBM/gt depth (PnPConfig.cov_scale_* are calibrated with SGBM depth); the pure PnP
    # mode with learned depth gets LEARNED_PNP_COV_SCALE (synthetic 00, median block NEES /
    # 2.37, the chi2(3) median: robust to the catastrophic frames the robust kernel handles).
    pnp_cov_scale: tuple[float, float] = (-1.0, -1.0)
    # lvo: chosen with lvo_align below by tools/sweep_fusion.py on the eight synthetic
    # training worlds 00, 01, 02, 08, 09, 11, 12, 13 (learned depth, 300 frames each; rot
    # {1, 3, 10} x trans {3, 10, 30, 100} x lvo_align {none, scale, scale_rotation}):
    # fused 3.18 / 0.91 against PnP alone 3.36 / 1.56, L-VO alone 12.93 / 11.04 and the
    # former unaligned (1, 10) 3.24 / 1.03 (t_rel % / r_rel deg/100 m, means over the
    # worlds). Those worlds cannot tell alignment from none (the best unaligned, (10, 10):
    # 3.14 / 0.92, a total 0.04 lower); alignment is kept because unaligned weights only
    # work where L-VO's scale happens to be right (tests/fusion/test_bias.py)
    lvo_cov_scale: tuple[float, float] = (10.0, 30.0)
    # L-VO's scale and rotation biases vary slowly with the scene (translation 0.75-1.03 of
    # the truth across the synthetic worlds, against 0.92-1.04 for PnP), which per-pair noise
    # cannot express: "scale_rotation" removes both, "scale" the scale only, relative to the
    # PnP stream over the previous lvo_align_window pairs (causal, so online and batch
    # agree; hybrid_vo.fusion.bias), before L-VO enters the graph; "none" keeps L-VO as is
    lvo_align: str = "scale_rotation"
    lvo_align_window: int = 50
    # extra translation-variance multiplier of the stride-s PnP skip factors: their rotation
    # helps the graph, but their translation is scale-biased (DIS under-estimates the larger
    # stride-2 flows: stride-2 scale ratio 0.86 / 0.96 against 0.92 / 1.00 at stride 1 on
    # synthetic 00 / 02). -1 = by depth source: learned LEARNED_SKIP_TRANS_SCALE (the sweep
    # above: 100 of {1, 3, 10, 100}), SGBM/gt 1 (calibrated by PipelineConfig.skip_cov_scale).
    skip_trans_scale: float = -1.0


@dataclass
class RunConfig:
    checkpoint_every: int = 25
    progress: bool = True
    # torch intra-op threads for the networks (0 = leave torch's setting): on a small shared
    # CPU, 2+ threads oversubscribe and made depth inference 20x slower than 1 thread
    torch_threads: int = 1
    # run each pair's PnP and skip factors on a worker thread beside the networks (depth,
    # L-VO) instead of after them, and read the frame after next on a reader thread; the same
    # results, the wall time per pair drops from the sum of the stages towards the longer of
    # the two (tools/bench_pipeline.py --serial)
    parallel: bool = True


@dataclass
class PipelineConfig:
    flow: FlowConfig = field(default_factory=FlowConfig)
    depth: DepthConfig = field(default_factory=DepthConfig)
    pnp: PnPConfig = field(default_factory=PnPConfig)
    lvo: LVOConfig = field(default_factory=LVOConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    run: RunConfig = field(default_factory=RunConfig)
    # extra PnP factors k -> k+s for each stride s here (e.g. [2]): one more flow pair and PnP
    # per stride and frame; longer baselines halve the per-metre rotation noise of the graph
    # (their translation weight: FusionConfig.skip_trans_scale)
    skip_strides: tuple[int, ...] = (2,)
    # variance multiplier of the skip factors on top of the PnP stream's calibrated covariance
    # (larger flows, larger and more correlated errors; tools/report_hybrid.py --calibrate)
    # calibrated with the PnP scales above: ratio of the stride-2 to the stride-1 median NEES
    # (synthetic 00+02, learned depth, auto mode: rot 1.50, trans 1.94)
    skip_cov_scale: float = 1.7


def skip_stream(s: int) -> str:
    """Name of the PnP stream over stride ``s`` (entry i holds frames i -> i + s)."""
    return f"pnp_s{int(s)}"


def note(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# -- per-frame results ---------------------------------------------------------------------
@dataclass
class StreamResults:
    """Per-pair results of every stream for pairs 0..n_pairs-1 (pair k = frames k, k+1).

    T: {stream: (M, 4, 4)}, cov: {stream: (M, 6, 6)} (frame of camera k), ok: {stream: (M,)
    bool}, status: {stream: (M,) str}; times: (M, len(STAGES)) seconds per stage; wall: (M,)
    seconds per pair end to end (less than the stages' sum where they ran in parallel, plus
    batch fusion's share; the checkpoint writes every ``run.checkpoint_every`` pairs are not
    in it); done: pairs filled.
    """

    n_pairs: int
    T: dict = field(default_factory=dict)
    cov: dict = field(default_factory=dict)
    ok: dict = field(default_factory=dict)
    status: dict = field(default_factory=dict)
    times: np.ndarray | None = None
    wall: np.ndarray | None = None
    done: int = 0

    @classmethod
    def empty(cls, n_pairs: int, names=STREAMS) -> "StreamResults":
        r = cls(n_pairs)
        for s in names:
            r.T[s] = np.tile(np.eye(4), (n_pairs, 1, 1))
            r.cov[s] = np.tile(np.eye(6), (n_pairs, 1, 1))
            r.ok[s] = np.zeros(n_pairs, bool)
            r.status[s] = np.array(["not_run"] * n_pairs, dtype=object)
        r.times = np.full((n_pairs, len(STAGES)), np.nan)
        r.wall = np.full(n_pairs, np.nan)
        return r

    def save(self, path: Path, meta: dict) -> None:
        """Atomic write (temporary file + rename)."""
        arrays = {"done": np.array(self.done), "times": self.times, "wall": self.wall,
                  "meta": np.array(json.dumps(meta)), "names": np.array(list(self.T))}
        for s in self.T:
            arrays[f"{s}_T"] = self.T[s]
            arrays[f"{s}_cov"] = self.cov[s]
            arrays[f"{s}_ok"] = self.ok[s]
            arrays[f"{s}_status"] = np.array([str(x) for x in self.status[s]])
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path, meta: dict) -> "StreamResults":
        try:
            z = np.load(path, allow_pickle=False)
            old = json.loads(str(z["meta"]))
        except Exception as exc:  # noqa: BLE001 - a broken checkpoint is bad input
            raise InputError(f"unreadable checkpoint ({type(exc).__name__}); delete it to start over",
                             path) from None
        if old != meta:
            diff = sorted(k for k in set(old) | set(meta) if old.get(k) != meta.get(k))
            raise InputError(f"checkpoint is of another run (differs in {', '.join(diff)}); "
                             "delete it or choose another --out", path)
        r = cls(int(meta["n_pairs"]))
        for s in [str(x) for x in z["names"]]:
            r.T[s] = z[f"{s}_T"]
            r.cov[s] = z[f"{s}_cov"]
            r.ok[s] = z[f"{s}_ok"]
            r.status[s] = z[f"{s}_status"].astype(object)
        r.times = z["times"]
        r.wall = z["wall"] if "wall" in z.files else np.full(r.n_pairs, np.nan)  # older checkpoints
        r.done = int(z["done"])
        return r


@dataclass
class PipelineResult:
    """Outputs of :func:`run_pipeline`.

    trajectories: {"pnp", "lvo", "fused": (N, 4, 4)} T_world_cam (streams that ran);
    streams: per-pair :class:`StreamResults`; stage_ms: {stage: median ms per pair};
    fps: {method: frames/s}, a single stream's from the stages it needs, the fused one's from
    the measured wall time per pair (:func:`method_fps`); marginals: (N, 6, 6) of the
    fused poses (GTSAM local tangent) or None; notes: what fell back and why.
    """

    trajectories: dict
    streams: StreamResults
    stage_ms: dict
    fps: dict
    marginals: np.ndarray | None
    notes: list
    depth_source: str
    fused_fallbacks: int = 0
    cov_scales: dict = field(default_factory=dict)  # fusion-time multipliers per stream


# -- input checks ------------------------------------------------------------------------
def check_sequence(seq: Sequence) -> None:
    """Refuse input the pipeline cannot use: a clip of one frame, intrinsics that do not match
    the images."""
    n = len(seq)
    if n < 2:
        raise InputError(f"sequence {seq.name}: the clip has {n} frame(s); odometry needs at least 2")
    intr = seq.intrinsics
    W, H = intr.size
    if not (0.2 * W < intr.cx < 0.8 * W and 0.2 * H < intr.cy < 0.8 * H) or intr.fx <= 0 or intr.fy <= 0:
        raise InputError(f"sequence {seq.name}: intrinsics (fx {intr.fx:.1f}, cx {intr.cx:.1f}, "
                         f"cy {intr.cy:.1f}) do not match {W}x{H} images (principal point far "
                         "from the image centre: calibration of another resolution?)")


def check_frame(seq: Sequence, i: int, img: np.ndarray, prev: np.ndarray | None) -> None:
    """Refuse blank frames, frames of the wrong size, and (outside synthetic worlds that stand
    still) bit-identical consecutive frames."""
    W, H = seq.intrinsics.size
    if img.shape[:2] != (H, W):
        raise InputError(f"sequence {seq.name} frame {int(seq.frame_ids[i])}: image is "
                         f"{img.shape[1]}x{img.shape[0]} but the intrinsics are for {W}x{H}")
    if int(img.max()) < 8 or float(img.std()) < 1.0:
        raise InputError(f"sequence {seq.name} frame {int(seq.frame_ids[i])}: the image is blank "
                         "(all black or constant)")
    if prev is not None and np.array_equal(img, prev):
        still = False
        if seq.source == "synthetic" and seq.poses is not None:
            rel = invert(seq.poses[i - 1]) @ seq.poses[i]
            still = np.linalg.norm(rel[:3, 3]) < 1e-6
        if not still:
            raise InputError(f"sequence {seq.name} frame {int(seq.frame_ids[i])} is a duplicate "
                             f"of frame {int(seq.frame_ids[i - 1])} (identical pixels)")


# -- front-end builders ------------------------------------------------------------------
class DepthSource:
    """Metric depth per frame from the configured source; ``kind`` says which one runs."""

    def __init__(self, seq: Sequence, cfg: DepthConfig, notes: list):
        self.seq = seq
        self.kind = cfg.source
        self._pred = None
        self.learned_max_depth = cfg.learned_max_depth
        if cfg.source not in ("learned", "sgbm", "gt"):
            raise InputError(f"depth.source must be 'learned', 'sgbm' or 'gt', got {cfg.source!r}")
        if cfg.source == "learned":
            try:
                from hybrid_vo.frontend.depth import load_depth_predictor

                self._pred = load_depth_predictor(cfg.weights or None)
            except (ImportError, InputError, FileNotFoundError) as exc:
                why = f"learned depth model not available ({type(exc).__name__}: {exc})"
                if cfg.fallback == "sgbm" and seq.stereo is not None:
                    msg = f"{why}; falling back to stereo SGBM depth"
                    note(f"hybrid-vo: {msg}")
                    notes.append(msg)
                    self.kind = "sgbm"
                else:
                    raise InputError(f"{why}, and sequence {seq.name} camera {seq.camera} has no "
                                     "right images for the SGBM fallback (depth.source: gt works "
                                     "for synthetic worlds)") from None
        if self.kind == "sgbm" and seq.stereo is None:
            raise InputError(f"depth.source sgbm: sequence {seq.name} camera {seq.camera} has no "
                             "right images")
        if self.kind == "gt" and seq.depth(0) is None:
            raise InputError(f"depth.source gt: sequence {seq.name} has no ground-truth depth "
                             "(only synthetic worlds do)")

    def __call__(self, i: int, img: np.ndarray) -> np.ndarray:
        if self.kind == "learned":
            d = np.asarray(self._pred.predict(img, self.seq.intrinsics), dtype=np.float32)
            d[~(d < self.learned_max_depth)] = 0.0
            return d
        if self.kind == "gt":
            return np.asarray(self.seq.depth(i), dtype=np.float32)
        from hybrid_vo.frontend.stereo import sgbm_depth

        return sgbm_depth(img, self.seq.right_image(i), self.seq.intrinsics, self.seq.stereo.baseline)


def load_lvo(cfg: LVOConfig, notes: list):
    """The L-VO predictor, or None (with a note) when it is disabled or not shipped."""
    if not cfg.enabled:
        return None
    try:
        from hybrid_vo.lvo.predictor import load_lvo_predictor

        return load_lvo_predictor(cfg.weights or None, variant=cfg.variant)
    except (ImportError, InputError, FileNotFoundError) as exc:
        msg = f"L-VO not available ({type(exc).__name__}: {exc}); the lvo stream is skipped"
        note(f"hybrid-vo: {msg}")
        notes.append(msg)
        return None


def _inv_depth(d: np.ndarray) -> np.ndarray:
    out = np.zeros_like(d, dtype=np.float32)
    ok = np.isfinite(d) & (d > 0)
    out[ok] = 1.0 / d[ok]
    return out


def _weights_digests(cfg: PipelineConfig, depth_kind: str, lvo_on: bool) -> dict:
    """Digests of the network weights in use, so that retrained (shipped) weights never
    resume from results of the old ones."""
    from hybrid_vo.training.checkpoint import file_digest

    out = {}
    if depth_kind == "learned":
        from hybrid_vo.frontend.depth import DEFAULT_WEIGHTS

        out["depth"] = file_digest(cfg.depth.weights or DEFAULT_WEIGHTS)
    if lvo_on:
        from hybrid_vo.lvo.predictor import SHIPPED

        out["lvo"] = file_digest(cfg.lvo.weights or SHIPPED.get(cfg.lvo.variant, ""))
    if cfg.flow.name == "learned":
        from hybrid_vo.frontend.flow_net import DEFAULT_FLOW_WEIGHTS

        out["flow"] = file_digest(DEFAULT_FLOW_WEIGHTS)
    return out


def _meta(seq: Sequence, cfg: PipelineConfig, depth_kind: str, lvo_on: bool) -> dict:
    front = {"flow": dataclasses.asdict(cfg.flow), "depth": dataclasses.asdict(cfg.depth),
             "depth_kind": depth_kind, "pnp": dataclasses.asdict(cfg.pnp),
             "lvo": dataclasses.asdict(cfg.lvo), "lvo_on": lvo_on,
             "weights": _weights_digests(cfg, depth_kind, lvo_on),
             "skip_strides": [int(x) for x in cfg.skip_strides],
             "skip_cov_scale": cfg.skip_cov_scale}
    h = hashlib.sha1(json.dumps(front, sort_keys=True, default=str).encode()).hexdigest()[:12]
    return {"sequence": seq.name, "camera": int(seq.camera), "source": seq.source,
            "size": list(seq.size), "frames": [int(seq.frame_ids[0]), int(seq.frame_ids[-1])],
            "n_pairs": len(seq) - 1, "front_end": h, "version": STATE_VERSION}


# -- fusion --------------------------------------------------------------------------------
LEARNED_PNP_COV_SCALE = (4.2, 7.7)  # synthetic 00, learned depth (FusionConfig comment)
LEARNED_SKIP_TRANS_SCALE = 100.0    # synthetic 00+02, learned depth (FusionConfig.skip_trans_scale)


def stream_cov_scales(cfg: FusionConfig, depth_kind: str, pnp_method: str = "auto") -> dict:
    """{stream: (rot, trans) variance multipliers} used when fusing (skip streams share pnp's).
    The essential / auto PnP modes are calibrated with learned depth in PnPConfig itself; the
    pure PnP mode with learned depth gets LEARNED_PNP_COV_SCALE."""
    p = tuple(cfg.pnp_cov_scale)
    if min(p) <= 0:
        p = LEARNED_PNP_COV_SCALE if depth_kind == "learned" and pnp_method == "pnp" else (1.0, 1.0)
    pnp = tuple(float(x) for x in p)
    skip_t = float(cfg.skip_trans_scale)
    if skip_t <= 0:
        skip_t = LEARNED_SKIP_TRANS_SCALE if depth_kind == "learned" else 1.0
    return {"pnp": pnp, "pnp_skip": (pnp[0], pnp[1] * skip_t),
            "lvo": tuple(float(x) for x in cfg.lvo_cov_scale)}


def scale_cov(cov: np.ndarray, scale) -> np.ndarray:
    """cov (..., 6, 6) with its rotation / translation blocks scaled by (rot, trans) variance
    multipliers (correlations kept)."""
    d = np.sqrt(np.r_[[scale[0]] * 3, [scale[1]] * 3])
    return np.asarray(cov) * d[:, None] * d[None, :]


def _scale_of(scales: dict, name: str):
    if name.startswith("pnp_s"):
        return scales.get("pnp_skip", scales.get("pnp", (1.0, 1.0)))
    return scales.get("pnp" if name.startswith("pnp") else name, (1.0, 1.0))


def fallback_cov(cfg: FusionConfig) -> np.ndarray:
    return np.diag([cfg.fallback_sigma_rot**2] * 3 + [cfg.fallback_sigma_trans**2] * 3)


def dead_reckon(T: np.ndarray, ok: np.ndarray, T0: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Chain one stream's relative poses; a failed pair repeats the last good motion
    (constant velocity; identity before the first). Returns (poses, number of fallbacks)."""
    rel = np.array(T, dtype=float)
    last = np.eye(4)
    n_fb = 0
    for k in range(len(rel)):
        if ok[k]:
            last = rel[k]
        else:
            rel[k] = last
            n_fb += 1
    return accumulate(rel, T0), n_fb


LVO_ALIGN_MODES = ("none", "scale", "scale_rotation")


def check_lvo_align(cfg: FusionConfig) -> None:
    """InputError unless fusion.lvo_align is a known mode with a window of at least 1."""
    if cfg.lvo_align not in LVO_ALIGN_MODES or int(cfg.lvo_align_window) < 1:
        raise InputError(f"fusion.lvo_align must be one of {', '.join(LVO_ALIGN_MODES)} with "
                         f"lvo_align_window >= 1, got {cfg.lvo_align!r} and "
                         f"{cfg.lvo_align_window!r}")


def lvo_align_settings(cfg: FusionConfig) -> dict | None:
    """The alignment settings (window, rotation) FusionConfig.lvo_align asks for, or None for
    "none" (hybrid_vo.fusion.bias: OnlineAlignment online, align_to_reference in batch)."""
    check_lvo_align(cfg)
    if cfg.lvo_align == "none":
        return None
    return {"window": int(cfg.lvo_align_window), "rotation": cfg.lvo_align == "scale_rotation"}


def lvo_aligner(cfg: FusionConfig, n_pairs: int):
    """The :class:`~hybrid_vo.fusion.bias.OnlineAlignment` of L-VO to PnP that
    FusionConfig.lvo_align asks for, or None for "none"."""
    from hybrid_vo.fusion.bias import OnlineAlignment

    settings = lvo_align_settings(cfg)
    return None if settings is None else OnlineAlignment(n_pairs, **settings)


def align_lvo(res: StreamResults, cfg: FusionConfig, n_pairs: int) -> StreamResults:
    """``res`` with the L-VO stream of the first n_pairs aligned to the PnP stream
    (FusionConfig.lvo_align; hybrid_vo.fusion.bias); ``res`` itself when there is nothing to
    align. The stored stream results are not changed."""
    from hybrid_vo.fusion.bias import align_to_reference

    settings = lvo_align_settings(cfg)
    if (settings is None or "lvo" not in cfg.streams or "lvo" not in res.T or "pnp" not in res.T
            or n_pairs == 0):
        return res
    n = n_pairs
    out = dataclasses.replace(res, T=dict(res.T), cov=dict(res.cov))
    out.T["lvo"], out.cov["lvo"] = res.T["lvo"].copy(), res.cov["lvo"].copy()
    out.T["lvo"][:n], out.cov["lvo"][:n], _ = align_to_reference(
        res.T["lvo"][:n], res.ok["lvo"][:n], res.T["pnp"][:n], res.ok["pnp"][:n], res.cov["lvo"][:n],
        **settings)
    return out


def robust_kernel(cfg: FusionConfig) -> str | None:
    """The robust kernel name PoseGraph takes (None for "none")."""
    return None if cfg.robust in ("none", "", None) else cfg.robust


def add_factor(graph, i: int, j: int, T: np.ndarray, cov: np.ndarray, source: str,
               scales: dict, robust: str | None) -> None:
    """A stream's measurement i -> j into ``graph`` with its fusion-time covariance
    multipliers (:func:`stream_cov_scales`)."""
    graph.add_relative(i, j, T, scale_cov(cov, _scale_of(scales, source)), robust=robust,
                       source=source)


def tightest_motion(measured: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """The motion (4, 4) of the (T, cov) measurement with the smallest translation covariance
    (trace): the constant-velocity guess a following pair without any measurement repeats,
    in batch and online fusion alike."""
    return min(measured, key=lambda m: float(np.trace(m[1][3:, 3:])))[0]


def last_measured_motion(res: StreamResults, streams, n_pairs: int) -> np.ndarray:
    """:func:`tightest_motion` of the latest pair before ``n_pairs`` that one of ``streams``
    measured (the identity when none did): where a resumed online run picks up."""
    for k in range(n_pairs - 1, -1, -1):
        measured = [(res.T[s][k], res.cov[s][k]) for s in streams if s in res.ok and res.ok[s][k]]
        if measured:
            return tightest_motion(measured)
    return np.eye(4)


def fuse(res: StreamResults, cfg: FusionConfig, T0: np.ndarray | None = None,
         n_pairs: int | None = None, scales: dict | None = None):
    """Batch pose graph over the first ``n_pairs`` pairs -> (graph, fallbacks)."""
    from hybrid_vo.fusion.pose_graph import PoseGraph

    scales = scales or {}
    n_pairs = res.done if n_pairs is None else n_pairs
    res = align_lvo(res, cfg, n_pairs)
    graph = PoseGraph(first_pose=T0)
    robust = robust_kernel(cfg)
    n_fb = 0
    last = np.eye(4)
    for k in range(n_pairs):
        measured = []
        for s in cfg.streams:
            if s in res.ok and res.ok[s][k]:
                add_factor(graph, k, k + 1, res.T[s][k], res.cov[s][k], s, scales, robust)
                measured.append((res.T[s][k], res.cov[s][k]))
        if measured:
            last = tightest_motion(measured)
        else:
            graph.add_relative(k, k + 1, last, fallback_cov(cfg), source="fallback")
            n_fb += 1
    for name in (n for n in res.T if n.startswith("pnp_s") and "pnp" in cfg.streams):
        stride = int(name[5:])
        for i in range(max(0, n_pairs + 1 - stride)):
            if res.ok[name][i]:
                add_factor(graph, i, i + stride, res.T[name][i], res.cov[name][i], name, scales,
                           robust)
    return graph, n_fb


# -- the loop --------------------------------------------------------------------------------
def run_pipeline(seq: Sequence, cfg: PipelineConfig | None = None, out_dir: str | Path | None = None,
                 streams: tuple[str, ...] = ("pnp", "lvo")) -> PipelineResult:
    """Run the front end and the streams over ``seq``, fuse, and return all trajectories.

    streams: which streams to compute ("pnp", "lvo"); out_dir: where the resumable
    checkpoint ``streams.npz`` lives (None = no checkpoint).
    """
    cfg = cfg or PipelineConfig()
    notes: list[str] = []
    check_sequence(seq)
    if cfg.run.torch_threads > 0:
        try:
            import torch

            torch.set_num_threads(cfg.run.torch_threads)
        except ImportError:
            pass
    from hybrid_vo.frontend.flow import make_flow_estimator, to_grey

    flow_kwargs = {"preset": cfg.flow.preset} if cfg.flow.name == "dis" else {}
    flow_est = make_flow_estimator(cfg.flow.name, **flow_kwargs)
    depth_src = DepthSource(seq, cfg.depth, notes)
    scale_sigma = {"learned": cfg.depth.scale_sigma_learned, "sgbm": cfg.depth.scale_sigma_sgbm,
                   "gt": cfg.depth.scale_sigma_gt}[depth_src.kind]
    cfg = dataclasses.replace(cfg, pnp=dataclasses.replace(cfg.pnp, depth_scale_sigma=scale_sigma))
    scales = stream_cov_scales(cfg.fusion, depth_src.kind, cfg.pnp.method)
    lvo = load_lvo(cfg.lvo, notes) if "lvo" in streams else None
    run_pnp = "pnp" in streams
    meta = _meta(seq, cfg, depth_src.kind, lvo is not None)
    n_pairs = len(seq) - 1
    strides = sorted({int(x) for x in cfg.skip_strides if int(x) >= 2}) if run_pnp else []
    names = STREAMS + tuple(skip_stream(x) for x in strides)
    ckpt = None if out_dir is None else Path(out_dir) / "streams.npz"
    if ckpt is not None and ckpt.is_file():
        res = StreamResults.load(ckpt, meta)
        if res.done < n_pairs:
            note(f"hybrid-vo: resuming {seq.name} from pair {res.done} of {n_pairs} ({ckpt})")
    else:
        res = StreamResults.empty(n_pairs, names)
    T0 = seq.poses[0] if seq.poses is not None else None

    check_lvo_align(cfg.fusion)
    isam_graph = aligner = None
    last_fb = np.eye(4)  # online: the motion a pair without any measurement repeats
    robust = robust_kernel(cfg.fusion)
    if cfg.fusion.mode == "isam2":
        from hybrid_vo.fusion.pose_graph import PoseGraph

        aligner = lvo_aligner(cfg.fusion, n_pairs)
        if res.done > 0:
            isam_graph, _ = fuse(res, cfg.fusion, T0, res.done, scales)
            isam_graph.update()
            last_fb = last_measured_motion(align_lvo(res, cfg.fusion, res.done), cfg.fusion.streams, res.done)
            if aligner is not None:
                d = res.done
                aligner.record_all(res.T["lvo"][:d], res.ok["lvo"][:d], res.T["pnp"][:d], res.ok["pnp"][:d])
        else:
            isam_graph = PoseGraph(first_pose=T0)
    elif cfg.fusion.mode != "batch":
        raise InputError(f"fusion.mode must be 'batch' or 'isam2', got {cfg.fusion.mode!r}")

    start = saved = res.done
    pairs = range(start, n_pairs)
    if cfg.run.progress and n_pairs - start > 1:
        from tqdm import tqdm

        pairs = tqdm(pairs, desc=f"pipeline {seq.name}", unit="frame", total=n_pairs,
                     initial=start, file=sys.stderr)
    img_k = depth_k = None
    history: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # frame -> (image, depth), for strides

    def geometry(k, img_k, img_k1, depth_k, flow, flow_bw, moving, past) -> tuple[float, float]:
        """The PnP estimate of pair k and the skip factors i -> k+1 (past: {stride: (image,
        depth) of frame i}); writes only those entries of ``res``. Returns their seconds."""
        t0 = time.perf_counter()
        grey_k1 = to_grey(img_k1)
        if run_pnp:
            p = estimate_relative_pose(flow, depth_k, seq.intrinsics, flow_bw=flow_bw,
                                       moving_mask=moving, cfg=cfg.pnp,
                                       grey_k=to_grey(img_k), grey_k1=grey_k1)
            res.T["pnp"][k], res.cov["pnp"][k] = p.T_rel, p.cov
            res.ok["pnp"][k], res.status["pnp"][k] = p.ok, p.status
        t1 = time.perf_counter()
        for stride, (im_i, d_i) in past.items():
            i, nm = k + 1 - stride, skip_stream(stride)
            f_s = flow_est(im_i, img_k1)
            b_s = flow_est(img_k1, im_i) if cfg.flow.backward else None
            p = estimate_relative_pose(f_s, d_i, seq.intrinsics, flow_bw=b_s, cfg=cfg.pnp,
                                       grey_k=to_grey(im_i), grey_k1=grey_k1)
            res.T[nm][i], res.cov[nm][i] = p.T_rel, p.cov * (cfg.skip_cov_scale if p.ok else 1.0)
            res.ok[nm][i], res.status[nm][i] = p.ok, p.status
        return t1 - t0, time.perf_counter() - t1

    # The geometric work of a pair (PnP, skip factors: OpenCV and NumPy) runs on one worker
    # thread while this thread runs the networks (depth of k+1, L-VO: torch); both release the
    # GIL in their heavy calls. The worker only writes its own entries of ``res`` and is
    # joined before anything reads them, and flow_est is never called by both at once.
    # A reader thread decodes the frame after next meanwhile (KITTI: a 1241x376 PNG + resize).
    pool = reader = next_image = failure = None

    def timed_image(i: int) -> tuple[np.ndarray, float]:
        t = time.perf_counter()
        return seq.image(i), time.perf_counter() - t

    if cfg.run.parallel:
        from concurrent.futures import ThreadPoolExecutor

        pool = ThreadPoolExecutor(1, thread_name_prefix="hybrid-vo-geometry") if run_pnp else None
        reader = ThreadPoolExecutor(1, thread_name_prefix="hybrid-vo-reader")
    try:
        for k in pairs:
            t0 = time.perf_counter()
            if img_k is None:
                img_k = seq.image(k)
                check_frame(seq, k, img_k, seq.image(k - 1) if k > 0 else None)
            if next_image is not None:  # read ahead: its decode time, not the wait, is "read"
                tw = time.perf_counter()
                img_k1, t_read = next_image.result()
                t_read -= time.perf_counter() - tw
            else:
                img_k1, t_read = seq.image(k + 1), 0.0
            next_image = reader.submit(timed_image, k + 2) if reader is not None and k + 2 <= n_pairs else None
            check_frame(seq, k + 1, img_k1, img_k)
            t1 = time.perf_counter()
            flow = flow_est(img_k, img_k1)
            flow_bw = flow_est(img_k1, img_k) if cfg.flow.backward else None
            t2 = time.perf_counter()
            if depth_k is None:
                depth_k = depth_src(k, img_k)
            past = {}
            for stride in strides:
                i = k + 1 - stride
                if i >= 0:
                    if i not in history:  # the first pairs after a resume
                        im_i = seq.image(i)
                        history[i] = (im_i, depth_src(i, im_i))
                    past[stride] = history[i]
            job = (k, img_k, img_k1, depth_k, flow, flow_bw, seq.moving_mask(k) if run_pnp else None, past)
            t3a = time.perf_counter()
            fut = pool.submit(geometry, *job) if pool is not None else None
            t_geo = geometry(*job) if fut is None else None
            t3b = time.perf_counter()
            depth_k1 = depth_src(k + 1, img_k1) if lvo is not None or k + 1 < n_pairs else None
            t4 = time.perf_counter()
            if lvo is not None:
                T_l, cov_l = lvo.predict(flow, _inv_depth(depth_k), _inv_depth(depth_k1))
                from hybrid_vo.fusion.pose_graph import cov_local_to_first

                # the L-VO predictor gives GTSAM's local tangent; streams store frame-of-camera-k
                ok_l = bool(np.all(np.isfinite(T_l)) and np.all(np.isfinite(cov_l)))
                res.T["lvo"][k] = T_l if ok_l else np.eye(4)
                res.cov["lvo"][k] = cov_local_to_first(T_l, cov_l) if ok_l else np.eye(6)
                res.ok["lvo"][k], res.status["lvo"][k] = ok_l, "ok" if ok_l else "non_finite"
            t5 = time.perf_counter()
            if fut is not None:
                t_geo = fut.result()
            if strides:
                history[k] = (img_k, depth_k)
                history[k + 1] = (img_k1, depth_k1)
                for old in [f for f in history if f < k + 2 - max(strides)]:
                    del history[old]
            t5b = time.perf_counter()
            if isam_graph is not None:
                measured = []
                for s in cfg.fusion.streams:
                    if res.ok[s][k]:
                        T_s, cov_s = res.T[s][k], res.cov[s][k]
                        if s == "lvo" and aligner is not None:  # as align_lvo does in batch
                            T_s, cov_s, _ = aligner.correct(k, T_s, cov_s)
                        add_factor(isam_graph, k, k + 1, T_s, cov_s, s, scales, robust)
                        measured.append((T_s, cov_s))
                if aligner is not None:
                    aligner.record(k, res.T["lvo"][k], res.ok["lvo"][k], res.T["pnp"][k], res.ok["pnp"][k])
                if measured:
                    last_fb = tightest_motion(measured)
                else:
                    isam_graph.add_relative(k, k + 1, last_fb, fallback_cov(cfg.fusion), source="fallback")
                for stride in strides:
                    i, nm = k + 1 - stride, skip_stream(stride)
                    if i >= 0 and res.ok[nm][i] and "pnp" in cfg.fusion.streams:
                        add_factor(isam_graph, i, k + 1, res.T[nm][i], res.cov[nm][i], nm, scales, robust)
                isam_graph.update()
            t6 = time.perf_counter()
            # depth: frame k+1's (and frame k's / the strides' frames' after a start or resume)
            res.times[k] = [t1 - t0 + t_read, t2 - t1, (t3a - t2) + (t4 - t3b), t_geo[0], t_geo[1], t5 - t4, t6 - t5b]
            res.wall[k] = t6 - t0
            res.done = k + 1
            img_k, depth_k = img_k1, depth_k1
            if ckpt is not None and (res.done % max(cfg.run.checkpoint_every, 1) == 0 or res.done == n_pairs):
                res.save(ckpt, meta)
                saved = res.done
    except BaseException as exc:  # Ctrl-C or bad input mid-run: keep every finished pair
        failure = exc
        raise
    finally:
        for ex in (pool, reader):  # the geometry worker finishes writing before any save
            if ex is not None:
                ex.shutdown(wait=True, cancel_futures=True)
        if failure is not None and ckpt is not None:
            if res.done > saved:
                try:
                    res.save(ckpt, meta)
                    saved = res.done
                except Exception:  # noqa: BLE001 - the original error is the one to report
                    pass
            if saved > start:
                why = "interrupted" if isinstance(failure, KeyboardInterrupt) else f"stopped ({type(failure).__name__})"
                note(f"hybrid-vo: {why} with {saved} of {n_pairs} pairs done; they are saved in {ckpt}: "
                     "run the same command again to resume")

    # -- trajectories --------------------------------------------------------------------
    traj: dict[str, np.ndarray] = {}
    active = [s for s in STREAMS if (s == "pnp" and run_pnp) or (s == "lvo" and lvo is not None)]
    for s in active:
        traj[s], n_fb = dead_reckon(res.T[s], res.ok[s], T0)
        if n_fb:
            counts = {st: int(np.sum(res.status[s] == st)) for st in set(res.status[s][~res.ok[s]])}
            msg = f"{s}: {n_fb} of {n_pairs} pairs failed {counts}; constant velocity used there"
            notes.append(msg)
    fuse_streams = tuple(s for s in cfg.fusion.streams if s in active)
    marg = None
    n_fb = 0
    t_f0 = time.perf_counter()
    if fuse_streams:
        fcfg = dataclasses.replace(cfg.fusion, streams=fuse_streams)
        if isam_graph is not None:
            traj["fused"] = isam_graph.update(extra_iterations=3)
            graph = isam_graph
            n_fb = sum(1 for f in graph.factors if f.source == "fallback")
        else:
            graph, n_fb = fuse(res, fcfg, T0, scales=scales)
            traj["fused"] = graph.optimize()
            if n_pairs:
                share = (time.perf_counter() - t_f0) / n_pairs
                res.times[:, STAGES.index("fusion")] = share
                res.wall = res.wall + share
        try:
            marg = graph.marginal_covariances()
        except RuntimeError as exc:  # indeterminate system: report, do not crash
            notes.append(f"marginals unavailable: {exc}")
        if n_fb:
            notes.append(f"fused: {n_fb} of {n_pairs} pairs had no stream measurement; "
                         "constant-velocity factor with inflated covariance used")
        if len(fuse_streams) < len(cfg.fusion.streams):
            notes.append(f"fused uses only {', '.join(fuse_streams)}")
    stage_ms = {st: float(np.nanmedian(res.times[:, i]) * 1e3) if np.any(np.isfinite(res.times[:, i])) else 0.0
                for i, st in enumerate(STAGES)}
    fps = method_fps(res.times, active, bool(fuse_streams), res.wall)
    return PipelineResult(traj, res, stage_ms, fps, marg, notes, depth_src.kind, n_fb, scales)


def method_fps(times: np.ndarray, streams: list[str], fused: bool, wall: np.ndarray | None = None) -> dict:
    """Frames per second of each method: a single stream's from the median per-pair time of
    the stages it uses (as if run alone); the fused one's from the median measured wall time
    per pair (``wall``, (M,) s) where it is known, else from the sum of all stages."""
    col = {s: i for i, s in enumerate(STAGES)}

    def fps(stages):
        t = np.nansum(times[:, [col[s] for s in stages]], axis=1)
        t = t[np.isfinite(t) & (t > 0)]
        return float(1.0 / np.median(t)) if t.size else float("nan")

    out = {}
    for s in streams:
        out[s] = fps(["read", "flow", "depth", s])
    if fused:
        w = np.asarray(wall if wall is not None else [], float)
        w = w[np.isfinite(w) & (w > 0)]
        out["fused"] = (float(1.0 / np.median(w)) if w.size
                        else fps(["read", "flow", "depth", *streams, "skip", "fusion"]))
    return out


# -- errors of short runs (no 100 m segment) -----------------------------------------------------
def per_frame_errors(gt: np.ndarray, est: np.ndarray) -> dict:
    """Per frame pair: translation error (m), relative scale error |(|t_est| / |t_gt|) - 1|
    (moving pairs only), rotation error (deg); and the drift over the run."""
    from hybrid_vo.geometry.se3 import relative_poses, rotation_angle

    rg, re = relative_poses(gt), relative_poses(est)
    t_err = np.linalg.norm(rg[:, :3, 3] - re[:, :3, 3], axis=1)
    ng, ne = np.linalg.norm(rg[:, :3, 3], axis=1), np.linalg.norm(re[:, :3, 3], axis=1)
    moving = ng > 0.05
    scale = np.abs(ne[moving] / ng[moving] - 1.0)
    r_err = np.degrees(rotation_angle(np.swapaxes(re[:, :3, :3], 1, 2) @ rg[:, :3, :3]))
    length = float(np.sum(ng))
    # drift: end-point error after aligning the first poses
    E = invert(invert(gt[0]) @ gt[-1]) @ (invert(est[0]) @ est[-1])
    return {"trans_err_m": float(np.mean(t_err)) if len(t_err) else float("nan"),
            "trans_err_median_m": float(np.median(t_err)) if len(t_err) else float("nan"),
            "scale_err_pct": float(100 * np.mean(scale)) if scale.size else float("nan"),
            "scale_err_median_pct": float(100 * np.median(scale)) if scale.size else float("nan"),
            "rot_err_deg": float(np.mean(r_err)) if len(r_err) else float("nan"),
            "path_length_m": length,
            "drift_t_m": float(np.linalg.norm(E[:3, 3])),
            "drift_t_pct": float(100 * np.linalg.norm(E[:3, 3]) / length) if length > 0 else float("nan"),
            "drift_r_deg": float(np.degrees(rotation_angle(E[:3, :3])))}
