"""OctoMap's voxel keys in numpy: a key per axis is floor(x / resolution) + 32768 (16 bits at
tree depth 16); one point per voxel of a scan, and coarse leaves split into the nodes of a
finer depth."""
from __future__ import annotations

import numpy as np


KEY_OFFSET = 32768  # OctoMap's tree_max_val at depth 16: key = floor(x / res) + 32768


def discretize_scan(points: np.ndarray, colors: np.ndarray | None, resolution: float
                    ) -> tuple[np.ndarray, np.ndarray | None]:
    """One point per voxel of edge ``resolution``: the mean of the points (N, 3) in it, with
    their mean colour (N, 3) uint8. Returns (M, 3) float64 and (M, 3) float (0..255) or None."""
    keys = np.floor(points / resolution).astype(np.int64)
    lo = keys.min(0)
    k = keys - lo
    span = k.max(0) + 1
    packed = (k[:, 0] * span[1] + k[:, 1]) * span[2] + k[:, 2]
    uniq, inv, counts = np.unique(packed, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    M = len(uniq)
    mean = np.stack([np.bincount(inv, points[:, j], M) for j in range(3)], -1) / counts[:, None]
    if colors is None:
        return mean, None
    col = np.stack([np.bincount(inv, colors[:, j].astype(float), M) for j in range(3)], -1) / counts[:, None]
    return mean, col


def expand_leaves(lower: np.ndarray, depth: np.ndarray, to_depth: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Leaves given by their lowest key (N, 3) and depth (N,) split into nodes at depth
    ``to_depth`` (coarser leaves only; finer ones are kept). Returns the lowest keys (M, 3) and
    the index (M,) of the leaf each comes from, in leaf order (x slowest within a leaf)."""
    d = depth.astype(np.int64)
    n = np.where(d < to_depth, 1 << np.maximum(to_depth - d, 0), 1)      # nodes per axis
    step = 1 << np.maximum(16 - np.maximum(d, to_depth), 0)              # keys per node
    counts = n ** 3
    src = np.repeat(np.arange(len(d)), counts)
    start = np.cumsum(counts) - counts
    t = np.arange(counts.sum()) - start[src]
    nn = n[src]
    ijk = np.stack([t // (nn * nn), (t // nn) % nn, t % nn], -1)
    return lower[src] + ijk * step[src, None], src
