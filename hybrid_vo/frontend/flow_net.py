"""A compact PWC-Net-style optical flow network (Sun et al. 2018), small enough for a CPU.

Shared feature pyramid (1/2 .. 1/16), at each level from coarse to fine: warp the second
image's features by the upsampled flow, a local correlation cost volume (radius r), and a
small estimator that refines the flow; a context stage at 1/4 and bilinear upsampling to
full resolution. Input: two (B, 3, H, W) images in [0, 1], H and W multiples of 16.
Output: list of flows finest first, (B, 2, H, W) then 1/4, 1/8, 1/16, in pixels of the
*full* image (coarse levels are in full-image pixels too, so one target scale fits all).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hybrid_vo.errors import InputError
from hybrid_vo.training.checkpoint import load_network


def _conv(cin, cout, stride=1):
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1), nn.LeakyReLU(0.1, inplace=True))


def correlation(f1: torch.Tensor, f2: torch.Tensor, radius: int) -> torch.Tensor:
    """Local cost volume: mean over channels of f1 * f2 shifted by (dx, dy) in [-r, r]^2,
    (B, (2r+1)^2, H, W)."""
    b, c, h, w = f1.shape
    p = F.pad(f2, (radius, radius, radius, radius))
    out = []
    for dy in range(2 * radius + 1):
        for dx in range(2 * radius + 1):
            out.append((f1 * p[:, :, dy:dy + h, dx:dx + w]).mean(1, keepdim=True))
    return F.leaky_relu(torch.cat(out, 1), 0.1)


def warp_features(feat: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
    """feat sampled at x + flow(x), flow (B, 2, h, w) in pixels of this level; zeros outside."""
    b, _, h, w = feat.shape
    v, u = torch.meshgrid(torch.arange(h, dtype=feat.dtype, device=feat.device),
                          torch.arange(w, dtype=feat.dtype, device=feat.device), indexing="ij")
    gx = 2.0 * (u + flow[:, 0]) / max(w - 1, 1) - 1.0
    gy = 2.0 * (v + flow[:, 1]) / max(h - 1, 1) - 1.0
    return F.grid_sample(feat, torch.stack([gx, gy], -1), mode="bilinear", padding_mode="zeros",
                         align_corners=True)


class FlowNet(nn.Module):
    """Levels 1/16, 1/8, 1/4 refine the flow; ``arch()`` is what checkpoints record."""

    def __init__(self, feat=(16, 32, 48, 64), radius: int = 3, est=(64, 48, 32)):
        super().__init__()
        self.feat_ch, self.radius, self.est_ch = tuple(int(c) for c in feat), int(radius), tuple(int(c) for c in est)
        layers, cin = [], 3
        for c in self.feat_ch:
            layers.append(nn.Sequential(_conv(cin, c, 2), _conv(c, c)))
            cin = c
        self.pyramid = nn.ModuleList(layers)
        nd = (2 * self.radius + 1) ** 2
        self.estimators = nn.ModuleList()
        for lvl in (3, 2, 1):  # feature index: 3 = 1/16, 2 = 1/8, 1 = 1/4
            cin = nd + self.feat_ch[lvl] + 2
            e1, e2, e3 = self.est_ch
            self.estimators.append(nn.Sequential(_conv(cin, e1), _conv(e1, e2), _conv(e2, e3),
                                                 nn.Conv2d(e3, 2, 3, 1, 1)))
        c = self.feat_ch[1] + 2
        self.context = nn.Sequential(nn.Conv2d(c, 32, 3, 1, 1), nn.LeakyReLU(0.1, inplace=True),
                                     nn.Conv2d(32, 32, 3, 1, 2, dilation=2), nn.LeakyReLU(0.1, inplace=True),
                                     nn.Conv2d(32, 32, 3, 1, 4, dilation=4), nn.LeakyReLU(0.1, inplace=True),
                                     nn.Conv2d(32, 2, 3, 1, 1))
        for e in self.estimators:
            nn.init.zeros_(e[-1].weight)
            nn.init.zeros_(e[-1].bias)
        nn.init.zeros_(self.context[-1].weight)
        nn.init.zeros_(self.context[-1].bias)

    def arch(self) -> dict:
        return {"name": "flownet", "feat": list(self.feat_ch), "radius": self.radius, "est": list(self.est_ch)}

    @classmethod
    def from_arch(cls, arch: dict) -> "FlowNet":
        return cls(**{k: v for k, v in arch.items() if k != "name"})

    def _features(self, x):
        x = (x - 0.45) / 0.225
        out = []
        for layer in self.pyramid:
            x = layer(x)
            out.append(x)
        return out

    def forward(self, img1: torch.Tensor, img2: torch.Tensor) -> list[torch.Tensor]:
        H, W = img1.shape[-2:]
        b = img1.shape[0]
        feats = self._features(torch.cat([img1, img2], 0))
        f1 = [f[:b] for f in feats]
        f2 = [f[b:] for f in feats]
        flows = []
        flow = None  # in pixels of the current level
        for k, lvl in enumerate((3, 2, 1)):
            a, c = f1[lvl], f2[lvl]
            h, w = a.shape[-2:]
            if flow is None:
                flow = a.new_zeros(b, 2, h, w)
                warped = c
            else:
                flow = 2.0 * F.interpolate(flow, size=(h, w), mode="bilinear", align_corners=False)
                warped = warp_features(c, flow)
            cost = correlation(a, warped, self.radius)
            flow = flow + self.estimators[k](torch.cat([cost, a, flow], 1))
            flows.append(flow * (W / w))
        flow = flow + self.context(torch.cat([f1[1], flow], 1))
        flows[-1] = flow * (W / flow.shape[-1])
        full = F.interpolate(flow, size=(H, W), mode="bilinear", align_corners=False) * (W / flow.shape[-1])
        return [full] + flows[::-1]


WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
DEFAULT_FLOW_WEIGHTS = WEIGHTS_DIR / "flow_synth_320x96.pt"


def load_flow_net(path: str | Path | None = None, device: str = "cpu") -> tuple[FlowNet, dict]:
    """The flow network and its checkpoint dict (None: the shipped weights)."""
    p = Path(path) if path is not None else DEFAULT_FLOW_WEIGHTS
    if not p.is_file():
        raise InputError("flow weights not found" + (" (shipped learned flow missing: use 'dis' or train it "
                                                     "with `hybrid-vo train flow`)" if path is None else ""), p)
    net, ck = load_network(p, FlowNet, "flownet", "flow network")
    return net.to(device).eval(), ck


def _to_tensor(img: np.ndarray) -> torch.Tensor:
    im = np.asarray(img)
    if im.ndim == 2:
        im = np.repeat(im[..., None], 3, axis=2)
    return torch.from_numpy(np.ascontiguousarray(im.transpose(2, 0, 1))).float().div_(255.0)[None]


def predict_flow(net: FlowNet, img1: np.ndarray, img2: np.ndarray, device: str = "cpu") -> np.ndarray:
    """(H, W, 2) float32 flow img1 -> img2. Sizes that are not multiples of 16 are padded
    (replicate) and the result cropped."""
    H, W = img1.shape[:2]
    x1, x2 = _to_tensor(img1).to(device), _to_tensor(img2).to(device)
    ph, pw = (-H) % 16, (-W) % 16
    if ph or pw:
        x1 = F.pad(x1, (0, pw, 0, ph), mode="replicate")
        x2 = F.pad(x2, (0, pw, 0, ph), mode="replicate")
    with torch.no_grad():
        flow = net(x1, x2)[0][0, :, :H, :W]
    return np.ascontiguousarray(flow.permute(1, 2, 0).cpu().numpy(), dtype=np.float32)
