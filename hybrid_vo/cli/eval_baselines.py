"""``hybrid-vo eval baselines``: the two classical baselines of baselines/ (fixed-height mono,
stereo SGBM + PnP) on the real KITTI clips and on synthetic worlds. The work:
:mod:`hybrid_vo.eval.baselines_report`."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from hybrid_vo.cli.app import eval_app


@eval_app.command("baselines")
def eval_baselines_command(
    out: Path = typer.Option(..., "--out", help="output folder (OUT/runs/ holds every run: reused unless --force)"),
    kitti: Optional[Path] = typer.Option(None, "--kitti", help="KITTI odometry root of the real clips (default: $HYBRID_VO_KITTI or data/kitti; none: skipped)"),
    sizes: str = typer.Option("full,320x96", "--sizes", help="working sizes of the real clips: full or WxH, comma separated"),
    synth: str = typer.Option("05", "--synth", help="synthetic world ids, comma separated, each optionally @WxH (e.g. 03,05,05@640x192; '' = none)"),
    synth_frames: int = typer.Option(300, "--synth-frames", help="frames per synthetic world"),
    synth_sizes: str = typer.Option("320x96", "--synth-sizes", help="render sizes of the synthetic worlds without @WxH, comma separated"),
    synth_cache: Optional[Path] = typer.Option(None, "--synth-cache", help="cache of the synthetic worlds (default: OUT/synth_cache)"),
    force: bool = typer.Option(False, "--force", help="rerun runs that already have results"),
) -> None:
    """Fixed-height mono (the paper's VISO2-M camera, 1.7 m and -0.03 rad; on synthetic worlds
    also their own 1.65 m, level) and stereo SGBM + PnP on the KITTI clips 01 (0-50), 00, 02,
    08, 09 and on synthetic worlds: per-frame translation, scale and rotation errors, ATE,
    t_rel / r_rel (runs of 100 m or more), velodyne ICP steps on 00. Writes OUT/report.md,
    OUT/report.json and OUT/scale_per_frame.png."""
    from hybrid_vo.cli.common import note
    from hybrid_vo.datasets.factory import resolve_root
    from hybrid_vo.errors import InputError
    from hybrid_vo.eval.baselines_report import run_baselines_report

    if kitti is not None and not (kitti / "poses").is_dir():
        raise InputError("--kitti: no poses/ folder here (a KITTI odometry root)", kitti)
    kroot = kitti if kitti is not None else resolve_root(None)[0]
    kroot = kroot if kroot is not None and (kroot / "poses").is_dir() else None
    res = run_baselines_report(out, kroot, sizes=sizes, synth=synth, synth_frames=synth_frames,
                               synth_sizes=synth_sizes, synth_cache=synth_cache, force=force, log=note)
    typer.echo(res["report_md"])
