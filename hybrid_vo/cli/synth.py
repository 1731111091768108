"""``hybrid-vo synth``: render a synthetic KITTI-like sequence with exact ground truth, or a
training/test set of several worlds (``--split``; the work: :mod:`hybrid_vo.synth.export`,
:mod:`hybrid_vo.synth.dataset`)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from hybrid_vo.cli.app import app
from hybrid_vo.cli.common import SizeOption


@app.command()
def synth(
    out: Path = typer.Option(..., "--out", help="Root folder of the KITTI-layout output."),
    seq: Optional[str] = typer.Option(None, "--seq", help="Sequence id (00-21 have a default length)."),
    frames: Optional[int] = typer.Option(None, "--frames", help="Number of frames (default: the whole "
                                         "trajectory, or the id's default length; required for ids > 21); "
                                         "with --split a cap per sequence."),
    size: SizeOption = "320x96",
    seed: int = typer.Option(0, "--seed", help="World seed (appearance, layout, generated trajectory)."),
    trajectory: Optional[Path] = typer.Option(None, "--trajectory", help="KITTI pose file (camera 0) to follow."),
    split: Optional[str] = typer.Option(None, "--split", help="Render a set instead of --seq: train (00,02,08,09), "
                                        "test (03-07,10), all, or a comma list of ids; OUT/seed_S/ per seed, OUT/dataset.json."),
    seeds: str = typer.Option("0,1,2", "--seeds", help="With --split: comma list of world seeds."),
    poses: Optional[Path] = typer.Option(None, "--poses", help="With --split: folder of KITTI pose files NN.txt to "
                                         "follow (default $HYBRID_VO_KITTI/poses when present)."),
    generated: bool = typer.Option(False, "--generated", help="With --split: generated trajectories only."),
    moving_cars: int = typer.Option(0, "--moving-cars", help="Cars driving on the other lanes (per 1000 frames with --split)."),
    supersample: int = typer.Option(1, "--supersample", help="s x s colour rays per pixel (anti-aliased "
                                    "edges, ~s^2 slower; depth and flow stay exact)."),
    right_flow: bool = typer.Option(False, "--right-flow", help="Also write flow_3 (right camera flow)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
):
    """Render a procedural driving world in the KITTI odometry layout (+ depth_2/3, flow_2).

    The world follows --trajectory, else $HYBRID_VO_KITTI/poses/NN.txt when present, else a KITTI-like trajectory generated from the id and seed. With --split, every sequence of the split for every seed of --seeds.

    Frames already written are kept (resume); a folder holding another world is refused.
    """
    from hybrid_vo.cli.common import note
    from hybrid_vo.datasets.selection import parse_seq, parse_size
    from hybrid_vo.errors import InputError

    w, h = parse_size(size)
    if frames is not None and frames < 2:
        raise InputError(f"--frames must be at least 2, got {frames}")
    if moving_cars < 0:
        raise InputError(f"--moving-cars must be >= 0, got {moving_cars}")
    if (seq is None) == (split is None):
        raise InputError("give either --seq (one sequence) or --split (a set of worlds)")
    if split is not None:
        if trajectory is not None or right_flow:
            raise InputError("--trajectory and --right-flow are for one --seq, not --split")
        _synth_split(out, split, seeds, (w, h), frames, None if generated else poses, generated, moving_cars,
                     not quiet, supersample)
        return
    from hybrid_vo.synth.export import export_sequence, resolve_trajectory

    seq_id = parse_seq(seq)
    traj, desc = resolve_trajectory(seq_id, frames, seed, trajectory)
    src = {"file": f"trajectory {desc['path']}", "kitti": f"KITTI ground truth {desc['path']}",
           "generated": "a generated KITTI-like trajectory"}[desc["source"]]
    note(f"synth: sequence {seq_id}, {len(traj)} frames at {w}x{h}, seed {seed}, following {src}")
    export_sequence(seq_id, out, n_frames=len(traj), size=(w, h), seed=seed, trajectory=trajectory,
                    moving_cars=moving_cars, progress=not quiet, supersample=supersample,
                    right_flow=right_flow)
    note(f"synth: wrote {out}/sequences/{seq_id} and {out}/poses/{seq_id}.txt")


def _synth_split(out: Path, split: str, seeds: str, size: tuple[int, int], frames: int | None, poses: Path | None,
                 generated: bool, moving_cars: int, progress: bool, supersample: int) -> None:
    """--split: every sequence of the split for every seed, OUT/seed_S/ each and OUT/dataset.json."""
    from hybrid_vo.cli.common import note
    from hybrid_vo.synth.dataset import generate_dataset, parse_seeds, parse_split, resolve_pose_dir

    seqs, seed_list = parse_split(split), parse_seeds(seeds)
    pose_dir = None if generated else resolve_pose_dir(poses)
    note(f"synth: sequences {','.join(seqs)}, seeds {seed_list}, {size[0]}x{size[1]}, "
         f"trajectories from {pose_dir or 'the generator'}")
    for r in generate_dataset(out, seqs, seed_list, size=size, n_frames=frames, pose_dir=pose_dir,
                              moving_cars=moving_cars, progress=progress, supersample=supersample):
        typer.echo(str(r))
    note(f"synth: wrote {out}/dataset.json")

