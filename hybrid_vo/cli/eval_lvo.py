"""``hybrid-vo eval lvo``: L-VO(3D) and L-VO(2D) alone on the synthetic test sequences
(Table-I style), and ``hybrid-vo eval lvo-curve``: the learning curve from those reports. The
work: :mod:`hybrid_vo.eval.lvo_report`, :mod:`hybrid_vo.eval.lvo_curve`."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from hybrid_vo.cli.app import eval_app

PAPER_TEST = "03,04,05,06,07,10"  # hybrid_vo.datasets.splits.PAPER_TEST


@eval_app.command("lvo")
def eval_lvo_command(
    seqs: str = typer.Option(PAPER_TEST, "--seqs", help="comma list of test sequences (default: the paper's test split)"),
    frames: int = typer.Option(400, "--frames", help="frames per test sequence (from the start)"),
    depth: str = typer.Option("gt", "--depth", help="depth input: gt (with --depth-noise) or predicted (the depth network)"),
    flow: str = typer.Option("dis", "--flow", help="flow input: dis or learned (on the images) or gt (the exact flow)"),
    flow_noise: float = typer.Option(0.0, "--flow-noise", help="Gaussian noise (px) added to the flow"),
    depth_noise: str = typer.Option("0.05,0.03", "--depth-noise", help="PIXEL,SCALE log-std of the noise on gt depth"),
    mean: str = typer.Option("closed", "--mean", help="translation mean: closed or sample"),
    model: Optional[List[str]] = typer.Option(None, "--model", help="VARIANT=PATH checkpoint, repeatable (default: shipped)"),
    variants: str = typer.Option("3d,2d", "--variants", help="comma list of the variants to report"),
    out: Path = typer.Option(Path("out/report_lvo"), "--out", help="output folder"),
    threads: int = typer.Option(2, "--threads", help="torch threads"),
    prepare_only: bool = typer.Option(False, "--prepare-only", help="only render and cache the test pairs"),
) -> None:
    """L-VO alone on synthetic worlds along the real KITTI test trajectories (seed 100; $DATA/kitti/poses,
    else generated drives): t_rel % / r_rel deg/100 m per sequence and the mean, against a
    constant mean-motion floor and the paper's numbers, with each model's NEES, how far its step
    length follows the depth's scale, its step-length error and inference time. Writes
    OUT/report.md, OUT/report.json, OUT/traj_<seq>.png and OUT/<variant>_<seq>.txt."""
    import torch

    from hybrid_vo.errors import InputError
    from hybrid_vo.eval.lvo_report import parse_report_options, prepare_test_data, run_lvo_report
    from hybrid_vo.lvo.train_config import default_cache_dir

    opts = parse_report_options(seqs, frames, depth, flow, flow_noise, depth_noise, mean, model or [], variants)
    if threads < 1:
        raise InputError(f"--threads must be at least 1, got {threads}")
    torch.set_num_threads(threads)
    if prepare_only:
        data = prepare_test_data(opts, default_cache_dir())
        typer.echo(f"prepared {sum(len(p) for p, _ in data.values())} test pairs in {default_cache_dir()}")
        return
    _, md = run_lvo_report(opts, out)
    typer.echo(md)


@eval_app.command("lvo-curve")
def eval_lvo_curve_command(
    runs: Optional[List[Path]] = typer.Argument(None, help="run folders of hybrid-vo train lvo (summary.json)"),
    reports: Optional[List[str]] = typer.Option(None, "--reports", help="report folder of each run (or of each "
                                                "--by-steps entry, DIR=3d keeps those variants), repeatable"),
    by_steps: Optional[str] = typer.Option(None, "--by-steps", help="comma list of the steps of the --reports: "
                                           "the training-length curve"),
    out: Path = typer.Option(Path("out/lvo_curve"), "--out", help="output folder"),
) -> None:
    """The L-VO learning curve: L-VO(3D)'s validation RMSE and test t_rel / r_rel against the
    training pairs, one line per training length (writes OUT/curve.md, .json, .png; reports
    default to out/report_lvo_curve_N for run folder out/train_lvo_curve_N); with --by-steps
    every variant's test error against training steps (OUT/steps.md, .json, .png)."""
    from hybrid_vo.eval.lvo_curve import data_curve, parse_steps, steps_curve

    if by_steps:
        _, md = steps_curve(parse_steps(by_steps), reports or [], out)
    else:
        _, md = data_curve(list(runs or []), [Path(r) for r in reports] if reports else None, out)
    typer.echo(md)
