"""Pinhole camera intrinsics, scaling with the image, projection and back-projection.

Pixel coordinates are (u, v) = (column, row) with the centre of the top-left pixel at
(0, 0), as in KITTI's projection matrices.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics for an image of ``width`` x ``height`` pixels.

    K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]].
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    skew: float = 0.0

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, self.skew, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return (self.width, self.height)

    @classmethod
    def from_K(cls, K: np.ndarray, width: int, height: int) -> "Intrinsics":
        K = np.asarray(K, dtype=float)
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                   int(width), int(height), float(K[0, 1]))

    def scaled(self, width: int, height: int) -> "Intrinsics":
        """Intrinsics of the same camera after resizing the image to ``width`` x ``height``.

        With pixel centres at integer coordinates, resizing by s maps u -> (u + 0.5) s - 0.5,
        so c' = (c + 0.5) s - 0.5 and f' = f s (area-averaging resize, as cv2.INTER_AREA).
        """
        sx = width / self.width
        sy = height / self.height
        return Intrinsics(self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5,
                          (self.cy + 0.5) * sy - 0.5, int(width), int(height), self.skew * sx)


def pixel_grid(width: int, height: int) -> np.ndarray:
    """(H, W, 2) float array of pixel coordinates (u, v)."""
    u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    return np.stack([u, v], axis=-1)


def backproject(depth: np.ndarray, intr: Intrinsics, uv: np.ndarray | None = None) -> np.ndarray:
    """Lift pixels to 3D camera points with the full intrinsics (skew included).

    depth: (H, W) metric z-depth, or (N,) when ``uv`` (N, 2) gives the pixels.
    Returns (H, W, 3) or (N, 3) points (X, Y, Z) in the camera frame.
    """
    depth = np.asarray(depth, dtype=float)
    if uv is None:
        uv = pixel_grid(depth.shape[1], depth.shape[0])
    u, v = uv[..., 0], uv[..., 1]
    y = (v - intr.cy) / intr.fy
    x = (u - intr.cx - intr.skew * y) / intr.fx
    return np.stack([x * depth, y * depth, depth], axis=-1)


def project(points: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Project camera-frame points (..., 3) -> pixels (..., 2) and depth z (...)."""
    P = np.asarray(points, dtype=float)
    z = P[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = P[..., 0] / z
        y = P[..., 1] / z
    u = intr.fx * x + intr.skew * y + intr.cx
    v = intr.fy * y + intr.cy
    return np.stack([u, v], axis=-1), z


def projection_jacobian(P: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """(N, 2, 3) d(u, v) / d(X, Y, Z) of the pixel projections of camera-frame points P (N, 3),
    u = fx X/Z + s Y/Z + cx, v = fy Y/Z + cy."""
    x, y, z = P[:, 0], P[:, 1], P[:, 2]
    fx, fy, s = intr.fx, intr.fy, intr.skew
    zi = 1.0 / z
    Jp = np.zeros((len(P), 2, 3))
    Jp[:, 0, 0] = fx * zi
    Jp[:, 0, 1] = s * zi
    Jp[:, 0, 2] = -(fx * x + s * y) * zi**2
    Jp[:, 1, 1] = fy * zi
    Jp[:, 1, 2] = -fy * y * zi**2
    return Jp
