"""KITTI raw recordings (rectified, synchronised drives) as a :class:`Sequence`.

Layout::

    ROOT/DATE/calib_cam_to_cam.txt        P_rect_0X, R_rect_00, S_rect_0X
    ROOT/DATE/calib_velo_to_cam.txt       R, T (velodyne -> unrectified camera 0), optional
    ROOT/DATE/DATE_drive_XXXX_sync/image_0X/data/%010d.png
    ROOT/DATE/DATE_drive_XXXX_sync/image_0X/timestamps.txt   'YYYY-MM-DD HH:MM:SS.fffffffff'
    ROOT/DATE/DATE_drive_XXXX_sync/velodyne_points/data/%010d.bin   optional

No ground-truth poses are read (the oxts GPS/IMU is not used), so ``poses`` is None; the
drives serve self-supervised stereo training of depth.
"""
from __future__ import annotations

import os
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from hybrid_vo.datasets.base import Sequence
from hybrid_vo.datasets.calib import RawCalib, read_raw_calib
from hybrid_vo.datasets.imageio import (ImageFilesMixin, check_same_size, check_size, find_right_images, list_frames,
                                        select_frames)
from hybrid_vo.datasets.velodyne import project_to_depth, read_velodyne
from hybrid_vo.errors import InputError
from hybrid_vo.geometry.camera import Intrinsics

RIGHT_OF = {0: 1, 2: 3}


def parse_timestamps(path: Path) -> np.ndarray:
    """KITTI raw ``timestamps.txt`` -> (N,) POSIX seconds (float64, UTC), strictly parsed."""
    if not path.is_file():
        raise InputError("timestamps file not found", path)
    try:
        lines = path.read_bytes().decode("utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        raise InputError("timestamps file is not readable text", path) from None
    while lines and not lines[-1].strip():
        lines.pop()
    out = []
    for lineno, line in enumerate(lines, start=1):
        text = line.strip()
        base, _, frac = text.partition(".")
        try:
            dt = datetime.strptime(base, "%Y-%m-%d %H:%M:%S").replace(tzinfo=timezone.utc)
            if frac and not frac.isdigit():
                raise ValueError
        except ValueError:
            raise InputError(f"line {lineno}: expected 'YYYY-MM-DD HH:MM:SS.fffffffff', got {text[:40]!r}",
                             path) from None
        out.append(dt.timestamp() + (int(frac) / 10 ** len(frac) if frac else 0.0))
    if not out:
        raise InputError("timestamps file is empty", path)
    t = np.array(out)
    if np.any(np.diff(t) < 0):
        raise InputError(f"line {int(np.argmax(np.diff(t) < 0)) + 2}: time goes backwards", path)
    return t


class KittiRaw(ImageFilesMixin, Sequence):
    """One camera of a rectified KITTI raw drive at the working size.

    Args:
        date_dir: the day's folder, e.g. ROOT/2011_09_26 (holds the calib_*.txt files).
        drive: drive folder name ("2011_09_26_drive_0001_sync") or its number (1, "0001").
        camera: 0, 1 (grey, replicated to RGB), 2, 3 (colour).
        frames: None (all frames) or (a, b): frames a..b-1.
        size: working (width, height); None keeps the full resolution.

    ``times`` are seconds since the drive's first timestamp (``t0``, POSIX seconds).
    """

    def __init__(self, date_dir: str | os.PathLike, drive: str | int, camera: int = 0,
                 frames: tuple[int | None, int | None] | None = None,
                 size: tuple[int, int] | None = (320, 96)):
        self.date_dir = Path(date_dir)
        if not self.date_dir.is_dir():
            raise InputError("KITTI raw date folder not found", self.date_dir)
        date = self.date_dir.name
        drive = str(drive)
        if drive.isdigit():
            drive = f"{date}_drive_{int(drive):04d}_sync"
        self.drive_dir = self.date_dir / drive
        if not self.drive_dir.is_dir():
            have = sorted(p.name for p in self.date_dir.glob("*_drive_*") if p.is_dir())
            raise InputError(f"unknown drive {drive!r} (drives here: {', '.join(have) or 'none'})", self.drive_dir)
        self.name = drive
        self.source = "kitti_raw"
        if camera not in (0, 1, 2, 3):
            raise InputError(f"camera must be 0, 1, 2 or 3, got {camera}")
        self.camera = int(camera)
        self.calib: RawCalib = read_raw_calib(self.date_dir)
        if self.camera not in self.calib.P_rect:
            raise InputError(f"no P_rect_{self.camera:02d} for camera {self.camera}", self.calib.path)
        cam_dir = self.drive_dir / f"image_{self.camera:02d}"
        img_dir = cam_dir / "data"
        if not img_dir.is_dir():
            raise InputError(f"camera {self.camera} has no image folder", img_dir)
        files = list_frames(img_dir)
        self.frame_ids = select_frames(list(files), frames, img_dir)
        self._files = [files[f] for f in self.frame_ids]
        self.full_size = check_same_size(self._files)
        if self.camera in self.calib.S_rect and self.calib.S_rect[self.camera] != self.full_size:
            s = self.calib.S_rect[self.camera]
            raise InputError(f"images are {self.full_size[0]}x{self.full_size[1]} but S_rect_{self.camera:02d} "
                             f"says {s[0]}x{s[1]} (not the rectified images?)", img_dir)
        self.full_intrinsics = Intrinsics.from_K(self.calib.P_rect[self.camera][:, :3], *self.full_size)
        size = check_size(size)
        self.intrinsics = self.full_intrinsics if size is None else self.full_intrinsics.scaled(*size)
        self._grey = self.camera in (0, 1)
        ts = parse_timestamps(cam_dir / "timestamps.txt")
        if len(ts) <= self.frame_ids[-1]:
            raise InputError(f"{len(ts)} timestamps but frame {self.frame_ids[-1]} is used", cam_dir / "timestamps.txt")
        self.t0 = float(ts[0])
        self._times = ts[self.frame_ids] - ts[0]
        self._right = self._find_right()

    def _find_right(self):
        rc = RIGHT_OF.get(self.camera)
        if rc is None or rc not in self.calib.P_rect:
            return None
        paths = find_right_images(self.drive_dir / f"image_{rc:02d}" / "data", self.frame_ids,
                                  self.full_size)
        return None if paths is None else (rc, paths)

    @property
    def times(self) -> np.ndarray:
        return self._times

    def _velo_path(self, i: int) -> Path:
        return self.drive_dir / "velodyne_points" / "data" / f"{int(self.frame_ids[i]):010d}.bin"

    def has_velodyne(self, i: int) -> bool:
        return self.calib.Tr is not None and self._velo_path(i).is_file()

    def velodyne_depth(self, i: int, camera: int | None = None, full_resolution: bool = False) -> np.ndarray:
        """Sparse z-depth (H, W) float32 of frame i's scan in ``camera`` (default this one)."""
        if self.calib.Tr is None:
            raise InputError("no calib_velo_to_cam.txt, cannot project scans", self.date_dir)
        cam = self.camera if camera is None else int(camera)
        if cam not in self.calib.P_rect:
            raise InputError(f"no P_rect_{cam:02d} for camera {cam}", self.calib.path)
        out = self.full_size if full_resolution else self.size
        return project_to_depth(read_velodyne(self._velo_path(i)), self.calib.P_rect[cam], self.calib.Tr,
                                self.full_size, out)

    def depth(self, i: int) -> np.ndarray | None:
        """Velodyne depth at the working size when the drive has scans, else None."""
        return self.velodyne_depth(i) if self.has_velodyne(i) else None
