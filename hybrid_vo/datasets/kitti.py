"""KITTI odometry sequences (and the synthetic worlds that export the same layout).

Layout (docs/conventions.md)::

    ROOT/sequences/NN/image_{0,1,2,3}/%06d.png   grey (0, 1) and colour (2, 3) cameras
    ROOT/sequences/NN/calib.txt                  P0..P3, Tr (velodyne -> camera 0)
    ROOT/sequences/NN/times.txt                  seconds, one line per source frame
    ROOT/sequences/NN/velodyne/%06d.bin          optional scans
    ROOT/sequences/NN/depth_C/%06d.png           optional ground-truth depth (synthetic)
    ROOT/sequences/NN/flow_C/%06d.npy            optional ground-truth flow (synthetic)
    ROOT/sequences/NN/mask_C/%06d.png            optional moving-object mask (synthetic)
    ROOT/poses/NN.txt                            camera-0 ground truth, one line per frame

A directory may hold only some frames of a sequence (a clip); the frames present are listed
and ``frames=(a, b)`` selects source frames a..b-1. Poses of camera c are the camera-0 ground
truth conjugated by the fixed cam0 -> cam c offset and re-based so that world = camera c at
source frame 0.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from hybrid_vo.datasets.base import Sequence
from hybrid_vo.datasets.calib import OdometryCalib, read_odometry_calib
from hybrid_vo.datasets.imageio import (ImageFilesMixin, check_same_size, check_size, find_right_images, list_frames,
                                        read_times, resize_depth, resize_flow, resize_image, select_frames)
from hybrid_vo.datasets.velodyne import project_to_depth, read_velodyne
from hybrid_vo.errors import InputError
from hybrid_vo.geometry.camera import Intrinsics
from hybrid_vo.geometry.se3 import conjugate, invert
from hybrid_vo.io.depth_flow import read_depth_png, read_flow
from hybrid_vo.io.poses import read_kitti_poses

RIGHT_OF = {0: 1, 2: 3}
GREY_CAMERAS = (0, 1)


def cam_poses_from_cam0(poses_cam0: np.ndarray, T_0_c: np.ndarray) -> np.ndarray:
    """(N, 4, 4) camera-0 poses -> camera-c poses, world = camera c at the first pose."""
    P = conjugate(poses_cam0, T_0_c)
    return invert(P[0]) @ P


class KittiOdometry(ImageFilesMixin, Sequence):
    """One camera of a KITTI odometry sequence at the working size.

    Args:
        root: dataset root (holds ``sequences/`` and ``poses/``).
        seq: sequence id, e.g. "05" (an int or "5" is accepted).
        camera: 0, 1 (grey, replicated to RGB) or 2, 3 (colour).
        frames: None (all frames present, which must be consecutive) or (a, b): source
            frames a..b-1 (either end may be None).
        size: working (width, height); None keeps the full resolution.
        source: value of the ``source`` attribute ("kitti", or "synthetic" for exported worlds).
    """

    def __init__(self, root: str | os.PathLike, seq: str | int, camera: int = 2,
                 frames: tuple[int | None, int | None] | None = None,
                 size: tuple[int, int] | None = (320, 96), source: str = "kitti"):
        self.root = Path(root)
        self.name = f"{int(seq):02d}" if str(seq).strip().isdigit() else str(seq)
        self.source = source
        if camera not in (0, 1, 2, 3):
            raise InputError(f"camera must be 0, 1, 2 or 3, got {camera}")
        self.camera = int(camera)
        self.seq_dir = self.root / "sequences" / self.name
        if not self.seq_dir.is_dir():
            have = sorted(p.name for p in (self.root / "sequences").glob("*") if p.is_dir()) \
                if (self.root / "sequences").is_dir() else []
            raise InputError(f"unknown sequence {self.name!r} (sequences here: "
                             f"{', '.join(have) or 'none'})", self.seq_dir)
        self.calib: OdometryCalib = read_odometry_calib(self.seq_dir / "calib.txt")
        self.image_dir = self.seq_dir / f"image_{self.camera}"
        if not self.image_dir.is_dir():
            raise InputError(f"camera {self.camera} has no image folder", self.image_dir)
        files = list_frames(self.image_dir)
        self.frames_present = np.array(list(files), dtype=np.int64)  # every frame on disk
        self.frame_ids = select_frames(list(files), frames, self.image_dir)
        self._files = [files[f] for f in self.frame_ids]
        self.full_size = check_same_size(self._files)
        K = self.calib.K(self.camera)
        self.full_intrinsics = Intrinsics.from_K(K, *self.full_size)
        size = check_size(size)
        self.intrinsics = self.full_intrinsics if size is None else self.full_intrinsics.scaled(*size)
        self._grey = self.camera in GREY_CAMERAS
        self._right = self._find_right()
        self._poses = self._load_poses()
        self._times = self._load_times()
        self.rig_pitch_rad = self._load_rig_pitch() if source == "synthetic" else None

    # -- images -------------------------------------------------------------------------
    def _find_right(self) -> tuple[int, list[Path]] | None:
        rc = RIGHT_OF.get(self.camera)
        if rc is None:
            return None
        paths = find_right_images(self.seq_dir / f"image_{rc}", self.frame_ids, self.full_size)
        return None if paths is None else (rc, paths)

    # -- poses and times ----------------------------------------------------------------
    def _load_poses(self) -> np.ndarray | None:
        path = self.root / "poses" / f"{self.name}.txt"
        if not path.is_file():
            return None
        gt = read_kitti_poses(path)
        need = int(self.frame_ids[-1]) + 1
        if len(gt) < need:
            raise InputError(f"pose file has {len(gt)} poses but frame {need - 1} is used "
                             f"(the pose count does not match the frames)", path)
        times = self.seq_dir / "times.txt"
        if times.is_file():
            n_times = len(read_times(times))
            if n_times != len(gt):
                raise InputError(f"pose file has {len(gt)} poses but {times} has {n_times} times "
                                 f"(the pose count does not match the frames)", path)
        poses = cam_poses_from_cam0(gt, self.calib.T_cam0_cam(self.camera))
        return poses[self.frame_ids]

    def _load_times(self) -> np.ndarray | None:
        path = self.seq_dir / "times.txt"
        if not path.is_file():
            return None
        t = read_times(path)
        if len(t) <= self.frame_ids[-1]:
            raise InputError(f"times file has {len(t)} lines but frame {self.frame_ids[-1]} is used", path)
        return t[self.frame_ids]

    def _load_rig_pitch(self) -> float | None:
        """A synthetic world's camera pitch over its road (world.json ``rig_pitch_rad``; None
        for an older export without it)."""
        import json

        path = self.seq_dir / "world.json"
        if not path.is_file():
            return None
        try:
            pitch = json.loads(path.read_text()).get("rig_pitch_rad")
        except ValueError:
            raise InputError("unreadable world.json", path) from None
        if pitch is not None and not (isinstance(pitch, (int, float)) and abs(pitch) < 0.3):
            raise InputError(f"rig_pitch_rad must be a number of radians below 0.3 in size, got {pitch!r}", path)
        return None if pitch is None else float(pitch)

    @property
    def poses(self) -> np.ndarray | None:
        return self._poses

    @property
    def times(self) -> np.ndarray | None:
        return self._times

    # -- ground-truth extras ------------------------------------------------------------
    def _extra(self, kind: str, i: int, ext: str) -> Path | None:
        p = self.seq_dir / f"{kind}_{self.camera}" / f"{int(self.frame_ids[i]):06d}{ext}"
        return p if p.is_file() else None

    def depth(self, i: int) -> np.ndarray | None:
        """Ground-truth depth at the working size: ``depth_C/`` when present, else the
        velodyne scan projected into this camera, else None."""
        p = self._extra("depth", i, ".png")
        if p is not None:
            d = read_depth_png(p)
            if (d.shape[1], d.shape[0]) != self.full_size:
                raise InputError(f"depth map is {d.shape[1]}x{d.shape[0]}, images are "
                                 f"{self.full_size[0]}x{self.full_size[1]}", p)
            return resize_depth(d, self.size)
        if self.has_velodyne(i):
            return self.velodyne_depth(i)
        return None

    def flow(self, i: int) -> np.ndarray | None:
        p = self._extra("flow", i, ".npy")
        if p is None:
            return None
        f = read_flow(p)
        if (f.shape[1], f.shape[0]) != self.full_size:
            raise InputError(f"flow is {f.shape[1]}x{f.shape[0]}, images are "
                             f"{self.full_size[0]}x{self.full_size[1]}", p)
        return resize_flow(f, self.size)

    def moving_mask(self, i: int) -> np.ndarray | None:
        """(H, W) bool mask of moving-object pixels from ``mask_C/%06d.png`` (255 = moving,
        written by the synthetic world), at the working size; None when absent. A working
        pixel is moving when any source pixel it covers is."""
        import cv2

        p = self._extra("mask", i, ".png")
        if p is None:
            return None
        m = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if m is None:
            raise InputError("unreadable mask PNG", p)
        if (m.shape[1], m.shape[0]) != self.full_size:
            raise InputError(f"mask is {m.shape[1]}x{m.shape[0]}, images are "
                             f"{self.full_size[0]}x{self.full_size[1]}", p)
        moving = (m > 127).astype(np.float32)
        if (m.shape[1], m.shape[0]) != self.size:
            moving = resize_image(moving, self.size)
        return moving > 0

    def _velo_path(self, i: int) -> Path:
        return self.seq_dir / "velodyne" / f"{int(self.frame_ids[i]):06d}.bin"

    def has_velodyne(self, i: int) -> bool:
        return self.calib.Tr is not None and self._velo_path(i).is_file()

    def velodyne_points(self, i: int) -> np.ndarray:
        """(N, 4) float32 scan of frame i (velodyne frame)."""
        return read_velodyne(self._velo_path(i))

    def velodyne_depth(self, i: int, camera: int | None = None, full_resolution: bool = False) -> np.ndarray:
        """Sparse z-depth (H, W) float32 of frame i's scan projected into ``camera`` (default
        this one), at the working size or at full resolution (0 = no point)."""
        if self.calib.Tr is None:
            raise InputError("calib.txt has no Tr (velodyne -> camera), cannot project scans",
                             self.calib.path)
        cam = self.camera if camera is None else int(camera)
        if cam not in self.calib.P:
            raise InputError(f"camera must be 0..3, got {cam}")
        out = self.full_size if full_resolution else self.size
        return project_to_depth(self.velodyne_points(i), self.calib.P[cam], self.calib.Tr,
                                self.full_size, out)
