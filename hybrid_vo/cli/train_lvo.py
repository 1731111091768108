"""``hybrid-vo train lvo``: train the L-VO network (paper recipe: hybrid_vo/lvo/train.py; config in train_config.py)."""
from __future__ import annotations

from typing import Optional

import typer

from hybrid_vo.cli.app import train_app
from hybrid_vo.cli.common import RecipeOption, config_or_recipe


@train_app.command("lvo")
def train_lvo_cmd(
    config: Optional[str] = typer.Option(None, "--config", help="YAML overriding LVOTrainConfig defaults"),
    recipe: RecipeOption = None,
    out: str = typer.Option("", "--out", help="run folder (default out/train_lvo_<variant>)"),
    resume: bool = typer.Option(False, "--resume", help="continue from OUT/last.pt"),
    variant: Optional[str] = typer.Option(None, "--variant", help="3d (dual stream) or 2d (flow only)"),
    split: Optional[str] = typer.Option(None, "--split", help="paper (00,02,08,09) or full (00-10)"),
    epochs: Optional[int] = typer.Option(None, "--epochs", help="epochs (full recipe: 100)"),
    batch_size: Optional[int] = typer.Option(None, "--batch-size", help="batch (paper: 100)"),
    lr: Optional[float] = typer.Option(None, "--lr", help="initial learning rate (paper: 1e-4)"),
    lr_decay: Optional[float] = typer.Option(None, "--lr-decay", help="learning-rate factor per epoch (paper: 0.95)"),
    lr_decay_1k: Optional[float] = typer.Option(None, "--lr-decay-1k",
                                                help="learning-rate factor per 1000 steps instead (learning curves)"),
    bf16: Optional[bool] = typer.Option(None, "--bf16/--no-bf16", help="bf16 autocast of the conv streams"),
    width: Optional[float] = typer.Option(None, "--width", help="channel multiplier (1.0 = paper)"),
    flow: Optional[str] = typer.Option(None, "--flow", help="flow of the synthetic worlds: dis or gt (exact)"),
    lambda_mean: Optional[float] = typer.Option(None, "--lambda-mean", help="extra L2 on the (x, z) means"),
    flow_noise: Optional[float] = typer.Option(None, "--flow-noise", help="flow noise augmentation (px)"),
    depth: Optional[str] = typer.Option(None, "--depth", help="depth of the synthetic worlds: gt or predicted"),
    synth_windows: Optional[int] = typer.Option(None, "--synth-windows", help="worlds per training sequence"),
    synth_frames: Optional[int] = typer.Option(None, "--synth-frames", help="frames per world"),
    time_limit: Optional[float] = typer.Option(None, "--time-limit", help="stop after this many minutes"),
    threads: Optional[int] = typer.Option(None, "--threads", help="torch CPU threads"),
    device: Optional[str] = typer.Option(None, "--device", help="cpu or cuda (a GPU)"),
    max_steps: Optional[int] = typer.Option(None, "--max-steps", help="stop after this many optimiser steps"),
    max_train_pairs: Optional[int] = typer.Option(None, "--max-train-pairs",
                                                  help="train on at most this many pairs (learning curves)"),
    ship: bool = typer.Option(False, "--ship", help="also write int8 weights to hybrid_vo/weights/"),
    prepare_only: bool = typer.Option(False, "--prepare-only", help="only render worlds and cache pairs"),
    ship_only: bool = typer.Option(False, "--ship-only", help="only write the int8 weights of the finished run in --out"),
    recalibrate: Optional[str] = typer.Option(None, "--recalibrate",
                                              help="mean or median: only calibrate the finished run in --out "
                                                   "again (on the config's calibration worlds, else its "
                                                   "validation pairs)"),
) -> None:
    """Train L-VO (3D or the 2D ablation) on cached flow + depth of synthetic worlds and the
    real KITTI clips; writes checkpoints, losses.csv, history.json and summary.json."""
    from hybrid_vo.cli.common import note
    from hybrid_vo.lvo.train_config import load_train_config
    from hybrid_vo.lvo.train import train_lvo
    from hybrid_vo.lvo.predictor import WEIGHTS_DIR

    over = {k: v for k, v in {
        "net.variant": variant, "data.split": split, "epochs": epochs, "batch_size": batch_size, "lr": lr, "lr_decay": lr_decay,
        "lr_decay_per_1k_steps": lr_decay_1k, "bf16": bf16,
        "net.width": width, "data.depth": depth, "data.flow": flow, "lambda_mean": lambda_mean,
        "aug.flow_noise_px": flow_noise, "data.synth_windows": synth_windows,
        "data.synth_frames": synth_frames, "time_limit_min": time_limit, "threads": threads,
        "max_steps": max_steps, "data.max_train_pairs": max_train_pairs, "device": device,
    }.items() if v is not None}
    if recalibrate is not None:
        over["calibration"] = recalibrate
    cfg = load_train_config(config_or_recipe(config, recipe), over)
    out_dir = out or f"out/train_lvo_{cfg.net.variant}"
    if not _other_mode(cfg, out_dir, recalibrate, ship_only, prepare_only):
        train_lvo(cfg, out_dir, resume=resume, log=note, ship_to=WEIGHTS_DIR if ship else None)


def _other_mode(cfg, out_dir: str, recalibrate: str | None, ship_only: bool, prepare_only: bool) -> bool:
    """--recalibrate, --ship-only or --prepare-only instead of training; True when one ran."""
    from hybrid_vo.cli.common import note
    from hybrid_vo.lvo.predictor import WEIGHTS_DIR

    if recalibrate is not None:
        from hybrid_vo.lvo.train import recalibrate_run

        recalibrate_run(cfg, out_dir, log=note)
        if not ship_only:
            return True
    if ship_only:
        from hybrid_vo.lvo.train import ship_run

        note(f"lvo: shipped {ship_run(out_dir, cfg.net.variant, WEIGHTS_DIR)}")
        return True
    if prepare_only:
        from hybrid_vo.lvo.train_data import build_calibration_pairs, build_datasets

        tr, va, _ = build_datasets(cfg, note)
        cal = build_calibration_pairs(cfg, note)
        note(f"lvo: cached {len(tr)} training and {len(va)} validation pairs"
             + (f", {len(cal)} calibration pairs" if cal is not None else ""))
        return True
    return False
