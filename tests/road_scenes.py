"""Synthetic road scenes of the road tests: points on a plane, clutter, a plane's depth, a
textured road seen from a pose."""
from __future__ import annotations

import numpy as np

from hybrid_vo.geometry.camera import Intrinsics, backproject

H_CAM = 1.65
INTR = Intrinsics(185.0, 183.0, 160.0, 47.0, 320, 96)   # KITTI's camera at 320x96


def road_points(rng, n, normal, height=H_CAM, noise=0.01, z=(3.0, 18.0), half_width=3.5):
    """n points on the plane normal . X = height, spread over the road ahead, noisy."""
    ex = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
    ex /= np.linalg.norm(ex)
    fwd = np.cross(ex, normal)
    fwd *= np.sign(fwd[2])
    P = (height * normal + np.outer(rng.uniform(-half_width, half_width, n), ex)
         + np.outer(rng.uniform(*z, n), fwd))
    return P + rng.normal(0.0, noise, P.shape)


def clutter(rng):
    """A wall on the right, a car box ahead (back face and roof) and points of a kerb top."""
    wall = np.column_stack([np.full(120, 4.0), rng.uniform(-2.0, 1.6, 120), rng.uniform(4, 16, 120)])
    back = np.column_stack([rng.uniform(-0.9, 0.9, 80), rng.uniform(0.2, 1.3, 80), np.full(80, 9.0)])
    roof = np.column_stack([rng.uniform(-0.9, 0.9, 40), np.full(40, 0.2), rng.uniform(9, 13, 40)])
    kerb = np.column_stack([np.full(40, -3.8), np.full(40, H_CAM - 0.12), rng.uniform(4, 15, 40)])
    return np.vstack([wall, back, roof, kerb])


def plane_depth(normal, height=H_CAM, intr=INTR):
    """(H, W) depth of the plane normal . X = height (0 where the ray misses it)."""
    rays = backproject(np.ones((intr.height, intr.width)), intr)
    nr = rays @ normal
    with np.errstate(divide="ignore"):
        return np.where(nr > 1e-6, height / nr, 0.0)


def texture(a, b):
    """Smooth value noise on plane coordinates (metres), fixed seed."""
    from scipy.ndimage import map_coordinates

    rng = np.random.default_rng(0)
    out = np.zeros_like(a)
    for cell, amp in ((0.12, 0.5), (0.4, 0.3), (1.5, 0.2)):
        grid = rng.random((256, 256))
        out += amp * map_coordinates(grid, [a / cell, b / cell], order=1, mode="grid-wrap")
    return out


def render_road(T_world_cam, n_world=np.array([0.0, 1.0, 0.0]), h=H_CAM, box_z=None, ss=2):
    """(H, W) uint8 view of a textured road n . X = h (world = camera 0) and, with box_z, a
    textured wall z = box_z (a van's back) across the lower image."""
    w, hh = INTR.width, INTR.height
    off = (np.arange(ss) + 0.5) / ss - 0.5
    U, V = np.meshgrid((np.arange(w)[:, None] + off).ravel(), (np.arange(hh)[:, None] + off).ravel())
    rays = np.stack([(U - INTR.cx) / INTR.fx, (V - INTR.cy) / INTR.fy, np.ones_like(U)], -1)
    d = rays @ T_world_cam[:3, :3].T
    c = T_world_cam[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (h - c @ n_world) / (d @ n_world)
    lam = np.where(lam > 0, lam, np.inf)
    P = c + d * np.where(np.isfinite(lam), lam, 0.0)[..., None]
    val = np.where(np.isfinite(lam), texture(P[..., 0] + 50.0, P[..., 2] + 50.0), 0.3)
    if box_z is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            lb = (box_z - c[2]) / d[..., 2]
        Pb = c + d * lb[..., None]
        hit = (lb > 0) & (lb < lam) & (np.abs(Pb[..., 0]) < 1.2) & (Pb[..., 1] > -0.5)
        val = np.where(hit, texture(Pb[..., 0] + 90.0, Pb[..., 1] + 90.0), val)
    val = val.reshape(hh, ss, w, ss).mean(axis=(1, 3))
    return np.clip(30 + 200 * val, 0, 255).astype(np.uint8)


def pose(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T
