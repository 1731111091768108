"""Test-time adaptation of the depth network to the sequence it runs on (``depth.adapt``).

The network trained on synthetic worlds and a few real clips meets a new street with depth of
the wrong shape: the road plane under the car sits at the right height, the houses and parked
cars that PnP reads are too near. Adaptation fine-tunes the network on the sequence's own
monocular frames, with no ground truth, no poses, no velodyne and no right image:

* each pair k -> k+1's rotation R_k and translation direction t_k come from the flow (the
  pipeline's PnP solver on the unadapted depth); its length exp(l_k), in the unadapted depth's
  scale, is a parameter adapted with the network;
* the loss of a target frame k with sources k-1 and k+1 is monodepth2's (Godard et al. 2019):
  photometric reprojection (SSIM + L1), the per-pixel minimum over the sources, auto-masking
  of pixels an unwarped source explains, edge-aware smoothness of the inverse depth;
* the depth and every length share one scale exp(s), which the photometric loss cannot see;
  the camera height sets it (Wagstaff & Kelly 2021; Xue et al. 2020): (log(h_k / camera
  height))^2, h_k the height of the road plane fitted under the car in frame k's adapted
  depth. s starts where the unadapted depth's road puts it and is baked into the adapted
  weights' reference focal f0, so the written network is metric on its own.

By default only the decoder adapts (the encoder's features are computed without gradients:
three times cheaper on a CPU, and a few hundred steps cannot retrain an encoder); batch-norm
statistics stay frozen. A run is deterministic for a seed and resumes exactly from its state
file. Offline (the default) the network adapts once on the whole sequence before the run;
online (``window`` W) it adapts block by block, so that frame k's depth comes from weights that
saw no frame after k + W. Pure torch over tensors; the glue to a sequence (its frames, motions,
blocks and files) is :mod:`hybrid_vo.frontend.depth_adapt_run`.
"""
from __future__ import annotations

import dataclasses
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from hybrid_vo.config import field

log = logging.getLogger(__name__)
ADAPT_VERSION = 2  # bump when the adaptation's computation changes: old states are not resumed


@dataclass
class DepthAdaptConfig:
    enabled: bool = True
    # the data sources a run adapts on (real streets; the synthetic worlds are the network's
    # own domain, where adapting did not help: docs/decisions.md); `hybrid-vo depth --adapt`
    # adapts on any source
    sources: tuple[Literal["kitti", "kitti_raw", "synthetic"], ...] = ("kitti", "kitti_raw")
    steps: int = field(200, ge=0)            # optimiser steps (per block in the online mode)
    batch: int = field(4, ge=1)              # target frames per step
    lr: float = field(1e-4, gt=0.0)          # Adam, the network (monodepth2's rate)
    length_lr: float = field(1e-2, gt=0.0)   # Adam, the per-pair log lengths l_k
    train: Literal["decoder", "all"] = "decoder"
    smoothness: float = field(1e-3, ge=0.0)  # edge-aware smoothness weight (monodepth2's)
    height_weight: float = field(1.0, ge=0.0)  # the camera-height anchor's weight
    # road pixels within this fraction of the height from the fitted road plane enter h_k
    # (kerbs, cars and driveways in the road region do not)
    height_trim: float = field(0.15, gt=0.0, lt=1.0)
    seed: int = 0
    checkpoint_every: int = field(25, ge=1)  # steps between the resumable state's writes
    # 0: adapt once on the whole sequence before the run; W > 0: online, in blocks of W frames,
    # each block's depth from weights adapted (``steps`` more) on frames up to the block's end
    # (at most k + W for frame k) from the previous block's, on the last 2 W frames
    window: int = field(0, ge=0)


@dataclass(frozen=True)
class PairMotion:
    """Motion of pair k -> k+1 for the photometric loss: X_{k+1} = R X_k + length * t_unit."""

    R: np.ndarray        # (3, 3)
    t_unit: np.ndarray   # (3,)
    length: float        # m, the initial length


def motion_from_T_rel(T_rel: np.ndarray) -> PairMotion | None:
    """The :class:`PairMotion` of a relative pose T_rel (camera k+1 in camera k); None
    without translation."""
    T = np.linalg.inv(np.asarray(T_rel, float))      # camera k points into camera k+1
    s = float(np.linalg.norm(T[:3, 3]))
    if not np.isfinite(s) or s < 1e-6:
        return None
    return PairMotion(T[:3, :3].copy(), T[:3, 3] / s, s)


