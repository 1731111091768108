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
    window: bool = typer.Option(True, "--window/--no-window", help="sliding window: finalise and free the octree tiles and TSDF blocks no ray can reach any more (bounded memory on long runs; docs/mapping.md)"),
    window_margin: float = typer.Option(10.0, "--window-margin", help="metres beyond the longest ray before a tile or block is finalised"),
    consistency: int = typer.Option(0, "--consistency", help="multi-view depth check: a pixel enters only where a frame among the n on each side agrees with its depth (0 = off)"),
    consistency_tol: float = typer.Option(0.05, "--consistency-tol", help="relative depth difference that still counts as agreement"),
    min_confidence: float = typer.Option(0.3, "--min-confidence", help="learned depth with a confidence channel: least confidence used (exp(-expected relative error / 0.1))"),
) -> None:
    """Fuse every frame's depth into an OctoMap occupancy tree (map.bt, map.ot) and an Open3D
    TSDF (map.ply, mesh.ply); writes occupied.ply, preview.png and map_stats.json."""
    from hybrid_vo.datasets.selection import parse_frames, parse_seq, parse_size
    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.errors import InputError
    from hybrid_vo.mapping.build import map_config, map_sequence

    seq_id = parse_seq(seq, raw_drives=True)
    fr = parse_frames(frames)
    wh = parse_size(size)
    if depth not in ("auto", "learned", "gt", "sgbm"):
        raise InputError(f"--depth must be auto, learned, gt or sgbm, got {depth!r}")
    cfg = map_config(min_depth=min_depth, max_depth=max_depth, stride=stride, resolution=resolution,
                     occ_threshold=occ_threshold, voxel=voxel, min_views=min_views, window=window,
                     window_margin=window_margin, consistency=consistency, consistency_tol=consistency_tol,
                     min_confidence=min_confidence)
    sequence = open_sequence(seq_id, root=root, camera=camera, frames=fr, size=wh)
    map_sequence(sequence, out, cfg=cfg, depth=depth, depth_weights=depth_weights, poses=poses, seq_id=seq_id)
