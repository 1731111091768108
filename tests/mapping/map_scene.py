"""A tiny analytic street for mapping tests: a ground plane, a box and a back wall, rendered
to exact z-depth by ray casting in numpy (camera frame as KITTI: x right, y down, z forward)."""
from __future__ import annotations

import numpy as np

from hybrid_vo.geometry.camera import Intrinsics, pixel_grid

GROUND_Y = 1.5                   # the ground is 1.5 m below the first camera
BOX_MIN = np.array([-1.0, 0.0, 8.0])
BOX_MAX = np.array([1.0, GROUND_Y, 10.0])
WALL_Z = 20.0

INTR = Intrinsics(fx=120.0, fy=120.0, cx=47.5, cy=23.5, width=96, height=48, skew=0.0)


def forward_poses(n: int, step: float = 0.5) -> np.ndarray:
    """(n, 4, 4) T_world_cam of a camera driving along +z."""
    P = np.tile(np.eye(4), (n, 1, 1))
    P[:, 2, 3] = step * np.arange(n)
    return P


def render_depth(T_world_cam: np.ndarray, intr: Intrinsics = INTR) -> np.ndarray:
    """(H, W) float32 z-depth of the scene (0 where a ray hits nothing within 100 m)."""
    uv = pixel_grid(intr.width, intr.height).reshape(-1, 2)
    y = (uv[:, 1] - intr.cy) / intr.fy
    x = (uv[:, 0] - intr.cx - intr.skew * y) / intr.fx
    d_cam = np.stack([x, y, np.ones_like(x)], -1)           # z = 1: ray parameter = z-depth
    R, c = T_world_cam[:3, :3], T_world_cam[:3, 3]
    d = d_cam @ R.T
    t = np.full(len(d), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = (GROUND_Y - c[1]) / d[:, 1]
        t = np.where((tg > 0), np.minimum(t, tg), t)
        tw = (WALL_Z - c[2]) / d[:, 2]
        t = np.where((tw > 0), np.minimum(t, tw), t)
        t0 = (BOX_MIN - c) / d
        t1 = (BOX_MAX - c) / d
    tn = np.nanmax(np.minimum(t0, t1), axis=1)
    tf = np.nanmin(np.maximum(t0, t1), axis=1)
    hit = (tn <= tf) & (tn > 0)
    t = np.where(hit, np.minimum(t, tn), t)
    t[~np.isfinite(t) | (t > 100)] = 0.0
    return t.reshape(intr.height, intr.width).astype(np.float32)


def surface_samples(spacing: float = 0.05, x_range=(-12.0, 12.0), z_range=(0.0, WALL_Z)) -> np.ndarray:
    """(N, 3) points on the scene's surfaces (ground, box faces, wall) at ``spacing`` metres."""
    s = spacing
    xs = np.arange(x_range[0], x_range[1] + 1e-9, s)
    zs = np.arange(z_range[0], z_range[1] + 1e-9, s)
    X, Z = np.meshgrid(xs, zs)
    ground = np.stack([X.ravel(), np.full(X.size, GROUND_Y), Z.ravel()], -1)
    inside = (ground[:, 0] > BOX_MIN[0]) & (ground[:, 0] < BOX_MAX[0]) & \
        (ground[:, 2] > BOX_MIN[2]) & (ground[:, 2] < BOX_MAX[2])
    ground = ground[~inside]
    ys = np.arange(-8.0, GROUND_Y + 1e-9, s)
    X, Y = np.meshgrid(xs, ys)
    wall = np.stack([X.ravel(), Y.ravel(), np.full(X.size, WALL_Z)], -1)
    faces = []
    bx = np.arange(BOX_MIN[0], BOX_MAX[0] + 1e-9, s)
    by = np.arange(BOX_MIN[1], BOX_MAX[1] + 1e-9, s)
    bz = np.arange(BOX_MIN[2], BOX_MAX[2] + 1e-9, s)
    for zf in (BOX_MIN[2], BOX_MAX[2]):
        A, B = np.meshgrid(bx, by)
        faces.append(np.stack([A.ravel(), B.ravel(), np.full(A.size, zf)], -1))
    for xf in (BOX_MIN[0], BOX_MAX[0]):
        A, B = np.meshgrid(by, bz)
        faces.append(np.stack([np.full(A.size, xf), A.ravel(), B.ravel()], -1))
    A, B = np.meshgrid(bx, bz)
    faces.append(np.stack([A.ravel(), np.full(A.size, BOX_MIN[1]), B.ravel()], -1))
    return np.concatenate([ground, wall] + faces)
