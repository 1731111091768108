"""What the commands share: the options naming a sequence (defined once here) and their
parsing (sizes, frame ranges, sequence ids)."""
from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Optional

import typer

from hybrid_vo.errors import InputError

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
JsonOption = Annotated[bool, typer.Option("--json", help="print the results as JSON instead of a table")]


def parse_size(text: str) -> tuple[int, int]:
    """'320x96' -> (320, 96) as (width, height)."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text or "")
    if not m:
        raise InputError(f"--size must look like WIDTHxHEIGHT (e.g. 320x96), got {text!r}")
    w, h = int(m.group(1)), int(m.group(2))
    if w < 16 or h < 16 or w > 8192 or h > 8192:
        raise InputError(f"--size {w}x{h} is out of range (16..8192 per side)")
    return w, h


def parse_frames(text: str | None) -> tuple[int | None, int | None] | None:
    """'A:B' -> (A, B): frames A..B-1 (a Python slice; either end may be left out)."""
    if text is None:
        return None
    m = re.fullmatch(r"\s*(\d*)\s*:\s*(\d*)\s*", text)
    if not m:
        raise InputError(f"--frames must look like A:B (frames A..B-1), got {text!r}")
    a = int(m.group(1)) if m.group(1) else None
    b = int(m.group(2)) if m.group(2) else None
    if a is not None and b is not None and b <= a:
        raise InputError(f"--frames {text}: the range is empty (B must be greater than A)")
    return a, b


def parse_seq(text: str, raw_drives: bool = False) -> str:
    """'5' or '05' -> '05' (KITTI sequence ids are two digits); with ``raw_drives`` also a
    KITTI raw drive folder name such as 2011_09_26_drive_0001_sync (kept as it is)."""
    from hybrid_vo.datasets.factory import RAW_DRIVE

    t = (text or "").strip()
    if raw_drives and re.fullmatch(RAW_DRIVE, t):
        return t
    if not re.fullmatch(r"\d{1,2}", t):
        also = " or a KITTI raw drive like 2011_09_26_drive_0001_sync" if raw_drives else ""
        raise InputError(f"--seq must be a sequence number like 05{also}, got {text!r}")
    return f"{int(t):02d}"



def note(msg: str) -> None:
    """A one-line message of a command for the user on stderr (the library logs instead:
    hybrid_vo.log)."""
    import sys

    print(msg, file=sys.stderr, flush=True)