# -- pure torch pieces -----------------------------------------------------------------------
def pixel_rays(K, h: int, w: int):
    """(H, W, 3) rays K^-1 [u, v, 1] (z = 1): a pixel's point is its depth times its ray."""
    import torch

    K = torch.as_tensor(np.asarray(K, float), dtype=torch.float32)
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32),
                          indexing="ij")
    return torch.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], torch.ones_like(u)], -1)


def road_height(depth, rays, mask, normal, trim: float = 0.15, max_tilt_deg: float = 5.0, iters: int = 3):
    """(B,) the camera's height (m) above the road plane fitted to ``depth`` (B, 1, H, W) m over
    the pixels of ``mask`` (H, W) bool; differentiable in the depth.

    The plane a . X = 1 (height 1 / |a|, normal a / |a|) is fitted by least squares, refitted
    on the points whose height from it lies within ``trim`` of the height (kerbs, cars); the
    fit is free in pitch and roll, which the real car's suspension changes. NaN where the
    fitted normal leaves the prior ``normal`` (3,) by more than ``max_tilt_deg`` (no road
    plane: a wall, a car ahead) or too few points remain."""
    import torch

    P = depth[:, 0][:, mask][..., None] * rays[mask][None]          # (B, M, 3)
    n0 = torch.as_tensor(np.asarray(normal, float), dtype=P.dtype)
    ok_px = (depth[:, 0][:, mask] > 0).to(P.dtype)                   # (B, M)
    hgt0 = (P.detach() @ n0)
    med = (hgt0 + (1 - ok_px) * 1e9).median(dim=1).values           # (B,) robust start: the median height
    w = ok_px * ((hgt0 - med[:, None]).abs() < trim * med[:, None]).to(P.dtype)
    a = None
    for _ in range(iters):
        A = torch.einsum("bm,bmi,bmj->bij", w, P, P) + 1e-6 * torch.eye(3, dtype=P.dtype)
        b = torch.einsum("bm,bmi->bi", w, P)
        a = torch.linalg.solve(A, b[..., None])[..., 0]              # (B, 3)
        h = 1.0 / a.norm(dim=1)
        dist = (P.detach() @ (a.detach() * h.detach()[:, None])[..., None])[..., 0] - h.detach()[:, None]
        w = ok_px * (dist.abs() < trim * h.detach()[:, None]).to(P.dtype)
    h = 1.0 / a.norm(dim=1)
    cos = (a.detach() @ n0) * h.detach()
    good = (cos > np.cos(np.radians(max_tilt_deg))) & (w.sum(1) >= 50)
    return torch.where(good, h, torch.full_like(h, float("nan")))


def metric_depth(q, f_ratio: float):
    """Metric depth (m) from the network's normalised inverse depth q: (1 / q) * f / f0."""
    return f_ratio / q


def source_transforms(motions_R, motions_t, log_len, k):
    """T_src_tgt (B, 4, 4) of the sources k+1 and k-1 of targets k (B,) long.

    motions_R (P, 3, 3), motions_t (P, 3) unit directions, log_len (P,) of pairs p -> p+1."""
    import torch

    b = len(k)
    s1 = torch.exp(log_len[k])[:, None]
    T_next = torch.eye(4).repeat(b, 1, 1)
    T_next[:, :3, :3] = motions_R[k]
    T_next[:, :3, 3] = s1 * motions_t[k]
    s0 = torch.exp(log_len[k - 1])[:, None]
    Rp, tp = motions_R[k - 1], s0 * motions_t[k - 1]
    T_prev = torch.eye(4).repeat(b, 1, 1)
    T_prev[:, :3, :3] = Rp.transpose(1, 2)
    T_prev[:, :3, 3] = -(Rp.transpose(1, 2) @ tp[:, :, None])[:, :, 0]
    return T_next, T_prev


def adaptation_loss(net, images, K, f_ratio, motions_R, motions_t, log_len, k, rays, road_mask, normal,
                    camera_height: float, cfg: DepthAdaptConfig, generator=None) -> dict:
    """The losses of targets k (B,) long: {"total", "photometric", "smoothness", "height",
    "height_ratio" (B,)}. images (N, 3, H, W) in [0, 1]; K (3, 3) at that size."""
    import torch

    from hybrid_vo.frontend.losses import edge_aware_smoothness, monocular_pose_loss

    tgt = images[k]
    if cfg.train == "decoder":
        with torch.no_grad():
            feats = net.encode(tgt)
        q = net.decode(feats)[0][:, :1]
    else:
        q = net(tgt)[0][:, :1]
    depth = metric_depth(q, f_ratio)
    T_next, T_prev = source_transforms(motions_R, motions_t, log_len, k)
    Kb = torch.as_tensor(K, dtype=torch.float32).expand(len(k), 3, 3)
    photo = monocular_pose_loss(tgt, [images[k + 1], images[k - 1]], depth, Kb, [T_next, T_prev],
                                generator=generator)
    smooth = edge_aware_smoothness(q, tgt)
    h = road_height(depth, rays, road_mask, normal, cfg.height_trim)
    ok = torch.isfinite(h)
    ratio = torch.log(h[ok] / camera_height)
    height = (ratio ** 2).mean() if ok.any() else torch.zeros(())
    total = photo + cfg.smoothness * smooth + cfg.height_weight * height
    return {"total": total, "photometric": photo, "smoothness": smooth, "height": height,
            "height_ratio": torch.exp(ratio.detach())}


