"""A tiny analytic street world rendered by ray casting, as a :class:`Sequence` for pipeline
and compare tests (no tests here: imported by tests/test_pipeline.py and
tests/cli/test_compare.py).

Ground plane y = +1.65 m (camera frame y down), facades at x = +-7 m up to 8 m, sky beyond;
textures are a fixed random texture sampled in world coordinates, so flow, stereo and KLT all
lock on. Ground-truth depth and poses are exact.
"""
from __future__ import annotations

import cv2
import numpy as np

from hybrid_vo.datasets.base import Sequence, StereoRig
from hybrid_vo.geometry.camera import Intrinsics
from hybrid_vo.geometry.se3 import make_pose, rot_y

CAM_H, HALF_W, WALL_TOP, FAR = 1.65, 7.0, -8.0, 80.0


def _texture(seed: int = 0, n: int = 512) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.zeros((n, n), np.float32)
    for s, a in ((4, 0.5), (16, 0.3), (64, 0.2)):
        small = rng.random((n // s + 1, n // s + 1)).astype(np.float32)
        t += a * cv2.resize(small, (n, n), interpolation=cv2.INTER_CUBIC)[:n, :n]
    t = (t - t.min()) / (t.max() - t.min())
    return (40 + 180 * t).astype(np.float32)


def street_trajectory(n: int, speed: float = 1.0, stop: tuple[int, int] | None = None,
                      seed: int = 0) -> np.ndarray:
    """(n, 4, 4) poses driving along +z with a gentle weave (yaw < 3 deg); frames in
    ``stop`` = (a, b) stand still."""
    rng = np.random.default_rng(seed)
    poses = np.empty((n, 4, 4))
    z, x = 0.0, 0.0
    phase = rng.uniform(0, 2 * np.pi)
    for k in range(n):
        if k > 0 and not (stop and stop[0] <= k < stop[1]):
            z += speed
        yaw = 0.05 * np.sin(0.08 * z + phase)
        x = 1.0 * np.sin(0.04 * z + phase)
        poses[k] = make_pose(rot_y(yaw), [x, 0.0, z])
    return poses


class StreetSequence(Sequence):
    """Analytic street world; ``image`` renders on demand (RGB uint8)."""

    def __init__(self, n: int = 20, size=(320, 96), speed: float = 1.0, stop=None, seed: int = 0,
                 name: str = "90", source: str = "synthetic"):
        W, H = size
        s = W / 1241.0
        self.intrinsics = Intrinsics(718.856 * s, 718.856 * H / 376.0, (607.19 + 0.5) * s - 0.5,
                                     (185.2 + 0.5) * H / 376.0 - 0.5, W, H)
        self.name, self.camera, self.source = name, 2, source
        self.frame_ids = np.arange(n)
        self._poses = street_trajectory(n, speed, stop, seed)
        self._tex = _texture(seed)
        self._cache: dict = {}

    @property
    def poses(self):
        return self._poses

    @property
    def times(self):
        return 0.1 * self.frame_ids.astype(float)

    @property
    def stereo(self):
        return StereoRig(0.54, 3)

    def _render(self, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        intr = self.intrinsics
        u, v = np.meshgrid(np.arange(intr.width, dtype=float), np.arange(intr.height, dtype=float))
        d_cam = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1)
        d = d_cam @ T[:3, :3].T
        c = T[:3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            tg = np.where(d[..., 1] > 1e-9, (CAM_H - c[1]) / d[..., 1], np.inf)
            tl = np.where(d[..., 0] < -1e-9, (-HALF_W - c[0]) / d[..., 0], np.inf)
            tr = np.where(d[..., 0] > 1e-9, (HALF_W - c[0]) / d[..., 0], np.inf)
        tw = np.minimum(tl, tr)
        P_w = c + tw[..., None] * d
        tw = np.where(P_w[..., 1] > WALL_TOP, tw, np.inf)
        t = np.minimum(tg, tw)
        P = c + np.where(np.isfinite(t), t, 0.0)[..., None] * d
        ground = tg <= tw
        a = np.where(ground, P[..., 0], P[..., 2])
        b = np.where(ground, P[..., 2], P[..., 1])
        texel = 0.04
        mx = np.mod(a / texel + np.where(ground, 0.0, 150.0), 512).astype(np.float32)
        my = np.mod(b / texel, 512).astype(np.float32)
        img = cv2.remap(self._tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
        img = np.where(ground, 0.8 * img, img)
        depth = np.where(np.isfinite(t) & (t < FAR), t, 0.0)  # z-depth: d_cam has z = 1
        img = np.where(depth > 0, img, 200.0)  # sky
        rgb = np.clip(np.stack([img, 0.95 * img, 0.9 * img], -1), 0, 255).astype(np.uint8)
        return rgb, depth.astype(np.float32)

    def _frame(self, i: int, right: bool = False):
        key = (i, right)
        if key not in self._cache:
            T = self._poses[i].copy()
            if right:
                T = T @ make_pose(np.eye(3), [0.54, 0.0, 0.0])
            self._cache[key] = self._render(T)
        return self._cache[key]

    def image(self, i: int) -> np.ndarray:
        return self._frame(i)[0]

    def right_image(self, i: int) -> np.ndarray:
        return self._frame(i, True)[0]

    def depth(self, i: int) -> np.ndarray:
        return self._frame(i)[1]
