"""A compact monocular depth network (Godard-style encoder-decoder with skip connections).

Input: (B, 3, H, W) float images in [0, 1] (grey images replicated to three channels),
H and W multiples of 32 (the working size is 320x96). Output: a list of ``n_scales``
(B, out_ch, H / 2^s, W / 2^s) tensors of *normalised inverse depth* q, finest first.

Output mapping (documented contract, used by the losses and the predictor):
    q = 1 / max_depth + (1 / min_depth - 1 / max_depth) * sigmoid(logit)      [1/m]
q is the inverse depth the scene would have if the camera's focal length were the
reference focal ``f0`` (in pixels at the image size fed to the network). For a camera of
focal f at that image size the metric depth is  depth = (1 / q) * f / f0  : the same image
seen through a longer lens shows things that are farther away. Stereo disparity in pixels
follows as  disparity = f * baseline / depth = f0 * baseline * q,  so the stereo losses need
only f0 and the baseline.

out_ch = 2 gives Godard's left and right inverse depths (both predicted from the left
image) for the left-right consistency loss; channel 0 is the one used at inference.
"""
from __future__ import annotations

import torch
from torch import nn
import torch.nn.functional as F

#: Reference focal length (pixels at 320x96): KITTI odometry camera 2, 718.856 * 320 / 1241.
F0_DEFAULT = 185.37


def _conv(cin, cout, stride=1):
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ELU(inplace=True))


class _ResBlock(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.c1 = nn.Conv2d(c, c, 3, 1, 1, bias=False)
        self.b1 = nn.BatchNorm2d(c)
        self.c2 = nn.Conv2d(c, c, 3, 1, 1, bias=False)
        self.b2 = nn.BatchNorm2d(c)

    def forward(self, x):
        y = F.elu(self.b1(self.c1(x)), inplace=True)
        return F.elu(x + self.b2(self.c2(y)), inplace=True)


class DepthNet(nn.Module):
    """Encoder (5 stride-2 stages with residual blocks) + decoder with skips and
    multi-scale sigmoid outputs. ``arch()`` returns the dict checkpoints record."""

    def __init__(self, enc=(16, 32, 64, 96, 128), dec=(12, 24, 48, 64, 96), n_scales: int = 4,
                 out_ch: int = 2, min_depth: float = 0.5, max_depth: float = 100.0,
                 f0: float = F0_DEFAULT):
        super().__init__()
        self.enc_ch, self.dec_ch = tuple(int(c) for c in enc), tuple(int(c) for c in dec)
        assert len(self.enc_ch) == 5 and len(self.dec_ch) == 5 and 1 <= n_scales <= 4
        self.n_scales, self.out_ch = int(n_scales), int(out_ch)
        self.min_depth, self.max_depth, self.f0 = float(min_depth), float(max_depth), float(f0)
        self.register_buffer("mean", torch.tensor([0.45, 0.45, 0.45]).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor([0.225, 0.225, 0.225]).view(1, 3, 1, 1), persistent=False)
        stages, cin = [], 3
        for i, c in enumerate(self.enc_ch):
            layers = [_conv(cin, c, 2)]
            if i >= 1:
                layers.append(_ResBlock(c))
            stages.append(nn.Sequential(*layers))
            cin = c
        self.encoder = nn.ModuleList(stages)
        # decoder level i works at 1/2^i resolution; level 4 input is the bottleneck (1/32)
        self.up_conv = nn.ModuleList()
        self.fuse_conv = nn.ModuleList()
        cin = self.enc_ch[4]
        for i in range(4, -1, -1):
            cout = self.dec_ch[i]
            self.up_conv.append(_conv(cin, cout))
            skip = self.enc_ch[i - 1] if i > 0 else 0
            self.fuse_conv.append(_conv(cout + skip, cout))
            cin = cout
        self.heads = nn.ModuleList(nn.Conv2d(self.dec_ch[s], self.out_ch, 3, 1, 1) for s in range(self.n_scales))
        # start near 10 m everywhere (a sensible prior for street scenes; an initial
        # disparity of half the image width would stall the stereo losses)
        lo, hi = 1.0 / self.max_depth, 1.0 / self.min_depth
        s0 = min(max((0.1 - lo) / (hi - lo), 1e-4), 1 - 1e-4)
        for h in self.heads:
            nn.init.normal_(h.weight, std=1e-3)
            nn.init.constant_(h.bias, float(torch.log(torch.tensor(s0 / (1 - s0)))))

    def arch(self) -> dict:
        return {"name": "depthnet", "enc": list(self.enc_ch), "dec": list(self.dec_ch),
                "n_scales": self.n_scales, "out_ch": self.out_ch, "min_depth": self.min_depth,
                "max_depth": self.max_depth, "f0": self.f0}

    @classmethod
    def from_arch(cls, arch: dict) -> "DepthNet":
        a = {k: v for k, v in arch.items() if k != "name"}
        return cls(**a)

    def to_inv_depth(self, logit: torch.Tensor) -> torch.Tensor:
        lo, hi = 1.0 / self.max_depth, 1.0 / self.min_depth
        return lo + (hi - lo) * torch.sigmoid(logit)

    def forward(self, img: torch.Tensor) -> list[torch.Tensor]:
        x = (img - self.mean) / self.std
        feats = []
        for stage in self.encoder:
            x = stage(x)
            feats.append(x)
        outs = {}
        x = feats[4]
        for j, i in enumerate(range(4, -1, -1)):
            x = self.up_conv[j](x)
            x = F.interpolate(x, scale_factor=2.0, mode="nearest")
            if i > 0:
                x = torch.cat([x, feats[i - 1]], dim=1)
            x = self.fuse_conv[j](x)
            if i < self.n_scales:
                outs[i] = self.to_inv_depth(self.heads[i](x))
        return [outs[s] for s in range(self.n_scales)]
