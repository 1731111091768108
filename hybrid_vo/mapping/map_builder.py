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

from hybrid_vo.errors import InputError
from hybrid_vo.geometry.camera import Intrinsics
from hybrid_vo.mapping.consistency import ConsistencyConfig
from hybrid_vo.mapping.occupancy import OccupancyConfig, OccupancyMap
from hybrid_vo.mapping.points import DepthFilter, frame_points, valid_depth_mask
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
    """What to build and how. keep_raw: also keep the unfused cloud of all frames (the
    baseline ``hybrid-vo eval map`` compares against; ``hybrid-vo map`` writes no such cloud, so
    it is off by default); raw_voxel: its voxel (m; the mean of the points in each voxel),
    merged every ``raw_compact_every`` frames; stats_every: frames between measurements of the maps' own memory and the octree's
    leaves (each is a pass over the whole tree; 1 = every frame)."""

    filter: DepthFilter = field(default_factory=DepthFilter)
    consistency: ConsistencyConfig = field(default_factory=ConsistencyConfig)   # multi-view check of the depth
    occupancy: OccupancyConfig = field(default_factory=OccupancyConfig)
    tsdf: TSDFConfig = field(default_factory=TSDFConfig)
    use_occupancy: bool = True
    use_tsdf: bool = True
    keep_raw: bool = False
    raw_voxel: float = 0.05
    raw_compact_every: int = 20
    stats_every: int = 25

    def __post_init__(self):
        if self.raw_voxel <= 0:
            raise InputError(f"raw_voxel must be positive metres, got {self.raw_voxel}")
        if self.stats_every < 1 or self.raw_compact_every < 1:
            raise InputError(f"stats_every and raw_compact_every must be >= 1 frames, got "
                             f"{self.stats_every}, {self.raw_compact_every}")


@dataclass
class FrameStats:
    """Per-frame cost: points inserted, seconds per stage, process RSS after the frame (bytes).
    occupancy_bytes, tsdf_bytes, octree_leaves: the latest measurement, taken after frame
    ``measured_at`` (every ``MapConfig.stats_every`` frames, and again when the map is read)."""

    index: int
    n_points: int
    t_backproject: float
    t_occupancy: float
    t_tsdf: float
    rss: int
    occupancy_bytes: int
    tsdf_bytes: int
    octree_leaves: int
    measured_at: int = -1


