"""The data interface every source provides (KITTI odometry, KITTI raw, synthetic worlds).

A :class:`Sequence` is a run of consecutive frames of one camera, already resized to the
working size, with intrinsics scaled to match. Everything downstream (front end, L-VO, PnP,
fusion, mapping, evaluation) reads frames only through this interface. No maths here.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from hybrid_vo.geometry.camera import Intrinsics


@dataclass(frozen=True)
class StereoRig:
    """Rectified stereo: the right camera sits ``baseline`` metres along +x of the left one."""

    baseline: float
    right_camera: int


class Sequence(ABC):
    """Consecutive frames of one camera at the working size.

    Attributes:
        name: sequence id, e.g. "05".
        camera: KITTI camera index (0, 1 grey; 2, 3 colour).
        frame_ids: (N,) original frame indices in the source (file numbers).
        intrinsics: intrinsics at the working size.
        source: "kitti", "kitti_raw" or "synthetic".
        rig_pitch_rad: the camera's pitch over the road (rad, negative = nose down) where the
            sequence knows it (a synthetic world's world.json), else None: the source's default
            (hybrid_vo.road.config.DATASET_DEFAULTS).
    """

    name: str
    camera: int
    frame_ids: np.ndarray
    intrinsics: Intrinsics
    source: str
    rig_pitch_rad: float | None = None

    def __len__(self) -> int:
        return len(self.frame_ids)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of every frame returned."""
        return self.intrinsics.size

    @abstractmethod
    def image(self, i: int) -> np.ndarray:
        """Frame i (0-based position in this sequence) as (H, W, 3) uint8 RGB.
        Grey cameras are replicated to three channels."""

    def right_image(self, i: int) -> np.ndarray | None:
        """The right stereo image of frame i, (H, W, 3) uint8, or None without stereo."""
        return None

    @property
    def stereo(self) -> StereoRig | None:
        """The stereo rig, or None when no right camera exists."""
        return None

    @property
    def poses(self) -> np.ndarray | None:
        """(N, 4, 4) ground-truth T_world_cam of *this* camera (world = this camera at the
        sequence's frame 0 of the source, not of the clip), or None when unknown."""
        return None

    @property
    def times(self) -> np.ndarray | None:
        """(N,) timestamps in seconds, or None."""
        return None

    def depth(self, i: int) -> np.ndarray | None:
        """Ground-truth metric z-depth (H, W) float32 at the working size (0 = invalid),
        or None when the source has none."""
        return None

    def flow(self, i: int) -> np.ndarray | None:
        """Ground-truth optical flow (H, W, 2) float32 (u, v) pixels from frame i to i+1 at
        the working size, or None when the source has none."""
        return None

    def moving_mask(self, i: int) -> np.ndarray | None:
        """(H, W) bool mask of pixels on moving objects in frame i, or None."""
        return None
