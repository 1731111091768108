"""A tiny analytic world for the baseline tests (imported as ``plane_world``): a textured road plane 1.7 m below the first
camera, two textured walls and a far facade, rendered by ray-plane intersection (numpy),
for a left camera and a right camera of a rectified stereo rig."""
from __future__ import annotations

import numpy as np
from scipy.ndimage import map_coordinates

from hybrid_vo.datasets.base import Sequence, StereoRig
from hybrid_vo.geometry.camera import Intrinsics

CAMERA_HEIGHT = 1.7
# planes n . X = h in world coordinates (x right, y down, z forward; world = first camera)
PLANES = [
    (np.array([0.0, 1.0, 0.0]), CAMERA_HEIGHT, (0, 2)),   # road, textured by (x, z)
    (np.array([-1.0, 0.0, 0.0]), 6.0, (2, 1)),            # left wall x = -6
    (np.array([1.0, 0.0, 0.0]), 7.0, (2, 1)),             # right wall x = +7
    (np.array([0.0, 0.0, 1.0]), 80.0, (0, 1)),            # facade at z = 80
]


class Texture:
    """Value noise on the plane coordinates (metres), a few octaves, smooth enough for LK."""

    def __init__(self, seed: int = 0, size: int = 512):
        rng = np.random.default_rng(seed)
        self.grids = [(rng.random((size, size)), cell, amp)
                      for cell, amp in ((0.15, 0.45), (0.5, 0.35), (2.0, 0.2))]

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        out = np.zeros_like(a)
        for grid, cell, amp in self.grids:
            out += amp * map_coordinates(grid, [a / cell, b / cell], order=1, mode="grid-wrap")
        return out


def render(T_world_cam: np.ndarray, intr: Intrinsics, texture: Texture, ss: int = 2) -> np.ndarray:
    """(H, W, 3) uint8 RGB view of the world, supersampled ss x ss."""
    w, h = intr.width, intr.height
    off = (np.arange(ss) + 0.5) / ss - 0.5
    uu = (np.arange(w)[:, None] + off[None, :]).ravel()
    vv = (np.arange(h)[:, None] + off[None, :]).ravel()
    U, V = np.meshgrid(uu, vv)
    rays = np.stack([(U - intr.cx) / intr.fx, (V - intr.cy) / intr.fy, np.ones_like(U)], -1)
    R, c = T_world_cam[:3, :3], T_world_cam[:3, 3]
    d = rays @ R.T
    best_t = np.full(U.shape, np.inf)
    val = np.full(U.shape, 0.5)
    for k, (n, off_h, (ia, ib)) in enumerate(PLANES):
        nd = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (off_h - n @ c) / nd
        hit = (t > 0) & (t < best_t) & np.isfinite(t)
        if not hit.any():
            continue
        P = c + d[hit] * t[hit, None]
        val[hit] = texture(P[:, ia] + 37.0 * k, P[:, ib])
        best_t[hit] = t[hit]
    val = val.reshape(h, ss, w, ss).mean(axis=(1, 3))
    img = np.clip(40 + 180 * val, 0, 255).astype(np.uint8)
    return np.repeat(img[..., None], 3, axis=2)


def pixel_depth(T_world_cam: np.ndarray, intr: Intrinsics, uv: np.ndarray) -> np.ndarray:
    """(N,) exact z-depth (m) of pixels uv (N, 2) of a camera at T_world_cam."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    rays = np.column_stack([(uv[:, 0] - intr.cx) / intr.fx, (uv[:, 1] - intr.cy) / intr.fy, np.ones(len(uv))])
    R, c = T_world_cam[:3, :3], T_world_cam[:3, 3]
    d = rays @ R.T
    best = np.full(len(uv), np.inf)
    for n, off_h, _ in PLANES:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (off_h - n @ c) / (d @ n)
        hit = (t > 0) & np.isfinite(t)
        best[hit] = np.minimum(best[hit], t[hit])
    return best  # rays have unit z: the ray parameter is the z-depth


class PlaneWorldSequence(Sequence):
    """Frames rendered on demand at ``poses`` (T_road_cam: camera in the road frame, whose
    y = 1.7 m plane is the road); optional right camera ``baseline`` m along +x.
    :attr:`poses` is the ground truth with world = the first camera, as the Sequence says."""

    def __init__(self, poses, intr, baseline=None, seed=0, blank=False):
        self.name = "synthetic-planes"
        self.camera = 2
        self.frame_ids = np.arange(len(poses))
        self.intrinsics = intr
        self.source = "synthetic"
        self._poses = np.asarray(poses, float)
        self._baseline = baseline
        self._tex = Texture(seed)
        self._blank = blank
        self._cache = {}

    def _view(self, i, right):
        key = (i, right)
        if key not in self._cache:
            T = self._poses[i].copy()
            if right:
                T = T @ np.array([[1, 0, 0, self._baseline], [0, 1, 0, 0], [0, 0, 1, 0],
                                  [0, 0, 0, 1.0]])
            img = render(T, self.intrinsics, self._tex)
            if self._blank:
                img = np.zeros_like(img)
            self._cache[key] = img
        return self._cache[key]

    def image(self, i):
        return self._view(i, False)

    def right_image(self, i):
        return None if self._baseline is None else self._view(i, True)

    @property
    def stereo(self):
        return None if self._baseline is None else StereoRig(self._baseline, 3)

    @property
    def poses(self):
        from hybrid_vo.geometry.se3 import invert

        return invert(self._poses[0]) @ self._poses


def kitti_like_intrinsics(width: int = 480, height: int = 146) -> Intrinsics:
    return Intrinsics(718.856, 718.856, 607.19, 185.22, 1241, 376).scaled(width, height)


def forward_poses(n: int, step: float = 1.0, yaw_per_frame: float = 0.0,
                  pitch: float = -0.03) -> np.ndarray:
    """(n, 4, 4) T_road_cam: straight (or gently turning) forward motion of ``step`` metres
    per frame at camera height 1.7 m, the camera pitched by ``pitch`` rad in VISO2's
    convention (negative = looking down: the road normal in the camera is
    (0, cos(-pitch), sin(-pitch)))."""
    from hybrid_vo.geometry.se3 import accumulate, make_pose, rot_x, rot_y

    rel = make_pose(rot_y(yaw_per_frame), [0.0, 0.0, step])
    body = accumulate(np.repeat(rel[None], n - 1, axis=0))
    return body @ make_pose(rot_x(pitch), np.zeros(3))
