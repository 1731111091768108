"""What the commands share: the options naming a sequence and the pipeline (defined once
here); their parsing is :mod:`hybrid_vo.datasets.selection`'s."""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer


# The options that name a sequence and its clip, the same in every command that reads one.
SeqOption = Annotated[str, typer.Option("--seq", help="sequence id, e.g. 05 (or a KITTI raw drive, e.g. 2011_09_26_drive_0001_sync)")]
RootOption = Annotated[Optional[Path], typer.Option(
    "--root", help="KITTI odometry or raw root (else $HYBRID_VO_KITTI, data/kitti, else the synthetic world)")]
CameraOption = Annotated[int, typer.Option("--camera", help="KITTI camera (0, 1 grey; 2, 3 colour)")]
FramesOption = Annotated[Optional[str], typer.Option("--frames", help="A:B = frames A..B-1")]
SizeOption = Annotated[str, typer.Option("--size", help="working size WxH")]
# The shipped pipeline presets (hybrid_vo.presets); --config goes on top.
PresetOption = Annotated[str, typer.Option("--preset", help="pipeline preset: fast (real time: PnP and road), default "
                                           "(the README's tables) or accurate (offline); --config goes on top")]
PipelineConfigOption = Annotated[Optional[Path], typer.Option("--config", help="pipeline YAML (on top of the preset)")]
# The training recipes of the shipped weights (hybrid_vo.recipes), instead of --config.
RecipeOption = Annotated[Optional[str], typer.Option("--recipe", help="a shipped recipe (hybrid_vo/recipes/NAME.yaml) "
                                                     "instead of --config")]
JsonOption = Annotated[bool, typer.Option("--json", help="print the results as JSON instead of a table")]


def note(msg: str) -> None:
    """A one-line message of a command for the user on stderr (the library logs instead:
    hybrid_vo.log)."""
    import sys

    print(msg, file=sys.stderr, flush=True)


def config_or_recipe(config, recipe: str | None):
    """The training YAML to load: ``--config`` or the shipped ``--recipe`` (not both), or None."""
    from hybrid_vo.errors import InputError
    from hybrid_vo.recipes import recipe_path

    if config is not None and recipe is not None:
        raise InputError("give --config or --recipe, not both")
    return recipe_path(recipe) if recipe is not None else config
