"""``hybrid-vo depth``: learned metric depth maps of a sequence (16-bit PNG, depth_m * 256)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from hybrid_vo.cli.app import app


@app.command("depth")
def depth_command(
    seq: str = typer.Option(..., "--seq", help="sequence id, e.g. 05"),
    root: Optional[Path] = typer.Option(None, "--root", help="KITTI odometry root (else $HYBRID_VO_KITTI, data/kitti, synthetic)"),
    camera: int = typer.Option(2, "--camera", help="KITTI camera (0/1 grey, 2/3 colour)"),
    frames: Optional[str] = typer.Option(None, "--frames", help="A:B = frames A..B-1"),
    out: Path = typer.Option(..., "--out", help="output folder for %06d.png depth maps"),
    weights: Optional[Path] = typer.Option(None, "--weights", help="depth checkpoint (default: the shipped weights)"),
    adapt: bool = typer.Option(False, "--adapt", help="adapt the network to these frames first (depth.adapt: self-supervised, scale from the camera height; weights in OUT/depth_adapt)"),
    adapt_steps: int = typer.Option(200, "--adapt-steps", help="with --adapt: optimiser steps"),
    config: Optional[Path] = typer.Option(None, "--config", help="pipeline YAML for --adapt (depth.adapt, road.camera_height_m, flow, pnp)"),
) -> None:
    """Predict metric depth for every frame and write OUT/%06d.png (16-bit, value = depth_m * 256,
    0 = invalid) at the resolution of the source images, named by source frame number. With
    --adapt the network is first fine-tuned on the sequence's own left frames
    (hybrid_vo.frontend.depth_adapt); its weights, OUT/depth_adapt/weights.pt, serve
    'hybrid-vo map --depth-weights' and --weights elsewhere."""
    from tqdm import tqdm

    from hybrid_vo.cli.common import note

    from hybrid_vo.datasets.selection import parse_frames, parse_seq
    from hybrid_vo.io.depth_flow import write_depth_png
    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.frontend.depth import load_depth_predictor
    from hybrid_vo.frontend.depth_source import BlockDepthSource, DepthSource

    seq_id = parse_seq(seq, raw_drives=True)
    fr = parse_frames(frames)
    sequence = open_sequence(seq_id, root=root, camera=camera, frames=fr, size=None)
    out.mkdir(parents=True, exist_ok=True)
    blocks = _adapted_weights(sequence, weights, adapt_steps, config, out) if adapt else ((0, weights),)
    # one block unless the online mode adapted per block of frames
    depth_of = BlockDepthSource([(first, DepthSource(sequence, "learned", predictor=load_depth_predictor(w)))
                                 for first, w in blocks])
    for i in tqdm(range(len(sequence)), desc=f"depth {seq_id}", unit="frame"):
        depth = depth_of(i, sequence.image(i))
        write_depth_png(out / f"{int(sequence.frame_ids[i]):06d}.png", depth)
    note(f"wrote {len(sequence)} depth maps ({sequence.size[0]}x{sequence.size[1]}, source "
         f"{sequence.source}) to {out}")


def _adapted_weights(sequence, weights: Optional[Path], steps: int, config: Optional[Path], out: Path) -> tuple:
    """The depth network ``weights`` adapted to ``sequence``: (first frame, weights) blocks
    (one, OUT/depth_adapt/weights.pt, unless the config's depth.adapt.window is online)."""
    from hybrid_vo.cli.common import note
    from hybrid_vo.config import load_config
    from hybrid_vo.frontend.depth_adapt_run import adapt_for_sequence
    from hybrid_vo.odometry.config import PipelineConfig

    over = {"depth.adapt.enabled": True, "depth.adapt.steps": int(steps),
            "depth.adapt.sources": [sequence.source]}   # --adapt: whatever the source
    if weights is not None:
        over["depth.weights"] = str(weights)
    cfg = load_config(PipelineConfig, config, over)
    notes: list = []
    adapted = adapt_for_sequence(sequence, cfg, out, notes)
    for msg in notes:
        note(msg)
    return adapted.blocks
