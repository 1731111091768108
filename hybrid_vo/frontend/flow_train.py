"""Training recipe of the learned flow: exact synthetic flow (+ photometric loss on real pairs).

- supervised: multi-scale end-point error against the synthetic world's exact flow
  (PWC-Net level weights), on worlds of :mod:`hybrid_vo.synth` (seeds disjoint from the
  evaluation worlds of ``hybrid-vo eval flow``);
- ``w_photo``: unsupervised SSIM + L1 photometric loss of img2 warped by the flow into img1
  on real KITTI pairs, with edge-aware flow smoothness, masked where img1 pixels leave the view.
Run: ``hybrid-vo train flow [--config YAML] [--out DIR] [--resume]`` (torchrun-ready).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybrid_vo.config import save_config
from hybrid_vo.datasets.entries import open_entry, open_synthetic
from hybrid_vo.datasets.factory import open_trajectory_world
from hybrid_vo.frontend.flow import skip_flow
from hybrid_vo.io.paths import shared_data_dir
from hybrid_vo.training import cleanup_distributed, fit, init_distributed, make_loader, seed_everything, wrap_model
from hybrid_vo.training.checkpoint import save_checkpoint


@dataclass
class FlowNetConfig:
    feat: list = field(default_factory=lambda: [16, 32, 48, 64])
    radius: int = 3
    est: list = field(default_factory=lambda: [64, 48, 32])


@dataclass
class FlowTrainConfig:
    seed: int = 0
    epochs: int = 20
    batch_size: int = 4
    lr: float = 4e-4
    time_limit_min: float = 0.0
    max_steps: int = 0
    threads: int = 2
    w_photo: float = 0.1
    smooth: float = 0.05
    grey_prob: float = 0.5
    synth_worlds: list = field(default_factory=lambda: ["00:0", "01:1", "02:2", "08:3", "09:4", "01:5"])
    synth_frames: int = 40
    # worlds along real KITTI trajectories "SEQ:SEED:A:B" (frames A..B-1 of poses/SEQ.txt under
    # ``synth_poses``, default the KITTI root's poses/): the training side only (00, 02, 08, 09)
    synth_trajectories: list = field(default_factory=list)
    synth_poses: str = ""
    synth_moving_cars: int = 0        # moving cars per 1000 frames in the trajectory worlds
    # frame skips: pairs k -> k+s of every synthetic world for each s here (exact flow composed
    # from the consecutive ones), the large displacements that DIS gets wrong
    synth_strides: list = field(default_factory=lambda: [1])
    synth_val: str = "03:1001:30"     # SEQ:SEED[:FRAMES] of the validation world
    synth_cache: str = ""             # "" = hybrid_vo.synth's default cache
    real_pairs: list = field(default_factory=lambda: ["01/0", "02/2", "08/2"])
    kitti_root: str = ""
    size: list = field(default_factory=lambda: [320, 96])
    ckpt_every: int = 1
    # also write last.pt every this many optimiser steps inside an epoch (a resumed run goes
    # on inside it); 0: at epoch ends only
    ckpt_every_steps: int = 500
    log_every: int = 10
    device: str = "cpu"
    # start from these weights (a flow checkpoint, e.g. the shipped
    # hybrid_vo/weights/flow_synth_320x96.pt): fine-tuning ("" = from scratch)
    init_weights: str = ""
    net: FlowNetConfig = field(default_factory=FlowNetConfig)


def _to_chw(img):
    return np.ascontiguousarray(img.transpose(2, 0, 1), dtype=np.float32) / 255.0


def _world(entry: str, size, n_frames: int, cache: str = ""):
    """A synthetic world from "SEQ:SEED[:FRAMES]" (FRAMES overrides ``n_frames``)."""
    parts = entry.split(":")
    seq, seed = parts[0], int(parts[1])
    n = int(parts[2]) if len(parts) > 2 else n_frames
    return open_synthetic(seq, size, n, seed, cache)


def synth_flow_samples(seq, strides=(1,)) -> list[dict]:
    """Training pairs k -> k+s of a synthetic world for each s in ``strides``, with the exact flow
    (2, H, W) (composed beyond s = 1; NaN where unknown, left out of the loss)."""
    out = []
    imgs = [_to_chw(seq.image(i)) for i in range(len(seq))]
    flows = [seq.flow(i) for i in range(len(seq) - 1)]
    for stride in strides:
        for i in range(len(seq) - stride):
            f = skip_flow(flows, i, stride)
            if f is None:
                continue
            out.append({"img1": imgs[i], "img2": imgs[i + stride],
                        "flow": np.ascontiguousarray(f.transpose(2, 0, 1), dtype=np.float32)})
    return out


def real_pairs(seq) -> list[dict]:
    imgs = [_to_chw(seq.image(i)) for i in range(len(seq))]
    return [{"img1": imgs[i], "img2": imgs[i + 1]} for i in range(len(seq) - 1)]


class FlowDataset:
    """Zips synthetic (supervised) and real (photometric) pairs with augmentation."""

    def __init__(self, synth: list[dict], real: list[dict], grey_prob: float = 0.5, augment: bool = True):
        from hybrid_vo.frontend.depth_data import Augment

        self.synth, self.real, self.augment = synth, real, augment
        self.aug = Augment(grey_prob)

    def __len__(self):
        return max(len(self.synth), len(self.real))

    def _one(self, s: dict, flip: bool) -> dict:
        import torch

        s = dict(s)
        if self.augment:
            s["img1"], s["img2"] = self.aug([s["img1"], s["img2"]])
            if flip:
                s = {k: v[..., ::-1].copy() for k, v in s.items()}
                if "flow" in s:
                    s["flow"][0] *= -1.0
        return {k: torch.as_tensor(v) for k, v in s.items()}

    def __getitem__(self, i):
        out = {}
        if self.synth:
            out["synth"] = self._one(self.synth[i % len(self.synth)], self.augment and np.random.random() < 0.5)
        if self.real:
            out["real"] = self._one(self.real[i % len(self.real)], self.augment and np.random.random() < 0.5)
        return out


def _levels(gt, preds):
    """[(exact flow at each prediction's size, valid mask or None)]: average-pooled, and where the
    exact flow is unknown (NaN: composed flows that leave the view) pooled over the known pixels
    only, a coarse pixel valid when most of it is known."""
    import torch
    import torch.nn.functional as F

    known = torch.isfinite(gt).all(dim=1, keepdim=True)
    if bool(known.all()):
        return [(gt if f.shape[-2:] == gt.shape[-2:] else F.adaptive_avg_pool2d(gt, f.shape[-2:]), None)
                for f in preds]
    known = known.to(gt.dtype)
    gt = torch.nan_to_num(gt) * known
    out = []
    for f in preds:
        if f.shape[-2:] == gt.shape[-2:]:
            out.append((gt, known))
            continue
        share = F.adaptive_avg_pool2d(known, f.shape[-2:])
        out.append((F.adaptive_avg_pool2d(gt, f.shape[-2:]) / share.clamp(min=1e-6), (share > 0.5).to(gt.dtype)))
    return out


def make_step_fn(cfg: FlowTrainConfig):
    import torch

    from hybrid_vo.frontend.losses import edge_aware_smoothness, flow_epe, photometric_error, warp_by_flow

    level_w = [1.0, 0.5, 0.25, 0.125]

    def step(model, batch):
        keys = [k for k in ("synth", "real") if k in batch]
        x1 = torch.cat([batch[k]["img1"] for k in keys], 0)
        x2 = torch.cat([batch[k]["img2"] for k in keys], 0)
        sizes = [batch[k]["img1"].shape[0] for k in keys]
        flows = model(x1, x2)
        logs, total = {}, x1.new_zeros(())
        parts = [dict(zip(keys, torch.split(f, sizes, 0))) for f in flows]
        if "synth" in batch:
            for w, p, (g, valid) in zip(level_w, parts, _levels(batch["synth"]["flow"], [p["synth"] for p in parts])):
                e = flow_epe(p["synth"], g, valid)
                total = total + w * e
                if p["synth"].shape[-2:] == batch["synth"]["flow"].shape[-2:]:
                    logs["epe"] = float(e.detach())
        if "real" in batch and cfg.w_photo > 0:
            b = batch["real"]
            f = parts[0]["real"]
            warped = warp_by_flow(b["img2"], f)
            h, w = f.shape[-2:]
            v, u = torch.meshgrid(torch.arange(h, dtype=f.dtype), torch.arange(w, dtype=f.dtype), indexing="ij")
            inside = ((u + f[:, 0] >= 0) & (u + f[:, 0] <= w - 1) & (v + f[:, 1] >= 0) & (v + f[:, 1] <= h - 1))
            inside = inside.unsqueeze(1).to(f.dtype)
            ph = (photometric_error(warped, b["img1"]) * inside).sum() / inside.sum().clamp(min=1)
            sm = edge_aware_smoothness(f[:, :1].abs() + 1.0, b["img1"]) + edge_aware_smoothness(f[:, 1:].abs() + 1.0, b["img1"])
            L = ph + cfg.smooth * sm
            logs["photo"] = float(ph.detach())
            total = total + cfg.w_photo * L
        return total, logs

    return step


def make_val_fn(val: list[dict]):
    import torch

    def val_fn(model):
        if not val:
            return {"loss": 0.0}
        errs = []
        for i in range(0, len(val), 8):
            ch = val[i:i + 8]
            x1 = torch.as_tensor(np.stack([s["img1"] for s in ch]))
            x2 = torch.as_tensor(np.stack([s["img2"] for s in ch]))
            g = torch.as_tensor(np.stack([s["flow"] for s in ch]))
            f = model(x1, x2)[0]
            errs.append(torch.linalg.vector_norm(f - g, dim=1).mean().item() * len(ch))
        epe = sum(errs) / len(val)
        return {"epe": epe, "loss": epe}

    return val_fn


def train_flow(cfg: FlowTrainConfig, out_dir, resume: bool = False, progress: bool = True):
    import dataclasses

    import torch

    from hybrid_vo.frontend.flow_net import FlowNet

    torch.set_num_threads(max(1, int(cfg.threads)))
    ctx = init_distributed(device=cfg.device)
    log = print if ctx.is_main else (lambda *a, **k: None)
    seed_everything(cfg.seed)
    size = tuple(cfg.size)
    t0 = time.monotonic()
    synth = []
    strides = [int(x) for x in cfg.synth_strides] or [1]
    for e in cfg.synth_worlds:
        synth += synth_flow_samples(_world(e, size, cfg.synth_frames, cfg.synth_cache), strides)
    poses = Path(cfg.synth_poses) if cfg.synth_poses else (Path(cfg.kitti_root) if cfg.kitti_root
                                                           else shared_data_dir() / "kitti") / "poses"
    for e in cfg.synth_trajectories:
        world = open_trajectory_world(e, poses, size, cfg.synth_moving_cars, cfg.synth_cache or None)
        synth += synth_flow_samples(world, strides)
    val = synth_flow_samples(_world(cfg.synth_val, size, 10, cfg.synth_cache)) if cfg.synth_val else []
    real = []
    if cfg.w_photo > 0:
        root = Path(cfg.kitti_root) if cfg.kitti_root else shared_data_dir() / "kitti"
        for e in cfg.real_pairs:   # "SEQ/CAMERA" or "SEQ/CAMERA/A:B"
            real += real_pairs(open_entry(root, e, size))
    log(f"flow data: {len(synth)} synthetic pairs, {len(real)} real pairs, {len(val)} val pairs "
        f"({time.monotonic() - t0:.0f} s)")
    ds = FlowDataset(synth, real, grey_prob=cfg.grey_prob)
    net = FlowNet(**dataclasses.asdict(cfg.net))
    arch = net.arch()
    if cfg.init_weights and not resume:
        from hybrid_vo.training.checkpoint import load_checkpoint

        load_checkpoint(cfg.init_weights, expected_arch=arch, model=net)
        log(f"flow: fine-tuning from {cfg.init_weights}")
    model = wrap_model(net, ctx)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=[int(cfg.epochs * 0.75)], gamma=0.2)
    loader = make_loader(ds, cfg.batch_size, ctx, seed=cfg.seed)
    out = Path(out_dir)
    if ctx.is_main:
        out.mkdir(parents=True, exist_ok=True)
        save_config(cfg, out / "config.yaml")
    res = fit(model, opt, loader, make_step_fn(cfg), epochs=cfg.epochs, out_dir=out, arch=arch, config=cfg,
              ctx=ctx, val_fn=make_val_fn(val), val_key="epe", scheduler=sched, resume=resume,
              ckpt_every=cfg.ckpt_every,
              ckpt_every_steps=cfg.ckpt_every_steps or None, log_every=cfg.log_every,
              time_limit_s=cfg.time_limit_min * 60 if cfg.time_limit_min > 0 else None,
              max_steps=cfg.max_steps if cfg.max_steps > 0 else None, desc="flow", progress=progress, grad_clip=10.0)
    cleanup_distributed()
    return res


def export_flow_weights(ckpt_path, out_path, metrics: dict | None = None):
    """Ship a flow checkpoint as float16 weights with its architecture and config."""
    from hybrid_vo.frontend.flow_net import load_flow_net

    net, ck = load_flow_net(ckpt_path)
    return save_checkpoint(out_path, net, None, ck.get("epoch", 0), ck.get("config"), net.arch(),
                           extra={"metrics": metrics or {}}, half=True)
