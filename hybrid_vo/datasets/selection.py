"""What a user selects of a data source, parsed once for every command, tool and recipe: a
sequence id (or a KITTI raw drive), a list of ids, a frame range and the working size; bad
text is an InputError naming the option."""
from __future__ import annotations

import re

from hybrid_vo.datasets.factory import RAW_DRIVE
from hybrid_vo.errors import InputError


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


def parse_seqs(text: str) -> list[str]:
    """'3, 05,10' -> ['03', '05', '10']."""
    out = []
    for s in (text or "").split(","):
        s = s.strip()
        if s:
            if not s.isdigit():
                raise InputError(f"sequence ids must be numbers like 05, got {s!r}")
            out.append(f"{int(s):02d}")
    return out


def parse_seq(text: str, raw_drives: bool = False) -> str:
    """'5' or '05' -> '05' (KITTI sequence ids are two digits); with ``raw_drives`` also a
    KITTI raw drive folder name such as 2011_09_26_drive_0001_sync (kept as it is)."""
    t = (text or "").strip()
    if raw_drives and re.fullmatch(RAW_DRIVE, t):
        return t
    if not re.fullmatch(r"\d{1,2}", t):
        also = " or a KITTI raw drive like 2011_09_26_drive_0001_sync" if raw_drives else ""
        raise InputError(f"--seq must be a sequence number like 05{also}, got {text!r}")
    return f"{int(t):02d}"
