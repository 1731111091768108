"""Trajectory files: KITTI odometry and TUM formats, both directions (docs/conventions.md).

KITTI: one line per frame, the 12 row-major values of the top 3x4 block of T_world_cam
(a full 16-value 4x4 row is accepted too). TUM: ``t tx ty tz qx qy qz qw`` per line, ``#``
comments allowed. Parsing is strict: every problem raises :class:`InputError` naming the file
and the line, so a malformed file never becomes a silently wrong trajectory. Writes are
atomic (temporary file, then rename).
"""
from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.io.atomic import write_text_atomic

# |R^T R - I| tolerated in a pose file's rotation block: loose enough for values written with
# four significant digits, tight enough to catch a wrong column order or garbage.
ORTHONORMAL_TOL = 1e-2

_SPLIT = re.compile(r"[\s,]+")


def _read_lines(path: Path, what: str) -> list[str]:
    if not path.exists():
        raise InputError(f"{what} file not found", path)
    if not path.is_file():
        raise InputError(f"{what} path is not a file", path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read {what} file ({exc.strerror})", path) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{what} file is not text (byte {exc.start} is not UTF-8)", path) from None
    if "\x00" in text:
        raise InputError(f"{what} file is not text (holds NUL bytes)", path)
    return text.splitlines()


def _parse_numbers(fields: list[str], path: Path, lineno: int) -> np.ndarray:
    try:
        vals = np.array([float(f) for f in fields], dtype=np.float64)
    except ValueError:
        bad = next(f for f in fields if not _is_float(f))
        raise InputError(f"line {lineno}: {bad[:40]!r} is not a number", path) from None
    if not np.all(np.isfinite(vals)):
        raise InputError(f"line {lineno}: holds NaN or infinite values", path)
    return vals


def _is_float(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _check_rotation(R: np.ndarray, path: Path, lineno: int) -> None:
    err = np.abs(R.T @ R - np.eye(3)).max()
    if not err < ORTHONORMAL_TOL or np.linalg.det(R) <= 0:
        raise InputError(
            f"line {lineno}: the 3x3 block is not a rotation (|R^T R - I| = {err:.3g}, "
            f"det = {np.linalg.det(R):.3g})", path)


def _content_lines(lines: list[str], path: Path, comments: bool):
    """Yield (lineno, fields) of non-empty lines; an empty line followed by more data is an
    error (it would shift every later frame by one)."""
    blank_at = None
    for lineno, raw in enumerate(lines, start=1):
        line = raw.strip()
        if comments and line.startswith("#"):
            continue
        if not line:
            blank_at = blank_at or lineno
            continue
        if blank_at is not None:
            raise InputError(f"line {blank_at}: empty line inside the file (one pose per line)", path)
        yield lineno, [f for f in _SPLIT.split(line) if f]


def read_kitti_poses(path: str | os.PathLike) -> np.ndarray:
    """Read a KITTI pose file -> (N, 4, 4) float64 T_world_cam."""
    path = Path(path)
    poses = []
    for lineno, fields in _content_lines(_read_lines(path, "pose"), path, comments=False):
        if len(fields) not in (12, 16):
            raise InputError(f"line {lineno}: expected 12 numbers (a 3x4 pose), got {len(fields)}", path)
        vals = _parse_numbers(fields, path, lineno)
        T = np.eye(4)
        if len(vals) == 16:
            T[:] = vals.reshape(4, 4)
            if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
                raise InputError(f"line {lineno}: the last row of a 4x4 pose must be 0 0 0 1", path)
        else:
            T[:3, :] = vals.reshape(3, 4)
        _check_rotation(T[:3, :3], path, lineno)
        poses.append(T)
    if not poses:
        raise InputError("pose file holds no poses", path)
    return np.stack(poses)


def _check_pose_array(poses: np.ndarray, path: Path) -> np.ndarray:
    P = np.asarray(poses, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (4, 4):
        raise InputError(f"poses must have shape (N, 4, 4), got {P.shape}", path)
    if not np.all(np.isfinite(P)):
        raise InputError("poses hold NaN or infinite values", path)
    return P


def write_kitti_poses(path: str | os.PathLike, poses: np.ndarray) -> None:
    """Write (N, 4, 4) poses as a KITTI pose file (12 values per line, %.9e)."""
    path = Path(path)
    P = _check_pose_array(poses, path)
    rows = P[:, :3, :].reshape(len(P), 12)
    text = "".join(" ".join(f"{v:.9e}" for v in row) + "\n" for row in rows)
    write_text_atomic(path, text)


def read_tum_poses(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM trajectory -> times (N,) seconds, poses (N, 4, 4) T_world_cam.

    Quaternions are (qx, qy, qz, qw); they are normalised when their norm is within 1% of 1,
    otherwise rejected. Times must increase strictly.
    """
    from scipy.spatial.transform import Rotation

    path = Path(path)
    times, trans, quats, linenos = [], [], [], []
    for lineno, fields in _content_lines(_read_lines(path, "trajectory"), path, comments=True):
        if len(fields) != 8:
            raise InputError(f"line {lineno}: expected 8 numbers (t tx ty tz qx qy qz qw), got {len(fields)}", path)
        vals = _parse_numbers(fields, path, lineno)
        q = vals[4:]
        n = float(np.linalg.norm(q))
        if not abs(n - 1.0) < 1e-2:
            raise InputError(f"line {lineno}: quaternion norm is {n:.4g}, not 1", path)
        if times and not vals[0] > times[-1]:
            raise InputError(f"line {lineno}: time {vals[0]!r} does not increase (previous {times[-1]!r})", path)
        times.append(vals[0])
        trans.append(vals[1:4])
        quats.append(q / n)
        linenos.append(lineno)
    if not times:
        raise InputError("trajectory file holds no poses", path)
    poses = np.tile(np.eye(4), (len(times), 1, 1))
    poses[:, :3, :3] = Rotation.from_quat(np.array(quats)).as_matrix()
    poses[:, :3, 3] = np.array(trans)
    return np.array(times), poses


def write_tum_poses(path: str | os.PathLike, times: np.ndarray, poses: np.ndarray) -> None:
    """Write times (N,) seconds and poses (N, 4, 4) as a TUM trajectory file."""
    from scipy.spatial.transform import Rotation

    path = Path(path)
    P = _check_pose_array(poses, path)
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    if len(t) != len(P):
        raise InputError(f"{len(t)} times for {len(P)} poses", path)
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise InputError("times must be finite and strictly increasing", path)
    R = P[:, :3, :3]
    err = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(initial=0.0)
    if err > ORTHONORMAL_TOL or np.any(np.linalg.det(R) <= 0):
        raise InputError("poses' 3x3 blocks are not rotations", path)
    q = Rotation.from_matrix(R).as_quat()  # (x, y, z, w)
    lines = [
        f"{ti:.9f} {x[0]:.9e} {x[1]:.9e} {x[2]:.9e} {qq[0]:.9f} {qq[1]:.9f} {qq[2]:.9f} {qq[3]:.9f}\n"
        for ti, x, qq in zip(t, P[:, :3, 3], q)
    ]
    write_text_atomic(path, "# timestamp tx ty tz qx qy qz qw\n" + "".join(lines))
