"""``hybrid-vo train curve``: what more real data buys, on the development clips
(:mod:`hybrid_vo.reproduce.curve`)."""
from __future__ import annotations

from pathlib import Path

import typer

from hybrid_vo.cli.app import train_app


@train_app.command("curve")
def train_curve_command(
    what: str = typer.Argument(..., help="depth (trained from scratch on 20..199 real stereo pairs) or lvo "
                               "(the shipped L-VO fine-tuned on 0..27 real pairs)"),
    steps: int = typer.Option(250, "--steps", help="optimiser steps a point"),
    counts: str = typer.Option("", "--counts", help="comma list of the points (real pairs; default: all of them)"),
    out: Path = typer.Option(Path("runs/curve"), "--out", help="folder of <what>_curve.json / .png and the runs"),
) -> None:
    """A learning curve against the number of real training pairs: depth scored on KITTI 00's
    velodyne, L-VO per pair on clip 01; resumable (points already in OUT/<what>_curve.json at the
    same --steps are kept)."""
    import json

    from hybrid_vo.errors import InputError
    from hybrid_vo.reproduce.curve import run_curve

    try:
        points = [int(x) for x in counts.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--counts expects a comma list of integers, got {counts!r}")
    typer.echo(json.dumps(run_curve(what, steps, out, points or None), indent=2))