# -- the adaptation loop ---------------------------------------------------------------------
@dataclass
class AdaptReport:
    steps: int
    seconds: float
    targets: int                 # frames that had both neighbours' motion
    loss_first: float
    loss_last: float
    height_ratio_before: float   # median h_k / camera height over the targets, unadapted
    height_ratio_after: float
    scale: float                 # the factor the adapted depth's scale was multiplied by
    lengths: list                # adapted per-pair lengths (m), NaN where no motion
    resumed_at: int = 0

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _trainable(net, cfg: DepthAdaptConfig) -> list:
    params = net.decoder_parameters() if cfg.train == "decoder" else list(net.parameters())
    keep = {id(p) for p in params}
    for p in net.parameters():
        p.requires_grad_(id(p) in keep)
    return params


def _median_height_ratio(net, images, f_ratio, rays, mask, normal, targets, cam_h, trim) -> float:
    import torch

    out = []
    with torch.no_grad():
        for i in range(0, len(targets), 8):
            q = net(images[targets[i:i + 8]])[0][:, :1]
            out.append(road_height(metric_depth(q, f_ratio), rays, mask, normal, trim) / cam_h)
    r = torch.cat(out).numpy() if out else np.array([])
    r = r[np.isfinite(r)]
    return float(np.median(r)) if r.size else float("nan")


def adapt_depth_net(net, images, K: np.ndarray, motions: list, road_mask: np.ndarray, normal: np.ndarray,
                    camera_height: float, cfg: DepthAdaptConfig, state_path: str | Path | None = None,
                    state_tag: str = "", progress: bool = False) -> AdaptReport:
    """Adapt ``net`` (a DepthNet, changed in place) to a sequence.

    images: (N, 3, H, W) float32 torch tensor in [0, 1] at the network's size; K: (3, 3) at
    that size; motions: N-1 :class:`PairMotion` or None (pair not measured); road_mask: (H, W)
    bool road region; normal: (3,) the rig's road normal (camera frame, pointing down);
    state_path: where the resumable state is written every ``cfg.checkpoint_every`` steps (a
    run with the same state file and ``state_tag`` continues from it, bit-identical to an
    uninterrupted one; a state of another tag is started afresh).
    """
    import torch

    n = images.shape[0]
    if len(motions) != n - 1:
        raise ValueError(f"adapt: {len(motions)} motions for {n} frames")
    h, w = images.shape[-2:]
    f_ratio = float(K[0, 0]) / net.f0
    valid, targets, R, t = _pair_tensors(motions)
    rays = pixel_rays(K, h, w)
    mask = torch.as_tensor(np.asarray(road_mask, bool))
    net.eval()   # batch-norm statistics frozen: a few frames of one street are not a batch
    before = _median_height_ratio(net, images, f_ratio, rays, mask, normal, targets, camera_height,
                                  cfg.height_trim)
    lengths0 = [float(m.length) if m is not None else float("nan") for m in motions]
    if len(targets) == 0 or cfg.steps == 0:
        return AdaptReport(0, 0.0, len(targets), float("nan"), float("nan"), before, before, 1.0, lengths0)
    log_scale, log_len, opt, gen = _optimiser(net, cfg, motions, before)
    step0, first = 0, float("nan")
    sp = Path(state_path) if state_path is not None else None
    st = _load_state(sp, state_tag) if sp is not None else None
    if st is not None:
        step0, first = _restore(st, net, opt, log_len, log_scale, gen)
        log.info(f"depth adapt: resuming at step {step0} of {cfg.steps} ({sp})")
    t0, last = time.perf_counter(), float("nan")
    for step in _step_range(step0, cfg.steps, progress):
        idx = torch.as_tensor(targets)[torch.randint(len(targets), (cfg.batch,), generator=gen)]
        L = adaptation_loss(net, images, K, f_ratio * torch.exp(log_scale), R, t, log_len + log_scale, idx,
                            rays, mask, normal, camera_height, cfg, gen)
        opt.zero_grad(set_to_none=True)
        L["total"].backward()
        opt.step()
        last = float(L["total"].detach())
        if step == 0:
            first = last
        done = step + 1
        if sp is not None and (done % cfg.checkpoint_every == 0 or done == cfg.steps):
            _save_state(sp, {"net": net.state_dict(), "opt": opt.state_dict(), "log_len": log_len.detach().clone(),
                             "log_scale": log_scale.detach().clone(), "generator": gen.get_state(), "step": done,
                             "loss_first": first, "tag": state_tag, "version": ADAPT_VERSION})
    for p in net.parameters():
        p.requires_grad_(True)
    scale = float(torch.exp(log_scale.detach()))
    net.f0 = net.f0 / scale   # the scale baked into the network: depth = (1 / q) * f / f0
    after = _median_height_ratio(net, images, float(K[0, 0]) / net.f0, rays, mask, normal, targets,
                                 camera_height, cfg.height_trim)
    lengths = [float(np.exp(x) * scale) if v else float("nan") for x, v in zip(log_len.detach().tolist(), valid)]
    return AdaptReport(cfg.steps, time.perf_counter() - t0, len(targets), first, last, before, after,
                       scale, lengths, resumed_at=step0)


