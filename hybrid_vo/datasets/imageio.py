"""Image files of a sequence: listing frames, checking sizes cheaply, reading and resizing
images, depth maps and flow fields to the working size.

Resizing follows docs/conventions.md: images with area averaging (cv2.INTER_AREA when
shrinking, bilinear when enlarging); depth never averages invalid (0) pixels in; flow is
resized like an image and its (u, v) scaled by the size ratio. Pixel centres sit at integer
coordinates, matching :meth:`hybrid_vo.geometry.camera.Intrinsics.scaled`.
"""
from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np

from hybrid_vo.datasets.base import StereoRig
from hybrid_vo.errors import InputError

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def check_size(size) -> tuple[int, int] | None:
    """A working size (width, height) of positive integers, or None (full resolution)."""
    if size is None:
        return None
    try:
        W, H = (int(v) for v in size)
        ok = (W, H) == tuple(size) and W > 0 and H > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise InputError(f"size must be (width, height) in positive pixels, got {size!r}")
    return W, H


def list_frames(folder: Path, pattern: str = r"(\d+)\.png") -> dict[int, Path]:
    """{frame number: path} of the files in ``folder`` whose names match ``pattern``."""
    rx = re.compile(pattern)
    out = {}
    for p in folder.iterdir():
        m = rx.fullmatch(p.name)
        if m:
            out[int(m.group(1))] = p
    return dict(sorted(out.items()))


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from a PNG header (reads 24 bytes); InputError when not a PNG."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(24)
    except OSError as exc:
        raise InputError(f"cannot read image ({exc.strerror})", path) from None
    if len(head) < 24 or head[:8] != _PNG_MAGIC or head[12:16] != b"IHDR":
        raise InputError("not a PNG image (bad or truncated header)", path)
    w, h = struct.unpack(">II", head[16:24])
    if w == 0 or h == 0:
        raise InputError("PNG image has zero size", path)
    return int(w), int(h)


def check_same_size(paths: list[Path]) -> tuple[int, int]:
    """Size (width, height) shared by all PNGs; InputError naming the first that differs."""
    if not paths:
        raise InputError("no images")
    size0 = png_size(paths[0])
    for p in paths[1:]:
        s = png_size(p)
        if s != size0:
            raise InputError(f"image is {s[0]}x{s[1]} but {paths[0].name} is {size0[0]}x{size0[1]} "
                             f"(mixed image sizes)", p)
    return size0


def find_right_images(folder: Path, frame_ids, left_size: tuple[int, int]) -> list[Path] | None:
    """The right camera's image paths for ``frame_ids`` in ``folder``, or None when the folder
    or any of the frames is missing (no stereo). InputError when their size differs from the
    left images' ``left_size`` (W, H)."""
    if not folder.is_dir():
        return None
    files = list_frames(folder)
    if not all(f in files for f in frame_ids):
        return None
    paths = [files[f] for f in frame_ids]
    size = check_same_size(paths)
    if size != tuple(left_size):
        raise InputError(f"right images are {size[0]}x{size[1]} but the left ones are "
                         f"{left_size[0]}x{left_size[1]}", folder)
    return paths


def read_rgb(path: Path, grey: bool, expect_size: tuple[int, int] | None = None) -> np.ndarray:
    """Read an image -> (H, W, 3) uint8 RGB; grey images are replicated to three channels."""
    import cv2

    if not path.is_file():
        raise InputError("image not found", path)
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
    if img is None:
        raise InputError("unreadable image", path)
    if grey:
        img = np.repeat(img[:, :, None], 3, axis=2)
    else:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if expect_size is not None and (img.shape[1], img.shape[0]) != tuple(expect_size):
        raise InputError(f"image is {img.shape[1]}x{img.shape[0]}, expected "
                         f"{expect_size[0]}x{expect_size[1]}", path)
    return img


