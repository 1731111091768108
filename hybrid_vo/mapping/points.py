"""Per-frame coloured point clouds from a depth map: filtering and back-projection.

The paper's equation (3.6): d_uv [u, v, 1]^T = K [X, Y, Z]^T with K = [[fx, s, cx], [0, fy, cy],
[0, 0, 1]]; :func:`hybrid_vo.geometry.camera.backproject` applies it with the skew. Learned depth
is blurred across object borders (a pixel between a car and the wall behind it gets a depth in
between, a "flying pixel"), so pixels on strong relative depth gradients and pixels next to
invalid regions (sky, depth 0) are dropped before mapping, together with pixels outside the
working range and, where the predictor gives one, low-confidence pixels.

Pure maths: numpy (and OpenCV's morphology) only, no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.geometry.camera import Intrinsics, backproject


@dataclass(frozen=True)
class DepthFilter:
    """Which depth pixels are trusted for mapping.

    min_depth, max_depth: the working range in metres (z-depth); learned depth is unreliable
        far away and a range limit also bounds the map's memory.
    max_rel_gradient: reject a pixel when max |d - d_neighbour| / d over its 8 neighbours
        exceeds this (0.1 = a 10 % jump); <= 0 disables the edge test.
    erode_px: erode the valid mask by this many pixels (drops the border against sky/invalid
        and the image border); 0 disables.
    min_confidence: keep pixels whose confidence is at least this (only when one is given);
        0.3 has the best F-score of {0, 0.3, 0.5, 0.7} on training world 02 / seed 50
        (``hybrid-vo eval map``, docs/mapping.md).
    stride: keep every ``stride``-th pixel in u and v (subsampling; 1 keeps all).
    """

    min_depth: float = 0.5
    max_depth: float = 40.0
    max_rel_gradient: float = 0.1
    erode_px: int = 1
    min_confidence: float = 0.3
    stride: int = 1

    def __post_init__(self):
        if not (0 <= self.min_depth < self.max_depth):
            raise InputError(f"depth range must satisfy 0 <= min < max, got {self.min_depth}..{self.max_depth} m")
        if self.stride < 1 or self.erode_px < 0:
            raise InputError(f"stride must be >= 1 and erode_px >= 0, got {self.stride}, {self.erode_px}")


def relative_depth_gradient(depth: np.ndarray) -> np.ndarray:
    """(H, W) max over the 8 neighbours of |d - d_n| / d (inf where d <= 0; neighbours that
    are invalid (0) do not count, the erosion handles those borders)."""
    d = np.asarray(depth, dtype=np.float64)
    H, W = d.shape
    pad = np.pad(d, 1, mode="edge")
    worst = np.zeros_like(d)
    for dv in (-1, 0, 1):
        for du in (-1, 0, 1):
            if dv == 0 and du == 0:
                continue
            n = pad[1 + dv:1 + dv + H, 1 + du:1 + du + W]
            diff = np.where(n > 0, np.abs(d - n), 0.0)
            worst = np.maximum(worst, diff)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(d > 0, worst / d, np.inf)
    return rel


def valid_depth_mask(depth: np.ndarray, filt: DepthFilter = DepthFilter(),
                     confidence: np.ndarray | None = None, keep: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: pixels of ``depth`` (metres, 0/NaN/inf = invalid) trusted for mapping;
    ``keep`` (H, W) bool, when given, is a further mask (e.g. multi-view consistency)."""
    import cv2

    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise InputError(f"depth must be (H, W), got shape {d.shape}")
    finite = np.isfinite(d) & (d > 0)
    d = np.where(finite, d, 0.0)
    ok = finite & (d >= filt.min_depth) & (d <= filt.max_depth)
    if filt.erode_px > 0:
        k = 2 * filt.erode_px + 1
        # the image border counts as invalid: pad with zeros before eroding
        m = np.pad(finite.astype(np.uint8), filt.erode_px)
        m = cv2.erode(m, np.ones((k, k), np.uint8))
        ok &= m[filt.erode_px:-filt.erode_px, filt.erode_px:-filt.erode_px].astype(bool)
    if filt.max_rel_gradient > 0:
        ok &= relative_depth_gradient(d) <= filt.max_rel_gradient
    if confidence is not None:
        c = np.asarray(confidence)
        if c.shape != d.shape:
            raise InputError(f"confidence shape {c.shape} differs from depth shape {d.shape}")
        ok &= c >= filt.min_confidence
    if keep is not None:
        k = np.asarray(keep, dtype=bool)
        if k.shape != d.shape:
            raise InputError(f"keep mask shape {k.shape} differs from depth shape {d.shape}")
        ok &= k
    if filt.stride > 1:
        sub = np.zeros_like(ok)
        sub[::filt.stride, ::filt.stride] = True
        ok &= sub
    return ok


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to (N, 3) points."""
    T = np.asarray(T, dtype=float)
    return points @ T[:3, :3].T + T[:3, 3]


@dataclass
class FramePoints:
    """One frame's filtered, coloured points in the world frame.

    points: (N, 3) float64 metres, world frame. colors: (N, 3) uint8 RGB.
    origin: (3,) camera centre in the world (the sensor origin of every ray).
    mask: (H, W) bool pixels used.
    """

    points: np.ndarray
    colors: np.ndarray
    origin: np.ndarray
    mask: np.ndarray


def frame_points(depth: np.ndarray, intr: Intrinsics, T_world_cam: np.ndarray,
                 rgb: np.ndarray | None = None, filt: DepthFilter = DepthFilter(),
                 confidence: np.ndarray | None = None, keep: np.ndarray | None = None) -> FramePoints:
    """Back-project the trusted pixels of one depth map into the world frame.

    depth: (H, W) metric z-depth of a camera with intrinsics ``intr`` (skew included).
    T_world_cam: (4, 4) camera pose. rgb: (H, W, 3) uint8 colours (grey when None).
    """
    depth = np.asarray(depth)
    if (depth.shape[1], depth.shape[0]) != intr.size:
        raise InputError(f"depth is {depth.shape[1]}x{depth.shape[0]} but the intrinsics are for "
                         f"{intr.width}x{intr.height}")
    T = np.asarray(T_world_cam, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"pose must be a finite 4x4 matrix, got shape {T.shape}")
    mask = valid_depth_mask(depth, filt, confidence, keep)
    vs, us = np.nonzero(mask)
    uv = np.stack([us, vs], axis=-1).astype(float)
    pts_cam = backproject(depth[vs, us], intr, uv)
    if rgb is None:
        colors = np.full((len(vs), 3), 160, np.uint8)
    else:
        rgb = np.asarray(rgb)
        if rgb.shape[:2] != depth.shape:
            raise InputError(f"image shape {rgb.shape[:2]} differs from depth shape {depth.shape}")
        colors = rgb[vs, us, :3].astype(np.uint8)
    return FramePoints(transform_points(T, pts_cam), colors, T[:3, 3].copy(), mask)


def voxel_downsample(points: np.ndarray, colors: np.ndarray | None, voxel: float
                     ) -> tuple[np.ndarray, np.ndarray | None]:
    """Average points (and colours) per cubic voxel of edge ``voxel`` metres: a bounded-size
    point cloud. Returns (M, 3) points and (M, 3) uint8 colours (or None)."""
    if len(points) == 0 or voxel <= 0:
        return points, colors
    keys = np.floor(points / voxel).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    M = len(counts)
    out = np.stack([np.bincount(inv, points[:, j], M) for j in range(3)], axis=-1) / counts[:, None]
    if colors is None:
        return out, None
    col = np.stack([np.bincount(inv, colors[:, j].astype(float), M) for j in range(3)], axis=-1)
    return out, np.clip(np.round(col / counts[:, None]), 0, 255).astype(np.uint8)
