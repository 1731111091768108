"""Losses for the depth and flow networks (pure torch, no I/O).

Images are (B, C, H, W) in [0, 1]; inverse depths (B, 1, H, W) in 1/m; disparities and flows
in pixels. Conventions follow Godard et al. 2017 (monodepth) and 2019 (monodepth2).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def ssim_dissimilarity(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """(1 - SSIM) / 2 per pixel with 3x3 average-pooled statistics, (B, C, H, W) in [0, 1]."""
    C1, C2 = 0.01 ** 2, 0.03 ** 2
    x = F.pad(x, (1, 1, 1, 1), mode="reflect")
    y = F.pad(y, (1, 1, 1, 1), mode="reflect")
    mu_x, mu_y = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sxx = F.avg_pool2d(x * x, 3, 1) - mu_x ** 2
    syy = F.avg_pool2d(y * y, 3, 1) - mu_y ** 2
    sxy = F.avg_pool2d(x * y, 3, 1) - mu_x * mu_y
    n = (2 * mu_x * mu_y + C1) * (2 * sxy + C2)
    d = (mu_x ** 2 + mu_y ** 2 + C1) * (sxx + syy + C2)
    return torch.clamp((1 - n / d) / 2, 0, 1)


def photometric_error(pred: torch.Tensor, target: torch.Tensor, alpha: float = 0.85) -> torch.Tensor:
    """Per-pixel appearance error alpha * SSIM + (1 - alpha) * L1, (B, 1, H, W)."""
    l1 = (pred - target).abs().mean(1, keepdim=True)
    return alpha * ssim_dissimilarity(pred, target).mean(1, keepdim=True) + (1 - alpha) * l1


def edge_aware_smoothness(inv_depth: torch.Tensor, img: torch.Tensor) -> torch.Tensor:
    """Edge-aware first-order smoothness of mean-normalised inverse depth (scalar)."""
    d = inv_depth / (inv_depth.mean((2, 3), keepdim=True) + 1e-7)
    dx = (d[..., :, 1:] - d[..., :, :-1]).abs()
    dy = (d[..., 1:, :] - d[..., :-1, :]).abs()
    ix = (img[..., :, 1:] - img[..., :, :-1]).abs().mean(1, keepdim=True)
    iy = (img[..., 1:, :] - img[..., :-1, :]).abs().mean(1, keepdim=True)
    return (dx * torch.exp(-ix)).mean() + (dy * torch.exp(-iy)).mean()


def _base_grid(b: int, h: int, w: int, device, dtype) -> tuple[torch.Tensor, torch.Tensor]:
    v, u = torch.meshgrid(torch.arange(h, device=device, dtype=dtype),
                          torch.arange(w, device=device, dtype=dtype), indexing="ij")
    return u.expand(b, h, w), v.expand(b, h, w)


def sample_at(img: torch.Tensor, u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Bilinear sample of img (B, C, H, W) at pixel coords u, v (B, H', W'); border padding."""
    h, w = img.shape[-2:]
    gx = 2.0 * u / max(w - 1, 1) - 1.0
    gy = 2.0 * v / max(h - 1, 1) - 1.0
    grid = torch.stack([gx, gy], dim=-1)
    return F.grid_sample(img, grid, mode="bilinear", padding_mode="border", align_corners=True)


def shift_horizontal(img: torch.Tensor, disp: torch.Tensor, sign: float) -> torch.Tensor:
    """img sampled at (u + sign * disp, v); disp (B, 1, H, W) in pixels."""
    b, _, h, w = img.shape
    u, v = _base_grid(b, h, w, img.device, img.dtype)
    return sample_at(img, u + sign * disp[:, 0], v)


def stereo_losses(left: torch.Tensor, right: torch.Tensor, q_left: torch.Tensor, q_right: torch.Tensor,
                  f0_baseline: torch.Tensor, smooth_w: float = 1e-3, lr_w: float = 1.0
                  ) -> dict[str, torch.Tensor]:
    """Godard's stereo losses at one scale (inverse depths already at image resolution).

    left, right: (B, 3, H, W) rectified pair; q_left, q_right: (B, 1, H, W) normalised inverse
    depths of each view; f0_baseline: (B,) f0 * baseline [px m], so disparity = f0 * B * q.
    The left view is rebuilt by sampling the right image at u - d_left (and vice versa).
    Returns appearance (both views), smoothness and left-right consistency terms.
    """
    s = f0_baseline.view(-1, 1, 1, 1)
    d_l, d_r = s * q_left, s * q_right
    left_rec = shift_horizontal(right, d_l, -1.0)
    right_rec = shift_horizontal(left, d_r, +1.0)
    appearance = photometric_error(left_rec, left).mean() + photometric_error(right_rec, right).mean()
    smooth = edge_aware_smoothness(q_left, left) + edge_aware_smoothness(q_right, right)
    d_r_in_l = shift_horizontal(d_r, d_l, -1.0)
    d_l_in_r = shift_horizontal(d_l, d_r, +1.0)
    # in units of image width, as Godard's width-normalised disparities
    lr = ((d_l - d_r_in_l).abs().mean() + (d_r - d_l_in_r).abs().mean()) / left.shape[-1]
    return {"appearance": appearance, "smooth": smooth_w * smooth, "lr": lr_w * lr}


