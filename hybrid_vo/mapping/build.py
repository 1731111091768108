"""The dense map of one sequence, built and written to a folder (what ``hybrid-vo map`` does
once its options are parsed).

:func:`map_sequence` resolves the poses (:func:`~hybrid_vo.mapping.poses.resolve_poses`) and
the depth source (:class:`~hybrid_vo.frontend.depth_source.DepthSource`), fuses every frame
with a :class:`~hybrid_vo.mapping.map_builder.MapBuilder` (:func:`fuse_sequence`) and writes,
in ``out`` (:func:`write_map`):

    map.ot, map.bt                    the OctoMap occupancy tree (.ot with colours)
    occupied.ply                      centres and colours of the occupied voxels
    mesh.ply, map.ply                 the TSDF surface: marching-cubes mesh and its points
    preview.png, preview_octomap.png  bird's-eye previews of both
    map_stats.json                    sequence, depth, poses, config, counts, per-frame stats
"""
from __future__ import annotations

import functools
import json
import logging
import sys
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.frontend.depth_adapt_run import adapted_weights_path
from hybrid_vo.mapping.consistency import ConsistencyConfig, consistent_mask
from hybrid_vo.mapping.io import write_mesh_ply, write_octree, write_ply
from hybrid_vo.mapping.map_builder import MapBuilder, MapConfig
from hybrid_vo.mapping.occupancy import OccupancyConfig
from hybrid_vo.mapping.points import DepthFilter
from hybrid_vo.mapping.preview import save_preview
from hybrid_vo.mapping.tsdf import TSDFConfig

log = logging.getLogger(__name__)


def map_config(*, min_depth: float = 0.5, max_depth: float = 40.0, stride: int = 1,
               resolution: float = 0.2, occ_threshold: float = 0.9, voxel: float = 0.15,
               min_views: float = 3.0, window: bool = True, window_margin: float = 10.0,
               consistency: int = ConsistencyConfig.neighbours,
               consistency_tol: float = ConsistencyConfig.rel_tol,
               min_confidence: float = DepthFilter.min_confidence) -> MapConfig:
    """MapConfig of the command's options: depth range (m) and pixel stride of the occupancy
    rays, OctoMap voxel edge (m) and occupancy threshold (probability), TSDF voxel edge (m) and
    the frames a TSDF voxel needs (min_views), the sliding window of both maps (window, and its
    margin in metres beyond the longest ray), the multi-view depth check (consistency: frames
    on each side, 0 = off; consistency_tol: relative agreement) and the learned depth's least
    confidence (min_confidence)."""
    return MapConfig(
        filter=DepthFilter(min_depth=min_depth, max_depth=max_depth, stride=stride, min_confidence=min_confidence),
        consistency=ConsistencyConfig(neighbours=consistency, rel_tol=consistency_tol),
        occupancy=OccupancyConfig(resolution=resolution, occupancy_threshold=occ_threshold, window=window,
                                  window_margin=window_margin),
        tsdf=TSDFConfig(voxel_size=voxel, depth_min=min_depth, depth_max=max_depth, min_weight=min_views,
                        window=window, window_margin=window_margin))


def for_sparse_depth(cfg: MapConfig) -> MapConfig:
    """``cfg`` for sparse ground truth (projected velodyne): no blur to remove, and eroding
    would delete every isolated pixel, so no edge filter and no erosion."""
    return replace(cfg, filter=replace(cfg.filter, erode_px=0, max_rel_gradient=0.0))


def fuse_sequence(sequence, T_world: np.ndarray, depth_of, cfg: MapConfig, *, desc: str = "mapping",
                  progress: bool = True, confidence_of=None) -> MapBuilder:
    """Every frame i of ``sequence`` fused into a new MapBuilder: depth ``depth_of(i)`` (H,W)
    metres (0 = none), pose T_world[i] (4,4) T_world_cam, colour ``sequence.image(i)``, and
    ``confidence_of(i)`` (H, W) in [0, 1] when given. With ``cfg.consistency.neighbours`` n > 0
    frame i enters once frame i+n's depth is known, keeping only the pixels that frames
    i-n..i+n agree with (:func:`~hybrid_vo.mapping.consistency.consistent_mask`)."""
    from tqdm import tqdm

    builder = MapBuilder(cfg)
    intr = sequence.intrinsics
    n_side = cfg.consistency.neighbours
    N = len(sequence)
    depths: dict[int, np.ndarray] = {}
    for i in tqdm(range(N), desc=desc, unit="frame", file=sys.stderr, disable=not progress):
        for j in range(i, min(N, i + n_side + 1)):
            if j not in depths:
                depths[j] = np.asarray(depth_of(j))
        keep = consistent_mask(i, depths, T_world, intr, cfg.consistency) if n_side else None
        conf = confidence_of(i) if confidence_of is not None else None
        builder.add_frame(depths[i], intr, T_world[i], sequence.image(i), conf, keep)
        depths.pop(i - n_side, None)
    return builder


