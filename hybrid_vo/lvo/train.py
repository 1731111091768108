"""Training recipe of L-VO (paper Sec. 4.2): typed config, cached data, augmentation, fit,
calibration of the covariance on validation residuals.

Full recipe (config defaults): Adam (0.9, 0.999), lr 1e-4 decayed by 0.95 per epoch, batch
100, 100 epochs, 320x96 inputs, L2 on the weights as Adam's (coupled) ``weight_decay`` (the
paper's lambda3 ||W||^2 has gradient 2 lambda3 W, i.e. weight_decay = 2 lambda3).

Augmentation, on cached flow + inverse depth (the images are gone by then):
* geometric: a horizontal mirror about the principal point column (u -> 2 cx - u, flow
  u -> -u) with mirrored labels (x -> -x, e_z -> -e_z, e_y -> -e_y): the only one of the
  paper's geometric augmentations that keeps the labels exact. Image translation shifts the
  principal point, image rotation mixes y into x (and needs fx = fy), and scaling the flow
  changes translation- and rotation-induced flow differently; a consistent version of those
  would need re-rendering, so they are not applied.
* scene scale (``scene_scale``): the whole scene and its motion scaled by one factor per pair
  (depths and translation times k, flow and rotation unchanged), which is exact and makes the
  metric scale of the translation follow the depth input rather than a speed prior.
* photometric: colour/brightness/gamma act on the images before flow; with cached flow they
  are replaced by perturbing the cached inputs: Gaussian flow noise (px) and a smooth
  multiplicative inverse-depth error (per-pixel field + a per-pair global scale), which also
  stands in for the errors of a learned depth network when training on ground-truth depth.

Deviations needed for stable/cheap training, all in the config: the association layer is run
once per cached pair and augmentation is applied after it (:class:`AssociatedPairs`); the
output biases start at the training means; the sigma of the bivariate Gaussian has a 5 mm
floor, raised to 5 cm and lowered linearly over the first ``sigma_warmup_steps`` steps
(without it the NLL spikes to 1e3-1e4 when sigma collapses early); ``bf16`` autocasts the
convolution streams (AMX on this CPU, ~3x faster), the regressors stay float32.

Run: ``hybrid-vo train lvo [--config YAML] [--out DIR] [--resume]``, or multi-process
``torchrun --nproc_per_node=N .venv/bin/hybrid-vo train lvo ...`` (DDP, gloo on CPU).
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from hybrid_vo.datasets.shared import cache_dir, shared_data_dir
from hybrid_vo.errors import InputError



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
    on real data only. Real KITTI clips in ``kitti_root`` (default the development data's kitti/, :func:`hybrid_vo.datasets.shared.shared_data_dir`) are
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
    # validation variances a few gross errors inflate (docs/lvo.md)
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


# -- data ------------------------------------------------------------------------------

def default_world_dir() -> Path:
    from hybrid_vo.synth.export import VERSION

    return cache_dir("lvo_worlds") / f"v{VERSION}"


def synthetic_world(seq: str, seed: int, size, n_frames: int | None, offset: int = 0,
                    world_dir: str | Path | None = None, progress: bool = True,
                    generated: bool = False, moving_cars: int = 0):
    """A synthetic world for ``seq`` opened as :class:`~hybrid_vo.datasets.kitti.KittiOdometry`
    (hybrid_vo.datasets.factory.open_synthetic_sequence; world_dir: its cache root, default
    the common synthetic cache).

    With the real KITTI pose file of ``seq`` (the development data's kitti/poses) the world follows
    frames ``offset .. offset + n_frames - 1`` of the real trajectory (rebased to start at the
    identity; that window is the world, opened whole); without it, frames 0..n_frames-1 (the
    id's default length when None) of the synth generator's KITTI-like drive of (seq, seed),
    which ``generated`` asks for whatever pose files exist. moving_cars: per 1000 frames.
    """
    from hybrid_vo.datasets.factory import open_synthetic_sequence
    from hybrid_vo.datasets.poses import read_kitti_poses

    size = (int(size[0]), int(size[1]))
    traj = shared_data_dir() / "kitti" / "poses" / f"{seq}.txt"
    if traj.is_file() and not generated:
        poses = read_kitti_poses(traj)
        n = len(poses) - offset if not n_frames else int(n_frames)
        if offset < 0 or offset + n > len(poses):
            raise InputError(f"frames {offset}..{offset + n - 1} are beyond the {len(poses)} poses", traj)
        return open_synthetic_sequence(seq, size=size, seed=seed, trajectory=poses[offset:offset + n],
                                       cache_dir=world_dir, progress=progress, reason=None,
                                       moving_cars=moving_cars)
    return open_synthetic_sequence(seq, frames=(0, int(n_frames)) if n_frames else None, size=size, seed=seed,
                                   cache_dir=world_dir, progress=progress, reason=None,
                                   moving_cars=moving_cars)


def trajectory_grade(poses: np.ndarray, span: int = 10) -> np.ndarray:
    """(N,) the trajectory's grade at each frame: |rise| / horizontal run over the next
    ``span`` frames (camera y is down), 0 where the camera moves less than 1 m."""
    t = np.asarray(poses)[:, :3, 3]
    g = np.zeros(len(t))
    if len(t) > span:
        d = t[span:] - t[:-span]
        run = np.linalg.norm(d[:, [0, 2]], axis=1)
        g[:-span] = np.where(run > 1.0, np.abs(d[:, 1]) / np.maximum(run, 1e-9), 0.0)
    return g


def window_offsets(seq: str, n_windows: int, n_frames: int, max_grade: float = 0.15) -> list[int]:
    """``n_windows`` start frames spread evenly over the real trajectory of ``seq``, over the
    windows whose grade stays within ``max_grade`` (the synthetic world's road follows the
    trajectory, but its terrain grid rises through the road on steeper climbs: the start of
    KITTI 08 climbs 23 %, and a world along it shows a grass wall an arm's length ahead)."""
    traj = shared_data_dir() / "kitti" / "poses" / f"{seq}.txt"
    if not traj.is_file() or not n_frames:
        return [0] * max(1, n_windows)
    from hybrid_vo.datasets.poses import read_kitti_poses

    steep = trajectory_grade(read_kitti_poses(traj)) > max_grade
    last = max(0, len(steep) - n_frames)
    clean = [a for a in range(last + 1) if not steep[a:a + n_frames].any()]
    if not clean:
        raise InputError(f"no {n_frames}-frame window of the trajectory stays within a {max_grade:.0%} grade", traj)
    if n_windows <= 1:
        return [clean[0]]
    return [clean[int(round(x))] for x in np.linspace(0, len(clean) - 1, n_windows)]


def cache_synthetic(seq: str, seed: int, cfg: LVODataConfig, cache: Path, offset: int = 0,
                    progress=True, generated: bool = False, stride: int = 1):
    """Pairs of one training world (stride-``stride`` pairs); an existing pair cache is used as
    it is (the world is neither opened nor re-rendered). Its name holds the renderer version
    and, for predicted depth, the depth weights' hash, so a new world or depth network makes a
    new cache."""
    from hybrid_vo.lvo.data import build_pair_cache, depth_tag, load_pair_cache
    from hybrid_vo.synth.export import VERSION

    def name(n):
        kind = "g" if generated else "o"
        extra = (f"_m{cfg.moving_cars}" if cfg.moving_cars else "") + (f"_k{stride}" if stride != 1 else "")
        return (f"synth_v{VERSION}_{seq}_{kind}{offset}_s{seed}_n{n}{extra}_{cfg.flow}_{depth_tag(cfg.depth)}_"
                f"{cfg.size[0]}x{cfg.size[1]}.npz")

    if cfg.synth_frames and (cache / name(cfg.synth_frames)).is_file():
        return load_pair_cache(cache / name(cfg.synth_frames))
    s = synthetic_world(seq, seed, cfg.size, cfg.synth_frames or None, offset, progress=progress,
                        generated=generated, moving_cars=cfg.moving_cars)
    path = cache / name(len(s))
    build_pair_cache(s, path, flow=cfg.flow, depth=cfg.depth, stride=stride,
                     extra_meta={"seed": seed, "offset": offset, "generated": generated,
                                 "moving_cars": cfg.moving_cars, "stride": stride}, progress=progress)
    ps = load_pair_cache(path)
    world_clearance(ps, s)
    return ps


def world_clearance(ps, seq=None) -> np.ndarray:
    """(N,) the camera's height above the surface under it in each cached frame of a synthetic
    world (:func:`hybrid_vo.synth.checks.camera_clearance` of its ground-truth depth), cached
    beside the pair file; ``seq``: the world (opened again from the cache when None)."""
    from hybrid_vo.lvo.data import side_array
    from hybrid_vo.synth.checks import camera_clearance

    def compute():
        world = seq
        if world is None:
            m = ps.meta
            world = synthetic_world(m["sequence"], m["seed"], m["size"], m["n_frames"], m["offset"],
                                    progress=False, generated=m.get("generated", False),
                                    moving_cars=m.get("moving_cars", 0))
        k = int(ps.meta.get("stride", 1))
        return np.array([camera_clearance(world.depth(i), world.intrinsics) for i in range(0, len(world), k)])

    return side_array(ps, "clearance", compute)


def synthetic_worlds(d: LVODataConfig, train_seqs) -> list[dict]:
    """The training worlds of a data config: for each sequence of ``d.synth_seqs`` (default
    ``train_seqs``) ``d.synth_windows`` windows of its real trajectory (seeds synth_seed + w)
    and one world on its generated drive per seed of ``d.generated_seeds``; each with every
    stride of ``d.pair_strides``. Items: {seq, seed, offset, generated, stride}."""
    out = []
    if d.synth_windows <= 0 and not d.generated_seeds:
        return out
    for seq in (list(d.synth_seqs) or list(train_seqs)):
        worlds = [(d.synth_seed + w, off, False) for w, off in
                  enumerate(window_offsets(seq, d.synth_windows, d.synth_frames))] if d.synth_windows > 0 else []
        worlds += [(int(sd), 0, True) for sd in d.generated_seeds]
        for seed, off, gen in worlds:
            for k in d.pair_strides:
                out.append({"seq": seq, "seed": seed, "offset": off, "generated": gen, "stride": int(k)})
    return out


def real_kitti_sets(cfg: LVODataConfig, seqs, cache: Path, log=print):
    """Cached pair sets of the real KITTI clips (colour camera 2 with SGBM depth; the grey
    sequence 01 uses cameras 0/1)."""
    from hybrid_vo.datasets.kitti import KittiOdometry
    from hybrid_vo.lvo.data import build_pair_cache, load_pair_cache

    root = Path(cfg.kitti_root) if cfg.kitti_root else shared_data_dir() / "kitti"
    if not (root / "sequences").is_dir():
        log(f"lvo data: no real KITTI clips at {root}; training on synthetic data only")
        return []
    out = []
    for seq in seqs:
        d = root / "sequences" / seq
        if not d.is_dir():
            continue
        cam = 0 if (d / "image_0").is_dir() and len(list((d / "image_0").glob("*.png"))) > \
            len(list((d / "image_2").glob("*.png"))) else 2
        s = KittiOdometry(root, seq, camera=cam, size=tuple(cfg.size))
        if s.poses is None or s.stereo is None or len(s) < 2:
            continue
        path = cache / f"kitti_{seq}_c{cam}_n{len(s)}_dis_sgbm_{cfg.size[0]}x{cfg.size[1]}.npz"
        # real clips have no ground-truth flow: DIS whatever the synthetic flow source
        build_pair_cache(s, path, flow="dis", depth="sgbm", extra_meta={"camera": cam})
        out.append(load_pair_cache(path))
    return out


def real_entry_sets(cfg: LVODataConfig, entries, cache: Path, log=print, progress: bool = True):
    """Cached pair sets of the KITTI entries ("SEQ/CAMERA" or "SEQ/CAMERA/A:B") of
    ``cfg.kitti_root`` with ``cfg.real_flow`` flow and ``cfg.real_depth`` depth (the pipeline's
    own front end with ``predicted``). A sequence without poses (or, for SGBM depth, without
    a right camera) cannot be trained on: it is skipped and said so."""
    from hybrid_vo.frontend.depth_train import open_entry
    from hybrid_vo.lvo.data import build_pair_cache, depth_tag, load_pair_cache

    if cfg.real_depth not in ("sgbm", "predicted"):
        raise InputError(f"lvo: data.real_depth must be sgbm or predicted, got {cfg.real_depth!r}")
    root = Path(cfg.kitti_root) if cfg.kitti_root else shared_data_dir() / "kitti"
    tag = depth_tag(cfg.real_depth, cfg.depth_weights or None)
    # the meta keeps the tag these caches always had: the bare source name unless other
    # weights than the shipped ones run (the file name carries the digest either way)
    meta_tag = tag if cfg.depth_weights else cfg.real_depth
    out = []
    for e in entries:
        s = open_entry(root, e, cfg.size)
        if s.poses is None:
            log(f"lvo data: {e}: no ground-truth poses ({root / 'poses' / (s.name + '.txt')}): "
                "it cannot be trained on for L-VO; skipped")
            continue
        if cfg.real_depth == "sgbm" and s.stereo is None:
            log(f"lvo data: {e}: no right camera for SGBM depth; skipped")
            continue
        if len(s) < 2:
            log(f"lvo data: {e}: {len(s)} frame(s), no pair; skipped")
            continue
        a, b = int(s.frame_ids[0]), int(s.frame_ids[-1])
        path = cache / (f"kitti_{s.name}_c{s.camera}_f{a}-{b}_{cfg.real_flow}_{tag}_"
                        f"{cfg.size[0]}x{cfg.size[1]}.npz")
        build_pair_cache(s, path, flow=cfg.real_flow, depth=cfg.real_depth,
                         depth_weights=cfg.depth_weights or None, meta_depth=meta_tag,
                         extra_meta={"camera": s.camera, "root": str(root)}, progress=progress)
        out.append(load_pair_cache(path))
    return out


def build_datasets(cfg: LVOTrainConfig, log=print):
    """(train AssociatedPairs, val AssociatedPairs, description) from the config. Each pair set
    is cached, associated (``data.depth_input``) into a memory map beside its cache file and
    let go, so no pair is held in memory."""
    from tqdm import tqdm

    from hybrid_vo.lvo.data import SPLITS, associated_inputs, split_train_val

    d = cfg.data
    if d.split not in SPLITS:
        raise InputError(f"lvo: split must be one of {sorted(SPLITS)}, got {d.split!r}")
    train_seqs, _ = SPLITS[d.split]
    cache = Path(d.cache_dir) if d.cache_dir else default_cache_dir()
    train_parts, val_parts, desc = [], [], []

    def add(ps, parts_idx, what):
        x = associated_inputs(ps, d.depth_input)
        for parts, idx in parts_idx:
            parts.append(AssociatedPart.of(ps, idx, x))
        desc.append(what)

    worlds = synthetic_worlds(d, train_seqs)
    for w in tqdm(worlds, desc="lvo worlds", disable=len(worlds) < 4):
        ps, keep = _cached_world(w, d, cache, progress=len(worlds) < 4)
        tr, va = split_train_val(ps, d.val_fraction)
        tr_idx, va_idx = tr.idx[keep[tr.idx]], va.idx[keep[va.idx]]
        dropped = len(tr.idx) + len(va.idx) - len(tr_idx) - len(va_idx)
        add(ps, [(train_parts, tr_idx), (val_parts, va_idx)],
            f"{_world_name(w, d)}: {len(tr_idx)} train + {len(va_idx)} val pairs"
            + (f" ({dropped} dropped: the camera is not at its height above the surface under it)" if dropped else ""))
    if d.real_kitti and d.real_seqs:
        for ps in real_entry_sets(d, d.real_seqs, cache, log):
            add(ps, [(train_parts, np.arange(len(ps)))],
                f"real KITTI {ps.name} camera {ps.meta['camera']} frames {ps.meta['frames'][0]}-"
                f"{ps.meta['frames'][1]} ({ps.meta['flow']} flow, {ps.meta['depth']} depth): {len(ps)} train pairs")
    elif d.real_kitti:
        for ps in real_kitti_sets(d, train_seqs, cache, log):
            add(ps, [(train_parts, np.arange(len(ps)))],
                f"real KITTI {ps.name} ({ps.meta['source']}, SGBM depth): {len(ps)} pairs")
    if d.real_val:
        for ps in real_entry_sets(d, d.real_val, cache, log):
            add(ps, [(val_parts, np.arange(len(ps)))],
                f"real KITTI {ps.name} camera {ps.meta['camera']} frames {ps.meta['frames'][0]}-"
                f"{ps.meta['frames'][1]}: {len(ps)} val pairs")
    if d.max_train_pairs > 0:
        train_parts = subset_parts(train_parts, d.max_train_pairs, d.subset_seed)
        desc.append(f"subset: {sum(len(p.idx) for p in train_parts)} training pairs of "
                    f"{len(train_parts)} pair sets (max_train_pairs {d.max_train_pairs}, seed {d.subset_seed})")
    for line in desc:
        log("lvo data: " + line)
    return AssociatedPairs(train_parts), AssociatedPairs(val_parts), desc


def _world_name(w: dict, d: LVODataConfig) -> str:
    """'synthetic 00 frames 117+420 seed 40 stride 2' for an item of :func:`synthetic_worlds`."""
    what = "generated drive" if w["generated"] else f"frames {w['offset']}+{d.synth_frames}"
    return f"synthetic {w['seq']} {what} seed {w['seed']}" + (f" stride {w['stride']}" if w["stride"] != 1 else "")


def _cached_world(w: dict, d: LVODataConfig, cache: Path, progress: bool):
    """(PairSet, (N,) bool pairs to keep) of one item of :func:`synthetic_worlds`."""
    ps = cache_synthetic(w["seq"], w["seed"], d, cache, w["offset"], generated=w["generated"],
                         stride=w["stride"], progress=progress)
    return ps, clear_pairs(world_clearance(ps), d.max_clearance_error)


def calibration_offsets(seq: str, d: LVODataConfig) -> list[int]:
    """Start frames of ``d.calib_windows`` calibration windows of ``seq``'s trajectory: halfway
    between consecutive training windows (:func:`window_offsets`), spread over those gaps."""
    if d.calib_windows <= 0:
        return []
    n = max(d.synth_windows, 1)
    if n == 1:
        return window_offsets(seq, 2, d.synth_frames)[1:] * d.calib_windows
    mids = window_offsets(seq, 2 * n - 1, d.synth_frames)[1::2]
    pick = np.linspace(0, len(mids) - 1, d.calib_windows).round().astype(int)
    return [mids[i] for i in pick]


def calibration_worlds(d: LVODataConfig, train_seqs) -> list[dict]:
    """The calibration worlds of ``d`` (``calib_windows``, ``calib_generated_seeds``; items as
    :func:`synthetic_worlds`); InputError when one of their seeds also makes a training world."""
    win_seeds = [d.calib_seed + w for w in range(max(d.calib_windows, 0))]
    gen_seeds = sorted({int(s) for s in d.calib_generated_seeds})
    used = {int(s) for s in d.generated_seeds} | set(range(d.synth_seed, d.synth_seed + max(d.synth_windows, 0)))
    clash = sorted(used & (set(win_seeds) | set(gen_seeds)))
    if clash:
        raise InputError(f"lvo: calibration world seeds {clash} also make training worlds "
                         f"(generated_seeds {list(d.generated_seeds)}, window seeds from {d.synth_seed})")
    out = []
    for seq in (list(d.synth_seqs) or list(train_seqs)):
        worlds = [(sd, off, False) for sd, off in zip(win_seeds, calibration_offsets(seq, d))]
        worlds += [(sd, 0, True) for sd in gen_seeds]
        out += [{"seq": seq, "seed": sd, "offset": off, "generated": gen, "stride": int(k)}
                for sd, off, gen in worlds for k in d.pair_strides]
    return out


def build_calibration_pairs(cfg: LVOTrainConfig, log=print):
    """AssociatedPairs of the calibration worlds (:func:`calibration_worlds`), or None when the
    config names none; cached like the training worlds."""
    from tqdm import tqdm

    from hybrid_vo.lvo.data import SPLITS, associated_inputs

    d = cfg.data
    worlds = calibration_worlds(d, SPLITS[d.split][0])
    if not worlds:
        return None
    cache = Path(d.cache_dir) if d.cache_dir else default_cache_dir()
    parts = []
    for w in tqdm(worlds, desc="lvo calibration worlds", disable=len(worlds) < 4):
        ps, keep = _cached_world(w, d, cache, progress=len(worlds) < 4)
        parts.append(AssociatedPart.of(ps, np.flatnonzero(keep), associated_inputs(ps, d.depth_input)))
        log(f"lvo data: calibration world: {_world_name(w, d)}: {int(keep.sum())} pairs")
    return AssociatedPairs(parts)


def calibration_what(d: LVODataConfig) -> str:
    parts = ([f"{d.calib_windows} trajectory windows a sequence, seeds from {d.calib_seed}"] if d.calib_windows > 0 else []) \
        + ([f"generated drives, seeds {list(d.calib_generated_seeds)}"] if d.calib_generated_seeds else [])
    return "calibration worlds (" + "; ".join(parts) + ")"


def calibration_pairs(cfg: LVOTrainConfig, val_ds=None, train_ds=None, log=print):
    """(pairs, what) the covariance is calibrated on: the calibration worlds when the config
    names them, else the validation pairs, else (no validation) the training pairs; the
    datasets are built from ``cfg`` when not given."""
    cal_ds = build_calibration_pairs(cfg, log)
    if cal_ds is not None and len(cal_ds):
        return cal_ds, calibration_what(cfg.data)
    if val_ds is None:
        train_ds, val_ds, _ = build_datasets(cfg, lambda *_: None)
    if len(val_ds):
        return val_ds, "validation pairs"
    return train_ds, "training pairs (no validation pairs)"


def clear_pairs(clearance: np.ndarray, max_error: float) -> np.ndarray:
    """(N-1,) bool: pairs whose two frames both have the camera within ``max_error`` m of its
    height above the surface under it (a world defect, or a car close ahead, otherwise)."""
    from hybrid_vo.synth.trajectory import CAMERA_HEIGHT_M

    ok = np.abs(np.asarray(clearance) - CAMERA_HEIGHT_M) <= max_error
    return ok[:-1] & ok[1:]


def subset_parts(parts: list, n: int, seed: int = 0) -> list:
    """Whole parts in a seeded random order until ``n`` pairs (the last part cut to fit):
    neighbouring frames stay together, so a smaller set is fewer scenes, not sparser ones."""
    order = np.random.default_rng(seed).permutation(len(parts))
    out, left = [], int(n)
    for j in order:
        if left <= 0:
            break
        p = parts[j]
        out.append(p if len(p.idx) <= left else dataclasses.replace(p, idx=p.idx[:left]))
        left -= len(out[-1].idx)
    return out


# -- augmentation (batch level, torch) ---------------------------------------------------

def mirror_about_cx(x, cx):
    """Mirror (B, C, H, W) maps about the column u = cx (per sample), bilinear, border."""
    import torch
    import torch.nn.functional as F

    B, _, H, W = x.shape
    u = torch.arange(W, dtype=x.dtype, device=x.device)
    src = 2.0 * cx.to(x.dtype)[:, None] - u[None]                      # (B, W)
    gx = (2.0 * src / (W - 1) - 1.0)[:, None, :].expand(B, H, W)
    gy = torch.linspace(-1, 1, H, dtype=x.dtype, device=x.device)[None, :, None].expand(B, H, W)
    return F.grid_sample(x, torch.stack([gx, gy], -1), mode="bilinear", padding_mode="border",
                         align_corners=True)


def mirror_depth_about_cx(d, cx):
    """Mirror inverse depth keeping invalid (0) pixels invalid (nearest on the mask)."""
    import torch

    m = (d > 0).to(d.dtype)
    num = mirror_about_cx(torch.cat([d * m, m], 1), cx)
    return torch.where(num[:, 1:] > 0.999, num[:, :1] / num[:, 1:].clamp_min(1e-6), torch.zeros_like(d))


def depth_log_noise(B: int, H: int, W: int, aug: LVOAugConfig, gen=None):
    """(n_k, n_k1), each (B, 1, H, W): the log errors the depth augmentation multiplies the
    inverse depths of frames k and k+1 by (None: no depth noise). Shared by both frames: a
    global scale (``depth_scale_noise``) and a smooth field (``depth_common_field``: the
    learned depth's shape error, which follows the scene); per frame: a smooth field
    (``depth_pixel_noise``) and a global scale (``depth_frame_scale_noise``). Smooth fields
    are Gaussian on a 16 px grid, bilinearly upsampled."""
    import torch
    import torch.nn.functional as F

    if not (aug.depth_pixel_noise > 0 or aug.depth_scale_noise > 0 or aug.depth_common_field > 0
            or aug.depth_frame_scale_noise > 0):
        return None

    def field(std):
        low = torch.randn(B, 1, max(2, H // 16), max(2, W // 16), generator=gen)
        return std * F.interpolate(low, size=(H, W), mode="bilinear", align_corners=False)

    g = aug.depth_scale_noise * torch.randn(B, 1, 1, 1, generator=gen)
    if aug.depth_common_field > 0:
        g = g + field(aug.depth_common_field)
    n = [g + field(aug.depth_pixel_noise), g + field(aug.depth_pixel_noise)]
    if aug.depth_frame_scale_noise > 0:
        n = [x + aug.depth_frame_scale_noise * torch.randn(B, 1, 1, 1, generator=gen) for x in n]
    return n[0], n[1]


def scene_scale_factors(B: int, aug: LVOAugConfig, gen=None):
    """(B,) factors k of the scene-scale augmentation (depth and translation times k), or None
    when ``aug.scene_scale`` is 0; log k uniform in [-scene_scale, scene_scale]."""
    import torch

    if not aug.scene_scale > 0:
        return None
    return torch.exp(aug.scene_scale * (2.0 * torch.rand(B, generator=gen) - 1.0))


def augment_batch(batch: dict, aug: LVOAugConfig, gen=None) -> dict:
    """Label-consistent mirror + input noise (see the module docstring). Returns a new dict."""
    import torch
    import torch.nn.functional as F

    flow, dk, dk1 = batch["flow"].clone(), batch["invd_k"].clone(), batch["invd_k1"].clone()
    t, e = batch["t"].clone(), batch["euler"].clone()
    B, _, H, W = flow.shape
    flip = torch.rand(B, generator=gen) < aug.flip_prob
    if flip.any():
        cx = batch["cx"][flip]
        f = mirror_about_cx(flow[flip], cx)
        f[:, 0] = -f[:, 0]
        flow[flip] = f
        dk[flip] = mirror_depth_about_cx(dk[flip], cx)
        dk1[flip] = mirror_depth_about_cx(dk1[flip], cx)
        t[flip, 0] = -t[flip, 0]
        e[flip, 0] = -e[flip, 0]
        e[flip, 1] = -e[flip, 1]
    if aug.flow_noise_px > 0:
        flow = flow + aug.flow_noise_px * torch.randn(flow.shape, generator=gen)
    noise = depth_log_noise(B, H, W, aug, gen)
    if noise is not None:
        dk = dk * torch.exp(noise[0])
        dk1 = dk1 * torch.exp(noise[1])
    k = scene_scale_factors(B, aug, gen)
    if k is not None:  # inverse depths divide by k, the translation multiplies
        dk, dk1 = dk / k.view(B, 1, 1, 1).to(dk.dtype), dk1 / k.view(B, 1, 1, 1).to(dk1.dtype)
        t = t * k.view(B, 1).to(t.dtype)
    return {**batch, "flow": flow, "invd_k": dk, "invd_k1": dk1, "t": t, "euler": e}


# -- associated pairs: the association layer run once, augmentation applied after it ----

@dataclass
class AssociatedPart:
    """Pairs ``idx`` of one pair set's associated inputs ``x`` ((N, 4, H, W) float16, a
    memory map or an array; :func:`hybrid_vo.lvo.data.associated_inputs`), their labels t,
    euler (N, 3) and the principal point column cx (px)."""

    x: np.ndarray
    idx: np.ndarray
    t: np.ndarray
    euler: np.ndarray
    cx: float

    @classmethod
    def of(cls, ps, idx, x) -> "AssociatedPart":
        return cls(x, np.asarray(idx, np.int64), ps.t, ps.euler, float(ps.meta["intrinsics"][2]))


class AssociatedPairs:
    """The 3D flow of every pair computed once (float16, (4, H, W) = u, v, F_Z, D_k per
    pair), so a training step skips the association; :func:`augment_associated` perturbs it.
    Built from :class:`AssociatedPart` s (memory-mapped: the pairs stay on disk) or, with
    :meth:`from_dataset`, in memory from a :class:`~hybrid_vo.lvo.data.PairDataset`.

    Inverse-depth noise after association: with D_k' = D_k e^{n0}, D_{k+1}' = D_{k+1} e^{n1}
    and W = D_{k+1}(p + F_XY) = F_Z + D_k, F_Z' = W e^{n1} - D_k e^{n0}, exact for associated
    pixels when the smooth field n1 is read at p instead of p + F_XY (fields vary over ~16 px).
    """

    def __init__(self, parts: list[AssociatedPart]):
        self.parts = [p for p in parts if len(p.idx)]
        self._offsets = np.cumsum([0] + [len(p.idx) for p in self.parts])

    @classmethod
    def from_dataset(cls, ds, depth_input: str = "raw", to_disk: bool = False,
                     progress: bool = True) -> "AssociatedPairs":
        """The pairs of a PairDataset (``to_disk``: memory-mapped beside their cache files)."""
        from tqdm import tqdm

        from hybrid_vo.lvo.data import associated_inputs

        parts = [AssociatedPart.of(v.ps, v.idx, associated_inputs(v.ps, depth_input, to_disk=to_disk))
                 for v in tqdm(ds.parts, desc="associate", disable=not progress, leave=False)]
        return cls(parts)

    def __len__(self) -> int:
        return int(self._offsets[-1])

    def __getitem__(self, i: int) -> dict:
        import torch

        j = int(np.searchsorted(self._offsets, int(i), side="right") - 1)
        p = self.parts[j]
        k = int(p.idx[int(i) - self._offsets[j]])
        return {"x": torch.from_numpy(np.asarray(p.x[k], dtype=np.float32)),
                "t": torch.from_numpy(p.t[k].astype(np.float32)),
                "euler": torch.from_numpy(p.euler[k].astype(np.float32)),
                "cx": torch.tensor(p.cx, dtype=torch.float32)}


def augment_associated(batch: dict, aug: LVOAugConfig, gen=None) -> dict:
    """Mirror about cx (labels mirrored) and input noise on associated batches ("x" =
    (B, 4, H, W) u, v, F_Z, D_k); same model as :func:`augment_batch`."""
    import torch
    import torch.nn.functional as F

    x, t, e = batch["x"].clone(), batch["t"].clone(), batch["euler"].clone()
    B, _, H, W = x.shape
    flip = torch.rand(B, generator=gen) < aug.flip_prob
    if flip.any():
        xf = mirror_about_cx(x[flip], batch["cx"][flip])
        xf[:, 0] = -xf[:, 0]
        x[flip] = xf
        t[flip, 0] = -t[flip, 0]
        e[flip, 0] = -e[flip, 0]
        e[flip, 1] = -e[flip, 1]
    if aug.flow_noise_px > 0:
        x[:, :2] += aug.flow_noise_px * torch.randn((B, 2, H, W), generator=gen)
    noise = depth_log_noise(B, H, W, aug, gen)
    if noise is not None:
        dk, fz = x[:, 3:4], x[:, 2:3]
        s0, s1 = torch.exp(noise[0]), torch.exp(noise[1])
        x[:, 2:3] = (fz + dk) * s1 - dk * s0
        x[:, 3:4] = dk * s0
    k = scene_scale_factors(B, aug, gen)
    if k is not None:  # F_Z and D_k are inverse depths: both divide by k
        x[:, 2:4] = x[:, 2:4] / k.view(B, 1, 1, 1).to(x.dtype)
        t = t * k.view(B, 1).to(t.dtype)
    return {**batch, "x": x, "t": t, "euler": e}


def forward_associated(model, batch: dict, device="cpu"):
    """Network outputs for an associated batch (at the network's input size)."""
    import torch

    from hybrid_vo.lvo.network import normalise_inputs
    from hybrid_vo.training.checkpoint import unwrap

    net = unwrap(model)
    x = batch["x"].to(device)
    flow_in, depth_in = normalise_inputs(x[:, :3], x[:, 3:4], net.arch)
    if getattr(net, "conv_bf16", False):
        cl = torch.channels_last
        flow_in = flow_in.contiguous(memory_format=cl)
        depth_in = None if depth_in is None else depth_in.contiguous(memory_format=cl)
    return model(flow_in, depth_in)


# -- steps -----------------------------------------------------------------------------

def forward_batch(model, batch: dict, device="cpu"):
    """Network outputs (trans (B, 6), rot_deg (B, 3)) for a batch of raw pairs."""
    from hybrid_vo.lvo.predictor import prepare_inputs
    from hybrid_vo.training.checkpoint import unwrap

    arch = unwrap(model).arch
    flow_in, depth_in, _ = prepare_inputs(batch["flow"].to(device), batch["invd_k"].to(device),
                                          batch["invd_k1"].to(device), arch)
    if getattr(unwrap(model), "conv_bf16", False):
        import torch

        cl = torch.channels_last
        flow_in = flow_in.contiguous(memory_format=cl)
        depth_in = None if depth_in is None else depth_in.contiguous(memory_format=cl)
    return model(flow_in, depth_in)


def predict_dataset(model, ds, batch_size: int = 64, device="cpu"):
    """(trans (N, 6), euler_pred rad (N, 3), t_gt (N, 3), euler_gt (N, 3)) without augmentation."""
    import torch
    from torch.utils.data import DataLoader

    outs = {"trans": [], "rot": [], "t": [], "e": []}
    model.eval()
    with torch.no_grad():
        for b in DataLoader(ds, batch_size=batch_size, shuffle=False):
            tr, rot = (forward_associated if "x" in b else forward_batch)(model, b, device)
            outs["trans"].append(tr.double().cpu().numpy())
            outs["rot"].append(np.deg2rad(rot.double().cpu().numpy()))
            outs["t"].append(b["t"].double().numpy())
            outs["e"].append(b["euler"].double().numpy())
    return tuple(np.concatenate(outs[k]) for k in ("trans", "rot", "t", "e"))


def val_metrics(trans, rot, t_gt, e_gt, calib=None) -> dict:
    """Validation numbers: NLL, RMS errors, NEES (2-dof x/z; 6-dof with a calibration)."""
    import torch

    from hybrid_vo.lvo.bivariate import bivariate_nll, xz_nees

    nll = float(bivariate_nll(torch.from_numpy(trans), torch.from_numpy(t_gt[:, [0, 2]])).mean())
    m = {"nll": nll,
         "rmse_x": float(np.sqrt(np.mean((trans[:, 0] - t_gt[:, 0]) ** 2))),
         "rmse_z": float(np.sqrt(np.mean((trans[:, 1] - t_gt[:, 2]) ** 2))),
         "rmse_y": float(np.sqrt(np.mean((trans[:, 5] - t_gt[:, 1]) ** 2))),
         "rmse_rot_deg": float(np.rad2deg(np.sqrt(np.mean(np.sum((rot - e_gt) ** 2, 1))))),
         "nees_xz_uncal": float(np.mean(xz_nees(trans, t_gt[:, [0, 2]])))}
    if calib is not None:
        m.update(nees6(trans, rot, t_gt, e_gt, calib))
    return m


def nees6(trans, rot, t_gt, e_gt, calib) -> dict:
    """Mean 6-dof NEES (should be ~6) and 2-dof x/z NEES (~2) under ``calib``."""
    from hybrid_vo.geometry.se3 import pose_from_xyz_euler
    from hybrid_vo.lvo.bivariate import nees, pose_covariance, xz_nees

    t_pred = np.stack([trans[:, 0], trans[:, 5], trans[:, 1]], 1)
    T_est = pose_from_xyz_euler(t_pred, rot)
    T_gt = pose_from_xyz_euler(t_gt, e_gt)
    covs = np.stack([pose_covariance(trans[i], rot[i], T_est[i, :3, :3], calib) for i in range(len(trans))])
    n6 = nees(T_est, covs, T_gt)
    return {"nees6_mean": float(np.mean(n6)), "nees6_median": float(np.median(n6)),
            "nees_xz": float(np.mean(xz_nees(trans, t_gt[:, [0, 2]], calib.sxz_scale)))}


def sigma_floor(step: int, cfg: LVOTrainConfig) -> float | None:
    """log-sigma lower bound at ``step``: linear from log(sigma_warmup_start) to the
    permanent floor over ``sigma_warmup_steps`` steps (None afterwards)."""
    from hybrid_vo.lvo.bivariate import LOG_SIGMA_MIN

    if cfg.sigma_warmup_steps <= 0 or step >= cfg.sigma_warmup_steps:
        return None
    a = step / cfg.sigma_warmup_steps
    return (1 - a) * float(np.log(cfg.sigma_warmup_start)) + a * LOG_SIGMA_MIN


def init_output_biases(net, ds) -> None:
    """Start the regressors at the training means of z, y and the Euler angles (the last
    layers are initialised near zero, so the first predictions are these means)."""
    import torch

    labels = [(p.ps.t, p.ps.euler) if hasattr(p, "ps") else (p.t, p.euler) for p in ds.parts]
    t = np.concatenate([a[p.idx] for (a, _), p in zip(labels, ds.parts)]) if len(ds) else np.zeros((1, 3))
    e = np.concatenate([b[p.idx] for (_, b), p in zip(labels, ds.parts)]) if len(ds) else np.zeros((1, 3))
    with torch.no_grad():
        net.trans_head[-1].bias[1] = float(t[:, 2].mean())
        net.trans_head[-1].bias[5] = float(t[:, 1].mean())
        net.rot_head[-1].bias[:] = torch.from_numpy(np.rad2deg(e.mean(0))).float()


def train_lvo(cfg: LVOTrainConfig, out_dir: str | Path, resume: bool = False, log=print,
              ship_to: str | Path | None = None) -> dict:
    """Build data, train, calibrate; writes ``out_dir/lvo_<variant>.pt`` (+ last/best.pt,
    losses.csv, history.json, summary.json). Returns the summary dict (empty off rank 0)."""
    import torch

    from hybrid_vo.lvo.predictor import lvo_arch_dict
    from hybrid_vo.training.distributed import cleanup_distributed, init_distributed, make_loader
    from hybrid_vo.training.loop import fit
    from hybrid_vo.training.seeding import seed_everything

    out = Path(out_dir)
    torch.set_num_threads(max(1, int(cfg.threads)))
    ctx = init_distributed(cfg.device)
    seed_everything(cfg.seed + ctx.rank, deterministic=False)
    arch = arch_from_config(cfg)
    train_ds, val_ds, desc = build_datasets(cfg, log if ctx.is_main else (lambda *_: None))
    if len(train_ds) == 0:
        raise InputError("lvo: no training pairs (check the split and data sources)")
    W, H = arch.input_size
    first = train_ds[0]["x" if isinstance(train_ds, AssociatedPairs) else "flow"]
    if tuple(first.shape[-2:]) != (H, W):
        raise InputError(f"lvo: cached pairs are {first.shape[-1]}x{first.shape[-2]}, the network takes {W}x{H}")
    model = _build_model(cfg, arch, train_ds, resume, ctx, log)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, betas=tuple(cfg.betas),
                           weight_decay=cfg.weight_decay)
    train_assoc = train_ds if isinstance(train_ds, AssociatedPairs) else \
        AssociatedPairs.from_dataset(train_ds, cfg.data.depth_input, progress=ctx.is_main)
    loader = make_loader(train_assoc, cfg.batch_size, ctx, shuffle=True, seed=cfg.seed)
    gamma = epoch_lr_factor(cfg, len(loader))
    resumed = _resumed_extra(out) if resume else {}   # the checkpoint is read once here
    _check_resumed_decay(resumed, gamma, out)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=1, gamma=gamma)
    step_fn, val_fn = _objective(cfg, val_ds, ctx, int(resumed.get("step", 0)))
    t0 = time.time()
    res = fit(model, opt, loader, step_fn, epochs=cfg.epochs, out_dir=out, arch=lvo_arch_dict(arch),
              config=dataclasses.asdict(cfg), ctx=ctx, val_fn=val_fn if len(val_ds) else None,
              val_key="loss", scheduler=sched, resume=resume, ckpt_every=cfg.ckpt_every,
              ckpt_every_steps=cfg.ckpt_every_steps or None,
              log_every=cfg.log_every,
              time_limit_s=cfg.time_limit_min * 60 if cfg.time_limit_min > 0 else None,
              max_steps=cfg.max_steps if cfg.max_steps > 0 else None,
              grad_clip=cfg.grad_clip or None, desc=f"lvo-{arch.variant}")
    summary = {}
    if ctx.is_main:
        summary = _calibrate_and_export(cfg, model, train_ds, val_ds, desc, res, t0,
                                        out, ship_to, ctx, log)
    cleanup_distributed()
    return summary


def epoch_lr_factor(cfg: LVOTrainConfig, steps_per_epoch: int) -> float:
    """The learning-rate factor applied after each epoch: ``cfg.lr_decay``, or with
    ``cfg.lr_decay_per_1k_steps`` > 0 that factor per 1 000 steps over an epoch of
    ``steps_per_epoch`` optimiser steps."""
    if cfg.lr_decay_per_1k_steps > 0:
        return float(cfg.lr_decay_per_1k_steps) ** (max(int(steps_per_epoch), 1) / 1000.0)
    return float(cfg.lr_decay)


def _check_resumed_decay(resumed: dict, gamma: float, out: Path) -> None:
    """A resumed run keeps the learning-rate factor its checkpoint was written with (the
    scheduler's state in ``resumed``, :func:`_resumed_extra`, holds it): refuse another one
    rather than ignore it."""
    saved = (resumed.get("scheduler") or {}).get("gamma")
    if saved is not None and not np.isclose(float(saved), gamma, rtol=1e-9, atol=0.0):
        raise InputError(f"the run was trained with a learning-rate factor of {float(saved):.6g} per epoch and "
                         f"this config asks for {gamma:.6g}; resume with the run's lr_decay / "
                         "lr_decay_per_1k_steps, or train into a new --out", Path(out) / "last.pt")


def _build_model(cfg: LVOTrainConfig, arch, train_ds, resume: bool, ctx, log):
    """The (DDP-wrapped) network: fine-tuned from ``cfg.init_weights``, else (not resuming)
    with the output biases at the training means; bf16 convolutions in channels_last."""
    import torch

    from hybrid_vo.lvo.network import LVONet
    from hybrid_vo.training.distributed import wrap_model

    net0 = LVONet(arch)
    if cfg.init_weights and not resume:
        from hybrid_vo.lvo.predictor import lvo_arch_dict
        from hybrid_vo.training.checkpoint import load_checkpoint

        load_checkpoint(cfg.init_weights, expected_arch=lvo_arch_dict(arch), model=net0)
        if ctx.is_main:
            log(f"lvo: fine-tuning from {cfg.init_weights}")
    elif not resume:
        init_output_biases(net0, train_ds)
    if cfg.bf16:
        net0.conv_bf16 = True
        net0 = net0.to(memory_format=torch.channels_last)
    return wrap_model(net0, ctx)


def _resumed_extra(out: Path) -> dict:
    """The ``extra`` record (optimiser step, scheduler state, ...) of the latest checkpoint in
    ``out``; {} when there is none."""
    from hybrid_vo.training.checkpoint import latest_checkpoint, read_checkpoint

    last = latest_checkpoint(out)
    return {} if last is None else dict(read_checkpoint(last).get("extra") or {})


def _objective(cfg: LVOTrainConfig, val_ds, ctx, step: int):
    """(step_fn, val_fn) of :func:`hybrid_vo.training.loop.fit`: the augmented L-VO loss of an
    associated batch (the sigma floor follows the step count, from ``step``) and the
    validation numbers with their loss."""
    import torch

    from hybrid_vo.lvo.bivariate import LossWeights, lvo_loss

    weights = LossWeights(cfg.lambda_y, cfg.lambda_rot, 0.0)
    gen = torch.Generator().manual_seed(cfg.seed + 7919 * ctx.rank)
    counter = {"step": step}

    def step_fn(m, batch):
        b = augment_associated(batch, cfg.aug, gen)
        trans, rot = forward_associated(m, b, ctx.device)
        floor = sigma_floor(counter["step"], cfg)
        counter["step"] += 1
        t_gt = b["t"].to(ctx.device)
        loss, parts = lvo_loss(trans, rot, t_gt, b["euler"].to(ctx.device), weights,
                               log_sigma_min=floor)
        if cfg.lambda_mean > 0:
            l_mu = (trans[:, :2] - t_gt[:, [0, 2]]).square().sum(1).mean()
            loss = loss + cfg.lambda_mean * l_mu
            parts["l2_mean"] = l_mu.item()
        return loss, parts

    def val_fn(m):
        if len(val_ds) == 0:
            return {}
        mm = val_metrics(*predict_dataset(m, val_ds, device=ctx.device))
        lw = weights
        mm["loss"] = mm["nll"] + lw.lambda_y * mm["rmse_y"] ** 2 + lw.lambda_rot * mm["rmse_rot_deg"] ** 2
        return mm

    return step_fn, val_fn


def _calibrate_and_export(cfg: LVOTrainConfig, model, train_ds, val_ds, desc, res, t0: float,
                          out: Path, ship_to, ctx, log) -> dict:
    """Calibrate the covariance on the validation pairs (the training pairs without any),
    write ``out/lvo_<variant>.pt`` (and an int8 copy into ``ship_to``) and summary.json (its
    wall_s: seconds since ``t0``, the start of the fit); returns the summary."""
    import torch

    from hybrid_vo.lvo.predictor import save_lvo_checkpoint
    from hybrid_vo.training.checkpoint import unwrap
    from hybrid_vo.training.loop import write_json_atomic

    net = unwrap(model)
    arch = net.arch
    net.conv_bf16 = False
    net = net.to(memory_format=torch.contiguous_format)
    cal_ds, cal_what = calibration_pairs(cfg, val_ds, train_ds, log)
    _, cal, metrics = calibrate_on(net, cal_ds, cfg.calibration, ctx.device)
    summary = {"variant": arch.variant, "arch": arch.to_dict(), "epochs_done": res.epochs_done,
               "steps": res.steps_done, "stopped_by_time": res.stopped_by_time,
               "train_pairs": len(train_ds), "val_pairs": len(val_ds), "data": desc,
               "wall_s": time.time() - t0, "calibration": cal.to_dict(), "val": metrics,
               "calibrated_on": cal_what, "calibration_pairs": len(cal_ds),
               "config": dataclasses.asdict(cfg)}
    final = out / f"lvo_{arch.variant}.pt"
    save_lvo_checkpoint(final, net, cal, meta=summary, config=dataclasses.asdict(cfg),
                        epoch=res.epochs_done)
    if ship_to is not None:
        save_lvo_checkpoint(Path(ship_to) / f"lvo_{arch.variant}.pt", net, cal,
                            meta=summary, config=dataclasses.asdict(cfg), quantize="int8",
                            epoch=res.epochs_done)
    write_json_atomic(out / "summary.json", summary)
    log(f"lvo-{arch.variant}: {res.epochs_done} epochs, {res.steps_done} steps, "
        f"val NLL {metrics['nll']:.3f}, rmse x/z {metrics['rmse_x']:.3f}/{metrics['rmse_z']:.3f} m, "
        f"rot {metrics['rmse_rot_deg']:.3f} deg, NEES6 {metrics['nees6_mean']:.2f} -> {final}")
    return summary


def calibrate_on(net, ds, statistic: str, device="cpu"):
    """The covariance calibration of ``net`` on the pairs ``ds`` by ``statistic`` (mean or
    median) -> (predictions, Calibration, validation metrics under it)."""
    from hybrid_vo.lvo.bivariate import calibrate

    pred = predict_dataset(net, ds, device=device)
    cal = calibrate(*pred, statistic=statistic)
    return pred, cal, val_metrics(*pred, calib=cal)


def finished_run(out_dir: str | Path, variant: str) -> Path:
    """``out_dir/lvo_<variant>.pt`` of a finished training run (InputError when absent)."""
    src = Path(out_dir) / f"lvo_{variant}.pt"
    if not src.is_file():
        raise InputError("no finished L-VO run here (train it first)", src)
    return src


def ship_run(out_dir: str | Path, variant: str, ship_to: str | Path) -> Path:
    """Write the int8 copy of a finished run's ``out_dir/lvo_<variant>.pt`` into ``ship_to``
    (what ``--ship`` does at the end of a run), with its calibration, meta and config."""
    from hybrid_vo.lvo.predictor import load_lvo_checkpoint, save_lvo_checkpoint

    model, calib, ck = load_lvo_checkpoint(finished_run(out_dir, variant))
    dst = Path(ship_to) / f"lvo_{variant}.pt"
    save_lvo_checkpoint(dst, model, calib, meta=(ck.get("extra") or {}).get("meta"), config=ck.get("config"),
                        quantize="int8", epoch=int(ck.get("epoch", 0)))
    return dst


def recalibrate_run(cfg: LVOTrainConfig, out_dir: str | Path, log=print) -> dict:
    """Calibrate a finished run's ``out_dir/lvo_<variant>.pt`` again with ``cfg.calibration``
    on ``cfg``'s calibration worlds, or its validation pairs when it names none (the weights
    are not touched); rewrites the checkpoint and summary.json (atomically) and returns
    {"before": ..., "after": ...} calibrations with their NEES on those pairs."""
    from hybrid_vo.lvo.predictor import load_lvo_checkpoint, save_lvo_checkpoint
    from hybrid_vo.training.loop import write_json_atomic

    out = Path(out_dir)
    src = finished_run(out, cfg.net.variant)
    model, old, ck = load_lvo_checkpoint(src)
    cal_ds, cal_what = calibration_pairs(cfg, log=log)
    if len(cal_ds) == 0:
        raise InputError("recalibrate: the config gives no pairs to calibrate on", src)
    pred, cal, metrics = calibrate_on(model, cal_ds, cfg.calibration, cfg.device)
    update = {"calibration": cal.to_dict(), "calibration_statistic": cfg.calibration, "val": metrics,
              "calibrated_on": cal_what, "calibration_pairs": len(cal_ds)}
    meta = dict((ck.get("extra") or {}).get("meta") or {})
    meta.update(update)
    save_lvo_checkpoint(src, model, cal, meta=meta, config=ck.get("config"), epoch=int(ck.get("epoch", 0)))
    if (out / "summary.json").is_file():
        summary = json.loads((out / "summary.json").read_text())
        summary.update(update)
        write_json_atomic(out / "summary.json", summary)
    before = {"calibration": old.to_dict(), **nees6(*pred, old)}
    log(f"lvo-{cfg.net.variant}: recalibrated ({cfg.calibration}) on {len(cal_ds)} {update['calibrated_on']}: "
        f"NEES6 mean / median {before['nees6_mean']:.2f} / {before['nees6_median']:.2f} -> "
        f"{metrics['nees6_mean']:.2f} / {metrics['nees6_median']:.2f} -> {src}")
    return {"before": before, "after": {"calibration": cal.to_dict(), **metrics}}


def load_train_config(path: str | Path | None = None, overrides: dict | None = None) -> LVOTrainConfig:
    from hybrid_vo.config import load_config

    return load_config(LVOTrainConfig, path, overrides)


def dump_json(obj) -> str:
    return json.dumps(obj, indent=2)
