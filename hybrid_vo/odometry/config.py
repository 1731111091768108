"""The pipeline's typed config groups (defaults here; a preset and a YAML override them through
:func:`load_pipeline_config`, which checks every value when it loads).

    cfg = load_pipeline_config("fast", "my.yaml", overrides={"fusion.mode": "isam2"})
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from hybrid_vo.config import field, load_config
from hybrid_vo.frontend.depth_adapt import DepthAdaptConfig
from hybrid_vo.geometry.pnp_types import PnPConfig
from hybrid_vo.presets import preset_path
from hybrid_vo.road.config import RoadStreamConfig
from hybrid_vo.streams import ALL_STREAMS, StreamName


@dataclass
class FlowConfig:
    name: Literal["dis", "learned"] = "dis"
    preset: Literal["ultrafast", "fast", "medium"] = "fast"  # DIS preset
    backward: bool = True          # also compute k+1 -> k flow for the forward-backward check
    weights: str = field("", path="file")  # learned flow checkpoint; "" = the shipped one


@dataclass
class DepthConfig:
    source: Literal["learned", "sgbm", "gt"] = "learned"   # gt: ground truth, diagnostics
    weights: str = field("", path="file")  # learned depth checkpoint; "" = the shipped one
    fallback: Literal["sgbm", "none"] = "sgbm"  # when the learned model is missing
    # the network's inference engine: ONNX Runtime (exported once, cached by the weights'
    # digest; the same outputs to 1e-6) when installed ("auto"), or torch
    backend: Literal["auto", "torch", "onnxruntime"] = "auto"
    # learned depth beyond this is treated as invalid: the network saturates near its range
    # end (100 m) on sky and distant facades, and such points made PnP see no translation
    learned_max_depth: float = field(50.0, gt=0.0)
    # relative std of the per-frame common depth-scale error, by source (the PnP covariance's
    # depth term; how each was measured: docs/decisions.md, "Figures behind the config")
    scale_sigma_learned: float = field(0.09, ge=0.0)
    scale_sigma_sgbm: float = field(0.03, ge=0.0)
    scale_sigma_gt: float = field(0.005, ge=0.0)
    # test-time adaptation of the learned depth to the sequence run (hybrid_vo.frontend.depth_adapt)
    adapt: DepthAdaptConfig = field(default_factory=DepthAdaptConfig)


@dataclass
class LVOConfig:
    enabled: bool = True
    weights: str = field("", path="file")  # "" = shipped lvo_<variant>.pt
    variant: Literal["3d", "2d"] = "3d"
    # the network's inference engine, as depth.backend (ONNX Runtime when installed: "auto")
    backend: Literal["auto", "torch", "onnxruntime"] = "auto"
    # with depth.adapt: the depth L-VO reads, "unadapted" (the network it was trained on) or
    # "adapted" (hybrid_vo.odometry.step.OdometryStep.lvo_depths)
    depth: Literal["unadapted", "adapted"] = "unadapted"


@dataclass
class FusionConfig:
    # the streams that enter the graph; road: the camera-height length factor (road.enabled
    # computes it)
    streams: tuple[StreamName, ...] = ALL_STREAMS
    # robust: a kernel on every factor ("huber", "cauchy"), none, or "gnc": graduated
    # non-convexity with a truncated least squares loss (GTSAM's GncLMOptimizer; batch mode
    # only: isam2 mode uses "huber" for it), where each factor ends in or out at the chi^2 quantile
    # gnc_probability of its dimension (hybrid_vo.fusion.pose_graph.PoseGraph); a Huber
    # kernel lets a confident wrong factor still pull its pair (docs/decisions.md)
    robust: Literal["none", "huber", "cauchy", "gnc"] = "gnc"
    gnc_probability: float = field(0.99, gt=0.0, lt=1.0)
    mode: Literal["batch", "isam2"] = "batch"  # batch: LM at the end; isam2: online
    fallback_sigma_rot: float = field(0.05, gt=0.0)   # rad, constant-velocity factor where no stream measured
    fallback_sigma_trans: float = field(1.0, gt=0.0)  # m
    # (rotation, translation) variance multipliers applied when a stream enters the graph
    # (and in its reported NEES). pnp: -1 = by depth source and PnP mode: 1 for the essential
    # and auto modes (PnPConfig.essential_cov_scale_* are calibrated with learned depth) and
    # for SGBM/gt depth (PnPConfig.cov_scale_* are calibrated with SGBM depth); the pure PnP
    # mode with learned depth gets LEARNED_PNP_COV_SCALE (a median-NEES calibration)
    pnp_cov_scale: tuple[float, float] = field((-1.0, -1.0), gt=0.0, allow=(-1.0,))
    # lvo: L-VO's rotation trusted at 3x its calibrated variance, its translation at 30x
    # (chosen with lvo_align by `hybrid-vo tune fusion` on training worlds: docs/decisions.md)
    lvo_cov_scale: tuple[float, float] = field((3.0, 30.0), gt=0.0)
    # road: (rot, trans) multipliers of the road stream's length covariance (its rotation and
    # direction are loose by construction, so only the translation one matters; chosen on
    # training worlds: docs/decisions.md, "Worlds along real trajectories")
    road_cov_scale: tuple[float, float] = field((1.0, 10.0), gt=0.0)
    # L-VO's scale and rotation biases vary slowly with the scene, which per-pair noise
    # cannot express: "scale_rotation" removes both, "scale" the scale only, relative to the
    # PnP stream over the previous lvo_align_window pairs (causal, so online and batch
    # agree; hybrid_vo.fusion.bias), before L-VO enters the graph; "none" keeps L-VO as is
    lvo_align: Literal["none", "scale", "scale_rotation"] = "none"
    lvo_align_window: int = field(50, ge=1)
    # extra translation-variance multiplier of the stride-s PnP skip factors: their rotation
    # helps the graph, but their translation is scale-biased (DIS under-estimates the larger
    # flows). -1 = by depth source: learned LEARNED_SKIP_TRANS_SCALE (swept on training
    # worlds), SGBM/gt 1 (calibrated by PipelineConfig.skip_cov_scale)
    skip_trans_scale: float = field(-1.0, gt=0.0, allow=(-1.0,))
    # covariance consistency (batch mode; hybrid_vo.fusion.consistency): after a first solve,
    # a stream whose median NEES against the fused poses over a window of its own factors
    # exceeds gate x 5.35 (the chi2(6) median) is inflated there and the graph solved again,
    # rounds times; window 0 = off. Chosen on the training-trajectory worlds (docs/decisions.md)
    consistency_window: int = field(30, ge=0)
    consistency_gate: float = field(2.0, gt=0.0)
    consistency_rounds: int = field(1, ge=1)
    # road anchor (hybrid_vo.fusion.bias.road_anchor_scales): PnP's and its skip factors'
    # translations times the median road/PnP length ratio of the previous window pairs where
    # it leaves exp(+-gate); 0 = off. Chosen on the training-trajectory worlds (docs/decisions.md)
    road_anchor_window: int = field(60, ge=0)
    road_anchor_gate: float = field(0.3, gt=0.0)
    road_anchor_min_pairs: int = field(10, ge=1)


@dataclass
class RunConfig:
    checkpoint_every: int = field(25, ge=1)
    progress: bool = True
    # torch intra-op and BLAS threads while the pipeline runs (restored after it; 0 = leave
    # them): on a small shared CPU more threads oversubscribe (docs/speed.md)
    torch_threads: int = field(1, ge=0)
    # run each pair's PnP and skip factors on a worker thread beside the networks (depth,
    # L-VO) and the road stream (which waits for PnP's motion) instead of after them, and read
    # the frame after next on a reader thread; the same results, the wall time per pair drops
    # from the sum of the stages towards the longer of the two (hybrid-vo bench pipeline
    # --serial; docs/speed.md)
    parallel: bool = True


@dataclass
class PipelineConfig:
    flow: FlowConfig = field(default_factory=FlowConfig)
    depth: DepthConfig = field(default_factory=DepthConfig)
    pnp: PnPConfig = field(default_factory=PnPConfig)
    lvo: LVOConfig = field(default_factory=LVOConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    road: RoadStreamConfig = field(default_factory=RoadStreamConfig)
    run: RunConfig = field(default_factory=RunConfig)
    # extra PnP factors k -> k+s for each stride s here (e.g. [2]): one more flow pair and PnP
    # per stride and frame; longer baselines halve the per-metre rotation noise of the graph
    # (their translation weight: FusionConfig.skip_trans_scale)
    skip_strides: tuple[int, ...] = field((2,), ge=2)
    # variance multiplier of the skip factors on top of the PnP stream's calibrated covariance
    # (larger flows, larger and more correlated errors): the ratio of the stride-2 to the
    # stride-1 median NEES, from `hybrid-vo calibrate` with the PnP scales
    skip_cov_scale: float = field(1.22, gt=0.0)


def load_pipeline_config(preset: str = "default", config=None, overrides: dict | None = None) -> PipelineConfig:
    """The defaults, then the shipped preset ``preset`` (:mod:`hybrid_vo.presets`), then the
    YAML file ``config`` (None: none), then dotted ``overrides``; every value checked."""
    return load_config(PipelineConfig, [preset_path(preset)] + ([] if config is None else [config]), overrides)
