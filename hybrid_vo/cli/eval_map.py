"""``hybrid-vo eval map``: map accuracy and completeness against the synthetic world's true
surfaces, with and without fusion, per depth condition. The work: :mod:`hybrid_vo.eval.map_eval`."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from hybrid_vo.cli.app import eval_app


@eval_app.command("map")
def eval_map_command(
    seq: str = typer.Option("07", "--seq", help="synthetic world (or sequence of --root) id"),
    frames: str = typer.Option("0:60", "--frames", help="A:B = frames A..B-1 of the world"),
    size: str = typer.Option("320x96", "--size", help="working size WxH"),
    root: Optional[Path] = typer.Option(None, "--root", help="a KITTI-layout root with depth_2/ (default: the synthetic world)"),
    poses: Optional[Path] = typer.Option(None, "--poses", help="KITTI pose file (e.g. the fused trajectory) of the 'given poses' conditions"),
    depth_weights: Optional[Path] = typer.Option(None, "--depth-weights", help="depth checkpoint of the 'learned' conditions (default: the shipped weights)"),
    resolution: float = typer.Option(0.2, "--resolution", help="OctoMap voxel edge (m)"),
    voxel: float = typer.Option(0.15, "--voxel", help="TSDF voxel edge (m)"),
    max_depth: float = typer.Option(30.0, "--max-depth", help="farthest depth mapped and scored (m)"),
    thresh: float = typer.Option(0.2, "--thresh", help="accuracy and completeness threshold (m)"),
    seed: int = typer.Option(0, "--seed", help="seed of the noisy condition's corruption"),
    world_seed: int = typer.Option(0, "--world-seed", help="seed of the synthetic world (tune on one no network trained on)"),
    consistency: int = typer.Option(0, "--consistency", help="multi-view depth check: frames on each side (0 = off)"),
    consistency_tol: float = typer.Option(0.05, "--consistency-tol", help="relative agreement of the multi-view check"),
    min_confidence: float = typer.Option(0.3, "--min-confidence", help="learned depth with a confidence channel: least confidence mapped"),
    occ_threshold: float = typer.Option(0.9, "--occ-threshold", help="OctoMap occupancy threshold (probability)"),
    prob_hit: float = typer.Option(0.7, "--prob-hit", help="OctoMap hit probability of a ray's end"),
    prob_miss: float = typer.Option(0.4, "--prob-miss", help="OctoMap miss probability along a ray"),
    min_views: float = typer.Option(3.0, "--min-views", help="TSDF voxels need this many frames"),
    trunc_voxels: float = typer.Option(4.0, "--trunc-voxels", help="TSDF truncation distance in voxels"),
    noise: float = typer.Option(0.03, "--noise", help="smooth relative depth error (std) of the noisy condition"),
    blob_share: float = typer.Option(0.03, "--blob-share", help="image share of wrong regions per noisy frame"),
    variants: Optional[str] = typer.Option(None, "--variants", help="more fusion settings in the same run, e.g. 'two-views:occ=0.75,views=2;mv2:mv=2,mvtol=0.05' (keys: occ, hit, miss, views, trunc, mv, mvtol, minconf)"),
    no_window: bool = typer.Option(False, "--no-window", help="one octree and one TSDF grid for the whole clip (no sliding window)"),
    only: Optional[str] = typer.Option(None, "--only", help="comma-separated substrings: run only the matching conditions"),
    out: Path = typer.Option(..., "--out", help="output folder"),
) -> None:
    """Map accuracy (share of map points within --thresh of the world's mesh, median distance)
    and completeness (share of the seen surface within --thresh of the map) of one frame, all
    frames unfused, OctoMap and TSDF, per depth condition: ground truth, learned-like
    corruption, the depth network. Writes OUT/eval_map.json, OUT/eval_map.png and previews."""
    from hybrid_vo.cli.common import note
    from hybrid_vo.eval.map_eval import MapEvalOptions, format_map_eval, run_map_eval

    paths = {k: None if v is None else str(v) for k, v in
             (("root", root), ("poses", poses), ("depth_weights", depth_weights), ("out", out))}
    opts = MapEvalOptions(seq=seq, frames=frames, size=size, resolution=resolution, voxel=voxel,
                          max_depth=max_depth, thresh=thresh, seed=seed, world_seed=world_seed,
                          consistency=consistency, consistency_tol=consistency_tol, min_confidence=min_confidence,
                          occ_threshold=occ_threshold, prob_hit=prob_hit, prob_miss=prob_miss, min_views=min_views,
                          trunc_voxels=trunc_voxels, noise=noise, blob_share=blob_share, variants=variants,
                          no_window=no_window, only=only, **paths)
    summary = run_map_eval(opts, log=note)
    typer.echo(format_map_eval(summary))
    note(f"eval map: wrote {out / 'eval_map.json'} and {out / 'eval_map.png'}")
