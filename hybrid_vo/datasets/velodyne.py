"""Velodyne scans (KITTI ``velodyne/%06d.bin``) and their projection to sparse depth maps.

A scan is float32 (x, y, z, reflectance) per point in the velodyne frame. Projected with
P_c @ Tr (Tr: velodyne -> rectified camera 0), a point gives pixel (u, v) and z-depth in
camera c; points behind the camera or outside the image are dropped and, where several land
on one pixel, the nearest is kept (a z-buffer).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError


def read_velodyne(path: str | os.PathLike) -> np.ndarray:
    """Read a KITTI velodyne scan -> (N, 4) float32 (x, y, z, reflectance)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("velodyne scan not found", path)
    data = np.fromfile(path, dtype=np.float32)
    if data.size % 4:
        raise InputError(f"velodyne scan size {data.size * 4} bytes is not a multiple of 16", path)
    pts = data.reshape(-1, 4)
    if not np.all(np.isfinite(pts[:, :3])):
        raise InputError("velodyne scan holds NaN or infinite coordinates", path)
    return pts


def project_to_depth(points: np.ndarray, P: np.ndarray, Tr: np.ndarray, full_size: tuple[int, int],
                     out_size: tuple[int, int] | None = None, min_depth: float = 1e-3) -> np.ndarray:
    """Sparse z-depth map of camera c from a scan.

    points: (N, >=3) velodyne points; P: (3, 4) projection of camera c at ``full_size``
    (width, height); Tr: (4, 4) velodyne -> rectified camera 0; out_size: (width, height) of the
    map (default ``full_size``); pixel coordinates are rescaled as u' = (u + 0.5) s - 0.5.
    Returns (H, W) float32 metres, 0 = no point.
    """
    W0, H0 = full_size
    W, H = out_size or full_size
    X = np.asarray(points, dtype=np.float64)[:, :3]
    proj = (np.asarray(P, float) @ np.asarray(Tr, float)) @ np.vstack([X.T, np.ones(len(X))])
    z = proj[2]
    keep = z > min_depth
    z = z[keep]
    u = (proj[0, keep] / z + 0.5) * (W / W0) - 0.5
    v = (proj[1, keep] / z + 0.5) * (H / H0) - 0.5
    ui = np.round(u).astype(np.int64)
    vi = np.round(v).astype(np.int64)
    inside = (ui >= 0) & (ui < W) & (vi >= 0) & (vi < H)
    ui, vi, z = ui[inside], vi[inside], z[inside]
    depth = np.full(H * W, np.inf)
    np.minimum.at(depth, vi * W + ui, z)
    depth[~np.isfinite(depth)] = 0.0
    return depth.reshape(H, W).astype(np.float32)
