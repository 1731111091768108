"""The dual-stream L-VO network (paper Sec. 3.4).

Stream A sees the 2D flow (2 channels), stream B the depth flow. Each stream is four 3x3
convolutions of stride 2 with 64, 128, 256, 512 channels (times ``width``) and ReLU, no
pooling. The two n-channel maps (n = 512) are concatenated (2n channels) and squeezed by a
1x1 convolution to n/4 = 128 channels -- the paper writes F_3D in R^{h x w x n/4}; we read n
as the channels of one stream. The flattened squeezed map feeds two three-layer fully
connected regressors (128, 128 hidden units, ReLU):

* translation head, 6 outputs: (mu_x, mu_z, log sigma_x, log sigma_z, rho_raw, y), metres;
  rho = tanh(rho_raw) (see :mod:`hybrid_vo.lvo.bivariate`);
* rotation head, 3 outputs: Euler angles (e_z, e_y, e_x) in DEGREES (R = Rz Ry Rx,
  docs/conventions.md); degrees keep the targets near unit scale.

What goes into stream B (``depth_inputs``): "fz" is the paper's depth flow F_Z alone;
"fz+invdepth" (default) adds the inverse depth D_k of frame k as a second channel, which
tells the network the metric depth at which the flow happens (translation = flow x depth /
focal), the scale cue a monocular VO needs.

Input normalisation (:func:`normalise_inputs`): flow is divided by the image width and
multiplied by ``FLOW_SCALE`` (= flow in units of 1/32 of the width, ~1 for KITTI speeds at
320x96, and independent of the resolution); inverse depth is multiplied by
``INV_DEPTH_SCALE`` (= 10 m / z), and F_Z by ``DEPTH_FLOW_SCALE`` (a 1 m step towards a
wall 10 m away gives ~2); both are clamped to [-CLAMP, CLAMP].

The L-VO(2D) ablation (``variant="2d"``) keeps only stream A; the squeeze maps n -> n/4.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from torch import nn

FLOW_SCALE = 32.0
INV_DEPTH_SCALE = 10.0
DEPTH_FLOW_SCALE = 200.0
CLAMP = 20.0


@dataclass(frozen=True)
class LVOArch:
    """Everything that fixes the parameter shapes; stored in checkpoints and compared on load."""

    variant: str = "3d"                 # "3d" (dual stream) or "2d" (flow stream only)
    width: float = 1.0                  # channel multiplier; 1.0 = paper (64, 128, 256, 512)
    input_size: tuple[int, int] = (320, 96)   # (W, H) the FC layers are sized for
    depth_inputs: str = "fz+invdepth"   # "fz" or "fz+invdepth"
    hidden: int = 128
    channels: tuple[int, ...] = field(default=(64, 128, 256, 512))

    def __post_init__(self):
        if self.variant not in ("3d", "2d"):
            raise ValueError(f"variant must be '3d' or '2d', got {self.variant!r}")
        if self.depth_inputs not in ("fz", "fz+invdepth"):
            raise ValueError(f"depth_inputs must be 'fz' or 'fz+invdepth', got {self.depth_inputs!r}")

    @property
    def stream_channels(self) -> tuple[int, ...]:
        return tuple(max(4, int(round(c * self.width))) for c in self.channels)

    @property
    def depth_in_channels(self) -> int:
        return 1 if self.depth_inputs == "fz" else 2

    @property
    def feature_hw(self) -> tuple[int, int]:
        """(h, w) after the four stride-2 convolutions (padding 1)."""
        W, H = self.input_size
        for _ in self.channels:
            H, W = (H + 1) // 2, (W + 1) // 2
        return H, W

    def to_dict(self) -> dict:
        d = asdict(self)
        d["input_size"] = list(self.input_size)
        d["channels"] = list(self.channels)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "LVOArch":
        d = dict(d)
        d["input_size"] = tuple(d["input_size"])
        d["channels"] = tuple(d["channels"])
        return cls(**d)


def conv_stream(in_ch: int, channels: tuple[int, ...]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for c in channels:
        layers += [nn.Conv2d(in_ch, c, 3, stride=2, padding=1), nn.ReLU(inplace=True)]
        in_ch = c
    return nn.Sequential(*layers)


def regressor(in_features: int, hidden: int, out: int) -> nn.Sequential:
    """Three fully connected layers: in -> hidden -> hidden -> out, ReLU between."""
    return nn.Sequential(nn.Linear(in_features, hidden), nn.ReLU(inplace=True),
                         nn.Linear(hidden, hidden), nn.ReLU(inplace=True),
                         nn.Linear(hidden, out))


def normalise_inputs(flow3d: torch.Tensor, inv_depth_k: torch.Tensor, arch: LVOArch,
                     image_width: int | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
    """(B, 3, H, W) 3D flow (u, v px, F_Z 1/m) and (B, 1, H, W) inverse depth (1/m) ->
    network inputs (flow stream (B, 2, H, W), depth stream (B, 1|2, H, W) or None for 2D)."""
    W = flow3d.shape[-1] if image_width is None else image_width
    xy = flow3d[:, :2] * (FLOW_SCALE / W)
    if arch.variant == "2d":
        return xy, None
    fz = (flow3d[:, 2:3] * DEPTH_FLOW_SCALE).clamp(-CLAMP, CLAMP)
    if arch.depth_inputs == "fz":
        return xy, fz
    d = torch.nan_to_num(inv_depth_k, nan=0.0).clamp_min(0.0) * INV_DEPTH_SCALE
    return xy, torch.cat([fz, d.clamp(max=CLAMP)], dim=1)


class LVONet(nn.Module):
    """Dual-stream L-VO regressor. forward(flow_in, depth_in) -> (trans (B, 6), rot (B, 3)).

    Inputs are the *normalised* streams of :func:`normalise_inputs` at ``arch.input_size``.
    """

    def __init__(self, arch: LVOArch | None = None):
        super().__init__()
        self.arch = arch or LVOArch()
        # bf16 autocast of the convolution streams and the squeeze (training speed on CPUs
        # with AMX / on GPUs); the regressors always run in float32. Not part of the arch.
        self.conv_bf16 = False
        ch = self.arch.stream_channels
        n = ch[-1]
        self.flow_stream = conv_stream(2, ch)
        if self.arch.variant == "3d":
            self.depth_stream = conv_stream(self.arch.depth_in_channels, ch)
            cat_ch = 2 * n
        else:
            self.depth_stream = None
            cat_ch = n
        self.squeeze = nn.Sequential(nn.Conv2d(cat_ch, n // 4, 1), nn.ReLU(inplace=True))
        h, w = self.arch.feature_hw
        flat = (n // 4) * h * w
        self.trans_head = regressor(flat, self.arch.hidden, 6)
        self.rot_head = regressor(flat, self.arch.hidden, 3)
        self._init_heads()

    def _init_heads(self) -> None:
        # start near the data: small means, sigma ~ exp(-2) m, rho ~ 0
        for head in (self.trans_head, self.rot_head):
            last = head[-1]
            nn.init.normal_(last.weight, std=1e-3)
            nn.init.zeros_(last.bias)
        with torch.no_grad():
            self.trans_head[-1].bias[2:4] = -2.0

    def forward(self, flow_in: torch.Tensor, depth_in: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        W, H = self.arch.input_size
        if flow_in.shape[-2:] != (H, W):
            raise ValueError(f"L-VO input must be {W}x{H}, got {flow_in.shape[-1]}x{flow_in.shape[-2]}")
        if self.depth_stream is not None and depth_in is None:
            raise ValueError("the 3D L-VO needs the depth-flow stream input")
        with torch.autocast(flow_in.device.type, dtype=torch.bfloat16, enabled=self.conv_bf16):
            feats = [self.flow_stream(flow_in)]
            if self.depth_stream is not None:
                feats.append(self.depth_stream(depth_in))
            f3d = self.squeeze(torch.cat(feats, dim=1))
        f3d = f3d.float().flatten(1)
        return self.trans_head(f3d), self.rot_head(f3d)
