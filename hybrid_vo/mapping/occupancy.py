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

Speed (issue 14): the live tree is OctoMap's ``ColorOcTree``, whose colour per node replaces a
Python-side colour table. Scans go in with ``lazy_eval`` and the tree is pruned and its inner
nodes refreshed every ``prune_every`` scans and before any query or file write: pyoctomap's
``insertPointCloud`` otherwise walks the whole tree after every scan (``updateInnerOccupancy``),
a cost that grows with the map. With ``discretize`` each scan casts one ray per end voxel
(to the mean of the points in it, with their mean colour) instead of one per pixel; the end
voxel of every pixel is the same, the free space along the bundle of rays to one voxel is
nearly so (tools/eval_map.py measures the effect).

Each voxel's colour is the mean colour of the points that hit it in the latest scan that hit
it (OctoMap's ``ColorOcTree`` keeps one colour per node; the .bt format is colourless).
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
    discretize: one ray per end voxel of a scan (the mean of its points) instead of one per
    point. prune_every: scans between prunings of the tree (0: only before queries/writes).
    """

    resolution: float = 0.2
    prob_hit: float = 0.7
    prob_miss: float = 0.4
    clamp_min: float = 0.12
    clamp_max: float = 0.97
    occupancy_threshold: float = 0.9
    max_range: float = -1.0
    discretize: bool = True
    prune_every: int = 10

    def __post_init__(self):
        if self.resolution <= 0:
            raise InputError(f"octree resolution must be positive metres, got {self.resolution}")
        if not (0.5 < self.prob_hit < 1 and 0 < self.prob_miss < 0.5):
            raise InputError(f"need 0.5 < prob_hit < 1 and 0 < prob_miss < 0.5, got {self.prob_hit}, {self.prob_miss}")
        if not (0 < self.clamp_min < self.occupancy_threshold < self.clamp_max < 1):
            raise InputError("need 0 < clamp_min < occupancy_threshold < clamp_max < 1, got "
                             f"{self.clamp_min}, {self.occupancy_threshold}, {self.clamp_max}")
        if self.prune_every < 0:
            raise InputError(f"prune_every must be >= 0 scans, got {self.prune_every}")


def configure_octree(cfg: OccupancyConfig, color: bool = False):
    """A fresh ``pyoctomap.OcTree`` (``ColorOcTree`` when ``color``) with the sensor model of
    ``cfg``."""
    import pyoctomap

    tree = (pyoctomap.ColorOcTree if color else pyoctomap.OcTree)(float(cfg.resolution))
    copy_sensor_model(cfg, tree)
    return tree


def copy_sensor_model(cfg: OccupancyConfig, tree) -> None:
    """Set hit/miss probabilities, clamping and the occupancy threshold of ``tree`` from ``cfg``."""
    tree.setProbHit(cfg.prob_hit)
    tree.setProbMiss(cfg.prob_miss)
    tree.setClampingThresMin(cfg.clamp_min)
    tree.setClampingThresMax(cfg.clamp_max)
    tree.setOccupancyThres(cfg.occupancy_threshold)


def pack_keys(keys: np.ndarray) -> np.ndarray:
    """(N, 3) OctoMap keys (16 bits each) -> (N,) int64, one number per voxel."""
    k = np.asarray(keys).astype(np.int64)
    return (k[:, 0] << 32) | (k[:, 1] << 16) | k[:, 2]


def unpack_keys(packed: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pack_keys`."""
    p = np.asarray(packed, np.int64)
    return np.stack([(p >> 32) & 0xFFFF, (p >> 16) & 0xFFFF, p & 0xFFFF], -1)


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


class OccupancyMap:
    """An OctoMap occupancy tree fed one scan (frame) at a time, with a colour per voxel.

    Memory: the tree is pruned every ``cfg.prune_every`` scans (children with equal values
    collapse into their parent), so large free or occupied regions are held by coarse nodes.
    ``tree`` (synchronised: pruned, inner nodes up to date) is a ``pyoctomap.ColorOcTree``; an
    ``OcTree`` read from a file may be assigned to it for queries.
    """

    def __init__(self, cfg: OccupancyConfig = OccupancyConfig()):
        self.cfg = cfg
        self._tree = configure_octree(cfg, color=True)
        self._dirty = False
        self.n_scans = 0

    @property
    def tree(self):
        """The OctoMap tree, pruned and with its inner nodes up to date."""
        self.sync()
        return self._tree

    @tree.setter
    def tree(self, tree) -> None:
        self._tree = tree
        self._dirty = False

    def sync(self) -> None:
        """Prune the tree and refresh its inner nodes if scans went in since the last time."""
        if self._dirty:
            if hasattr(self._tree, "prune"):
                self._tree.prune()
            self._tree.updateInnerOccupancy()
            self._dirty = False

    # --- keys --------------------------------------------------------------------------
    def keys_of(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) int64 OctoMap keys of points (metres)."""
        return np.floor(np.asarray(points, float) / self._tree.getResolution()).astype(np.int64) + _KEY_OFFSET

    def centers_of(self, keys: np.ndarray) -> np.ndarray:
        """(N, 3) voxel centres of OctoMap keys."""
        return (np.asarray(keys, float) - _KEY_OFFSET + 0.5) * self._tree.getResolution()

    # --- updates -----------------------------------------------------------------------
    def insert_scan(self, points: np.ndarray, origin: np.ndarray, colors: np.ndarray | None = None) -> int:
        """Integrate one scan: rays from ``origin`` (3,) to each of ``points`` (N, 3) metres,
        world frame, colours (N, 3) uint8 (grey when None). Each voxel is updated at most once
        per scan (hit wins over miss). Returns the number of points given."""
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        org = np.ascontiguousarray(origin, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(org))):
            raise InputError("occupancy scan holds NaN/inf points or origin")
        if colors is not None and len(colors) != len(pts):
            raise InputError(f"occupancy scan has {len(pts)} points but {len(colors)} colours")
        if len(pts):
            cols = np.full((len(pts), 3), 160.0) if colors is None else np.asarray(colors, float).reshape(-1, 3)
            if self.cfg.discretize:
                pts, cols = discretize_scan(pts, cols, self.cfg.resolution)
                pts = np.ascontiguousarray(pts)
            # lazy: no pruning / inner update per voxel, and no whole-tree pass afterwards
            self._tree.insertPointCloud(pts, org, float(self.cfg.max_range), True, False,
                                        colors=np.ascontiguousarray(cols / 255.0))
            self._dirty = True
        self.n_scans += 1
        if self.cfg.prune_every and self.n_scans % self.cfg.prune_every == 0:
            self.sync()
        return len(points)

    # --- queries -----------------------------------------------------------------------
    def occupancy_at(self, points: np.ndarray) -> np.ndarray:
        """(N,) occupancy probability of the leaves holding ``points``; NaN where unknown."""
        self.sync()
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.full(len(pts), np.nan)
        for i, p in enumerate(pts):
            node = self._tree.search(np.ascontiguousarray(p))
            if node is not None:
                out[i] = node.getOccupancy()
        return out

    def leaves(self, min_prob: float | None = None, with_colors: bool = False):
        """Leaves at full resolution: (M, 3) int64 keys and (M,) occupancy probabilities
        (and (M, 3) uint8 colours when ``with_colors``; grey for a tree without colours), only
        those with P > ``min_prob`` when given. Pruned (coarse) leaves are expanded into their
        finest voxels."""
        self.sync()
        tree = self._tree
        res = tree.getResolution()
        colored = with_colors and hasattr(tree, "integrateNodeColor")
        keys, probs, cols = [], [], []
        for it in tree.begin_leafs():
            p = it.current_node.getOccupancy()
            if min_prob is not None and p <= min_prob:
                continue
            c = np.asarray(it.getCoordinate(), dtype=float)
            n = int(round(it.getSize() / res))
            if n <= 1:
                k = np.floor(c / res).astype(np.int64)[None] + _KEY_OFFSET
            else:
                lo = np.floor((c - 0.5 * n * res) / res + 0.5).astype(np.int64) + _KEY_OFFSET
                k = lo + np.stack(np.meshgrid(*(np.arange(n),) * 3, indexing="ij"), -1).reshape(-1, 3)
            keys.append(k)
            probs.append(np.full(len(k), p))
            if with_colors:
                cols.append(np.tile(np.asarray(it.getColor() if colored else (160, 160, 160), np.uint8), (len(k), 1)))
        if not keys:
            empty = (np.zeros((0, 3), np.int64), np.zeros(0))
            return empty + (np.zeros((0, 3), np.uint8),) if with_colors else empty
        out = (np.concatenate(keys), np.concatenate(probs))
        return out + (np.concatenate(cols),) if with_colors else out

    def occupied_voxels(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Occupied voxels (P > threshold) at full resolution: centres (M, 3) metres, colours
        (M, 3) uint8 (grey where no colour was seen) and probabilities (M,)."""
        k, pr, cols = self.leaves(self.cfg.occupancy_threshold, with_colors=True)
        return self.centers_of(k), cols, pr

    def memory_bytes(self) -> int:
        """Bytes held by the octree (OctoMap's estimate; a pass over the whole tree)."""
        return int(self.tree.memoryUsage())

    def num_leaves(self) -> int:
        """Leaves of the (pruned) tree (a pass over the whole tree)."""
        return int(self.tree.getNumLeafNodes())
