"""Typed config of L-VO training (:func:`~hybrid_vo.lvo.train.train_lvo`): the network, the data, the
augmentation and the schedule, with the paper's recipe as defaults (Sec. 4.2; the module
docstring of :mod:`hybrid_vo.lvo.train`)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from hybrid_vo.config import load_config
from hybrid_vo.io.paths import cache_dir


def default_cache_dir() -> Path:
    return cache_dir("lvo_pairs")


@dataclass
class LVONetConfig:
    variant: str = "3d"
    width: float = 1.0
    depth_inputs: str = "fz+invdepth"


@dataclass
class LVODataConfig:
    """split: "paper" (train 00,02,08,09) or "full" (00-10). Synthetic worlds: ``synth_windows``
    per sequence, each ``synth_frames`` frames of the real KITTI trajectory (windows spread
    over it, one world seed each) when its pose file is available; ``synth_windows: 0`` trains
    on real data only. Real KITTI clips in ``kitti_root`` (default the development data's kitti/, :func:`hybrid_vo.io.paths.shared_data_dir`) are
    added (``real_kitti``): the split's sequences with SGBM stereo depth, or with
    ``real_seqs`` the entries listed ("SEQ/CAMERA" or "SEQ/CAMERA/A:B", any KITTI root) with
    ``real_depth`` (sgbm, or predicted: the depth network ``depth_weights``, "" = shipped) and
    ``real_flow`` (dis or learned); ``real_val`` entries validate (and calibrate) instead of
    the last ``val_fraction`` of the synthetic worlds."""

    split: str = "paper"
    synth_windows: int = 3            # worlds per training sequence (windows of its trajectory)
    synth_frames: int = 200           # frames per world (0 = the whole trajectory)
    synth_seed: int = 0               # world w of a sequence uses seed synth_seed + w
    val_fraction: float = 0.1
    real_kitti: bool = True
    kitti_root: str = ""
    flow: str = "dis"
    depth: str = "gt"
    cache_dir: str = ""
    size: list = field(default_factory=lambda: [320, 96])
    real_seqs: list = field(default_factory=list)
    real_val: list = field(default_factory=list)
    real_depth: str = "sgbm"
    real_flow: str = "dis"
    depth_weights: str = ""
    # the depth L-VO's association layer is fed: "raw" (the depth source's) or "road" (the
    # learned depth times the road depth factor of frame k, as the pipeline feeds it then)
    depth_input: str = "raw"
    # worlds at scale (issue 17): the sequences whose real trajectories the synthetic worlds
    # follow ([] = the split's training sequences), extra worlds on the generator's own drive
    # of each of them (one per seed in generated_seeds, synth_frames frames), moving cars per
    # 1000 frames, and pair strides (2 = every other frame: the speed of a car going twice as
    # fast, or a 5 Hz camera; stride-s pairs start every s frames)
    synth_seqs: list = field(default_factory=list)
    generated_seeds: list = field(default_factory=list)
    moving_cars: int = 0
    pair_strides: list = field(default_factory=lambda: [1])
    # learning curves: train on at most this many pairs (0 = all), whole pair sets drawn in an
    # order fixed by subset_seed (the last one cut), validation unchanged
    max_train_pairs: int = 0
    subset_seed: int = 0
    # synthetic pairs where the camera is further than this (m) from its 1.65 m above the
    # surface under it are dropped: where a generated drive returns to a place at another
    # height, the terrain of the other pass rises through the road (hybrid_vo.synth.checks)
    max_clearance_error: float = 0.15
    # worlds that only calibrate the covariance, never trained or validated on (whole unseen
    # worlds, as the test worlds are), every stride of pair_strides: per sequence of
    # synth_seqs, calib_windows windows of its real trajectory halfway between the training
    # windows (seeds calib_seed + w), and one world on its generated drive per seed of
    # calib_generated_seeds. None of them = calibrate on the validation pairs (the last
    # val_fraction of each training world)
    calib_windows: int = 0
    calib_seed: int = 40
    calib_generated_seeds: list = field(default_factory=list)


@dataclass
class LVOAugConfig:
    flip_prob: float = 0.5
    flow_noise_px: float = 0.1
    depth_pixel_noise: float = 0.05   # std of log inverse depth, smooth field per frame
    depth_scale_noise: float = 0.03   # std of a per-pair global log scale
    # std of a smooth log field shared by both frames (the learned depth's shape error, which
    # moves with the scene) and of an extra global log scale per frame; see depth_log_noise
    depth_common_field: float = 0.0
    depth_frame_scale_noise: float = 0.0
    # half-range of a per-pair log scale of the whole scene, uniform: both depths and the
    # translation label times exp(u), the flow and rotation unchanged (exact: a scene scaled
    # with its motion gives the same images). The depth noise above leaves the label alone and
    # so teaches the network to ignore the depth's scale; this teaches it to follow it
    scene_scale: float = 0.0


@dataclass
class LVOTrainConfig:
    seed: int = 0
    epochs: int = 100
    batch_size: int = 100
    lr: float = 1e-4
    lr_decay: float = 0.95
    # > 0: the learning-rate factor per 1 000 optimiser steps instead; the per-epoch factor is
    # then this ** (steps per epoch / 1000), so runs on pair sets of any size decay alike per
    # step (a learning curve whose points all end at the same low rate)
    lr_decay_per_1k_steps: float = 0.0
    betas: list = field(default_factory=lambda: [0.9, 0.999])
    weight_decay: float = 1e-5
    lambda_mean: float = 0.0          # extra L2 on (mu_x, mu_z) in m^2 (0 = paper's pure NLL)
    lambda_y: float = 100.0
    lambda_rot: float = 1.0
    grad_clip: float = 100.0
    sigma_warmup_steps: int = 200     # sigma floor falls from sigma_warmup_start to 5 mm
    sigma_warmup_start: float = 0.05  # metres
    bf16: bool = False                # bf16 autocast of the conv streams (+ channels_last)
    time_limit_min: float = 0.0
    threads: int = 2
    device: str = "cpu"
    # the covariance calibration (hybrid_vo.lvo.bivariate.calibrate) on the calibration worlds,
    # else the validation pairs (calibration_pairs):
    # median (squared residuals and NEES matched by their medians) or mean. The scale run's
    # 24 000-step L-VO(3D) read 6-dof NEES 7.36 mean / 5.17 median on the unseen test worlds
    # calibrated by the median (ideal 6 / 5.35), and 2.55 / 1.88 by the mean, whose
    # validation variances a few gross errors inflate (git show 3991067:docs/lvo.md)
    calibration: Literal["mean", "median"] = "median"
    ckpt_every: int = 1
    # also write last.pt every this many optimiser steps inside an epoch (a resumed run goes
    # on inside it); 0: at epoch ends only
    ckpt_every_steps: int = 500
    log_every: int = 10
    max_steps: int = 0                # 0 = no limit; otherwise stop after this many optimiser steps
    # start from these weights (an L-VO checkpoint such as the shipped lvo_3d.pt, of the same
    # architecture) instead of random ones: fine-tuning ("" = from scratch)
    init_weights: str = ""
    net: LVONetConfig = field(default_factory=LVONetConfig)
    data: LVODataConfig = field(default_factory=LVODataConfig)
    aug: LVOAugConfig = field(default_factory=LVOAugConfig)


def arch_from_config(cfg: LVOTrainConfig):
    from hybrid_vo.lvo.network import LVOArch

    return LVOArch(variant=cfg.net.variant, width=float(cfg.net.width),
                   input_size=tuple(cfg.data.size), depth_inputs=cfg.net.depth_inputs)


def load_train_config(path: str | Path | None = None, overrides: dict | None = None) -> LVOTrainConfig:
    return load_config(LVOTrainConfig, path, overrides)
