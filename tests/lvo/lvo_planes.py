"""Analytic L-VO training pairs for the tests: a corridor of planes (ground, two walls, far
wall) seen from two camera poses, giving exact flow, inverse depths and motion labels."""
import numpy as np


from hybrid_vo.geometry.camera import Intrinsics, pixel_grid
from hybrid_vo.geometry.se3 import euler_zyx_to_matrix

# (normal n, offset c): points with n . X = c, in camera-k coordinates (y down)
PLANES = [(np.array([0.0, 1.0, 0.0]), 1.65), (np.array([1.0, 0.0, 0.0]), 7.0),
          (np.array([1.0, 0.0, 0.0]), -6.0), (np.array([0.0, 0.0, 1.0]), 45.0)]


def ray_depth(intr, R, t):
    """z-depth (H, W) in a camera at (R, t) (camera-k frame) of the planes scene."""
    uv = pixel_grid(intr.width, intr.height)
    d = np.stack([(uv[..., 0] - intr.cx) / intr.fx, (uv[..., 1] - intr.cy) / intr.fy,
                  np.ones(uv.shape[:2])], -1)
    dw = d @ R.T
    best = np.full(uv.shape[:2], np.inf)
    for n, c in PLANES:
        den = dw @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (c - n @ t) / den
        lam[~np.isfinite(lam) | (lam <= 0.1)] = np.inf
        best = np.minimum(best, lam)
    return best


def make_pair(intr, t, e):
    """flow (H, W, 2), inverse depth k, k+1 (H, W) for T_rel = (R(e), t)."""
    R = euler_zyx_to_matrix(e)
    zk = ray_depth(intr, np.eye(3), np.zeros(3))
    zk1 = ray_depth(intr, R, np.asarray(t, float))
    uv = pixel_grid(intr.width, intr.height)
    X = np.stack([(uv[..., 0] - intr.cx) / intr.fx * zk, (uv[..., 1] - intr.cy) / intr.fy * zk, zk], -1)
    Xk1 = (X - t) @ R            # R^T (X - t)
    u = intr.fx * Xk1[..., 0] / Xk1[..., 2] + intr.cx
    v = intr.fy * Xk1[..., 1] / Xk1[..., 2] + intr.cy
    flow = np.stack([u - uv[..., 0], v - uv[..., 1]], -1).astype(np.float32)
    return flow, (1 / zk).astype(np.float32), (1 / zk1).astype(np.float32)


def make_pairs(n, seed=0, size=(320, 96), cx=None):
    rng = np.random.default_rng(seed)
    W, H = size
    intr = Intrinsics(185.0 * W / 320, 185.0 * W / 320, (W / 2 - 2.5) if cx is None else cx, H / 2, W, H)
    t = np.stack([rng.normal(0, 0.05, n), rng.normal(0, 0.01, n), rng.uniform(0.3, 1.5, n)], 1)
    e = np.stack([rng.normal(0, 0.003, n), rng.normal(0, 0.02, n), rng.normal(0, 0.003, n)], 1)
    data = [make_pair(intr, t[i], e[i]) for i in range(n)]
    return intr, t, e, data


