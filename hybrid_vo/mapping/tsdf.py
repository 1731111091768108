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
    in voxels; 4 x 0.15 m = 0.6 m. ``hybrid-vo eval map`` on the synthetic world: 8 voxels helps
    zero-mean depth noise (F 0.77 -> 0.87) but hurts the biased errors of the shipped depth
    network (accuracy 0.20 -> 0.13), so the default stays at 4), depth_min/depth_max (m, integration range), min_weight (frames a voxel needs at
    extraction), outlier_neighbors / outlier_std (statistical outlier removal; 0 neighbours
    disables it). window: every ``window_every`` frames, blocks farther from the camera than
    the longest integration ray so far plus ``window_margin`` (m) are finalised (see
    :class:`TSDFMap`)."""

    voxel_size: float = 0.15
    block_resolution: int = 8
    trunc_voxels: float = 4.0
    depth_min: float = 0.5
    depth_max: float = 40.0
    min_weight: float = 3.0
    initial_blocks: int = 4000
    outlier_neighbors: int = 20
    outlier_std: float = 2.0
    window: bool = True
    window_margin: float = 10.0
    window_every: int = 10

    def __post_init__(self):
        if self.window_margin <= 0 or self.window_every < 1:
            raise InputError(f"TSDF window needs window_margin > 0 m and window_every >= 1 frames, got "
                             f"{self.window_margin}, {self.window_every}")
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
    """The TSDF of a sequence (CPU, Open3D tensor API).

    Sliding window (``cfg.window``, issue 14.7): every ``window_every`` frames, once some block
    lies more than the longest integration ray so far (depth times the widest pixel ray, plus
    the truncation) plus two margins from the camera, every block beyond one margin is
    finalised: the marching-cubes triangles touching it are cut out of the live grid's surface
    and kept (float32 vertices and colours, int32 triangles), and the blocks are erased from
    the hash map, whose slots are then reused, so the grid stops growing. No later frame can
    reach a finalised block; a revisit starts new blocks there (the old surface stays, the
    new one is added beside it). Triangles across the cut use the near side's voxels as they
    were at the cut. A clip that never leaves the window is never cut and gives Open3D's mesh.
    """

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
        self._reach = 0.0
        self._pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []   # finalised surface
        self.n_blocks_finalised = 0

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
        try:
            blocks = self.grid.compute_unique_block_coordinates(
                dimg, K, extrinsic, depth_scale=1.0, depth_max=float(self.cfg.depth_max),
                trunc_voxel_multiplier=trunc)
        except RuntimeError as exc:        # Open3D samples the pixels: a few valid ones may touch none
            if "No block is touched" not in str(exc):
                raise
            self.n_frames += 1
            return
        self.grid.integrate(blocks, dimg, cimg, K, K, extrinsic, depth_scale=1.0,
                            depth_max=float(self.cfg.depth_max), trunc_voxel_multiplier=trunc)
        self.n_frames += 1
        ok = (d > 0) & (d <= self.cfg.depth_max)
        corners = np.array([[0, 0], [intr0.width, 0], [0, intr0.height], [intr0.width, intr0.height]], float)
        widest = np.max(np.hypot(np.hypot((corners[:, 0] - intr0.cx) / intr0.fx,
                                          (corners[:, 1] - intr0.cy) / intr0.fy), 1.0))
        self._reach = max(self._reach, float(d[ok].max()) * widest + trunc * self.cfg.voxel_size)
        if self.cfg.window and self.n_frames % self.cfg.window_every == 0:
            self._finalise_far_blocks(np.asarray(T_world_cam, float)[:3, 3])

    def _finalise_far_blocks(self, origin: np.ndarray) -> None:
        """Cut the blocks beyond the window out of the grid, keeping their surface."""
        o3c = self._o3c
        hm = self.grid.hashmap()
        idx = hm.active_buf_indices()
        if len(idx) == 0:
            return
        keys = hm.key_tensor()[idx].numpy().astype(np.int64)           # (B, 3) block coordinates
        edge = self.cfg.voxel_size * self.cfg.block_resolution
        lo = keys * edge
        dist = np.linalg.norm(np.maximum(np.maximum(lo - origin, origin - (lo + edge)), 0.0), axis=1)
        limit = self._reach + self.cfg.window_margin
        if not np.any(dist > limit + self.cfg.window_margin):
            return
        far = dist > limit
        mesh = self.grid.extract_triangle_mesh(weight_threshold=self.cfg.min_weight - 0.5)
        if "indices" in mesh.triangle and "positions" in mesh.vertex and len(mesh.triangle.indices):
            v = mesh.vertex.positions.numpy()
            c = mesh.vertex.colors.numpy() if "colors" in mesh.vertex else np.full(v.shape, 0.63, np.float32)
            tri = mesh.triangle.indices.numpy()
            # a triangle goes with the finalised surface when its marching cube may use a far
            # voxel: a vertex within one voxel of a far block
            vox = self.cfg.voxel_size
            lo_b = np.floor((v - vox) / edge).astype(np.int64)
            hi_b = np.floor((v + vox) / edge).astype(np.int64)
            base = np.minimum(keys.min(0), lo_b.min(0)) - 1
            span = np.maximum(keys.max(0), hi_b.max(0)) - base + 2

            def pack(k):
                k = k - base
                return (k[:, 0] * span[1] + k[:, 1]) * span[2] + k[:, 2]

            far_ids = np.sort(pack(keys[far]))
            vfar = np.zeros(len(v), bool)
            for sx in (lo_b, hi_b):
                for sy in (lo_b, hi_b):
                    for sz in (lo_b, hi_b):
                        k = np.stack([sx[:, 0], sy[:, 1], sz[:, 2]], -1)
                        vfar |= np.isin(pack(k), far_ids, assume_unique=False)
            tsel = vfar[tri].any(1)
            if tsel.any():
                t = tri[tsel]
                used, inv = np.unique(t.ravel(), return_inverse=True)
                self._pieces.append((v[used].astype(np.float32), c[used].astype(np.float32),
                                     inv.reshape(-1, 3).astype(np.int32)))
        # the hash map reuses an erased block's slot without clearing it: zero the voxels first
        # (a fresh slot is zeroed at allocation), else a new block starts with stale weights
        slots = idx[o3c.Tensor(np.flatnonzero(far).astype(np.int64))]
        for vt in hm.value_tensors():
            vt[slots] = 0
        hm.erase(o3c.Tensor(keys[far].astype(np.int32)))
        self.n_blocks_finalised += int(far.sum())

    def extract_mesh(self, min_weight: float | None = None):
        """Marching-cubes surface of voxels seen by >= ``min_weight`` frames, as a legacy
        ``open3d.geometry.TriangleMesh`` with vertex colours (may be empty)."""
        o3d = self._o3d
        w = self.cfg.min_weight if min_weight is None else float(min_weight)
        if self.n_frames == 0:
            return o3d.geometry.TriangleMesh()
        if self._pieces and w != self.cfg.min_weight:
            raise InputError(f"the TSDF window finalised surface at min_weight {self.cfg.min_weight}; "
                             f"cannot extract at {w} (set TSDFConfig.window=False)")
        # Open3D keeps voxels with weight strictly above the threshold; weights count frames
        mesh = self.grid.extract_triangle_mesh(weight_threshold=w - 0.5).to_legacy() \
            if self.grid.hashmap().size() else o3d.geometry.TriangleMesh()
        if not self._pieces:
            return mesh
        vs = [p[0] for p in self._pieces] + [np.asarray(mesh.vertices, np.float32)]
        cs = [p[1] for p in self._pieces] + [np.asarray(mesh.vertex_colors, np.float32).reshape(-1, 3)
                                             if mesh.has_vertex_colors() else np.full((len(mesh.vertices), 3), 0.63, np.float32)]
        off = np.cumsum([0] + [len(v) for v in vs[:-1]])
        ts = [p[2] + o for p, o in zip(self._pieces, off)] + [np.asarray(mesh.triangles, np.int64) + off[-1]]
        out = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.concatenate(vs).astype(np.float64)),
                                        o3d.utility.Vector3iVector(np.concatenate(ts).astype(np.int32)))
        out.vertex_colors = o3d.utility.Vector3dVector(np.concatenate(cs).astype(np.float64))
        return out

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
        return cap * self.cfg.block_resolution ** 3 * 5 * 4 + sum(a.nbytes for p in self._pieces for a in p)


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
