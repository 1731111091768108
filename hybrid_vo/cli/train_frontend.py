"""``hybrid-vo train depth`` and ``hybrid-vo train flow``: train the front-end networks."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from hybrid_vo.cli.app import train_app


def _overrides(items: list[str] | None) -> dict:
    import yaml

    from hybrid_vo.errors import InputError

    out = {}
    for it in items or []:
        if "=" not in it:
            raise InputError(f"--set expects key=value (e.g. epochs=5), got {it!r}")
        k, v = it.split("=", 1)
        out[k.strip()] = yaml.safe_load(v)
    return out


@train_app.command("depth")
def train_depth_command(
    config: Optional[Path] = typer.Option(None, "--config", help="YAML overriding DepthTrainConfig defaults"),
    out: Path = typer.Option(Path("runs/depth"), "--out", help="run folder (checkpoints, logs)"),
    resume: bool = typer.Option(False, "--resume", help="continue from OUT/last.pt"),
    set_: Optional[List[str]] = typer.Option(None, "--set", help="dotted override, e.g. --set data.synth_frames=20"),
) -> None:
    """Train the monocular depth network (stereo / synthetic / monocular-with-poses / SGBM
    teacher modes, see hybrid_vo/frontend/depth_train.py). Works under torchrun (DDP)."""
    from hybrid_vo.config import load_config
    from hybrid_vo.frontend.depth_train import DepthTrainConfig, train_depth

    cfg = load_config(DepthTrainConfig, config, _overrides(set_))
    res = train_depth(cfg, out, resume=resume)
    print(f"depth training: {res.epochs_done} epochs, {res.steps_done} steps, {res.wall_s:.0f} s -> {out}")


@train_app.command("flow")
def train_flow_command(
    config: Optional[Path] = typer.Option(None, "--config", help="YAML overriding FlowTrainConfig defaults"),
    out: Path = typer.Option(Path("runs/flow"), "--out", help="run folder (checkpoints, logs)"),
    resume: bool = typer.Option(False, "--resume", help="continue from OUT/last.pt"),
    set_: Optional[List[str]] = typer.Option(None, "--set", help="dotted override, e.g. --set epochs=5"),
) -> None:
    """Train the compact learned optical flow on the synthetic world's exact flow (plus a
    photometric loss on real KITTI pairs). Works under torchrun (DDP)."""
    from hybrid_vo.config import load_config
    from hybrid_vo.frontend.flow_train import FlowTrainConfig, train_flow

    cfg = load_config(FlowTrainConfig, config, _overrides(set_))
    res = train_flow(cfg, out, resume=resume)
    print(f"flow training: {res.epochs_done} epochs, {res.steps_done} steps, {res.wall_s:.0f} s -> {out}")
