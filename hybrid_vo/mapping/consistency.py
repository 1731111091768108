"""Multi-view depth consistency: keep a pixel's depth only where neighbouring frames agree.

A depth pixel of frame i is lifted to 3D, moved into a neighbouring frame j through the poses
and projected there; it agrees with j when j's own depth at that pixel is within ``rel_tol``
(relative, of the reprojected depth) of the reprojected depth. As in MVS depth fusion
(Galliani et al. 2015; COLMAP's fusion), a pixel enters the map only where at least
``min_agree`` neighbours agree, so depth that is wrong in one frame leaves a hole instead of a
false surface. A pixel that no neighbour sees (it projects outside every neighbour's image or
onto its invalid depth) has no evidence and is dropped too.

Pure maths: numpy only, no I/O.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.geometry.camera import Intrinsics, backproject, project


@dataclass(frozen=True)
class ConsistencyConfig:
    """neighbours: frames on each side of frame i that are checked (0 = off); rel_tol:
    agreement bound on |z_reprojected - z_neighbour| / z_reprojected; min_agree: neighbours
    that must agree for a pixel to stay."""

    neighbours: int = 0
    rel_tol: float = 0.05
    min_agree: int = 1

    def __post_init__(self):
        if self.neighbours < 0 or self.min_agree < 1 or not self.rel_tol > 0:
            raise InputError(f"consistency needs neighbours >= 0, min_agree >= 1 and rel_tol > 0, got "
                             f"{self.neighbours}, {self.min_agree}, {self.rel_tol}")
        if self.neighbours and self.min_agree > 2 * self.neighbours:
            raise InputError(f"min_agree {self.min_agree} is more than the {2 * self.neighbours} "
                             f"neighbours checked")


def depth_agreement(depth_i: np.ndarray, T_world_i: np.ndarray, depth_j: np.ndarray,
                    T_world_j: np.ndarray, intr: Intrinsics, rel_tol: float) -> np.ndarray:
    """(H, W) bool: pixels of ``depth_i`` (metres, 0 = invalid) whose 3D point, seen from frame
    j (poses T_world_cam (4, 4) of both), lands on a valid pixel of ``depth_j`` (nearest pixel)
    whose depth is within ``rel_tol`` of the point's depth in j."""
    d_i = np.asarray(depth_i, dtype=np.float64)
    d_j = np.asarray(depth_j, dtype=np.float64)
    if d_i.shape != d_j.shape or d_i.ndim != 2:
        raise InputError(f"depth maps must be (H, W) of one shape, got {d_i.shape} and {d_j.shape}")
    H, W = d_i.shape
    valid = np.isfinite(d_i) & (d_i > 0)
    vs, us = np.nonzero(valid)
    X_i = backproject(d_i[vs, us], intr, np.stack([us, vs], axis=-1).astype(float))
    T_ji = np.linalg.inv(np.asarray(T_world_j, float)) @ np.asarray(T_world_i, float)
    X_j = X_i @ T_ji[:3, :3].T + T_ji[:3, 3]
    uv, z = project(X_j, intr)
    u = np.rint(uv[:, 0]).astype(np.int64)
    v = np.rint(uv[:, 1]).astype(np.int64)
    inside = (z > 0) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    d_seen = np.zeros_like(z)
    d_seen[inside] = d_j[v[inside], u[inside]]
    ok = inside & np.isfinite(d_seen) & (d_seen > 0) & (np.abs(z - d_seen) <= rel_tol * z)
    out = np.zeros((H, W), dtype=bool)
    out[vs[ok], us[ok]] = True
    return out


def consistent_mask(i: int, depths: dict[int, np.ndarray], poses: np.ndarray, intr: Intrinsics,
                    cfg: ConsistencyConfig) -> np.ndarray:
    """(H, W) bool: pixels of frame i's depth that at least ``cfg.min_agree`` of the frames
    i-n..i+n (n = ``cfg.neighbours``, those present in ``depths``) agree with. ``depths``: frame
    index -> (H, W) depth; ``poses``: (N, 4, 4) T_world_cam of every frame. With
    ``cfg.neighbours == 0`` every valid pixel of frame i."""
    d_i = depths[i]
    if cfg.neighbours == 0:
        return np.isfinite(d_i) & (d_i > 0)
    votes = np.zeros(np.shape(d_i), dtype=np.int32)
    for j in range(i - cfg.neighbours, i + cfg.neighbours + 1):
        if j != i and j in depths:
            votes += depth_agreement(d_i, poses[i], depths[j], poses[j], intr, cfg.rel_tol)
    return votes >= cfg.min_agree


__all__ = ["ConsistencyConfig", "depth_agreement", "consistent_mask"]
