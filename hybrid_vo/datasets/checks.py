"""Checks of what a sequence delivers, before any maths runs on it (shared by the pipeline
and the baselines): a clip long enough, intrinsics that fit the images, frames of the right
size and not blank. Bit-identical consecutive frames are not an error: the camera stood
still, or the dataset repeated a frame (:func:`is_duplicate`), and the odometry treats the
pair as a standstill.
"""
from __future__ import annotations

import numpy as np

from hybrid_vo.errors import InputError


def check_sequence(seq) -> None:
    """Refuse a clip of fewer than 2 frames and intrinsics that do not match the images."""
    n = len(seq)
    if n < 2:
        raise InputError(f"sequence {seq.name}: the clip has {n} frame(s); odometry needs at least 2")
    intr = seq.intrinsics
    W, H = intr.size
    if not (0.2 * W < intr.cx < 0.8 * W and 0.2 * H < intr.cy < 0.8 * H) or intr.fx <= 0 or intr.fy <= 0:
        raise InputError(f"sequence {seq.name}: intrinsics (fx {intr.fx:.1f}, cx {intr.cx:.1f}, "
                         f"cy {intr.cy:.1f}) do not match {W}x{H} images (principal point far "
                         "from the image centre: calibration of another resolution?)")


def check_frame(seq, i: int, img: np.ndarray, colour: bool = False) -> None:
    """Refuse a frame of the wrong size or shape and a blank one (all black or constant).
    ``colour``: also require (H, W, 3)."""
    W, H = seq.intrinsics.size
    fid = int(seq.frame_ids[i])
    if img is None or img.ndim not in (2, 3) or (colour and (img.ndim != 3 or img.shape[2] != 3)):
        raise InputError(f"sequence {seq.name} frame {fid}: expected an (H, W{', 3' if colour else ''}) "
                         f"image, got {None if img is None else img.shape}")
    if img.shape[:2] != (H, W):
        raise InputError(f"sequence {seq.name} frame {fid}: image is "
                         f"{img.shape[1]}x{img.shape[0]} but the intrinsics are for {W}x{H}")
    if int(img.max()) < 8 or float(img.std()) < 1.0:
        raise InputError(f"sequence {seq.name} frame {fid}: the image is blank "
                         "(all black or constant)")


def is_duplicate(img: np.ndarray, prev: np.ndarray | None) -> bool:
    """True when ``img`` has exactly the pixels of the previous frame."""
    return prev is not None and img.shape == prev.shape and np.array_equal(img, prev)
