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
) -> None:
    """Predict metric depth for every frame and write OUT/%06d.png (16-bit, value = depth_m * 256,
    0 = invalid) at the resolution of the source images, named by source frame number."""
    from tqdm import tqdm

    from hybrid_vo.cli.common import note, parse_frames, parse_seq
    from hybrid_vo.datasets.depth_io import write_depth_png
    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.frontend.depth import load_depth_predictor

    seq_id = parse_seq(seq, raw_drives=True)
    fr = parse_frames(frames)
    predictor = load_depth_predictor(weights)
    sequence = open_sequence(seq_id, root=root, camera=camera, frames=fr, size=None)
    out.mkdir(parents=True, exist_ok=True)
    for i in tqdm(range(len(sequence)), desc=f"depth {seq_id}", unit="frame"):
        depth = predictor.predict(sequence.image(i), sequence.intrinsics)
        write_depth_png(out / f"{int(sequence.frame_ids[i]):06d}.png", depth)
    note(f"wrote {len(sequence)} depth maps ({sequence.size[0]}x{sequence.size[1]}, source "
         f"{sequence.source}) to {out}")
