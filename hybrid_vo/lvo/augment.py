"""Augmentation of cached L-VO pairs (flow + inverse depth; the images are gone by then):
the mirror about the principal point, the exact scene scale, flow noise and a smooth
inverse-depth error (module docstring of :mod:`hybrid_vo.lvo.train`), and the associated-pair
cache the layer runs once for (:class:`AssociatedPairs`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.lvo.assoc_cache import associated_inputs
from hybrid_vo.lvo.train_config import LVOAugConfig
from hybrid_vo.training.checkpoint import unwrap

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
    memory map or an array; :func:`hybrid_vo.lvo.assoc_cache.associated_inputs`), their labels t,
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

    net = unwrap(model)
    x = batch["x"].to(device)
    flow_in, depth_in = normalise_inputs(x[:, :3], x[:, 3:4], net.arch)
    if getattr(net, "conv_bf16", False):
        cl = torch.channels_last
        flow_in = flow_in.contiguous(memory_format=cl)
        depth_in = None if depth_in is None else depth_in.contiguous(memory_format=cl)
    return model(flow_in, depth_in)