class MapBuilder:
    """Feed frames with :meth:`add_frame`; read the maps with the ``*_points`` methods."""

    def __init__(self, cfg: MapConfig = MapConfig()):
        self.cfg = cfg
        self.occupancy = OccupancyMap(cfg.occupancy) if cfg.use_occupancy else None
        self.tsdf = TSDFMap(cfg.tsdf) if cfg.use_tsdf else None
        self._raw = _VoxelMeans(cfg.raw_voxel)
        self._raw_pending: list[tuple[np.ndarray, np.ndarray]] = []
        self._mem = (0, 0, 0, -1)          # occupancy bytes, TSDF bytes, leaves, frame measured
        self.stats: list[FrameStats] = []
        self.poses: list[np.ndarray] = []

    def add_frame(self, depth: np.ndarray, intr: Intrinsics, T_world_cam: np.ndarray,
                  rgb: np.ndarray | None = None, confidence: np.ndarray | None = None,
                  keep: np.ndarray | None = None) -> FrameStats:
        """Fuse one frame: depth (H, W) metres, pose T_world_cam (4, 4), rgb (H, W, 3) uint8;
        confidence (H, W) in [0, 1] and keep (H, W) bool (multi-view consistency) narrow the
        pixels that enter."""
        t0 = time.perf_counter()
        fp = frame_points(depth, intr, T_world_cam, rgb, self.cfg.filter, confidence, keep)
        t1 = time.perf_counter()
        if self.occupancy is not None:
            self.occupancy.insert_scan(fp.points, fp.origin, fp.colors)
        t2 = time.perf_counter()
        if self.tsdf is not None:
            # the TSDF sees the same trusted pixels (without the subsampling stride: it
            # integrates per voxel, not per point)
            if self.cfg.filter.stride == 1:
                mask = fp.mask
            else:
                mask = valid_depth_mask(depth, replace(self.cfg.filter, stride=1), confidence, keep)
            self.tsdf.integrate(depth, intr, T_world_cam, rgb, valid=mask)
        t3 = time.perf_counter()
        if self.cfg.keep_raw:
            self._raw_pending.append((fp.points, fp.colors))
            if len(self._raw_pending) >= self.cfg.raw_compact_every:
                self._compact_raw()
        self.poses.append(np.asarray(T_world_cam, float))
        index = len(self.stats)
        if (index + 1) % self.cfg.stats_every == 0 or index == 0:
            self._measure(index)
        occ_b, tsdf_b, leaves, at = self._mem
        st = FrameStats(index, len(fp.points), t1 - t0, t2 - t1, t3 - t2, rss_bytes(), occ_b, tsdf_b, leaves, at)
        self.stats.append(st)
        return st

    def _measure(self, index: int) -> None:
        self._mem = (self.occupancy.memory_bytes() if self.occupancy else 0,
                     self.tsdf.memory_bytes() if self.tsdf else 0,
                     self.occupancy.num_leaves() if self.occupancy else 0, index)

    def _refresh_last_stats(self) -> None:
        """Measure the maps' memory after the last frame (if not done yet) into its stats."""
        if self.stats and self._mem[3] != len(self.stats) - 1:
            self._measure(len(self.stats) - 1)
            occ_b, tsdf_b, leaves, at = self._mem
            self.stats[-1] = replace(self.stats[-1], occupancy_bytes=occ_b, tsdf_bytes=tsdf_b,
                                     octree_leaves=leaves, measured_at=at)

    def _compact_raw(self) -> None:
        if self._raw_pending:
            self._raw.add(np.concatenate([p for p, _ in self._raw_pending]),
                          np.concatenate([c for _, c in self._raw_pending]))
            self._raw_pending = []

    def raw_points(self) -> tuple[np.ndarray, np.ndarray]:
        """All frames' filtered back-projected points, unfused: the mean point and colour of
        each ``raw_voxel`` voxel."""
        self._compact_raw()
        return self._raw.means()

    def occupancy_points(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres and colours of the occupied OctoMap voxels."""
        if self.occupancy is None:
            return np.zeros((0, 3)), np.zeros((0, 3), np.uint8)
        self._refresh_last_stats()
        c, col, _ = self.occupancy.occupied_voxels()
        return c, col

    def tsdf_points(self, min_weight: float | None = None, remove_outliers: bool = True
                    ) -> tuple[np.ndarray, np.ndarray]:
        """TSDF surface points and colours (after statistical outlier removal)."""
        if self.tsdf is None:
            return np.zeros((0, 3)), np.zeros((0, 3), np.uint8)
        self._refresh_last_stats()
        return self.tsdf.extract_points(min_weight, remove_outliers)



class _VoxelMeans:
    """Mean point, mean colour and point count per cubic voxel of edge ``voxel`` metres:
    sorted int64 voxel ids beside an (M, 7) float64 table (x, y, z, r, g, b, count). The means
    stay in float64 so that each lies in its own voxel."""

    def __init__(self, voxel: float):
        self.voxel = float(voxel)
        self._ids = np.zeros(0, np.int64)
        self._tab = np.zeros((0, 7))

    def _voxel_ids(self, points: np.ndarray) -> np.ndarray:
        k = np.floor(points / self.voxel).astype(np.int64) + (1 << 20)   # 21 bits per axis
        if k.size and (k.min() < 0 or k.max() >= 1 << 21):
            raise InputError(f"raw cloud: points beyond {self.voxel * (1 << 20):.0f} m of the origin")
        return (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]

    def add(self, points: np.ndarray, colors: np.ndarray) -> None:
        """Add (N, 3) points (metres) and their (N, 3) uint8 colours."""
        if len(points) == 0:
            return
        new_ids, inv = np.unique(self._voxel_ids(points), return_inverse=True)
        inv = inv.ravel()
        vals = np.column_stack([points, np.asarray(colors, float)])
        n = np.bincount(inv, minlength=len(new_ids)).astype(np.float64)
        sums = np.stack([np.bincount(inv, vals[:, j], len(new_ids)) for j in range(6)], -1)
        pos = np.searchsorted(self._ids, new_ids)
        found = pos < len(self._ids)
        found[found] = self._ids[pos[found]] == new_ids[found]
        old = self._tab[pos[found]]
        tot = old[:, 6:7] + n[found, None]
        self._tab[pos[found], :6] = (old[:, :6] * old[:, 6:7] + sums[found]) / tot
        self._tab[pos[found], 6] = tot[:, 0]
        fresh = np.column_stack([sums[~found] / n[~found, None], n[~found]])
        self._ids = np.insert(self._ids, pos[~found], new_ids[~found])
        self._tab = np.insert(self._tab, pos[~found], fresh, axis=0)

    def means(self) -> tuple[np.ndarray, np.ndarray]:
        """(M, 3) mean points and (M, 3) uint8 mean colours, one per voxel."""
        if len(self._tab) == 0:
            return np.zeros((0, 3)), np.zeros((0, 3), np.uint8)
        return (self._tab[:, :3].copy(),
                np.clip(np.round(self._tab[:, 3:6]), 0, 255).astype(np.uint8))
