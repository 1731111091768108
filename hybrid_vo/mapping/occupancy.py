"""Probabilistic occupancy fusion with OctoMap (Hornung et al. 2013) through ``pyoctomap``.

Each leaf n stores the log-odds L(n) = log P(n) / (1 - P(n)); a scan o_t updates it as in the
paper's equation (section 3.6),

    P(n | o_1:t) = [1 + (1 - P(n|o_t))/P(n|o_t) * (1 - P(n|o_1:t-1))/P(n|o_1:t-1) * P(n)/(1 - P(n))]^-1,

i.e. L(n | o_1:t) = L(n | o_1:t-1) + L(n | o_t) with a uniform prior P(n) = 0.5, clamped to
[l_min, l_max]. The beam model gives L(n | o_t) = logit(prob_hit) for the voxel holding a ray's
end point and logit(prob_miss) for every voxel the ray crosses before it (free space), as
OctoMap's ``insertPointCloud`` computes with its 3D DDA ray traversal. A voxel is occupied when
P > ``occupancy_threshold``.

With the defaults (hit 0.7, miss 0.4, threshold 0.9) one or two hits (P = 0.7, 0.845) stay
*below* the threshold: a voxel must be confirmed by three views before it enters the map (0.75
asks for two), and a wrong depth in front of a real surface is carved away by the rays of the
other views that pass through it. This is the multi-view outlier removal the paper relies on;
tools/eval_map.py measures the trade-off (stricter: more accurate, less complete).

Colours are averaged per voxel beside the tree (OctoMap's OcTree stores no colour; the .bt
format is colourless).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.errors import InputError

_KEY_OFFSET = 32768  # OctoMap's tree_max_val at depth 16: key = floor(x / res) + 32768


def logit(p: float) -> float:
    return float(np.log(p / (1.0 - p)))


@dataclass(frozen=True)
class OccupancyConfig:
    """OctoMap sensor model and map parameters (probabilities in (0, 1), lengths in metres).

    max_range: rays longer than this are cut there (free space only, no end point); <= 0 = no
    limit (the depth filter's range limit then bounds the rays).
    """

    resolution: float = 0.2
    prob_hit: float = 0.7
    prob_miss: float = 0.4
    clamp_min: float = 0.12
    clamp_max: float = 0.97
    occupancy_threshold: float = 0.9
    max_range: float = -1.0

    def __post_init__(self):
        if self.resolution <= 0:
            raise InputError(f"octree resolution must be positive metres, got {self.resolution}")
        if not (0.5 < self.prob_hit < 1 and 0 < self.prob_miss < 0.5):
            raise InputError(f"need 0.5 < prob_hit < 1 and 0 < prob_miss < 0.5, got {self.prob_hit}, {self.prob_miss}")
        if not (0 < self.clamp_min < self.occupancy_threshold < self.clamp_max < 1):
            raise InputError("need 0 < clamp_min < occupancy_threshold < clamp_max < 1, got "
                             f"{self.clamp_min}, {self.occupancy_threshold}, {self.clamp_max}")


def configure_octree(cfg: OccupancyConfig):
    """A fresh ``pyoctomap.OcTree`` with the sensor model of ``cfg``."""
    import pyoctomap

    tree = pyoctomap.OcTree(float(cfg.resolution))
    tree.setProbHit(cfg.prob_hit)
    tree.setProbMiss(cfg.prob_miss)
    tree.setClampingThresMin(cfg.clamp_min)
    tree.setClampingThresMax(cfg.clamp_max)
    tree.setOccupancyThres(cfg.occupancy_threshold)
    return tree


class OccupancyMap:
    """An OctoMap occupancy tree fed one scan (frame) at a time, plus per-voxel colours.

    Memory: the tree prunes children with equal values as it goes (OctoMap's online pruning,
    ``lazy_eval=False``), so large free or occupied regions collapse into coarse nodes; the
    colour table holds one entry per voxel ever hit.
    """

    def __init__(self, cfg: OccupancyConfig = OccupancyConfig()):
        self.cfg = cfg
        self.tree = configure_octree(cfg)
        self._color_sum: dict[int, np.ndarray] = {}
        self.n_scans = 0

    # --- keys --------------------------------------------------------------------------
    def keys_of(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) int64 OctoMap keys of points (metres)."""
        return np.floor(np.asarray(points, float) / self.tree.getResolution()).astype(np.int64) + _KEY_OFFSET

    def centers_of(self, keys: np.ndarray) -> np.ndarray:
        """(N, 3) voxel centres of OctoMap keys."""
        return (np.asarray(keys, float) - _KEY_OFFSET + 0.5) * self.tree.getResolution()

    @staticmethod
    def _pack(keys: np.ndarray) -> np.ndarray:
        k = keys.astype(np.int64)
        return (k[:, 0] << 32) | (k[:, 1] << 16) | k[:, 2]

    # --- updates -----------------------------------------------------------------------
    def insert_scan(self, points: np.ndarray, origin: np.ndarray, colors: np.ndarray | None = None) -> int:
        """Integrate one scan: rays from ``origin`` (3,) to each of ``points`` (N, 3) metres,
        world frame. Each voxel is updated at most once per scan (hit wins over miss).
        Returns the number of points inserted."""
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        org = np.ascontiguousarray(origin, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(org))):
            raise InputError("occupancy scan holds NaN/inf points or origin")
        if len(pts):
            self.tree.insertPointCloud(pts, org, float(self.cfg.max_range), False, False)
            if colors is not None:
                self._add_colors(pts, np.asarray(colors))
        self.n_scans += 1
        return len(pts)

    def _add_colors(self, pts: np.ndarray, colors: np.ndarray) -> None:
        packed = self._pack(self.keys_of(pts))
        uniq, inv = np.unique(packed, return_inverse=True)
        inv = inv.ravel()
        n = np.bincount(inv, minlength=len(uniq)).astype(float)
        sums = np.stack([np.bincount(inv, colors[:, j].astype(float), len(uniq)) for j in range(3)] + [n], -1)
        table = self._color_sum
        for k, s in zip(uniq.tolist(), sums):
            acc = table.get(k)
            if acc is None:
                table[k] = s
            else:
                acc += s

    # --- queries -----------------------------------------------------------------------
    def occupancy_at(self, points: np.ndarray) -> np.ndarray:
        """(N,) occupancy probability of the leaves holding ``points``; NaN where unknown."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.full(len(pts), np.nan)
        for i, p in enumerate(pts):
            node = self.tree.search(np.ascontiguousarray(p))
            if node is not None:
                out[i] = node.getOccupancy()
        return out

    def leaves(self, min_prob: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Leaves at full resolution: (M, 3) int64 keys and (M,) occupancy probabilities,
        only those with P > ``min_prob`` when given. Pruned (coarse) leaves are expanded
        into their finest voxels."""
        res = self.tree.getResolution()
        keys, probs = [], []
        for it in self.tree.begin_leafs():
            p = it.current_node.getOccupancy()
            if min_prob is not None and p <= min_prob:
                continue
            c = np.asarray(it.getCoordinate(), dtype=float)
            n = int(round(it.getSize() / res))
            if n <= 1:
                keys.append(np.floor(c / res).astype(np.int64)[None] + _KEY_OFFSET)
                probs.append(np.array([p]))
            else:
                lo = np.floor((c - 0.5 * n * res) / res + 0.5).astype(np.int64) + _KEY_OFFSET
                g = np.stack(np.meshgrid(*(np.arange(n),) * 3, indexing="ij"), -1).reshape(-1, 3)
                keys.append(lo + g)
                probs.append(np.full(len(g), p))
        if not keys:
            return np.zeros((0, 3), np.int64), np.zeros(0)
        return np.concatenate(keys), np.concatenate(probs)

    def occupied_voxels(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Occupied voxels (P > threshold) at full resolution: centres (M, 3) metres, colours
        (M, 3) uint8 (grey where no colour was seen) and probabilities (M,)."""
        k, pr = self.leaves(self.cfg.occupancy_threshold)
        cols = np.full((len(k), 3), 160, np.uint8)
        table = self._color_sum
        for i, pk in enumerate(self._pack(k).tolist()):
            s = table.get(pk)
            if s is not None and s[3] > 0:
                cols[i] = np.clip(np.round(s[:3] / s[3]), 0, 255)
        return self.centers_of(k), cols, pr

    def forget_free_colors(self) -> int:
        """Drop colour entries of voxels that are now free (P < 0.5): bounds the colour table on
        long runs. Returns how many were dropped."""
        if not self._color_sum:
            return 0
        packed = np.fromiter(self._color_sum.keys(), dtype=np.int64, count=len(self._color_sum))
        keys = np.stack([(packed >> 32) & 0xFFFF, (packed >> 16) & 0xFFFF, packed & 0xFFFF], -1)
        probs = self.occupancy_at(self.centers_of(keys))   # one tree search per entry
        drop = packed[~(probs >= 0.5)]
        for k in drop.tolist():
            del self._color_sum[k]
        return len(drop)

    def memory_bytes(self) -> int:
        """Bytes held by the octree (OctoMap's estimate) plus the colour table."""
        return int(self.tree.memoryUsage()) + len(self._color_sum) * 120

    def num_leaves(self) -> int:
        return int(self.tree.getNumLeafNodes())
