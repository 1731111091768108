"""``hybrid-vo compare``: run baseline, PnP, L-VO and fused odometry on one sequence
(the work: :mod:`hybrid_vo.eval.compare`)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from hybrid_vo.cli.app import app
from hybrid_vo.cli.common import CameraOption, FramesOption, PresetOption, RootOption, SeqOption, SizeOption

METHODS_HELP = "comma list of baseline, pnp, lvo, road, fused, stereo"


@app.command()
def compare(
    seq: SeqOption,
    root: RootOption = None,
    camera: CameraOption = 2,
    frames: FramesOption = None,
    size: SizeOption = "320x96",
    methods: str = typer.Option("baseline,pnp,lvo,road,fused", "--methods", help=METHODS_HELP),
    out: Path = typer.Option(Path("runs/compare"), "--out", help="output folder"),
    preset: PresetOption = "default",
    config: Optional[Path] = typer.Option(None, "--config", help="YAML overriding the pipeline config (OUT/config.yaml of a run repeats it)"),
    tum: bool = typer.Option(False, "--tum", help="also write TUM pose files"),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="write PNG plots"),
    baseline_camera: str = typer.Option("road", "--baseline-camera",
                                        help="the fixed-height baseline's camera: road (the road stream's height and pitch: "
                                             "road.camera_height_m / road.pitch_rad or the data source's) or paper (the "
                                             "paper's VISO2-M values, 1.7 m, -0.03 rad)"),
) -> None:
    """Run each method, print a Table-I style table, write poses, config.yaml, summary.json
    and plots."""
    from hybrid_vo.datasets.selection import parse_frames, parse_seq, parse_size
    from hybrid_vo.eval.compare import format_table, parse_methods, run_compare

    summary = run_compare(parse_seq(seq, raw_drives=True), root=root, camera=camera,
                          frames=parse_frames(frames), size=parse_size(size),
                          methods=parse_methods(methods), out=out, config=config, tum=tum,
                          plots=plots, baseline_cam=baseline_camera, preset=preset)
    print(format_table(summary))
