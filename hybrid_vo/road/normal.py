"""The road normal in the camera frame and its angles.

Camera frame as in docs/conventions.md: x right, y down, z forward; the road normal points down
(+y). Pitch follows VISO2's convention (negative = nose down): n = (0, cos(-pitch), sin(-pitch)).
"""
from __future__ import annotations

import numpy as np


def normal_from_pitch(pitch: float, roll: float = 0.0) -> np.ndarray:
    """(3,) unit road normal pointing down in the camera frame for a camera pitched by
    ``pitch`` (VISO2 convention, negative = nose down) and rolled by ``roll`` (rad)."""
    n = np.array([0.0, np.cos(-pitch), np.sin(-pitch)])
    c, s = np.cos(roll), np.sin(roll)
    return np.array([c * n[0] - s * n[1], s * n[0] + c * n[1], n[2]])


def pitch_of(normal: np.ndarray) -> float:
    """Pitch (VISO2 convention) of a downward road normal: -atan2(n_z, n_y)."""
    return float(-np.arctan2(normal[2], normal[1]))


def tilt_of(normal: np.ndarray) -> tuple[float, float]:
    """(pitch, roll) in rad of a downward unit road normal, the exact inverse of
    :func:`normal_from_pitch` (n = (-sin r cos p, cos r cos p, -sin p)); its pitch differs from
    :func:`pitch_of`'s by O(roll^2 pitch)."""
    n = np.asarray(normal, float)
    return float(-np.arctan2(n[2], np.hypot(n[0], n[1]))), float(np.arctan2(-n[0], n[1]))


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two unit vectors in degrees."""
    return float(np.degrees(np.arccos(np.clip(float(np.dot(a, b)), -1.0, 1.0))))


def tangent_basis(n0: np.ndarray) -> np.ndarray:
    """(3, 3) rows e_x, n0, e_z: an orthonormal frame whose second axis is the normal."""
    ex = np.array([1.0, 0.0, 0.0]) - n0[0] * n0
    ex /= np.linalg.norm(ex)
    ez = np.cross(ex, n0)
    if ez[2] < 0:
        ez = -ez
    return np.stack([ex, n0, ez])
