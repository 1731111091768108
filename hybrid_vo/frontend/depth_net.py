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

Encoders: ``"compact"`` (5 stride-2 stages, one residual block from the second on) or
``"resnet"`` (a ResNet-style encoder as monodepth2's ResNet-18: a stride-2 stem, then stages
of ``blocks`` basic blocks at 1/4 .. 1/32, widths ``enc``). Both feed the same skip decoder.

Confidence: with ``conf=True`` every output scale has one more channel after the out_ch
inverse depths, ``s = log b``: the log of the expected relative error |q - q_true| / q_true of
channel 0 (a Laplacian scale, trained by negative log-likelihood on the supervised targets).
``exp(-s)`` is high where the network expects to be right.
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


class _BasicBlock(nn.Module):
    """ResNet basic block (two 3x3 convolutions, ReLU), strided with a 1x1 projection."""

    def __init__(self, cin, cout, stride=1):
        super().__init__()
        self.c1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.b1 = nn.BatchNorm2d(cout)
        self.c2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.b2 = nn.BatchNorm2d(cout)
        self.proj = None
        if stride != 1 or cin != cout:
            self.proj = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        y = F.relu(self.b1(self.c1(x)), inplace=True)
        y = self.b2(self.c2(y))
        return F.relu(y + (x if self.proj is None else self.proj(x)), inplace=True)


def _compact_encoder(widths) -> list[nn.Module]:
    stages, cin = [], 3
    for i, c in enumerate(widths):
        layers = [_conv(cin, c, 2)]
        if i >= 1:
            layers.append(_ResBlock(c))
        stages.append(nn.Sequential(*layers))
        cin = c
    return stages


def _resnet_encoder(widths, blocks) -> list[nn.Module]:
    """Stem (7x7 stride 2) at 1/2, then max-pool + blocks[0] at 1/4 and strided stages."""
    stem = nn.Sequential(nn.Conv2d(3, widths[0], 7, 2, 3, bias=False), nn.BatchNorm2d(widths[0]),
                         nn.ReLU(inplace=True))
    stages, cin = [stem], widths[0]
    for i, (c, n) in enumerate(zip(widths[1:], blocks)):
        layers = [nn.MaxPool2d(3, 2, 1)] if i == 0 else []
        for j in range(int(n)):
            layers.append(_BasicBlock(cin, c, stride=2 if (j == 0 and i > 0) else 1))
            cin = c
        stages.append(nn.Sequential(*layers))
    return stages


ENCODERS = ("compact", "resnet")


class DepthNet(nn.Module):
    """Encoder (``encoder``: "compact" or "resnet", five stages at 1/2 .. 1/32) + decoder
    with skips and multi-scale sigmoid outputs (and, with ``conf``, a log-scale channel).
    ``arch()`` returns the dict checkpoints record."""

    def __init__(self, enc=(16, 32, 64, 96, 128), dec=(12, 24, 48, 64, 96), n_scales: int = 4,
                 out_ch: int = 2, min_depth: float = 0.5, max_depth: float = 100.0,
                 f0: float = F0_DEFAULT, encoder: str = "compact", blocks=(2, 2, 2, 2),
                 conf: bool = False):
        super().__init__()
        self.enc_ch, self.dec_ch = tuple(int(c) for c in enc), tuple(int(c) for c in dec)
        if len(self.enc_ch) != 5 or len(self.dec_ch) != 5 or not 1 <= n_scales <= 4:
            raise ValueError("DepthNet: enc and dec need 5 widths each and n_scales 1..4")
        if encoder not in ENCODERS:
            raise ValueError(f"DepthNet: encoder must be one of {ENCODERS}, got {encoder!r}")
        self.encoder_name, self.blocks, self.conf = str(encoder), tuple(int(b) for b in blocks), bool(conf)
        if len(self.blocks) != 4:
            raise ValueError("DepthNet: blocks needs 4 counts (the resnet stages at 1/4 .. 1/32)")
        self.n_scales, self.out_ch = int(n_scales), int(out_ch)
        self.min_depth, self.max_depth, self.f0 = float(min_depth), float(max_depth), float(f0)
        self.register_buffer("mean", torch.tensor([0.45, 0.45, 0.45]).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor([0.225, 0.225, 0.225]).view(1, 3, 1, 1), persistent=False)
        stages = (_compact_encoder(self.enc_ch) if self.encoder_name == "compact"
                  else _resnet_encoder(self.enc_ch, self.blocks))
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
        n_out = self.out_ch + int(self.conf)
        self.heads = nn.ModuleList(nn.Conv2d(self.dec_ch[s], n_out, 3, 1, 1) for s in range(self.n_scales))
        # start near 10 m everywhere (a sensible prior for street scenes; an initial
        # disparity of half the image width would stall the stereo losses)
        lo, hi = 1.0 / self.max_depth, 1.0 / self.min_depth
        s0 = min(max((0.1 - lo) / (hi - lo), 1e-4), 1 - 1e-4)
        for h in self.heads:
            nn.init.normal_(h.weight, std=1e-3)
            nn.init.constant_(h.bias, float(torch.log(torch.tensor(s0 / (1 - s0)))))
            if self.conf:   # expected relative error starts at exp(-1.5) = 0.22
                nn.init.constant_(h.bias[self.out_ch:], -1.5)

    def arch(self) -> dict:
        a = {"name": "depthnet", "enc": list(self.enc_ch), "dec": list(self.dec_ch),
             "n_scales": self.n_scales, "out_ch": self.out_ch, "min_depth": self.min_depth,
             "max_depth": self.max_depth, "f0": self.f0}
        if self.encoder_name != "compact" or self.conf:   # older checkpoints: compact, no conf
            a.update(encoder=self.encoder_name, blocks=list(self.blocks), conf=self.conf)
        return a

    @classmethod
    def from_arch(cls, arch: dict) -> "DepthNet":
        a = {k: v for k, v in arch.items() if k != "name"}
        return cls(**a)

    def to_inv_depth(self, logit: torch.Tensor) -> torch.Tensor:
        lo, hi = 1.0 / self.max_depth, 1.0 / self.min_depth
        return lo + (hi - lo) * torch.sigmoid(logit)

    def encode(self, img: torch.Tensor) -> list[torch.Tensor]:
        """The five encoder features (1/2 .. 1/32) of images (B, 3, H, W) in [0, 1]."""
        x = (img - self.mean) / self.std
        feats = []
        for stage in self.encoder:
            x = stage(x)
            feats.append(x)
        return feats

    def decode(self, feats: list[torch.Tensor]) -> list[torch.Tensor]:
        """The multi-scale outputs (finest first) from :meth:`encode`'s features."""
        outs = {}
        x = feats[4]
        for j, i in enumerate(range(4, -1, -1)):
            x = self.up_conv[j](x)
            x = F.interpolate(x, scale_factor=2.0, mode="nearest")
            if i > 0:
                x = torch.cat([x, feats[i - 1]], dim=1)
            x = self.fuse_conv[j](x)
            if i < self.n_scales:
                h = self.heads[i](x)
                q = self.to_inv_depth(h[:, :self.out_ch])
                outs[i] = torch.cat([q, h[:, self.out_ch:]], 1) if self.conf else q
        return [outs[s] for s in range(self.n_scales)]

    def decoder_parameters(self) -> list[nn.Parameter]:
        """The decoder's and heads' parameters (what test-time adaptation trains by default)."""
        return [p for m in (self.up_conv, self.fuse_conv, self.heads) for p in m.parameters()]

    def forward(self, img: torch.Tensor) -> list[torch.Tensor]:
        return self.decode(self.encode(img))
