"""3D flow association layer (paper Sec. 3.3).

Given dense 2D flow F_XY (pixels, frame k -> k+1) and the inverse depth maps D_k, D_{k+1},
the depth flow is

    F_Z(p) = D_{k+1}(p + F_XY(p)) - D_k(p)

with D_{k+1} sampled bilinearly at the flowed position. The 3D flow is the concatenation
(F_XY, F_Z). Following the paper, inverse depth (1/m) is used rather than depth.

Pixels that cannot be associated -- the flowed position leaves the image, or D_k(p) or the
bilinear support of D_{k+1} is invalid (0, negative or NaN) -- get F_Z interpolated from
valid neighbours with a pull-push (pyramid normalised convolution) fill, which is
differentiable with respect to the valid values. The fraction of filled pixels is reported.

Everything here is pure torch; shapes are (B, C, H, W).
"""
from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn


class AssociationOutput(NamedTuple):
    """flow3d: (B, 3, H, W) = (u, v, F_Z) with u, v in pixels and F_Z in 1/m;
    valid: (B, 1, H, W) bool, True where F_Z was associated (not filled);
    fill_fraction: (B,) fraction of pixels whose F_Z was filled."""

    flow3d: torch.Tensor
    valid: torch.Tensor
    fill_fraction: torch.Tensor


def _valid_inverse_depth(d: torch.Tensor) -> torch.Tensor:
    return torch.isfinite(d) & (d > 0)


def sample_bilinear(img: torch.Tensor, flow: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Sample ``img`` (B, C, H, W) at p + flow(p), flow (B, 2, H, W) in pixels (u, v).

    Pixel centres are at integer coordinates (align_corners=True). Returns the samples
    (B, C, H, W) and a bool mask (B, 1, H, W) of positions inside the image.
    """
    B, _, H, W = flow.shape
    ys, xs = torch.meshgrid(torch.arange(H, dtype=flow.dtype, device=flow.device),
                            torch.arange(W, dtype=flow.dtype, device=flow.device), indexing="ij")
    x = xs + flow[:, 0]
    y = ys + flow[:, 1]
    inside = (x >= 0) & (x <= W - 1) & (y >= 0) & (y <= H - 1)
    gx = 2.0 * x / max(W - 1, 1) - 1.0
    gy = 2.0 * y / max(H - 1, 1) - 1.0
    grid = torch.stack([gx, gy], dim=-1)
    out = F.grid_sample(img, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    return out, inside.unsqueeze(1)


def pull_push_fill(x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Fill the invalid pixels of ``x`` (B, C, H, W) from valid neighbours.

    Pull: a pyramid of 2x2 normalised averages (sum(x*m) / sum(m)) until every coarse cell
    has support; push: bilinear up-sampling of the coarser filled level into the holes.
    Valid pixels are returned unchanged; holes get a smooth, local interpolation. Gradients
    flow to the valid values. An image without any valid pixel is filled with 0.
    """
    m = valid.to(x.dtype)
    if bool(valid.all()):
        return x
    H, W = x.shape[-2:]
    if H == 1 and W == 1:
        return torch.where(valid, x, torch.zeros_like(x))
    num = F.avg_pool2d(x * m, 2, ceil_mode=True)
    den = F.avg_pool2d(m, 2, ceil_mode=True)
    coarse_valid = den > 0
    coarse = torch.where(coarse_valid, num / den.clamp_min(1e-12), torch.zeros_like(num))
    coarse = pull_push_fill(coarse, coarse_valid)
    up = F.interpolate(coarse, size=(H, W), mode="bilinear", align_corners=False)
    return torch.where(valid, x, up)


def associate_3d_flow(flow: torch.Tensor, inv_depth_k: torch.Tensor,
                      inv_depth_k1: torch.Tensor, support: float = 0.999) -> AssociationOutput:
    """The association layer as a function.

    flow: (B, 2, H, W) pixels k -> k+1; inv_depth_k, inv_depth_k1: (B, 1, H, W) in 1/m,
    0 or NaN = invalid. ``support`` is the least bilinear weight of valid D_{k+1} pixels a
    sample needs (0.999: all four neighbours valid; lower values renormalise over the valid
    ones).
    """
    if flow.ndim != 4 or flow.shape[1] != 2:
        raise ValueError(f"flow must be (B, 2, H, W), got {tuple(flow.shape)}")
    for name, d in (("inv_depth_k", inv_depth_k), ("inv_depth_k1", inv_depth_k1)):
        if d.shape != (flow.shape[0], 1) + flow.shape[2:]:
            raise ValueError(f"{name} must be (B, 1, H, W) = {(flow.shape[0], 1) + tuple(flow.shape[2:])}, "
                             f"got {tuple(d.shape)}")
    vk = _valid_inverse_depth(inv_depth_k)
    vk1 = _valid_inverse_depth(inv_depth_k1)
    dk = torch.where(vk, inv_depth_k, torch.zeros_like(inv_depth_k))
    dk1 = torch.where(vk1, inv_depth_k1, torch.zeros_like(inv_depth_k1))
    mk1 = vk1.to(flow.dtype)
    sampled = sample_bilinear(torch.cat([dk1 * mk1, mk1], dim=1), flow)
    (both, inside) = sampled
    num, weight = both[:, :1], both[:, 1:]
    warped = num / weight.clamp_min(1e-6)
    valid = vk & inside & (weight >= support)
    fz = torch.where(valid, warped - dk, torch.zeros_like(dk))
    fz = pull_push_fill(fz, valid)
    fill_fraction = 1.0 - valid.flatten(1).to(flow.dtype).mean(dim=1)
    return AssociationOutput(torch.cat([flow, fz], dim=1), valid, fill_fraction)


class FlowAssociation3D(nn.Module):
    """nn.Module wrapper of :func:`associate_3d_flow` (no parameters)."""

    def __init__(self, support: float = 0.999):
        super().__init__()
        self.support = float(support)

    def forward(self, flow: torch.Tensor, inv_depth_k: torch.Tensor,
                inv_depth_k1: torch.Tensor) -> AssociationOutput:
        return associate_3d_flow(flow, inv_depth_k, inv_depth_k1, self.support)
