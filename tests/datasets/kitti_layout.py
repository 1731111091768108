"""Writes tiny KITTI odometry layouts (images, calib, times, poses, extras) and KITTI raw
drives for the tests."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from hybrid_vo.io.poses import write_kitti_poses
from hybrid_vo.geometry.se3 import make_pose, rot_y

FX, CX, CY = 50.0, 39.5, 23.5
BASELINE = 0.5
T2X = 0.06  # camera 2 sits 6 cm left of camera 0, like KITTI


def projection(tx: float) -> np.ndarray:
    """P = K [I | (tx, 0, 0)]."""
    return np.array([[FX, 0, CX, FX * tx], [0, FX, CY, 0], [0, 0, 1, 0]])


def calib_text(tr_key: str = "Tr") -> str:
    Ps = [projection(0.0), projection(-BASELINE), projection(T2X), projection(T2X - BASELINE)]
    lines = [f"P{c}: " + " ".join(f"{v:.12e}" for v in P.ravel()) for c, P in enumerate(Ps)]
    Tr = np.hstack([np.eye(3), [[0.0], [0.0], [-0.3]]])
    lines.append(f"{tr_key}: " + " ".join(f"{v:.12e}" for v in Tr.ravel()))
    return "\n".join(lines) + "\n"


def gt_poses(n: int) -> np.ndarray:
    """Camera-0 ground truth: driving forward 1 m per frame while turning 2 deg per frame."""
    return np.stack([make_pose(rot_y(np.deg2rad(2.0 * k)), [0.3 * k, 0.0, 1.0 * k]) for k in range(n)])


def make_kitti(root: Path, seq: str = "04", n: int = 12, present=range(2, 10), size=(80, 48),
               cameras=(0, 1, 2, 3), extras: bool = True) -> Path:
    d = root / "sequences" / seq
    rng = np.random.default_rng(0)
    W, H = size
    for c in cameras:
        (d / f"image_{c}").mkdir(parents=True, exist_ok=True)
        for f in (range(n) if c in (0, 1) else present):
            if c in (0, 1):
                img = rng.integers(0, 255, (H, W), dtype=np.uint8)
            else:
                img = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
            cv2.imwrite(str(d / f"image_{c}" / f"{f:06d}.png"), img)
    (d / "calib.txt").write_text(calib_text())
    (d / "times.txt").write_text("".join(f"{0.1 * k:.6e}\n" for k in range(n)))
    write_kitti_poses(root / "poses" / f"{seq}.txt", gt_poses(n))
    if extras:
        from hybrid_vo.io.depth_flow import write_depth_png, write_flow

        for f in present:
            depth = np.full((H, W), 10.0 + f)
            depth[:, : W // 2] = 5.0
            write_depth_png(d / "depth_2" / f"{f:06d}.png", depth)
            flow = np.zeros((H, W, 2), np.float32)
            flow[..., 0], flow[..., 1] = 4.0, -2.0
            write_flow(d / "flow_2" / f"{f:06d}.npy", flow)
    return root


RAW_DATE = "2011_09_26"


def make_kitti_raw(root, n=6, size=(64, 32)):
    """A raw date folder ROOT/2011_09_26 with drive 0007 (grey stereo, random images); returns
    the date folder."""
    date = root / RAW_DATE
    drive = date / f"{RAW_DATE}_drive_0007_sync"
    W, H = size
    P0 = "50 0 31.5 0 0 50 15.5 0 0 0 1 0"
    P1 = "50 0 31.5 -27 0 50 15.5 0 0 0 1 0"
    date.mkdir(parents=True)
    (date / "calib_cam_to_cam.txt").write_text(
        "calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.95e-02\n"
        f"S_rect_00: {W} {H}\nR_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_00: {P0}\n"
        f"S_rect_01: {W} {H}\nR_rect_01: 1 0 0 0 1 0 0 0 1\nP_rect_01: {P1}\n")
    (date / "calib_velo_to_cam.txt").write_text("calib_time: x\nR: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\n")
    rng = np.random.default_rng(0)
    for c in (0, 1):
        d = drive / f"image_{c:02d}" / "data"
        d.mkdir(parents=True)
        for f in range(n):
            cv2.imwrite(str(d / f"{f:010d}.png"), rng.integers(0, 255, (H, W), dtype=np.uint8))
        (drive / f"image_{c:02d}" / "timestamps.txt").write_text(
            "".join(f"{RAW_DATE.replace('_', '-')} 13:02:{25 + 0.1 * f:012.9f}\n" for f in range(n)))
    return date
