"""``hybrid-vo calibrate``: the PnP stream's covariance multipliers from its NEES on synthetic
worlds (the work: :mod:`hybrid_vo.eval.calibrate`, the maths: :mod:`hybrid_vo.fusion.calibration`)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from hybrid_vo.cli.app import app


@app.command()
def calibrate(
    seqs: str = typer.Option("00,02", "--seqs", help="synthetic world ids, comma separated (training worlds)"),
    frames: int = typer.Option(300, "--frames", help="frames per world (from frame 0)"),
    seed: Optional[int] = typer.Option(None, "--seed", help="world seed (default 50, hybrid_vo.datasets.splits.TUNING_SEED: worlds no shipped network was trained on)"),
    config: Optional[Path] = typer.Option(None, "--config", help="pipeline YAML (its cov scales are set to 1)"),
    out: Path = typer.Option(Path("runs/calibrate"), "--out", help="output folder (calibration.json, stream caches)"),
    as_json: bool = typer.Option(False, "--json", help="print the whole result as JSON"),
    allow_test_split: bool = typer.Option(False, "--allow-test-split",
                                          help="let the paper's test-split worlds (03-07, 10) be calibrated on (for diagnosis only)"),
) -> None:
    """Run the PnP stream (and skip factors) with unscaled covariances on the worlds and print
    the variance multipliers that calibrate each 3-dof block's NEES (mean / 3 with SGBM or
    ground-truth depth; median / 2.366 with learned depth), as YAML for --config."""
    import json

    from hybrid_vo.cli.common import note

    from hybrid_vo.datasets.selection import parse_seq
    from hybrid_vo.datasets.splits import TUNING_SEED
    from hybrid_vo.eval.calibrate import calibration_yaml, run_calibration

    ids = [parse_seq(s) for s in seqs.split(",") if s.strip()]
    res = run_calibration(ids, frames, config, out, seed=TUNING_SEED if seed is None else seed, log=note,
                          allow_test_split=allow_test_split)
    typer.echo(json.dumps(res, indent=2) if as_json else calibration_yaml(res))
    note(f"calibrate: wrote {out / 'calibration.json'}")
