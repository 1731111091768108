"""Depth and flow files (docs/conventions.md).

Depth: 16-bit PNG, value = round(depth_m * 256), 0 = invalid (KITTI depth benchmark).
Flow: float32 .npy of shape (H, W, 2), (u, v) pixels from frame k to k+1.
Writes are atomic (temporary file, then rename) so an interrupted run leaves no torn file.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.io.atomic import write_atomic

DEPTH_SCALE = 256.0
MAX_DEPTH_PNG = 65535 / DEPTH_SCALE  # 255.996 m


def write_depth_png(path: str | Path, depth: np.ndarray) -> None:
    """Write metric depth (H, W); NaN, inf, <= 0 become 0 (invalid); clipped at 255.99 m."""
    import cv2

    path = Path(path)
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise InputError(f"depth must be 2-D (H, W), got shape {d.shape}", path)
    valid = np.isfinite(d) & (d > 0)
    q = np.zeros(d.shape, dtype=np.uint16)
    q[valid] = np.clip(np.round(d[valid] * DEPTH_SCALE), 1, 65535).astype(np.uint16)
    write_atomic(path, lambda tmp: cv2.imwrite(str(tmp), q))


def read_depth_png(path: str | Path) -> np.ndarray:
    """Read a depth PNG -> (H, W) float32 metres, 0 = invalid."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise InputError("depth file not found", path)
    q = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if q is None:
        raise InputError("unreadable depth PNG", path)
    if q.dtype != np.uint16 or q.ndim != 2:
        raise InputError(f"depth PNG must be single-channel 16-bit, got {q.dtype} with shape {q.shape}", path)
    return q.astype(np.float32) / np.float32(DEPTH_SCALE)


def write_flow(path: str | Path, flow: np.ndarray) -> None:
    """Write optical flow (H, W, 2) as float32 .npy."""
    path = Path(path)
    f = np.asarray(flow, dtype=np.float32)
    if f.ndim != 3 or f.shape[2] != 2:
        raise InputError(f"flow must have shape (H, W, 2), got {f.shape}", path)
    write_atomic(path, lambda tmp: np.save(tmp, f))


def read_flow(path: str | Path) -> np.ndarray:
    """Read optical flow .npy -> (H, W, 2) float32."""
    path = Path(path)
    if not path.is_file():
        raise InputError("flow file not found", path)
    try:
        f = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise InputError(f"unreadable flow file ({exc})", path) from None
    if f.ndim != 3 or f.shape[2] != 2:
        raise InputError(f"flow must have shape (H, W, 2), got {f.shape}", path)
    if not np.all(np.isfinite(f)):
        raise InputError("flow holds NaN or infinite values", path)
    return f.astype(np.float32, copy=False)
