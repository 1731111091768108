"""``hybrid-vo synth``: render a synthetic KITTI-like sequence with exact ground truth."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from hybrid_vo.cli.app import app


@app.command()
def synth(
    seq: str = typer.Option(..., "--seq", help="Sequence id (00-21 have a default length)."),
    out: Path = typer.Option(..., "--out", help="Root folder of the KITTI-layout output."),
    frames: Optional[int] = typer.Option(None, "--frames", help="Number of frames (default: the whole "
                                         "trajectory, or the id's default length; required for ids > 21)."),
    size: str = typer.Option("320x96", "--size", help="Image size WIDTHxHEIGHT (1241x376 = KITTI)."),
    seed: int = typer.Option(0, "--seed", help="World seed (appearance, layout, generated trajectory)."),
    trajectory: Optional[Path] = typer.Option(None, "--trajectory", help="KITTI pose file (camera 0) to follow."),
    moving_cars: int = typer.Option(0, "--moving-cars", help="Cars driving on the other lanes."),
    supersample: int = typer.Option(1, "--supersample", help="s x s colour rays per pixel (anti-aliased "
                                    "edges, ~s^2 slower; depth and flow stay exact)."),
    right_flow: bool = typer.Option(False, "--right-flow", help="Also write flow_3 (right camera flow)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
):
    """Render a procedural driving world in the KITTI odometry layout (+ depth_2/3, flow_2).

    The world follows --trajectory, else $HYBRID_VO_KITTI/poses/NN.txt when present, else a KITTI-like trajectory generated from the id and seed.

    Frames already written are kept (resume); a folder holding another world is refused.
    """
    from hybrid_vo.cli.common import note, parse_seq, parse_size
    from hybrid_vo.errors import InputError
    from hybrid_vo.synth.export import export_sequence, resolve_trajectory

    seq_id = parse_seq(seq)
    w, h = parse_size(size)
    if frames is not None and frames < 2:
        raise InputError(f"--frames must be at least 2, got {frames}")
    if moving_cars < 0:
        raise InputError(f"--moving-cars must be >= 0, got {moving_cars}")
    poses, desc = resolve_trajectory(seq_id, frames, seed, trajectory)
    src = {"file": f"trajectory {desc['path']}", "kitti": f"KITTI ground truth {desc['path']}",
           "generated": "a generated KITTI-like trajectory"}[desc["source"]]
    note(f"synth: sequence {seq_id}, {len(poses)} frames at {w}x{h}, seed {seed}, following {src}")
    export_sequence(seq_id, out, n_frames=len(poses), size=(w, h), seed=seed,
                    trajectory=trajectory if trajectory is not None else None,
                    moving_cars=moving_cars, progress=not quiet, supersample=supersample,
                    right_flow=right_flow)
    note(f"synth: wrote {out}/sequences/{seq_id} and {out}/poses/{seq_id}.txt")
