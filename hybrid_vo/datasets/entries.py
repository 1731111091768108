"""Entries that name a clip in training and evaluation configs: a KITTI odometry clip
"SEQ/CAMERA" or "SEQ/CAMERA/A:B", a KITTI raw drive "DATE/DATE_drive_XXXX_sync", and the
cached synthetic world (id, seed) with its first frames."""
from __future__ import annotations

from pathlib import Path

from hybrid_vo.datasets.factory import open_synthetic_sequence
from hybrid_vo.datasets.kitti import KittiOdometry
from hybrid_vo.datasets.kitti_raw import KittiRaw
from hybrid_vo.errors import InputError


def parse_entry(entry: str) -> tuple[str, int, tuple[int | None, int | None] | None]:
    """"SEQ/CAMERA" or "SEQ/CAMERA/A:B" -> (seq, camera, frames (A, B) or None)."""
    parts = str(entry).split("/")
    try:
        if len(parts) not in (2, 3):
            raise ValueError
        frames = None
        if len(parts) == 3:
            a, b = parts[2].split(":")
            frames = (int(a) if a.strip() else None, int(b) if b.strip() else None)
        return f"{int(parts[0]):02d}", int(parts[1]), frames
    except ValueError:
        raise InputError(f"training config: sequence entries look like '01/0' (SEQ/CAMERA) or "
                         f"'01/0/0:40' (frames 0..39), got {entry!r}") from None


def open_entry(root: Path, entry: str, size):
    """The KITTI odometry Sequence an entry names, at ``size``."""
    seq, cam, frames = parse_entry(entry)
    return KittiOdometry(root, seq, camera=cam, frames=frames, size=tuple(size) if size else None)


def open_raw_drive(root: Path, drive: str, size):
    """A KITTI raw drive ("DATE/DATE_drive_XXXX_sync") as a stereo Sequence (grey cams 0/1)."""
    date, name = drive.split("/")
    return KittiRaw(root / date, name, camera=0, size=size)


def open_synthetic(seq: str, size, n_frames: int, seed: int, cache: str | Path | None = None):
    """Frames 0..n_frames-1 of the cached synthetic world (seq, seed) as a Sequence with depth
    and flow (hybrid_vo.datasets.factory.open_synthetic_sequence)."""
    return open_synthetic_sequence(seq, frames=(0, int(n_frames)), size=tuple(size), seed=seed, reason=None,
                                   cache_dir=Path(cache) if cache else None)
