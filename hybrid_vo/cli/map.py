"""``hybrid-vo map``: a dense 3D map of a sequence from (learned) depth and a trajectory."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from hybrid_vo.cli.app import app


@app.command("map")
def map_command(
    seq: str = typer.Option(..., "--seq", help="sequence id, e.g. 07"),
    root: Optional[Path] = typer.Option(None, "--root", help="KITTI odometry root (else $HYBRID_VO_KITTI, data/kitti, synthetic)"),
    camera: int = typer.Option(2, "--camera", help="KITTI camera (2 = left colour)"),
    frames: Optional[str] = typer.Option(None, "--frames", help="A:B = frames A..B-1"),
    size: str = typer.Option("320x96", "--size", help="working size WxH"),
    depth: str = typer.Option("auto", "--depth", help="depth source: learned | gt | sgbm | auto (learned, else sgbm, else gt; said on stderr)"),
    depth_weights: Optional[Path] = typer.Option(None, "--depth-weights", help="depth checkpoint (default: shipped weights)"),
    poses: str = typer.Option("gt", "--poses", help="gt | fused | a KITTI pose file (one line per frame run, or per source frame)"),
    out: Path = typer.Option(..., "--out", help="output folder"),
    resolution: float = typer.Option(0.2, "--resolution", help="OctoMap voxel edge (m)"),
    voxel: float = typer.Option(0.15, "--voxel", help="TSDF voxel edge (m)"),
    min_depth: float = typer.Option(0.5, "--min-depth", help="nearest depth used (m)"),
    max_depth: float = typer.Option(40.0, "--max-depth", help="farthest depth used (m)"),
    stride: int = typer.Option(1, "--stride", help="use every n-th pixel for the occupancy rays"),
    min_views: float = typer.Option(3.0, "--min-views", help="TSDF voxels need this many frames"),
    occ_threshold: float = typer.Option(0.9, "--occ-threshold", help="OctoMap occupancy threshold (0.75: two hits, 0.9: three)"),
) -> None:
    """Fuse every frame's depth into an OctoMap occupancy tree (map.bt, map.ot) and an Open3D
    TSDF (map.ply, mesh.ply); writes occupied.ply, preview.png and map_stats.json."""
    import json
    import sys
    from dataclasses import asdict, replace

    import numpy as np
    from tqdm import tqdm

    from hybrid_vo.cli.common import note, parse_frames, parse_seq, parse_size
    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.errors import InputError
    from hybrid_vo.frontend.depth_source import DepthSource
    from hybrid_vo.mapping.io import write_mesh_ply, write_octree, write_ply
    from hybrid_vo.mapping.map_builder import MapBuilder, MapConfig
    from hybrid_vo.mapping.occupancy import OccupancyConfig
    from hybrid_vo.mapping.points import DepthFilter
    from hybrid_vo.mapping.poses import resolve_poses
    from hybrid_vo.mapping.preview import save_preview
    from hybrid_vo.mapping.tsdf import TSDFConfig

    seq_id = parse_seq(seq, raw_drives=True)
    fr = parse_frames(frames)
    wh = parse_size(size)
    if depth not in ("auto", "learned", "gt", "sgbm"):
        raise InputError(f"--depth must be auto, learned, gt or sgbm, got {depth!r}")
    cfg = MapConfig(
        filter=DepthFilter(min_depth=min_depth, max_depth=max_depth, stride=stride),
        occupancy=OccupancyConfig(resolution=resolution, occupancy_threshold=occ_threshold),
        tsdf=TSDFConfig(voxel_size=voxel, depth_min=min_depth, depth_max=max_depth, min_weight=min_views))
    sequence = open_sequence(seq_id, root=root, camera=camera, frames=fr, size=wh)
    n = len(sequence)
    T_world = resolve_poses(poses, sequence, Path(out) / "pipeline")
    # learned depth as the network gives it (the map's own --max-depth filters it); auto:
    # learned, else SGBM, else ground truth (said on stderr)
    depth_of = DepthSource(sequence, depth, depth_weights, fallback="none")
    depth = depth_of.kind
    if depth == "gt" and np.mean(depth_of(0) > 0) < 0.3:
        # sparse ground truth (projected velodyne): no blur to remove, and eroding would
        # delete every isolated pixel
        note("map: sparse ground-truth depth (velodyne): no edge filter or erosion")
        cfg = replace(cfg, filter=replace(cfg.filter, erode_px=0, max_rel_gradient=0.0))
    out.mkdir(parents=True, exist_ok=True)
    note(f"map: sequence {seq_id} ({sequence.source}), {n} frames at {wh[0]}x{wh[1]}, "
         f"depth {depth}, poses {poses} -> {out}")

    builder = MapBuilder(cfg)
    intr = sequence.intrinsics
    for i in tqdm(range(n), desc="mapping", unit="frame", file=sys.stderr):
        d = depth_of(i)
        builder.add_frame(d, intr, T_world[i], sequence.image(i))

    occ_pts, occ_cols = builder.occupancy_points()
    if len(occ_pts) == 0:
        note(f"map: no voxel reached the occupancy threshold {occ_threshold} ({n} frames; one frame "
             "gives P = 0.7 per hit): occupied.ply is empty, lower --occ-threshold for short clips")
    write_octree(builder.occupancy.tree, out / "map.ot")
    write_octree(builder.occupancy.tree, out / "map.bt")
    write_ply(out / "occupied.ply", occ_pts, occ_cols)
    views = min(float(min_views), float(n))
    mesh = builder.tsdf.extract_mesh(views)
    write_mesh_ply(out / "mesh.ply", mesh)
    pts, cols = builder.tsdf_points(views)
    write_ply(out / "map.ply", pts, cols)
    save_preview(out / "preview.png", pts, cols, T_world,
                 title=f"sequence {seq_id} ({sequence.source}): TSDF surface, {len(pts)} points, "
                       f"{n} frames, depth {depth}")
    save_preview(out / "preview_octomap.png", occ_pts, occ_cols, T_world,
                 title=f"sequence {seq_id}: OctoMap occupied voxels ({resolution} m), {len(occ_pts)}")
    stats = {
        "sequence": seq_id, "source": sequence.source, "frames": [int(sequence.frame_ids[0]), int(sequence.frame_ids[-1])],
        "depth": depth, "poses": poses, "config": asdict(cfg),
        "occupied_voxels": int(len(occ_pts)), "tsdf_points": int(len(pts)),
        "octree_leaves": builder.occupancy.num_leaves(),
        "per_frame": [asdict(s) for s in builder.stats],
    }
    tmp = out / ".map_stats.json.tmp"
    tmp.write_text(json.dumps(stats, indent=1))
    tmp.replace(out / "map_stats.json")
    last = builder.stats[-1]
    note(f"map: {len(occ_pts)} occupied voxels, {len(pts)} surface points; RSS {last.rss / 2**20:.0f} MiB, "
         f"octree {last.occupancy_bytes / 2**20:.1f} MiB, TSDF {last.tsdf_bytes / 2**20:.1f} MiB")