def resize_image(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize (H, W[, C]) to ``size`` (width, height): area averaging when shrinking."""
    import cv2

    W, H = size
    if (img.shape[1], img.shape[0]) == (W, H):
        return img
    shrink = W <= img.shape[1] and H <= img.shape[0]
    return cv2.resize(img, (W, H), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def resize_depth(depth: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize a metric depth map (0 = invalid) without blending invalid pixels or depths
    across edges.

    Dense maps (at least half valid) are sampled at the nearest source pixel
    (cv2.INTER_NEAREST_EXACT, pixel-centre aligned). Sparse maps (LiDAR-like) would lose most
    points that way, so each valid source pixel is carried to the output pixel it falls in and
    the nearest depth is kept there.
    """
    import cv2

    W, H = size
    d = np.asarray(depth, dtype=np.float32)
    H0, W0 = d.shape
    if (W0, H0) == (W, H):
        return d
    valid = d > 0
    if valid.mean() >= 0.5 or W > W0 or H > H0:
        return cv2.resize(d, (W, H), interpolation=cv2.INTER_NEAREST_EXACT)
    v, u = np.nonzero(valid)
    uo = np.minimum(((u + 0.5) * (W / W0)).astype(np.int64), W - 1)
    vo = np.minimum(((v + 0.5) * (H / H0)).astype(np.int64), H - 1)
    out = np.full(H * W, np.inf, dtype=np.float32)
    np.minimum.at(out, vo * W + uo, d[v, u])
    out[~np.isfinite(out)] = 0.0
    return out.reshape(H, W)


def resize_flow(flow: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize optical flow (H, W, 2) to ``size`` (width, height), scaling u by W'/W and v by
    H'/H so it stays in pixels of the new image."""
    W, H = size
    f = np.asarray(flow, dtype=np.float32)
    H0, W0 = f.shape[:2]
    if (W0, H0) == (W, H):
        return f
    out = resize_image(f, size).astype(np.float32, copy=True)
    out[..., 0] *= W / W0
    out[..., 1] *= H / H0
    return out


def read_times(path: Path) -> np.ndarray:
    """A ``times.txt`` (one number of seconds per line) -> (N,) float64, strictly parsed."""
    if not path.is_file():
        raise InputError("times file not found", path)
    try:
        lines = path.read_bytes().decode("utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        raise InputError("times file is not readable text", path) from None
    while lines and not lines[-1].strip():
        lines.pop()
    vals = []
    for lineno, line in enumerate(lines, start=1):
        fields = line.split()
        if len(fields) != 1:
            raise InputError(f"line {lineno}: expected one time in seconds, got {len(fields)} values", path)
        try:
            t = float(fields[0])
        except ValueError:
            raise InputError(f"line {lineno}: {fields[0][:40]!r} is not a number", path) from None
        if not np.isfinite(t):
            raise InputError(f"line {lineno}: time is not finite", path)
        vals.append(t)
    if not vals:
        raise InputError("times file is empty", path)
    t = np.array(vals)
    if np.any(np.diff(t) < 0):
        k = int(np.argmax(np.diff(t) < 0)) + 2
        raise InputError(f"line {k}: time goes backwards", path)
    return t


def select_frames(present: list[int], frames: tuple[int | None, int | None] | None,
                  folder: Path) -> np.ndarray:
    """Source frame numbers to use: all present ones (which must be consecutive), or a..b-1
    of ``frames`` = (a, b) (either may be None), each of which must be present."""
    if not present:
        raise InputError("empty clip: no frames found", folder)
    span = _spans(present)
    if frames is None:
        if len(span) > 1:
            raise InputError(f"frames present are not consecutive ({_fmt(span)}); choose a range "
                             f"with --frames A:B", folder)
        return np.array(present, dtype=np.int64)
    a, b = frames
    a = present[0] if a is None else int(a)
    b = present[-1] + 1 if b is None else int(b)
    if b <= a:
        raise InputError(f"frames {a}:{b} is an empty range", folder)
    have = set(present)
    missing = [f for f in range(a, b) if f not in have]
    if missing:
        raise InputError(f"frame {missing[0]} requested ({a}:{b}) but not present "
                         f"(frames present: {_fmt(span)})", folder)
    return np.arange(a, b, dtype=np.int64)


def _spans(nums: list[int]) -> list[tuple[int, int]]:
    spans, start, prev = [], nums[0], nums[0]
    for n in nums[1:]:
        if n != prev + 1:
            spans.append((start, prev))
            start = n
        prev = n
    spans.append((start, prev))
    return spans


def _fmt(spans: list[tuple[int, int]]) -> str:
    return ", ".join(f"{a}-{b}" if a != b else f"{a}" for a, b in spans)


class ImageFilesMixin:
    """``image``, ``right_image`` and ``stereo`` of a Sequence whose frames are image files.

    The class sets ``_files`` (left image paths), ``_right`` ((right camera, paths) or None,
    see :func:`find_right_images`), ``_grey``, ``full_size``, ``size``, ``camera`` and a
    ``calib`` with ``baseline(left, right)``.
    """

    def image(self, i: int) -> np.ndarray:
        return resize_image(read_rgb(self._files[i], self._grey, self.full_size), self.size)

    def right_image(self, i: int) -> np.ndarray | None:
        if self._right is None:
            return None
        return resize_image(read_rgb(self._right[1][i], self._grey, self.full_size), self.size)

    @property
    def stereo(self) -> StereoRig | None:
        if self._right is None:
            return None
        rc = self._right[0]
        return StereoRig(baseline=self.calib.baseline(self.camera, rc), right_camera=rc)