def supervised_inv_depth_loss(q: torch.Tensor, q_gt: torch.Tensor, valid: torch.Tensor,
                              grad_w: float = 0.5) -> torch.Tensor:
    """L1 on normalised inverse depth (relative to the target) over valid pixels, plus an L1
    on its horizontal/vertical gradients where both neighbours are valid (sharp edges)."""
    valid = valid.to(q.dtype)
    n = valid.sum().clamp(min=1.0)
    scale = (q_gt * valid).sum() / n + 1e-6
    err = (q - q_gt) / scale
    loss = (err.abs() * valid).sum() / n
    if grad_w > 0:
        vx = valid[..., :, 1:] * valid[..., :, :-1]
        vy = valid[..., 1:, :] * valid[..., :-1, :]
        gx = (err[..., :, 1:] - err[..., :, :-1]).abs() * vx
        gy = (err[..., 1:, :] - err[..., :-1, :]).abs() * vy
        loss = loss + grad_w * (gx.sum() / vx.sum().clamp(min=1) + gy.sum() / vy.sum().clamp(min=1))
    return loss


def laplacian_relative_nll(q: torch.Tensor, log_b: torch.Tensor, q_gt: torch.Tensor,
                           valid: torch.Tensor) -> torch.Tensor:
    """Laplacian negative log-likelihood of the relative error r = |q - q_gt| / q_gt under the
    predicted scale b = exp(log_b): r / b + log b, mean over valid pixels. q is detached, so
    the loss trains the confidence channel only. All (B, 1, H, W)."""
    v = valid.to(q.dtype) * (q_gt > 0).to(q.dtype)
    r = (q.detach() - q_gt).abs() / q_gt.clamp(min=1e-6)
    log_b = log_b.clamp(-7.0, 3.0)
    nll = r * torch.exp(-log_b) + log_b
    return (nll * v).sum() / v.sum().clamp(min=1.0)


def reproject(depth: torch.Tensor, K: torch.Tensor, T_src_tgt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Where each target pixel lands in the source image.

    depth: (B, 1, H, W) metric depth of the target; K: (B, 3, 3); T_src_tgt: (B, 4, 4) maps
    target-camera points into the source camera (T_src_tgt = inv(T_w_src) @ T_w_tgt).
    Returns u, v (B, H, W) pixel coords in the source and a (B, 1, H, W) in-front mask.
    """
    b, _, h, w = depth.shape
    u, v = _base_grid(b, h, w, depth.device, depth.dtype)
    pix = torch.stack([u, v, torch.ones_like(u)], dim=1).reshape(b, 3, -1)
    rays = torch.linalg.solve(K, pix)
    pts = rays * depth.reshape(b, 1, -1)
    pts = T_src_tgt[:, :3, :3] @ pts + T_src_tgt[:, :3, 3:]
    z = pts[:, 2:3]
    proj = K @ pts
    zc = z.clamp(min=1e-3)
    us = (proj[:, 0:1] / zc).reshape(b, h, w)
    vs = (proj[:, 1:2] / zc).reshape(b, h, w)
    return us, vs, (z > 1e-3).reshape(b, 1, h, w)


def monocular_pose_loss(target: torch.Tensor, sources: list[torch.Tensor], depth: torch.Tensor,
                        K: torch.Tensor, T_src_tgt: list[torch.Tensor],
                        generator: torch.Generator | None = None) -> torch.Tensor:
    """Monodepth2 photometric reprojection loss with known relative poses.

    Per pixel: the minimum over sources of the reprojection error, with auto-masking of pixels
    where an unwarped source already matches better (static scenes, cars moving with us).
    The tie-breaking noise of the auto-mask is drawn from ``generator`` (reproducible) when
    given.
    """
    errs, ident = [], []
    for src, T in zip(sources, T_src_tgt):
        us, vs, front = reproject(depth, K, T)
        warped = sample_at(src, us, vs)
        h, w = src.shape[-2:]
        inside = ((us >= 0) & (us <= w - 1) & (vs >= 0) & (vs <= h - 1)).unsqueeze(1) & front
        e = photometric_error(warped, target)
        errs.append(torch.where(inside, e, torch.full_like(e, 1e3)))
        noise = torch.rand(e.shape, generator=generator, dtype=e.dtype, device=e.device)
        ident.append(photometric_error(src, target) + 1e-5 * noise)
    reproj = torch.cat(errs, 1).min(1, keepdim=True).values
    idmin = torch.cat(ident, 1).min(1, keepdim=True).values
    keep = (reproj < idmin) & (reproj < 1e2)
    return (reproj * keep).sum() / keep.sum().clamp(min=1)


def flow_epe(flow: torch.Tensor, flow_gt: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Mean end-point error (pixels); flows (B, 2, H, W), valid (B, 1, H, W) or None."""
    e = torch.linalg.vector_norm(flow - flow_gt, dim=1, keepdim=True)
    if valid is None:
        return e.mean()
    valid = valid.to(e.dtype)
    return (e * valid).sum() / valid.sum().clamp(min=1)


def warp_by_flow(img: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
    """img2 (B, C, H, W) sampled at x + flow(x): img2 brought into frame 1."""
    b, _, h, w = img.shape
    u, v = _base_grid(b, h, w, img.device, img.dtype)
    return sample_at(img, u + flow[:, 0], v + flow[:, 1])
