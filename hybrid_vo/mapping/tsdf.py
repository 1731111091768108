"""Truncated signed distance fusion of depth maps with Open3D's VoxelBlockGrid.

Every frame's depth is integrated into a hashed voxel-block TSDF (Newcombe et al. 2011 /
Niessner et al. 2013, Open3D ``open3d.t.geometry.VoxelBlockGrid``): each voxel keeps a running
weighted mean of the truncated signed distance to the observed surface, its colour, and a weight
= the number of frames that observed it. The surface is the zero level set (marching cubes);
keeping only voxels seen by at least ``min_weight`` frames and removing statistical outliers
cleans single-view errors.

Open3D's integration ignores skew, so a skewed camera is first resampled onto a skew-free
one (a horizontal shear of the image; see :func:`remove_skew`).

Only blocks within ``depth_max`` of a camera are allocated, so memory grows with the observed
surface area (not with the bounding box), bounded by voxel size and range.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.geometry.camera import Intrinsics


@dataclass(frozen=True)
class TSDFConfig:
    """voxel_size (m), block_resolution (voxels per block edge), trunc_voxels (truncation distance
    in voxels; 4 x 0.15 m = 0.6 m. tools/eval_map.py on the synthetic world: 8 voxels helps
    zero-mean depth noise (F 0.77 -> 0.87) but hurts the biased errors of the shipped depth
    network (accuracy 0.20 -> 0.13), so the default stays at 4), depth_min/depth_max (m, integration range), min_weight (frames a voxel needs at
    extraction), outlier_neighbors / outlier_std (statistical outlier removal; 0 neighbours
    disables it)."""

    voxel_size: float = 0.15
    block_resolution: int = 8
    trunc_voxels: float = 4.0
    depth_min: float = 0.5
    depth_max: float = 40.0
    min_weight: float = 3.0
    initial_blocks: int = 4000
    outlier_neighbors: int = 20
    outlier_std: float = 2.0

    def __post_init__(self):
        if self.voxel_size <= 0 or self.trunc_voxels <= 0 or self.depth_max <= self.depth_min:
            raise InputError(f"bad TSDF parameters: voxel {self.voxel_size} m, truncation {self.trunc_voxels} "
                             f"voxels, range {self.depth_min}..{self.depth_max} m")


def remove_skew(depth: np.ndarray, rgb: np.ndarray | None, intr: Intrinsics
                ) -> tuple[np.ndarray, np.ndarray | None, Intrinsics]:
    """Resample an image of a skewed camera onto the skew-free camera with the same fx, fy, cx, cy.

    A ray (x, y) lands at u = fx x + s y + cx in the skewed image and at u0 = fx x + cx in the
    skew-free one, so u = u0 + s (v - cy) / fy on the same row v. Depth (z) is unchanged along a
    ray; it is sampled with nearest neighbour (no mixing across depth edges), colour bilinearly.
    """
    if intr.skew == 0.0:
        return depth, rgb, intr
    import cv2

    H, W = depth.shape
    u0, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    map_u = (u0 + intr.skew * (v - intr.cy) / intr.fy).astype(np.float32)
    d = cv2.remap(np.asarray(depth, np.float32), map_u, v, cv2.INTER_NEAREST,
                  borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    c = None if rgb is None else cv2.remap(np.ascontiguousarray(rgb), map_u, v, cv2.INTER_LINEAR,
                                            borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return d, c, Intrinsics(intr.fx, intr.fy, intr.cx, intr.cy, intr.width, intr.height, 0.0)


class TSDFMap:
    """A growing TSDF of a sequence (CPU, Open3D tensor API)."""

    def __init__(self, cfg: TSDFConfig = TSDFConfig()):
        import open3d as o3d
        import open3d.core as o3c

        self.cfg = cfg
        self._o3d, self._o3c = o3d, o3c
        self.device = o3c.Device("CPU:0")
        self.grid = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight", "color"),
            attr_dtypes=(o3c.float32, o3c.float32, o3c.float32),
            attr_channels=((1), (1), (3)),
            voxel_size=float(cfg.voxel_size), block_resolution=int(cfg.block_resolution),
            block_count=int(cfg.initial_blocks), device=self.device)
        self.n_frames = 0

    def integrate(self, depth: np.ndarray, intr: Intrinsics, T_world_cam: np.ndarray,
                  rgb: np.ndarray | None = None, valid: np.ndarray | None = None) -> None:
        """Fuse one depth map (H, W) metres (0 = invalid) seen from ``T_world_cam``.
        ``valid`` (H, W) bool, when given, masks the pixels to use (the mapping filter)."""
        o3d, o3c = self._o3d, self._o3c
        d = np.asarray(depth, np.float32).copy()
        if d.shape != (intr.height, intr.width):
            raise InputError(f"depth is {d.shape[1]}x{d.shape[0]} but the intrinsics are for {intr.width}x{intr.height}")
        d[~np.isfinite(d)] = 0.0
        d[d < self.cfg.depth_min] = 0.0
        if valid is not None:
            d[~valid] = 0.0
        col = np.full(d.shape + (3,), 160, np.uint8) if rgb is None else np.asarray(rgb)[..., :3]
        d, col, intr0 = remove_skew(d, col, intr)
        if not np.any((d > 0) & (d <= self.cfg.depth_max)):
            # nothing to integrate (Open3D raises "No block is touched"); the frame still counts
            self.n_frames += 1
            return
        K = o3c.Tensor(intr0.K, o3c.float64)
        extrinsic = o3c.Tensor(np.linalg.inv(np.asarray(T_world_cam, float)), o3c.float64)
        dimg = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(d)))
        cimg = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(col, dtype=np.float32) / 255.0))
        trunc = float(self.cfg.trunc_voxels)
        blocks = self.grid.compute_unique_block_coordinates(
            dimg, K, extrinsic, depth_scale=1.0, depth_max=float(self.cfg.depth_max),
            trunc_voxel_multiplier=trunc)
        self.grid.integrate(blocks, dimg, cimg, K, K, extrinsic, depth_scale=1.0,
                            depth_max=float(self.cfg.depth_max), trunc_voxel_multiplier=trunc)
        self.n_frames += 1

    def extract_mesh(self, min_weight: float | None = None):
        """Marching-cubes surface of voxels seen by >= ``min_weight`` frames, as a legacy
        ``open3d.geometry.TriangleMesh`` with vertex colours (may be empty)."""
        w = self.cfg.min_weight if min_weight is None else float(min_weight)
        if self.n_frames == 0:
            return self._o3d.geometry.TriangleMesh()
        # Open3D keeps voxels with weight strictly above the threshold; weights count frames
        mesh = self.grid.extract_triangle_mesh(weight_threshold=w - 0.5)
        return mesh.to_legacy()

    def extract_points(self, min_weight: float | None = None, remove_outliers: bool = True
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Dense surface points (M, 3) metres and colours (M, 3) uint8: the mesh vertices
        (Open3D's CPU point extraction of this grid returns nothing in 0.20, the mesh is
        the same zero crossings), after statistical outlier removal."""
        mesh = self.extract_mesh(min_weight)
        pts = np.asarray(mesh.vertices)
        if len(pts) == 0:
            return np.zeros((0, 3)), np.zeros((0, 3), np.uint8)
        cols = np.asarray(mesh.vertex_colors) if mesh.has_vertex_colors() else np.full((len(pts), 3), 0.63)
        if remove_outliers and self.cfg.outlier_neighbors > 0 and len(pts) > self.cfg.outlier_neighbors:
            pts, cols = statistical_outlier_filter(pts, cols, self.cfg.outlier_neighbors, self.cfg.outlier_std)
        return pts, np.clip(np.round(cols * 255), 0, 255).astype(np.uint8)

    def num_blocks(self) -> int:
        return int(self.grid.hashmap().size())

    def memory_bytes(self) -> int:
        """Bytes of the allocated voxel blocks (tsdf + weight + colour, float32)."""
        cap = int(self.grid.hashmap().capacity())
        return cap * self.cfg.block_resolution ** 3 * 5 * 4


def statistical_outlier_filter(points: np.ndarray, colors: np.ndarray | None, neighbors: int = 20,
                               std_ratio: float = 2.0) -> tuple[np.ndarray, np.ndarray | None]:
    """Open3D's statistical outlier removal: drop points whose mean distance to their
    ``neighbors`` nearest neighbours is more than ``std_ratio`` standard deviations above the
    mean. points (N, 3); colors (N, 3) float in [0, 1] or uint8 (kept in the same dtype)."""
    import open3d as o3d

    if len(points) <= neighbors:
        return points, colors
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
    _, idx = pc.remove_statistical_outlier(nb_neighbors=int(neighbors), std_ratio=float(std_ratio))
    idx = np.asarray(idx, dtype=np.int64)
    return np.asarray(points)[idx], None if colors is None else np.asarray(colors)[idx]