def _optimiser(net, cfg: DepthAdaptConfig, motions: list, height_ratio: float):
    """(log_scale, log_len, Adam, generator) of an adaptation. Depth and lengths share one scale
    exp(log_scale), which the photometric loss cannot see and the camera-height anchor sets; it
    starts where the unadapted road plane puts it (``height_ratio``: road height / camera height)."""
    import torch

    s0 = -np.log(height_ratio) if np.isfinite(height_ratio) and height_ratio > 0 else 0.0
    log_scale = torch.tensor(s0, dtype=torch.float32, requires_grad=True)
    log_len = torch.tensor([np.log(m.length) if m is not None else 0.0 for m in motions],
                           dtype=torch.float32, requires_grad=True)
    params = _trainable(net, cfg)
    opt = torch.optim.Adam([{"params": params, "lr": cfg.lr},
                            {"params": [log_len, log_scale], "lr": cfg.length_lr}])
    return log_scale, log_len, opt, torch.Generator().manual_seed(int(cfg.seed))


def _pair_tensors(motions: list):
    """(valid (N-1,) bool, target frames (M,) int64 whose both pairs are measured, R (N-1, 3, 3),
    t_unit (N-1, 3) float32 tensors; identity / zero where a pair is not measured)."""
    import torch

    n = len(motions) + 1
    valid = np.array([m is not None for m in motions])
    targets = np.array([k for k in range(1, n - 1) if valid[k - 1] and valid[k]], dtype=np.int64)
    R = torch.tensor(np.stack([m.R if m is not None else np.eye(3) for m in motions]), dtype=torch.float32)
    t = torch.tensor(np.stack([m.t_unit if m is not None else np.zeros(3) for m in motions]), dtype=torch.float32)
    return valid, targets, R, t


def _restore(st: dict, net, opt, log_len, log_scale, gen) -> tuple[int, float]:
    """Put a saved adaptation state back; returns (its step, its first loss)."""
    import torch

    net.load_state_dict(st["net"])
    opt.load_state_dict(st["opt"])
    with torch.no_grad():
        log_len.copy_(st["log_len"])
        log_scale.copy_(st["log_scale"])
    gen.set_state(st["generator"])
    return int(st["step"]), float(st["loss_first"])


def _step_range(step0: int, steps: int, progress: bool):
    """Steps step0..steps-1, with a progress bar when asked and more than one is left."""
    if not (progress and steps - step0 > 1):
        return range(step0, steps)
    from tqdm import tqdm

    return tqdm(range(step0, steps), desc="adapt depth", unit="step", total=steps, initial=step0)


def _load_state(path: Path, tag: str) -> dict | None:
    """The resumable state at ``path`` when it is one of this run (its tag and version)."""
    import torch

    if not path.is_file():
        return None
    try:
        st = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - a torn or foreign file is restarted, not trusted
        log.warning(f"depth adapt: state {path} unreadable ({type(exc).__name__}); starting afresh")
        return None
    if not isinstance(st, dict) or st.get("tag") != tag or st.get("version") != ADAPT_VERSION:
        return None
    return st


def _save_state(path: Path, state: dict) -> None:
    import torch

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
