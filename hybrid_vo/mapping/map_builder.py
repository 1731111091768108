"""Frame-by-frame dense mapping: filter and back-project each depth map, fuse it into the
OctoMap occupancy tree and the Open3D TSDF, and keep a bounded single-view point cloud
(the unfused baseline the paper compares against).

No file I/O here: :mod:`hybrid_vo.mapping.io` and the ``map`` command write the results.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, replace

import numpy as np

from hybrid_vo.geometry.camera import Intrinsics
from hybrid_vo.mapping.occupancy import OccupancyConfig, OccupancyMap
from hybrid_vo.mapping.points import DepthFilter, frame_points, valid_depth_mask, voxel_downsample
from hybrid_vo.mapping.tsdf import TSDFConfig, TSDFMap


def rss_bytes() -> int:
    """Resident set size of this process in bytes (Linux /proc; ru_maxrss elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        import resource

        return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


@dataclass(frozen=True)
class MapConfig:
    """What to build and how. raw_voxel: voxel (m) of the accumulated single-view cloud,
    re-downsampled every ``raw_compact_every`` frames so it stays bounded; color_gc_every:
    frames between dropping colours of voxels that became free."""

    filter: DepthFilter = field(default_factory=DepthFilter)
    occupancy: OccupancyConfig = field(default_factory=OccupancyConfig)
    tsdf: TSDFConfig = field(default_factory=TSDFConfig)
    use_occupancy: bool = True
    use_tsdf: bool = True
    keep_raw: bool = True
    raw_voxel: float = 0.05
    raw_compact_every: int = 20
    color_gc_every: int = 100


@dataclass
class FrameStats:
    """Per-frame cost: points inserted, seconds per stage, memory after the frame (bytes)."""

    index: int
    n_points: int
    t_backproject: float
    t_occupancy: float
    t_tsdf: float
    rss: int
    occupancy_bytes: int
    tsdf_bytes: int
    octree_leaves: int


class MapBuilder:
    """Feed frames with :meth:`add_frame`; read the maps with the ``*_points`` methods."""

    def __init__(self, cfg: MapConfig = MapConfig()):
        self.cfg = cfg
        self.occupancy = OccupancyMap(cfg.occupancy) if cfg.use_occupancy else None
        self.tsdf = TSDFMap(cfg.tsdf) if cfg.use_tsdf else None
        self._raw_pts: list[np.ndarray] = []
        self._raw_cols: list[np.ndarray] = []
        self.stats: list[FrameStats] = []
        self.poses: list[np.ndarray] = []

    def add_frame(self, depth: np.ndarray, intr: Intrinsics, T_world_cam: np.ndarray,
                  rgb: np.ndarray | None = None, confidence: np.ndarray | None = None) -> FrameStats:
        """Fuse one frame: depth (H, W) metres, pose T_world_cam (4, 4), rgb (H, W, 3) uint8."""
        t0 = time.perf_counter()
        fp = frame_points(depth, intr, T_world_cam, rgb, self.cfg.filter, confidence)
        t1 = time.perf_counter()
        if self.occupancy is not None:
            self.occupancy.insert_scan(fp.points, fp.origin, fp.colors)
            if self.cfg.color_gc_every and (len(self.stats) + 1) % self.cfg.color_gc_every == 0:
                self.occupancy.forget_free_colors()
        t2 = time.perf_counter()
        if self.tsdf is not None:
            # the TSDF sees the same trusted pixels (without the subsampling stride: it
            # integrates per voxel, not per point)
            if self.cfg.filter.stride == 1:
                mask = fp.mask
            else:
                mask = valid_depth_mask(depth, replace(self.cfg.filter, stride=1), confidence)
            self.tsdf.integrate(depth, intr, T_world_cam, rgb, valid=mask)
        t3 = time.perf_counter()
        if self.cfg.keep_raw:
            self._raw_pts.append(fp.points)
            self._raw_cols.append(fp.colors)
            if len(self._raw_pts) >= self.cfg.raw_compact_every:
                self._compact_raw()
        self.poses.append(np.asarray(T_world_cam, float))
        st = FrameStats(len(self.stats), len(fp.points), t1 - t0, t2 - t1, t3 - t2, rss_bytes(),
                        self.occupancy.memory_bytes() if self.occupancy else 0,
                        self.tsdf.memory_bytes() if self.tsdf else 0,
                        self.occupancy.num_leaves() if self.occupancy else 0)
        self.stats.append(st)
        return st

    def _compact_raw(self) -> None:
        pts = np.concatenate(self._raw_pts) if self._raw_pts else np.zeros((0, 3))
        cols = np.concatenate(self._raw_cols) if self._raw_cols else np.zeros((0, 3), np.uint8)
        pts, cols = voxel_downsample(pts, cols, self.cfg.raw_voxel)
        self._raw_pts, self._raw_cols = [pts], [cols]

    def raw_points(self) -> tuple[np.ndarray, np.ndarray]:
        """All frames' filtered back-projected points, unfused (voxel-averaged at raw_voxel)."""
        self._compact_raw()
        return self._raw_pts[0], self._raw_cols[0]

    def occupancy_points(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres and colours of the occupied OctoMap voxels."""
        if self.occupancy is None:
            return np.zeros((0, 3)), np.zeros((0, 3), np.uint8)
        c, col, _ = self.occupancy.occupied_voxels()
        return c, col

    def tsdf_points(self, min_weight: float | None = None, remove_outliers: bool = True
                    ) -> tuple[np.ndarray, np.ndarray]:
        """TSDF surface points and colours (after statistical outlier removal)."""
        if self.tsdf is None:
            return np.zeros((0, 3)), np.zeros((0, 3), np.uint8)
        return self.tsdf.extract_points(min_weight, remove_outliers)

