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
    from hybrid_vo.mapping.io import write_mesh_ply, write_octree, write_ply
    from hybrid_vo.mapping.map_builder import MapBuilder, MapConfig
    from hybrid_vo.mapping.occupancy import OccupancyConfig
    from hybrid_vo.mapping.points import DepthFilter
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
    if depth == "auto":
        depth = auto_depth_kind(sequence, depth_weights)
    depth_of = depth_source(depth, sequence, depth_weights)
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


def resolve_poses(spec: str, sequence, pipeline_dir: Path | None = None):
    """(N, 4, 4) T_world_cam for the frames of ``sequence`` from 'gt', 'fused' (runs the
    pipeline, resumable in ``pipeline_dir``) or a KITTI pose file."""
    import numpy as np

    from hybrid_vo.cli.common import note
    from hybrid_vo.errors import InputError

    n = len(sequence)
    if spec == "gt":
        P = sequence.poses
        if P is None:
            raise InputError(f"sequence {sequence.name} has no ground-truth poses; pass --poses fused "
                             "(this toolkit's odometry) or --poses FILE")
        return np.asarray(P, float)
    if spec == "fused":
        try:
            from hybrid_vo.pipeline import run_pipeline
        except ImportError as exc:
            raise InputError("--poses fused needs hybrid_vo.pipeline; pass a trajectory file "
                             "(`hybrid-vo compare` writes DIR/fused/NN.txt) as --poses FILE") from exc
        note(f"map: estimating the fused trajectory of {n} frames (L-VO + PnP in GTSAM)")
        result = run_pipeline(sequence, None, out_dir=pipeline_dir)
        P = np.asarray(result.trajectories["fused"], float)
        if P.shape != (n, 4, 4):
            raise InputError(f"the pipeline returned {P.shape[0]} fused poses for {n} frames")
        return P
    from hybrid_vo.datasets.poses import read_kitti_poses

    path = Path(spec)
    P = read_kitti_poses(path)
    ids = np.asarray(sequence.frame_ids)
    if len(P) == n:
        return P
    if len(P) > ids[-1]:
        note(f"map: {path} has {len(P)} poses: taking those of source frames {ids[0]}..{ids[-1]}")
        return P[ids]
    raise InputError(f"pose file has {len(P)} poses, but {n} frames (source frames {ids[0]}..{ids[-1]}) "
                     "are mapped", path)


def auto_depth_kind(sequence, weights: Path | None) -> str:
    """'learned' when the depth network loads, else 'sgbm' with a right camera, else 'gt'."""
    from hybrid_vo.cli.common import note
    from hybrid_vo.errors import InputError

    try:
        from hybrid_vo.frontend.depth import load_depth_predictor

        load_depth_predictor(None if weights is None else str(weights))
        return "learned"
    except (ImportError, InputError) as exc:
        kind = "sgbm" if sequence.stereo is not None else "gt"
        note(f"map: learned depth not available ({exc}); using --depth {kind}")
        return kind


def depth_source(kind: str, sequence, weights: Path | None):
    """A function i -> (H, W) metric depth of frame i at the working size."""
    from hybrid_vo.errors import InputError

    if kind == "gt":
        if sequence.depth(0) is None:
            raise InputError(f"sequence {sequence.name} ({sequence.source}) has no ground-truth depth "
                             "(depth_N/ or velodyne); use --depth sgbm or learned")

        def gt(i):
            d = sequence.depth(i)
            if d is None:
                raise InputError(f"frame {int(sequence.frame_ids[i])} has no ground-truth depth")
            return d
        return gt
    if kind == "sgbm":
        rig = sequence.stereo
        if rig is None:
            raise InputError(f"sequence {sequence.name} has no right camera for --depth sgbm")
        from hybrid_vo.frontend.stereo import sgbm_depth

        return lambda i: sgbm_depth(sequence.image(i), sequence.right_image(i), sequence.intrinsics,
                                    rig.baseline)
    try:
        from hybrid_vo.frontend.depth import load_depth_predictor
    except ImportError as exc:
        raise InputError("--depth learned needs hybrid_vo.frontend.depth, which is not available "
                         "yet; use --depth gt or sgbm") from exc
    predictor = load_depth_predictor(None if weights is None else str(weights))
    return lambda i: predictor.predict(sequence.image(i), sequence.intrinsics)
