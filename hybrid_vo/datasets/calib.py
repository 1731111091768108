"""KITTI calibration files (odometry ``calib.txt`` and raw ``calib_cam_to_cam.txt`` /
``calib_velo_to_cam.txt``), parsed strictly into numpy arrays.

A projection matrix P_c = K [I | t_c] maps points of the rectified camera-0 frame into
camera c; ``t_c = K^-1 P_c[:, 3]`` is camera 0's origin seen from camera c, so
T_c_0 = [I | t_c] and T_0_c = [I | -t_c]. For KITTI's rectified rigs t_c is (almost) pure x,
``t_x = P_c[0, 3] / P_c[0, 0]``.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError


def read_key_values(path: str | os.PathLike) -> dict[str, tuple[int, str]]:
    """``KEY: values`` lines -> {key: (line number, value text)}; strict about the syntax."""
    path = Path(path)
    if not path.is_file():
        raise InputError("calibration file not found", path)
    try:
        text = path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError):
        raise InputError("calibration file is not readable text", path) from None
    out: dict[str, tuple[int, str]] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        key, sep, value = line.partition(":")
        if not sep or not key.strip() or " " in key.strip():
            raise InputError(f"line {lineno}: expected 'KEY: values', got {line[:40]!r}", path)
        key = key.strip()
        if key in out:
            raise InputError(f"line {lineno}: {key} given twice", path)
        out[key] = (lineno, value.strip())
    return out


def parse_matrix(entries: dict[str, tuple[int, str]], key: str, shape: tuple[int, int], path: Path) -> np.ndarray:
    """The values of ``key`` as a finite float64 array of ``shape`` (row-major)."""
    if key not in entries:
        raise InputError(f"{key} is missing", path)
    lineno, text = entries[key]
    fields = text.split()
    n = shape[0] * shape[1]
    if len(fields) != n:
        raise InputError(f"line {lineno}: {key} needs {n} numbers, got {len(fields)}", path)
    try:
        vals = np.array([float(f) for f in fields])
    except ValueError:
        raise InputError(f"line {lineno}: {key} holds a value that is not a number", path) from None
    if not np.all(np.isfinite(vals)):
        raise InputError(f"line {lineno}: {key} holds NaN or infinite values", path)
    return vals.reshape(shape)


def _check_projection(P: np.ndarray, key: str, path: Path) -> None:
    K = P[:, :3]
    if not (K[0, 0] > 0 and K[1, 1] > 0 and abs(K[2, 2] - 1.0) < 1e-6 and abs(K[1, 0]) < 1e-9
            and abs(K[2, 0]) < 1e-9 and abs(K[2, 1]) < 1e-9):
        raise InputError(f"{key} is not a rectified projection matrix K [I | t] (fx, fy > 0, "
                         f"last row 0 0 1)", path)


def _rigid(M: np.ndarray, key: str, path: Path) -> np.ndarray:
    T = np.eye(4)
    T[:3, :] = M
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-3 or np.linalg.det(R) <= 0:
        raise InputError(f"{key}: the 3x3 block is not a rotation", path)
    return T


def camera_offset(P: np.ndarray) -> np.ndarray:
    """T_0_c (4x4): pose of camera c in the rectified camera-0 frame, from P_c = K [I | t_c]."""
    K = P[:, :3]
    t_c = np.linalg.solve(K, P[:, 3])
    T = np.eye(4)
    T[:3, 3] = -t_c
    return T


@dataclass(frozen=True)
class OdometryCalib:
    """Calibration of one KITTI odometry sequence.

    P: {camera: (3, 4) projection matrix of the rectified camera (full resolution)}.
    Tr: (4, 4) velodyne -> rectified camera 0, or None when the file has no Tr.
    """

    P: dict[int, np.ndarray]
    Tr: np.ndarray | None
    path: Path = field(compare=False)

    def K(self, camera: int) -> np.ndarray:
        return self.P[camera][:, :3]

    def T_cam0_cam(self, camera: int) -> np.ndarray:
        """T_0_c: pose of camera ``camera`` in camera 0 (a pure translation)."""
        return camera_offset(self.P[camera])

    def baseline(self, left: int, right: int) -> float:
        """Stereo baseline in metres, (P_left[0,3] - P_right[0,3]) / fx."""
        return float((self.P[left][0, 3] - self.P[right][0, 3]) / self.P[left][0, 0])


def read_odometry_calib(path: str | os.PathLike) -> OdometryCalib:
    """Parse an odometry ``calib.txt`` (P0..P3; Tr or Tr_velo_to_cam optional)."""
    path = Path(path)
    entries = read_key_values(path)
    P = {}
    for c in range(4):
        P[c] = parse_matrix(entries, f"P{c}", (3, 4), path)
        _check_projection(P[c], f"P{c}", path)
    tr_key = "Tr" if "Tr" in entries else ("Tr_velo_to_cam" if "Tr_velo_to_cam" in entries else None)
    Tr = None if tr_key is None else _rigid(parse_matrix(entries, tr_key, (3, 4), path), tr_key, path)
    return OdometryCalib(P=P, Tr=Tr, path=path)


@dataclass(frozen=True)
class RawCalib:
    """Calibration of one KITTI raw recording day.

    P_rect: {camera: (3, 4)} rectified projection matrices; S_rect: {camera: (width, height)}
    of the rectified images; R_rect_00: (4, 4) rectifying rotation of camera 0;
    T_velo_cam0: (4, 4) velodyne -> unrectified camera 0, or None; Tr: (4, 4) velodyne ->
    rectified camera 0 (R_rect_00 @ T_velo_cam0), or None.
    """

    P_rect: dict[int, np.ndarray]
    S_rect: dict[int, tuple[int, int]]
    R_rect_00: np.ndarray
    T_velo_cam0: np.ndarray | None
    path: Path = field(compare=False)

    @property
    def Tr(self) -> np.ndarray | None:
        return None if self.T_velo_cam0 is None else self.R_rect_00 @ self.T_velo_cam0

    def T_cam0_cam(self, camera: int) -> np.ndarray:
        return camera_offset(self.P_rect[camera])

    def baseline(self, left: int, right: int) -> float:
        return float((self.P_rect[left][0, 3] - self.P_rect[right][0, 3]) / self.P_rect[left][0, 0])


def read_raw_calib(date_dir: str | os.PathLike) -> RawCalib:
    """Parse ``DATE/calib_cam_to_cam.txt`` (P_rect_0X, R_rect_00, S_rect_0X) and, when present,
    ``DATE/calib_velo_to_cam.txt`` (R, T)."""
    date_dir = Path(date_dir)
    cam = date_dir / "calib_cam_to_cam.txt"
    entries = read_key_values(cam)
    P, S = {}, {}
    for c in range(4):
        key = f"P_rect_{c:02d}"
        if key not in entries:
            continue
        P[c] = parse_matrix(entries, key, (3, 4), cam)
        _check_projection(P[c], key, cam)
        s = parse_matrix(entries, f"S_rect_{c:02d}", (1, 2), cam).ravel()
        if not (s[0] >= 1 and s[1] >= 1 and s[0] == int(s[0]) and s[1] == int(s[1])):
            raise InputError(f"S_rect_{c:02d} must be a positive integer image size", cam)
        S[c] = (int(s[0]), int(s[1]))
    if not P:
        raise InputError("no P_rect_0X matrices", cam)
    R_rect = np.eye(4)
    R_rect[:3, :3] = parse_matrix(entries, "R_rect_00", (3, 3), cam)
    _rigid(np.hstack([R_rect[:3, :3], np.zeros((3, 1))]), "R_rect_00", cam)
    velo = date_dir / "calib_velo_to_cam.txt"
    T_velo = None
    if velo.is_file():
        ev = read_key_values(velo)
        R = parse_matrix(ev, "R", (3, 3), velo)
        t = parse_matrix(ev, "T", (3, 1), velo)
        T_velo = _rigid(np.hstack([R, t]), "R", velo)
    return RawCalib(P_rect=P, S_rect=S, R_rect_00=R_rect, T_velo_cam0=T_velo, path=cam)
