"""Training recipe of the depth network: typed config, data assembly, losses per mode, fit.

Modes (weights in :class:`DepthTrainConfig`; a weight of 0 switches a mode off):
- ``w_stereo``: self-supervised rectified stereo (Godard: SSIM + L1 appearance of both views,
  edge-aware smoothness, left-right consistency); metric through the known baseline.
- ``w_synth``: supervised on the synthetic world's exact depth (L1 + gradient on normalised
  inverse depth).
- ``w_mono``: monocular video with known ground-truth poses (monodepth2 minimum
  reprojection with auto-masking) for sequences with poses.
- ``w_sgbm``: OpenCV SGBM depth of the stereo pairs (computed at twice the working size) as a
  supervised teacher where it is valid.
- ``w_conf``: with ``net.conf``, the confidence channel's Laplacian negative log-likelihood
  of the relative error of the (detached) inverse depth on the supervised targets (synthetic
  exact depth, SGBM), so the confidence learns where the depth is wrong without bending it.

Run: ``hybrid-vo train depth [--config YAML] [--out DIR] [--resume]`` or, multi-process,
``torchrun --nproc_per_node=N $(which hybrid-vo) train depth ...``.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from hybrid_vo.config import save_config
from hybrid_vo.datasets.entries import open_entry, open_raw_drive, open_synthetic
from hybrid_vo.datasets.factory import open_trajectory_world as open_world
from hybrid_vo.io.paths import shared_data_dir
from hybrid_vo.training import cleanup_distributed, fit, init_distributed, make_loader, seed_everything, wrap_model


@dataclass
class DepthNetConfig:
    enc: list = field(default_factory=lambda: [16, 32, 64, 96, 128])
    dec: list = field(default_factory=lambda: [12, 24, 48, 64, 96])
    n_scales: int = 4
    min_depth: float = 0.5
    max_depth: float = 100.0
    f0: float = 185.37
    encoder: Literal["compact", "resnet"] = "compact"
    blocks: list = field(default_factory=lambda: [2, 2, 2, 2])   # resnet: basic blocks per stage
    conf: bool = False                # a per-pixel confidence (log expected relative error) channel


@dataclass
class DepthDataConfig:
    """Sources. Sequence entries are "SEQ/CAMERA" of KITTI odometry (left camera; its right
    neighbour is used for stereo), or "SEQ/CAMERA/A:B" for source frames A..B-1 of it (a
    clip, e.g. to keep a held-out tail out of training). Empty roots mean ``$HYBRID_VO_SHARED_DATA`` or
    the development data folder (kitti/ and kitti_raw/; :func:`hybrid_vo.io.paths.shared_data_dir`)."""

    kitti_root: str = ""
    kitti_raw_root: str = ""
    stereo: list = field(default_factory=lambda: ["01/0", "01/2", "02/2", "08/2"])
    raw_drives: list = field(default_factory=lambda: ["2011_09_26/2011_09_26_drive_0001_sync"])
    raw_step: int = 1
    mono: list = field(default_factory=lambda: ["01/0", "02/2", "08/2"])
    val: list = field(default_factory=lambda: ["09/2"])
    synth_seqs: list = field(default_factory=lambda: ["00", "01", "02", "08", "09", "11", "12", "13"])
    synth_seed: int = 0
    synth_frames: int = 160
    synth_sky_far: bool = True        # supervise pixels without depth (sky) as the far end
    synth_step: int = 2
    synth_val_seed: int = 1000
    synth_cache: str = ""             # cache folder of the synthetic worlds ("" = hybrid_vo.synth default)
    # worlds along real KITTI trajectories, "SEQ:SEED:A:B" (frames A..B-1 of the world laid along
    # poses/SEQ.txt of ``synth_poses``); every ``synth_step``-th frame
    synth_trajectories: list = field(default_factory=list)
    synth_poses: str = ""             # folder of KITTI pose files ("" = the KITTI root's poses/)
    synth_moving_cars: int = 0        # moving cars per 1000 frames in the trajectory worlds
    # held-out trajectory worlds for validation (checkpoint choice), same form
    synth_val_trajectories: list = field(default_factory=list)
    size: list = field(default_factory=lambda: [320, 96])


@dataclass
class DepthTrainConfig:
    seed: int = 0
    epochs: int = 30
    batch_size: int = 4               # per mode and per process
    lr: float = 3e-4
    weight_decay: float = 0.0
    # "step": x0.2 after 75 % of the epochs; "cosine": cosine decay to 1 % over the epochs
    lr_schedule: Literal["step", "cosine"] = "step"
    time_limit_min: float = 0.0       # 0 = no limit; otherwise stop (and checkpoint) after it
    max_steps: int = 0                # 0 = no limit; otherwise stop after this many optimiser steps
    threads: int = 2
    w_stereo: float = 1.0
    w_synth: float = 1.0
    w_mono: float = 0.5
    w_sgbm: float = 0.0
    w_conf: float = 0.1
    smooth: float = 1e-3
    lr_consistency: float = 1.0
    grey_prob: float = 0.5
    crop_width: int = 0               # >0: train on random full-height crops this wide (cheaper)
    ckpt_every: int = 1
    # also write last.pt every this many optimiser steps inside an epoch (a resumed run goes
    # on inside it); 0: at epoch ends only
    ckpt_every_steps: int = 500
    log_every: int = 10
    device: str = "cpu"
    # start from these weights (a depth checkpoint, e.g. the shipped
    # hybrid_vo/weights/depth_kitti_320x96.pt) instead of random ones: fine-tuning; its
    # architecture must be ``net``'s ("" = from scratch)
    init_weights: str = ""
    net: DepthNetConfig = field(default_factory=DepthNetConfig)
    data: DepthDataConfig = field(default_factory=DepthDataConfig)


def open_trajectory_world(d: DepthDataConfig, entry: str, size):
    """The synthetic world a "SEQ:SEED:A:B" entry names, along the real trajectory of SEQ."""
    poses = Path(d.synth_poses) if d.synth_poses else _kitti_root(d) / "poses"
    return open_world(entry, poses, size, d.synth_moving_cars, d.synth_cache or None)


def _kitti_root(cfg: DepthDataConfig) -> Path:
    return Path(cfg.kitti_root) if cfg.kitti_root else shared_data_dir() / "kitti"


def _raw_root(cfg: DepthDataConfig) -> Path:
    return Path(cfg.kitti_raw_root) if cfg.kitti_raw_root else shared_data_dir() / "kitti_raw"


def build_datasets(cfg: DepthTrainConfig, log=print):
    """(train MixedDepthDataset, val dict) from the config; missing optional sources are
    reported and skipped, a listed KITTI sequence that is missing is an InputError."""
    from hybrid_vo.frontend.depth_data import (MixedDepthDataset, ModeDataset, mono_samples, stereo_samples,
                                               synth_samples)

    d = cfg.data
    size = tuple(d.size)
    hi = (2 * size[0], 2 * size[1])
    f0 = cfg.net.f0
    root = _kitti_root(d)
    stereo, synth, mono = [], [], []
    if cfg.w_stereo > 0 or cfg.w_sgbm > 0:
        for e in d.stereo:
            s = open_entry(root, e, size)
            if s.stereo is None:
                log(f"depth data: {e}: no right camera images; skipped for stereo training")
                continue
            t = open_entry(root, e, hi) if cfg.w_sgbm > 0 else None
            stereo += stereo_samples(s, f0, teacher=t)
        for drive in d.raw_drives:
            s = open_raw_drive(_raw_root(d), drive, size)
            t = open_raw_drive(_raw_root(d), drive, hi) if cfg.w_sgbm > 0 else None
            stereo += stereo_samples(s, f0, step=d.raw_step, teacher=t)
    if cfg.w_mono > 0:
        for e in d.mono:
            s = open_entry(root, e, size)
            if s.poses is None:
                log(f"depth data: {e}: no ground-truth poses; skipped for monocular training")
                continue
            mono += mono_samples(s)
    synth_val = []
    far_q = 1.0 / cfg.net.max_depth if d.synth_sky_far else None
    if cfg.w_synth > 0 and d.synth_seqs:
        for k, sq in enumerate(d.synth_seqs):
            s = open_synthetic(sq, size, d.synth_frames, d.synth_seed + k, d.synth_cache)
            synth += synth_samples(s, f0, step=d.synth_step, far_q=far_q)
        s = open_synthetic(d.synth_seqs[0], size, max(4, d.synth_frames // 4), d.synth_val_seed,
                           d.synth_cache)
        synth_val = synth_samples(s, f0, step=2)
    if cfg.w_synth > 0:
        for e in d.synth_trajectories:
            synth += synth_samples(open_trajectory_world(d, e, size), f0, step=d.synth_step, far_q=far_q)
        for e in d.synth_val_trajectories:
            synth_val += synth_samples(open_trajectory_world(d, e, size), f0, step=4)
    val_stereo = []
    for e in d.val:
        s = open_entry(root, e, size)
        if s.stereo is None:
            log(f"depth data: {e}: no right camera images; not used for validation")
            continue
        val_stereo += stereo_samples(s, f0, teacher=open_entry(root, e, hi))
    modes = {}
    w = {"stereo": max(cfg.w_stereo, cfg.w_sgbm), "synth": cfg.w_synth, "mono": cfg.w_mono}
    for kind, samples in (("stereo", stereo), ("synth", synth), ("mono", mono)):
        if w[kind] > 0 and samples:
            modes[kind] = ModeDataset(kind, samples, augment=True, grey_prob=cfg.grey_prob,
                                       crop_width=cfg.crop_width)
        log(f"depth data: {kind}: {len(samples)} samples" + ("" if w[kind] > 0 else " (mode off)"))
    return MixedDepthDataset(modes), {"stereo": val_stereo, "synth": synth_val}


def _down(x, s: int):
    """Average-pool by 2^s (images); identity for s = 0."""
    import torch.nn.functional as F

    return x if s == 0 else F.avg_pool2d(x, 2 ** s)


def _down_target(q, valid, s: int):
    """Valid-aware average pooling of a sparse/dense target by 2^s."""
    import torch.nn.functional as F

    if s == 0:
        return q, valid
    v = valid.to(q.dtype)
    num, den = F.avg_pool2d(q * v, 2 ** s), F.avg_pool2d(v, 2 ** s)
    return num / den.clamp(min=1e-6), den > 0.5


def _scale_K(K, s: int):
    """Intrinsics (B, 3, 3) after downsampling by 2^s (pixel centres at integers)."""
    if s == 0:
        return K
    f = 1.0 / 2 ** s
    Ks = K.clone()
    Ks[:, 0, 0] *= f
    Ks[:, 1, 1] *= f
    Ks[:, 0, 1] *= f
    Ks[:, 0, 2] = (K[:, 0, 2] + 0.5) * f - 0.5
    Ks[:, 1, 2] = (K[:, 1, 2] + 0.5) * f - 0.5
    return Ks


def make_step_fn(cfg: DepthTrainConfig):
    """step_fn(model, batch) -> (loss, logs) for :func:`hybrid_vo.training.fit`. All modes
    share one forward pass over the concatenated inputs; each output scale s is scored at its
    own resolution against 2^s-average-pooled images/targets (as in Godard et al. 2017)."""
    import torch

    c = 2 if cfg.net.conf else None     # the confidence channel (after the two inverse depths)
    w_conf = cfg.w_conf if c is not None else 0.0

    def step(model, batch):
        keys = [k for k in ("stereo", "synth", "mono") if k in batch]
        inputs = {"stereo": "left", "synth": "image", "mono": "target"}
        x = torch.cat([batch[k][inputs[k]] for k in keys], 0)
        sizes = [batch[k][inputs[k]].shape[0] for k in keys]
        outs = model(x)
        logs, total = {}, x.new_zeros(())
        n_sc = len(outs)

        def add(name, value, weight):
            nonlocal total
            logs[name] = logs.get(name, 0.0) + float(value.detach()) / n_sc
            total = total + weight * value / n_sc

        for s_i, q_all in enumerate(outs):
            parts = dict(zip(keys, torch.split(q_all, sizes, 0)))
            if "stereo" in parts:
                _stereo_terms(batch["stereo"], parts["stereo"], s_i, cfg, c, w_conf, add)
            if "synth" in parts:
                _synth_terms(batch["synth"], parts["synth"], s_i, cfg, c, w_conf, add)
            if "mono" in parts:
                _mono_terms(batch["mono"], parts["mono"][:, :1], s_i, cfg, add)
        return total, logs

    return step


def _stereo_terms(b: dict, q, s_i: int, cfg: DepthTrainConfig, c: int | None, w_conf: float, add) -> None:
    """Scale s_i's stereo self-supervision (Godard) and SGBM teacher terms (with the confidence's
    likelihood on the teacher), each booked through ``add(name, value, weight)``."""
    from hybrid_vo.frontend.losses import laplacian_relative_nll, stereo_losses, supervised_inv_depth_loss

    if cfg.w_stereo > 0:
        L = stereo_losses(_down(b["left"], s_i), _down(b["right"], s_i), q[:, :1], q[:, 1:2],
                          b["f0b"] / 2 ** s_i, smooth_w=cfg.smooth / 2 ** s_i, lr_w=cfg.lr_consistency)
        for k, v in L.items():
            add(f"st_{k}", v, cfg.w_stereo)
    if cfg.w_sgbm > 0 and "q_sgbm" in b:
        qt, vt = _down_target(b["q_sgbm"], b["sgbm_valid"], s_i)
        add("sgbm", supervised_inv_depth_loss(q[:, :1], qt, vt), cfg.w_sgbm)
        if w_conf > 0:
            add("conf_sgbm", laplacian_relative_nll(q[:, :1], q[:, c:c + 1], qt, vt), w_conf)


def _synth_terms(b: dict, q, s_i: int, cfg: DepthTrainConfig, c: int | None, w_conf: float, add) -> None:
    """Scale s_i's supervised term on the synthetic exact depth (and the confidence's likelihood)."""
    from hybrid_vo.frontend.losses import laplacian_relative_nll, supervised_inv_depth_loss

    qt, vt = _down_target(b["q_gt"], b["valid"], s_i)
    add("synth", supervised_inv_depth_loss(q[:, :1], qt, vt), cfg.w_synth)
    if w_conf > 0:
        add("conf_synth", laplacian_relative_nll(q[:, :1], q[:, c:c + 1], qt, vt), w_conf)


def _mono_terms(b: dict, q, s_i: int, cfg: DepthTrainConfig, add) -> None:
    """Scale s_i's monocular term: monodepth2's minimum reprojection with the known poses, plus
    edge-aware smoothness."""
    from hybrid_vo.frontend.losses import edge_aware_smoothness, monocular_pose_loss

    tgt = _down(b["target"], s_i)
    K = _scale_K(b["K"], s_i)
    f = b["K"][:, 0, 0].view(-1, 1, 1, 1)   # depth from q uses the focal at full size
    depth = f / (cfg.net.f0 * q)
    Lm = monocular_pose_loss(tgt, [_down(b["prev"], s_i), _down(b["next"], s_i)], depth, K,
                             [b["T_prev_tgt"], b["T_next_tgt"]])
    Lm = Lm + cfg.smooth / 2 ** s_i * edge_aware_smoothness(q, tgt)
    add("mono", Lm, cfg.w_mono)


def make_val_fn(val: dict, cfg: DepthTrainConfig):
    """Validation: metric AbsRel (no median scaling) of the left inverse depth against SGBM
    on the held-out stereo clips, and against exact depth on a held-out synthetic world."""
    import numpy as np
    import torch

    def absrel(model, imgs, qs, valids):
        if not imgs:
            return None
        num, den = 0.0, 0
        for i in range(0, len(imgs), 8):
            x = torch.as_tensor(np.stack(imgs[i:i + 8]))
            q = model(x)[0][:, :1].numpy()
            qt, v = np.stack(qs[i:i + 8]), np.stack(valids[i:i + 8])
            v = v & (qt > 0)
            d_pred, d_gt = 1.0 / q[v], 1.0 / qt[v]     # both normalised to f0: the ratio is metric
            keep = d_gt < 80.0
            num += float(np.sum(np.abs(np.minimum(d_pred[keep], 80.0) - d_gt[keep]) / d_gt[keep]))
            den += int(keep.sum())
        return num / max(den, 1)

    def val_fn(model):
        out = {}
        st = val.get("stereo", [])
        r = absrel(model, [s["left"] for s in st], [s["q_sgbm"] for s in st if "q_sgbm" in s],
                   [s["sgbm_valid"] for s in st if "q_sgbm" in s])
        if r is not None:
            out["absrel_sgbm"] = r
        sy = val.get("synth", [])
        r = absrel(model, [s["image"] for s in sy], [s["q_gt"] for s in sy], [s["valid"] for s in sy])
        if r is not None:
            out["absrel_synth"] = r
        out["loss"] = float(np.mean(list(out.values()))) if out else 0.0
        return out

    return val_fn


def train_depth(cfg: DepthTrainConfig, out_dir: str | Path, resume: bool = False, progress: bool = True):
    """Train per ``cfg`` into ``out_dir`` (last.pt, best.pt, losses.csv, history.json, config.yaml)."""
    import torch

    from hybrid_vo.frontend.depth_net import DepthNet

    torch.set_num_threads(max(1, int(cfg.threads)))
    ctx = init_distributed(device=cfg.device)
    log = print if ctx.is_main else (lambda *a, **k: None)
    seed_everything(cfg.seed)
    out = Path(out_dir)
    t0 = time.monotonic()
    train_ds, val = build_datasets(cfg, log=log)
    log(f"depth data ready in {time.monotonic() - t0:.0f} s: {len(train_ds)} mixed items")
    net = DepthNet(**dataclasses.asdict(cfg.net))
    arch = net.arch()
    if cfg.init_weights and not resume:
        from hybrid_vo.training.checkpoint import load_checkpoint

        load_checkpoint(cfg.init_weights, expected_arch=arch, model=net)
        log(f"depth: fine-tuning from {cfg.init_weights}")
    model = wrap_model(net, ctx)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    if cfg.lr_schedule == "cosine":
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, cfg.epochs), eta_min=cfg.lr * 0.01)
    else:
        sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=[int(cfg.epochs * 0.75)], gamma=0.2)
    loader = make_loader(train_ds, cfg.batch_size, ctx, seed=cfg.seed)
    if ctx.is_main:
        out.mkdir(parents=True, exist_ok=True)
        save_config(cfg, out / "config.yaml")
    res = fit(model, opt, loader, make_step_fn(cfg), epochs=cfg.epochs, out_dir=out, arch=arch,
              config=cfg, ctx=ctx, val_fn=make_val_fn(val, cfg), val_key="loss", scheduler=sched,
              resume=resume, ckpt_every=cfg.ckpt_every,
              ckpt_every_steps=cfg.ckpt_every_steps or None, log_every=cfg.log_every,
              time_limit_s=cfg.time_limit_min * 60 if cfg.time_limit_min > 0 else None,
              max_steps=cfg.max_steps if cfg.max_steps > 0 else None, desc="depth", progress=progress)
    cleanup_distributed()
    return res