def write_map(builder: MapBuilder, out: Path, sequence, T_world: np.ndarray, *, seq_id: str,
              depth: str, poses: str) -> dict:
    """Write the map files of ``builder`` (module doc) into the existing folder ``out`` and
    return the map_stats.json content; ``depth`` and ``poses`` name the sources used."""
    cfg = builder.cfg
    if builder.occupancy is None or builder.tsdf is None:
        raise InputError("write_map needs both maps: MapConfig use_occupancy and use_tsdf must be true")
    n = len(sequence)
    occ_cfg, min_views = cfg.occupancy, cfg.tsdf.min_weight
    occ_pts, occ_cols = builder.occupancy_points()
    if len(occ_pts) == 0:
        log.info(f"map: no voxel reached the occupancy threshold {occ_cfg.occupancy_threshold} ({n} frames; "
                 "one frame gives P = 0.7 per hit): occupied.ply is empty, lower --occ-threshold for short clips")
    tree = builder.occupancy.export_tree()        # the whole map, finalised tiles included
    write_octree(tree, out / "map.ot")
    write_octree(tree, out / "map.bt")
    write_ply(out / "occupied.ply", occ_pts, occ_cols)
    views = min(float(min_views), float(n))
    write_mesh_ply(out / "mesh.ply", builder.tsdf.extract_mesh(views))
    pts, cols = builder.tsdf_points(views)
    write_ply(out / "map.ply", pts, cols)
    save_preview(out / "preview.png", pts, cols, T_world,
                 title=f"sequence {seq_id} ({sequence.source}): TSDF surface, {len(pts)} points, "
                       f"{n} frames, depth {depth}")
    save_preview(out / "preview_octomap.png", occ_pts, occ_cols, T_world,
                 title=f"sequence {seq_id}: OctoMap occupied voxels ({occ_cfg.resolution} m), {len(occ_pts)}")
    stats = {
        "sequence": seq_id, "source": sequence.source,
        "frames": [int(sequence.frame_ids[0]), int(sequence.frame_ids[-1])],
        "depth": depth, "poses": poses, "config": asdict(cfg),
        "occupied_voxels": int(len(occ_pts)), "tsdf_points": int(len(pts)),
        "octree_leaves": builder.occupancy.num_leaves(),
        "per_frame": [asdict(s) for s in builder.stats],
    }
    tmp = out / ".map_stats.json.tmp"
    tmp.write_text(json.dumps(stats, indent=1))
    tmp.replace(out / "map_stats.json")
    return stats


def map_sequence(sequence, out: Path, *, cfg: MapConfig | None = None, depth: str = "auto",
                 depth_weights: Path | None = None, poses: str = "gt", seq_id: str | None = None,
                 progress: bool = True) -> dict:
    """Build the map of ``sequence`` (an opened dataset sequence) and write it into ``out``
    (created). depth: learned | gt | sgbm | auto (learned, else SGBM, else ground truth);
    poses: gt | fused (the pipeline runs in out/pipeline) | a KITTI pose file. Returns the
    map_stats.json content."""
    from hybrid_vo.frontend.depth_source import DepthSource
    from hybrid_vo.mapping.poses import resolve_poses

    out = Path(out)
    cfg = cfg or MapConfig()
    seq_id = sequence.name if seq_id is None else seq_id
    n = len(sequence)
    T_world = resolve_poses(poses, sequence, out / "pipeline")
    adapted = adapted_weights_path(out / "pipeline")   # the pipeline's depth.adapt, if it ran
    if depth_weights is None and depth in ("learned", "auto") and poses == "fused" and adapted.is_file():
        log.info(f"map: depth from the network the pipeline adapted to this sequence ({adapted})")
        depth_weights = adapted
    # learned depth as the network gives it (the map's own max_depth filters it)
    depth_of = DepthSource(sequence, depth, depth_weights, fallback="none")
    depth = depth_of.kind
    if depth == "gt" and np.mean(depth_of(0) > 0) < 0.3:
        log.info("map: sparse ground-truth depth (velodyne): no edge filter or erosion")
        cfg = for_sparse_depth(cfg)
    out.mkdir(parents=True, exist_ok=True)
    log.info(f"map: sequence {seq_id} ({sequence.source}), {n} frames at {sequence.intrinsics.width}x"
             f"{sequence.intrinsics.height}, depth {depth}, poses {poses} -> {out}")
    # one prediction a frame, read twice (depth, then confidence) while the frame is fused
    estimate = functools.lru_cache(maxsize=2 * cfg.consistency.neighbours + 2)(depth_of.with_confidence)
    builder = fuse_sequence(sequence, T_world, lambda i: estimate(i)[0], cfg, progress=progress,
                            confidence_of=lambda i: estimate(i)[1])
    stats = write_map(builder, out, sequence, T_world, seq_id=seq_id, depth=depth, poses=poses)
    last = builder.stats[-1]
    log.info(f"map: {stats['occupied_voxels']} occupied voxels, {stats['tsdf_points']} surface points; "
             f"RSS {last.rss / 2**20:.0f} MiB, octree {last.occupancy_bytes / 2**20:.1f} MiB, "
             f"TSDF {last.tsdf_bytes / 2**20:.1f} MiB")
    return stats
