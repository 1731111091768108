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
``hybrid-vo eval map`` measures the trade-off (stricter: more accurate, less complete).

Speed: the live tree is OctoMap's ``ColorOcTree`` (a colour per node). Scans go in with
``lazy_eval``; the tree is pruned and its inner nodes refreshed every ``prune_every`` scans and
before any query or file write (``insertPointCloud`` otherwise walks the whole tree after every
scan). With ``discretize`` each scan casts one ray per end voxel (to the mean of its points, with
their mean colour) instead of one per pixel: the same end voxels, nearly the same free space.

Each voxel's colour is the mean colour of the points that hit it in the latest scan that hit
it (OctoMap's ``ColorOcTree`` keeps one colour per node; the .bt format is colourless).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.mapping.octree_keys import KEY_OFFSET, discretize_scan, expand_leaves
from hybrid_vo.mapping.octree_stream import Leaves, cut_subtrees, decode_ot, empty_leaves, encode_ot


def logit(p: float) -> float:
    return float(np.log(p / (1.0 - p)))


@dataclass(frozen=True)
class OccupancyConfig:
    """OctoMap sensor model and map parameters (probabilities in (0, 1), lengths in metres).

    max_range: rays longer than this are cut there (free space only, no end point); <= 0 = no
    limit (the depth filter's range limit then bounds the rays).
    discretize: one ray per end voxel of a scan (the mean of its points) instead of one per
    point. prune_every: scans between prunings of the tree (0: only before queries/writes).
    window: keep only the tiles near the camera in the live tree (sliding window, see
    :class:`OccupancyMap`); tile_depth: OctoMap depth of a tile (edge resolution * 2^(16 -
    tile_depth): 25.6 m at 0.2 m and depth 9); window_margin (m): a tile is finalised when it
    lies farther than the longest ray so far plus this margin from the camera, and reloaded
    when a camera comes within the longest ray plus half of it.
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
    window: bool = True
    tile_depth: int = 9
    window_margin: float = 10.0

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
        if not (1 <= self.tile_depth <= 16) or self.window_margin <= 0:
            raise InputError(f"need 1 <= tile_depth <= 16 and window_margin > 0 m, got {self.tile_depth}, "
                             f"{self.window_margin}")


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


def tree_from_stream(cls, data: bytes, cfg: OccupancyConfig, prefix: str, failure: str):
    """A pyoctomap tree of class ``cls`` (OcTree, ColorOcTree) read from the ``.ot`` stream
    ``data`` (pyoctomap reads files only: through a temporary file), with the sensor model of
    ``cfg``; InputError ``failure`` when it does not read."""
    import os
    import tempfile

    fd, path = tempfile.mkstemp(suffix=".ot", prefix=prefix)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        tree = cls(float(cfg.resolution)).read(path)
    finally:
        os.unlink(path)
    if tree is None:
        raise InputError(failure, path)
    copy_sensor_model(cfg, tree)
    return tree


class OccupancyMap:
    """An OctoMap occupancy tree fed one scan (frame) at a time, with a colour per voxel.

    Memory: the tree is pruned every ``cfg.prune_every`` scans (children with equal values
    collapse into their parent), so large free or occupied regions are held by coarse nodes.
    ``tree`` (synchronised: pruned, inner nodes up to date) is the live ``pyoctomap.ColorOcTree``;
    an ``OcTree`` read from a file may be assigned to it for queries.

    Sliding window (``cfg.window``, issue 14.7): the world is cut into cubic tiles (the octree
    nodes at ``cfg.tile_depth``, 25.6 m at 0.2 m). At every pruning, the tiles farther from the
    camera than the longest ray so far plus ``window_margin`` (no ray of a later scan from near
    here can reach them) are *finalised*: their leaves (keys, depth, log-odds, colour; 14 bytes
    a leaf against OctoMap's ~40 bytes a node) move to a table and the live tree is rebuilt
    without them, so the live tree, and the cost of inserting into it, stay bounded. A tile is
    *reloaded* exactly (its leaves back into the live tree) when a camera comes within the
    longest ray plus half the margin, so a revisit updates the same log-odds as one tree would.
    A clip whose tiles all stay near the camera is never cut, and its tree and outputs are
    OctoMap's own. :meth:`leaves`, :meth:`occupied_voxels`, :meth:`export_tree` and
    :meth:`occupancy_at` cover finalised and live tiles; ``tree`` only the live ones.
    """

    def __init__(self, cfg: OccupancyConfig = OccupancyConfig()):
        self.cfg = cfg
        self._tree = configure_octree(cfg, color=True)
        self._dirty = False
        self.n_scans = 0
        self._reach = 0.0                      # longest ray so far (m)
        self._origin = None                    # latest sensor origin
        self._live_tiles: set[tuple] = set()   # tiles scans touched since they were last cut
        self._final: dict[tuple, tuple] = {}   # tile -> (lower keys uint16, depth, log-odds, colours)
        self._export = None                    # cached whole-map OcTree (None: stale)
        self.n_finalised = 0                   # tiles finalised so far (a reloaded one counts again)
        self.n_reloaded = 0

    @property
    def tree(self):
        """The live OctoMap tree (the tiles near the camera), pruned, inner nodes up to date."""
        self.sync()
        return self._tree

    @tree.setter
    def tree(self, tree) -> None:
        self._tree = tree
        self._dirty = False
        self._final = {}
        self._live_tiles = set()
        self._export = None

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
        return np.floor(np.asarray(points, float) / self._tree.getResolution()).astype(np.int64) + KEY_OFFSET

    def centers_of(self, keys: np.ndarray) -> np.ndarray:
        """(N, 3) voxel centres of OctoMap keys."""
        return (np.asarray(keys, float) - KEY_OFFSET + 0.5) * self._tree.getResolution()

    # --- sliding window ------------------------------------------------------------------
    @property
    def _tile_shift(self) -> int:
        return 16 - self.cfg.tile_depth

    def _tile_distance(self, tiles: np.ndarray, origin: np.ndarray) -> np.ndarray:
        """(T,) distance (m) from ``origin`` to the cubes of tiles (T, 3) (tile coordinates)."""
        res = self.cfg.resolution
        edge = res * (1 << self._tile_shift)
        lo = (tiles.astype(float) * (1 << self._tile_shift) - KEY_OFFSET) * res
        gap = np.maximum(np.maximum(lo - origin, origin - (lo + edge)), 0.0)
        return np.linalg.norm(gap, axis=1)

    def _rebuild(self, leaves) -> None:
        """Replace the live tree by a ColorOcTree holding exactly ``leaves`` (octree_stream.Leaves)."""
        self._load_live(encode_ot(leaves, self.cfg.resolution, color=True), dirty=False)

    def _load_live(self, data: bytes, dirty: bool) -> None:
        """Make the ColorOcTree ``.ot`` stream ``data`` the live tree (with the configured
        sensor model); ``dirty``: its inner nodes need a refresh before they are read."""
        import pyoctomap

        self._tree = tree_from_stream(pyoctomap.ColorOcTree, data, self.cfg, "hvo_window_",
                                      "could not rebuild the live octree from its window")
        self._dirty = dirty

    def _live_leaves(self):
        self.sync()
        if self._tree.size() == 0:
            return empty_leaves(True)
        return decode_ot(self._tree.write())

    def _finalise_far_tiles(self) -> None:
        """Move the tiles beyond the window out of the live tree. Checked on the tiles that
        scans touched (their bounding boxes); the tree is cut only when a tile lies a whole
        tile edge beyond the window, and then every tile beyond it goes, so cuts are rare."""
        if not self._live_tiles:
            return
        limit = self._reach + self.cfg.window_margin
        edge = self.cfg.resolution * (1 << self._tile_shift)
        tiles = np.array(sorted(self._live_tiles), np.int64)
        dist = self._tile_distance(tiles, self._origin)
        if not np.any(dist > limit + edge):
            return
        self.sync()
        half = (1 << self._tile_shift) >> 1

        def far(keys):
            return self._tile_distance((keys - half) >> self._tile_shift, self._origin) > limit

        data, cut = cut_subtrees(self._tree.write(), self.cfg.tile_depth, far)
        for key, part in cut:
            t = tuple(int(v) for v in (key - half) >> self._tile_shift)
            self._final[t] = (part.lower_corner().astype(np.uint16), part.depth.copy(),
                              part.logodds.copy(), part.colors.copy())
            self.n_finalised += 1
        self._live_tiles = {t for t, dd in zip(map(tuple, tiles.tolist()), dist) if dd <= limit}
        if cut:
            self._load_live(data, dirty=True)  # inner nodes above the cut are stale

    def _touch_tiles(self, lo_key: np.ndarray, hi_key: np.ndarray) -> None:
        """Record the tiles of the key box [lo_key, hi_key] as live."""
        lo, hi = lo_key >> self._tile_shift, hi_key >> self._tile_shift
        g = np.stack(np.meshgrid(*[np.arange(lo[i], hi[i] + 1) for i in range(3)], indexing="ij"), -1)
        self._live_tiles.update(map(tuple, g.reshape(-1, 3).tolist()))

    def _final_leaves(self, tiles=None):
        """Finalised leaves (all, or of the given tile keys) as octree_stream.Leaves."""
        keys = sorted(self._final) if tiles is None else tiles
        parts = []
        for t in keys:
            lower, dep, lo, col = self._final[t]
            half = (1 << (16 - dep.astype(np.int64))) >> 1
            parts.append(Leaves(lower.astype(np.int64) + half[:, None], dep, lo, col))
        return Leaves.concat(parts, True) if parts else empty_leaves(True)

    def _reload_near_tiles(self, origin: np.ndarray) -> None:
        """Put finalised tiles a ray from ``origin`` could reach back into the live tree."""
        tiles = list(self._final)
        d = self._tile_distance(np.array(tiles, np.int64), origin)
        near = [t for t, dist in zip(tiles, d) if dist <= self._reach + 0.5 * self.cfg.window_margin]
        if not near:
            return
        back = self._final_leaves(near)
        for t in near:
            del self._final[t]
        self.n_reloaded += len(near)
        self._rebuild(Leaves.concat([self._live_leaves(), back], True))
        self._live_tiles.update(near)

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
            reach = float(np.sqrt(np.max(np.sum((pts - org) ** 2, axis=1))))
            if self.cfg.max_range > 0:
                reach = min(reach, float(self.cfg.max_range))
            self._reach = max(self._reach, reach)
            if self.cfg.window and self._final:
                self._reload_near_tiles(org)
            cols = np.full((len(pts), 3), 160.0) if colors is None else np.asarray(colors, float).reshape(-1, 3)
            if self.cfg.discretize:
                pts, cols = discretize_scan(pts, cols, self.cfg.resolution)
                pts = np.ascontiguousarray(pts)
            # lazy: no pruning / inner update per voxel, and no whole-tree pass afterwards
            self._tree.insertPointCloud(pts, org, float(self.cfg.max_range), True, False,
                                        colors=np.ascontiguousarray(cols / 255.0))
            self._dirty = True
            self._export = None
            k = self.keys_of(np.vstack([pts.min(0), pts.max(0), org]))
            self._touch_tiles(k.min(0), k.max(0))
        self._origin = org
        self.n_scans += 1
        if self.cfg.prune_every and self.n_scans % self.cfg.prune_every == 0:
            self.sync()
            if self.cfg.window:
                self._finalise_far_tiles()
        return len(points)

    # --- queries -----------------------------------------------------------------------
    def all_leaves(self):
        """Every leaf of the map, finalised tiles (by tile) then the live tree (iterator order):
        ``octree_stream.Leaves`` with colours."""
        live = self._live_leaves()
        if not self._final:
            return live
        return Leaves.concat([self._final_leaves(), live], True)

    def export_tree(self):
        """The whole map as one tree: the live ``ColorOcTree`` when no tile was finalised,
        else a ``pyoctomap.OcTree`` built from every leaf (same log-odds and sensor model)."""
        if not self._final:
            return self.tree
        if self._export is None:
            import pyoctomap

            from hybrid_vo.mapping.octree_stream import encode_ot

            data = encode_ot(self.all_leaves(), self.cfg.resolution, color=False)
            self._export = tree_from_stream(pyoctomap.OcTree, data, self.cfg, "hvo_export_",
                                            "could not assemble the octree of the whole map")
        return self._export

    def occupancy_at(self, points: np.ndarray) -> np.ndarray:
        """(N,) occupancy probability of the leaves holding ``points``; NaN where unknown."""
        self.sync()
        tree = self.export_tree()
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.full(len(pts), np.nan)
        for i, p in enumerate(pts):
            node = tree.search(np.ascontiguousarray(p))
            if node is not None:
                out[i] = node.getOccupancy()
        return out

    def leaves(self, min_prob: float | None = None, with_colors: bool = False):
        """Leaves at full resolution: (M, 3) int64 keys and (M,) occupancy probabilities
        (and (M, 3) uint8 colours when ``with_colors``), only those with P > ``min_prob`` when
        given. Pruned (coarse) leaves are expanded into their finest voxels. Decoded from the
        tree's own stream with numpy (:mod:`.octree_stream`), not a per-leaf loop."""
        if self._final or hasattr(self._tree, "integrateNodeColor"):
            L = self.all_leaves()
        else:                                   # an OcTree assigned to ``tree``
            L = decode_ot(self._tree.write())
        p = 1.0 - 1.0 / (1.0 + np.exp(L.logodds.astype(np.float64)))
        sel = np.ones(len(L), bool) if min_prob is None else p > min_prob
        L = L.take(sel)
        p = p[sel]
        keys, src = expand_leaves(L.lower_corner(), L.depth)
        if not with_colors:
            return keys, p[src]
        cols = np.full((len(L), 3), 160, np.uint8) if L.colors is None else L.colors
        return keys, p[src], cols[src]

    def occupied_voxels(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Occupied voxels (P > threshold) at full resolution: centres (M, 3) metres, colours
        (M, 3) uint8 (grey where no colour was seen) and probabilities (M,)."""
        k, pr, cols = self.leaves(self.cfg.occupancy_threshold, with_colors=True)
        return self.centers_of(k), cols, pr

    def memory_bytes(self) -> int:
        """Bytes held by the octree (OctoMap's estimate of the live tree; a pass over it) plus
        the finalised tiles' tables."""
        fin = sum(sum(a.nbytes for a in v) for v in self._final.values())
        return int(self.tree.memoryUsage()) + fin

    def num_leaves(self) -> int:
        """Leaves of the (pruned) live tree plus those of the finalised tiles."""
        return int(self.tree.getNumLeafNodes()) + sum(len(v[1]) for v in self._final.values())
