"""``hybrid-vo reproduce``: the paper's protocol (train on KITTI 00, 02, 08, 09; test on 03-07
and 10) on the user's KITTI root in one command (the work: :mod:`hybrid_vo.reproduce`)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from hybrid_vo.cli.app import app


@app.command()
def reproduce(
    root: Path = typer.Option(..., "--root", help="KITTI odometry root (sequences/, poses/); clips are fine"),
    train: str = typer.Option("00,02,08,09", "--train", help="training sequences"),
    test: str = typer.Option("03,04,05,06,07,10", "--test", help="test sequences"),
    camera: str = typer.Option("2", "--camera", help="camera 0-3, or auto: per sequence the one with most frames"),
    budget: str = typer.Option("smoke", "--budget", help="smoke (minutes), cpu (a 2-core night), paper (GPU, the paper's schedule)"),
    out: Path = typer.Option(Path("runs/reproduce"), "--out", help="output folder"),
    resume: bool = typer.Option(False, "--resume", help="continue the run in OUT (finished stages are kept)"),
    init: str = typer.Option("shipped", "--init", help="shipped (fine-tune the shipped weights) or scratch"),
    flow: str = typer.Option("dis", "--flow", help="dis, or learned (fine-tuned)"),
    sgbm_teacher: bool = typer.Option(False, "--sgbm-teacher/--no-sgbm-teacher", help="SGBM depth as a depth-training teacher"),
    synthetic: bool = typer.Option(False, "--synthetic/--no-synthetic", help="add the synthetic worlds to depth, flow and L-VO training"),
    size: str = typer.Option("320x96", "--size", help="working size WxH"),
    methods: str = typer.Option("baseline,pnp,lvo,fused", "--methods", help="compare's methods on the test sequences"),
    recipe: Optional[Path] = typer.Option(None, "--recipe", help="YAML of per-stage overrides: depth:, flow:, lvo: (training config keys), pipeline:"),
    estimate: bool = typer.Option(True, "--estimate/--no-estimate", help="time a few steps first and print each stage's estimate"),
) -> None:
    """Train depth, flow and L-VO on the training sequences, calibrate the streams'
    covariances on held-out frames, run compare on the test sequences; writes OUT/table1.md,
    OUT/summary.json, OUT/config.yaml (for `hybrid-vo compare --config`), OUT/weights/."""
    import yaml

    from hybrid_vo.datasets.selection import parse_size
    from hybrid_vo.datasets.selection import parse_seqs
    from hybrid_vo.errors import InputError
    from hybrid_vo.eval.compare import parse_methods
    from hybrid_vo.reproduce import Options
    from hybrid_vo.reproduce import reproduce as run

    cam = camera.strip().lower()
    if cam != "auto" and cam not in ("0", "1", "2", "3"):
        raise InputError(f"--camera must be 0, 1, 2, 3 or auto, got {camera!r}")
    rec = {}
    if recipe is not None:
        if not recipe.is_file():
            raise InputError("recipe file not found", recipe)
        try:
            rec = yaml.safe_load(recipe.read_text()) or {}
        except yaml.YAMLError as exc:
            raise InputError(f"malformed YAML: {exc}", recipe) from None
        bad = set(rec) - {"depth", "flow", "lvo", "pipeline"} if isinstance(rec, dict) else {"<top level>"}
        if bad:
            raise InputError(f"recipe: unknown section(s) {sorted(bad)}; known: depth, flow, lvo, pipeline", recipe)
    opt = Options(root=str(root.resolve()), train=parse_seqs(train), test=parse_seqs(test), camera=cam,
                  budget=budget, init=init, flow=flow, sgbm_teacher=sgbm_teacher, synthetic=synthetic,
                  size=list(parse_size(size)), methods=parse_methods(methods), recipe=rec)
    summary = run(opt, out, resume=resume, estimate=estimate)
    print((out / "table1.md").read_text())
    print("seconds per stage: " + ", ".join(f"{k} {v:.0f}" for k, v in summary["seconds"].items()))
