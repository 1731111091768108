"""``hybrid-vo train depth`` and ``hybrid-vo train flow``: train the front-end networks.

The shipped weights come from the shipped recipes (hybrid_vo/recipes/), e.g.
``hybrid-vo train depth --recipe depth_kitti_320x96 --time-limit 80 --out runs/depth --ship``.
"""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from hybrid_vo.cli.app import train_app
from hybrid_vo.cli.common import RecipeOption, config_or_recipe

ResumeOption = typer.Option(False, "--resume", help="continue from OUT/last.pt")
TimeLimitOption = typer.Option(None, "--time-limit", help="stop (and checkpoint) after this many minutes of wall time")
ExportOption = typer.Option(None, "--export", help="then write OUT/last.pt as float16 weights to this file")
ShipOption = typer.Option(False, "--ship", help="then write OUT/last.pt as float16 weights over the shipped file")


def _overrides(items: list[str] | None, time_limit: float | None) -> dict:
    """``--set key=value`` items and ``--time-limit`` as a config dict."""
    from hybrid_vo.config import parse_overrides

    out = parse_overrides(items)
    if time_limit is not None:
        out["time_limit_min"] = time_limit
    return out


def _export_to(export: Path | None, ship: bool, shipped: Path) -> Path | None:
    """Where the finished run's weights go: ``--export``, the shipped file (``--ship``) or nowhere."""
    from hybrid_vo.errors import InputError

    if export is not None and ship:
        raise InputError("give --export or --ship, not both")
    return shipped if ship else export


@train_app.command("depth")
def train_depth_command(
    config: Optional[Path] = typer.Option(None, "--config", help="YAML overriding DepthTrainConfig defaults"),
    recipe: RecipeOption = None,
    out: Path = typer.Option(Path("runs/depth"), "--out", help="run folder (checkpoints, logs)"),
    resume: bool = ResumeOption,
    time_limit: Optional[float] = TimeLimitOption,
    set_: Optional[List[str]] = typer.Option(None, "--set", help="dotted override, e.g. --set data.synth_frames=20"),
    export: Optional[Path] = ExportOption,
    ship: bool = ShipOption,
) -> None:
    """Train the monocular depth network (stereo / synthetic / monocular-with-poses / SGBM
    teacher modes, see hybrid_vo/frontend/depth_train.py). Works under torchrun (DDP)."""
    from hybrid_vo.config import load_config
    from hybrid_vo.frontend.depth import DEFAULT_WEIGHTS, export_depth_weights
    from hybrid_vo.frontend.depth_train import DepthTrainConfig, train_depth
    from hybrid_vo.training.distributed import is_main_launch

    dest = _export_to(export, ship, DEFAULT_WEIGHTS)
    cfg = load_config(DepthTrainConfig, config_or_recipe(config, recipe), _overrides(set_, time_limit))
    res = train_depth(cfg, out, resume=resume)
    print(f"depth training: {res.epochs_done} epochs, {res.steps_done} steps, {res.wall_s:.0f} s -> {out}")
    if dest is not None and is_main_launch():
        print(f"exported {export_depth_weights(out / 'last.pt', dest)}")


@train_app.command("flow")
def train_flow_command(
    config: Optional[Path] = typer.Option(None, "--config", help="YAML overriding FlowTrainConfig defaults"),
    recipe: RecipeOption = None,
    out: Path = typer.Option(Path("runs/flow"), "--out", help="run folder (checkpoints, logs)"),
    resume: bool = ResumeOption,
    time_limit: Optional[float] = TimeLimitOption,
    set_: Optional[List[str]] = typer.Option(None, "--set", help="dotted override, e.g. --set epochs=5"),
    export: Optional[Path] = ExportOption,
    ship: bool = ShipOption,
) -> None:
    """Train the compact learned optical flow on the synthetic world's exact flow (plus a
    photometric loss on real KITTI pairs). Works under torchrun (DDP)."""
    from hybrid_vo.config import load_config
    from hybrid_vo.frontend.flow_net import DEFAULT_FLOW_WEIGHTS
    from hybrid_vo.frontend.flow_train import FlowTrainConfig, export_flow_weights, train_flow
    from hybrid_vo.training.distributed import is_main_launch

    dest = _export_to(export, ship, DEFAULT_FLOW_WEIGHTS)
    cfg = load_config(FlowTrainConfig, config_or_recipe(config, recipe), _overrides(set_, time_limit))
    res = train_flow(cfg, out, resume=resume)
    print(f"flow training: {res.epochs_done} epochs, {res.steps_done} steps, {res.wall_s:.0f} s -> {out}")
    if dest is not None and is_main_launch():
        print(f"exported {export_flow_weights(out / 'last.pt', dest)}")
