"""Preview images of a map: a bird's-eye view coloured by height and a perspective view from a
virtual camera above and behind the start, both with the trajectory drawn in.

Rendering is a plain numpy z-buffer point splat (Open3D's offscreen renderer needs a display or
EGL, which headless machines often lack). Frames as in KITTI: x right, y down, z forward, so the
height above the first camera is -y.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hybrid_vo.geometry.camera import Intrinsics, project
from hybrid_vo.io.atomic import write_figure_atomic


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """T_world_cam of a camera at ``eye`` looking at ``target`` (x right, y down, z forward),
    with ``up`` (world direction) pointing to the top of the image."""
    eye, target, up = (np.asarray(a, float) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(-up, z)  # right = down x forward
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def splat(points: np.ndarray, colors: np.ndarray, T_world_cam: np.ndarray, intr: Intrinsics,
          point_px: int = 2, background=(255, 255, 255)) -> np.ndarray:
    """Render coloured points (N, 3) world, colours (N, 3) uint8, as squares of ``point_px``
    pixels with a z-buffer (nearest point wins). Returns (H, W, 3) uint8."""
    H, W = intr.height, intr.width
    img = np.empty((H, W, 3), np.uint8)
    img[:] = np.asarray(background, np.uint8)
    if len(points) == 0:
        return img
    T_cw = np.linalg.inv(T_world_cam)
    pc = points @ T_cw[:3, :3].T + T_cw[:3, 3]
    uv, z = project(pc, intr)
    ok = z > 0.1
    uv, z, col = uv[ok], z[ok], colors[ok]
    u = np.round(uv[:, 0]).astype(np.int64)
    v = np.round(uv[:, 1]).astype(np.int64)
    zbuf = np.full(H * W, np.inf)
    idx_img = np.full(H * W, -1, np.int64)
    r = max(1, int(point_px))
    for du in range(-(r // 2), r - r // 2):
        for dv in range(-(r // 2), r - r // 2):
            uu, vv = u + du, v + dv
            inside = (uu >= 0) & (uu < W) & (vv >= 0) & (vv < H)
            lin = vv[inside] * W + uu[inside]
            zz = z[inside]
            ids = np.nonzero(inside)[0]
            order = np.argsort(-zz)  # far first, near last: near overwrites
            lin, zz, ids = lin[order], zz[order], ids[order]
            closer = zz < zbuf[lin]
            # among duplicates in one pass the last (nearest) write wins
            zbuf[lin[closer]] = zz[closer]
            idx_img[lin[closer]] = ids[closer]
    hit = idx_img >= 0
    flat = img.reshape(-1, 3)
    flat[hit] = col[idx_img[hit]]
    return img


def top_view(points: np.ndarray, cell: float, values: np.ndarray, bounds=None) -> tuple[np.ndarray, tuple]:
    """Bird's-eye raster over (x, z): per cell the value of the highest point (smallest y).
    Returns (rows, cols) float image (NaN = empty; row 0 = largest z) and the extent
    (x_min, x_max, z_min, z_max) for matplotlib."""
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    if bounds is None:
        bounds = (x.min(), x.max(), z.min(), z.max())
    x0, x1, z0, z1 = bounds
    nc = max(1, int(np.ceil((x1 - x0) / cell)))
    nr = max(1, int(np.ceil((z1 - z0) / cell)))
    c = np.clip(((x - x0) / cell).astype(np.int64), 0, nc - 1)
    r = np.clip(((z1 - z) / cell).astype(np.int64), 0, nr - 1)
    order = np.argsort(-y)  # lowest first, highest written last wins
    grid = np.full(nr * nc, np.nan)
    grid[(r * nc + c)[order]] = values[order]
    return grid.reshape(nr, nc), (x0, x0 + nc * cell, z1 - nr * cell, z1)


def perspective_camera(poses: np.ndarray, back: float = 12.0, up: float = 7.0, ahead: float = 18.0
                       ) -> np.ndarray:
    """A virtual camera ``back`` m behind and ``up`` m above the first pose, looking at the
    point ``ahead`` m in front of it (in the first camera's axes)."""
    T0 = np.asarray(poses[0], float)
    R0, c0 = T0[:3, :3], T0[:3, 3]
    eye = c0 + R0 @ np.array([0.0, -up, -back])
    target = c0 + R0 @ np.array([0.0, 0.0, ahead])
    return look_at(eye, target, R0 @ np.array([0.0, -1.0, 0.0]))


def fit_intrinsics(points: np.ndarray, T_world_cam: np.ndarray, width: int, height: int,
                   margin: float = 0.92) -> Intrinsics:
    """Square-pixel intrinsics that frame the 1st..99th percentile of the points seen from
    ``T_world_cam`` (in front of it) in a ``width`` x ``height`` image."""
    T_cw = np.linalg.inv(T_world_cam)
    pc = points @ T_cw[:3, :3].T + T_cw[:3, 3] if len(points) else np.zeros((0, 3))
    pc = pc[pc[:, 2] > 0.5]
    if len(pc) < 10:
        return Intrinsics(0.5 * width, 0.5 * width, (width - 1) / 2, (height - 1) / 2, width, height)
    x, y = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    (x0, x1), (y0, y1) = np.percentile(x, [1, 99]), np.percentile(y, [1, 99])
    f = margin * min(width / max(x1 - x0, 1e-3), height / max(y1 - y0, 1e-3))
    return Intrinsics(f, f, (width - 1) / 2 - f * (x0 + x1) / 2, (height - 1) / 2 - f * (y0 + y1) / 2,
                      width, height)


def save_preview(path: str | Path, points: np.ndarray, colors: np.ndarray, poses: np.ndarray,
                 title: str = "", max_points: int = 400_000, seed: int = 0) -> Path:
    """Write a PNG with a bird's-eye view (colour = height above the first camera) and a
    perspective view (point colours) of the map, with the camera trajectory."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pts = np.asarray(points, float).reshape(-1, 3)
    cols = np.asarray(colors, np.uint8).reshape(-1, 3)
    if len(pts) > max_points:
        keep = np.random.default_rng(seed).choice(len(pts), max_points, replace=False)
        pts, cols = pts[keep], cols[keep]
    centres = np.asarray(poses, float)[:, :3, 3]
    fig, axes = plt.subplots(1, 2, figsize=(15, 6.6), gridspec_kw={"width_ratios": [1, 1.6]})
    ax = axes[0]
    if len(pts):
        height = -pts[:, 1]
        lo, hi = np.percentile(height, [2, 98])
        span = max(np.ptp(pts[:, 0]), np.ptp(pts[:, 2]), 1.0)
        cell = max(span / 400.0, 0.05)
        grid, ext = top_view(pts, cell, height)
        im = ax.imshow(grid, extent=ext, cmap="viridis", vmin=lo, vmax=hi, interpolation="nearest")
        fig.colorbar(im, ax=ax, fraction=0.04, label="height above first camera (m)")
    ax.plot(centres[:, 0], centres[:, 2], "r-", lw=1.5, label="camera path")
    ax.plot(centres[:1, 0], centres[:1, 2], "r^", ms=7)
    ax.set_xlabel("x (m, right)")
    ax.set_ylabel("z (m, forward)")
    ax.set_title("top view")
    ax.set_aspect("equal")
    ax.legend(loc="lower right", fontsize=8)
    ax = axes[1]
    T_view = perspective_camera(poses)
    vintr = fit_intrinsics(pts, T_view, 960, 480)
    img = splat(pts, cols, T_view, vintr, point_px=3, background=(235, 235, 240))
    ax.imshow(img)
    uv, z = project((centres - T_view[:3, 3]) @ T_view[:3, :3], vintr)
    ok = z > 0.1
    ax.plot(uv[ok, 0], uv[ok, 1], "r-", lw=1.5)
    ax.set_xlim(0, vintr.width)
    ax.set_ylim(vintr.height, 0)
    ax.set_axis_off()
    ax.set_title("perspective (from above and behind the start)")
    fig.suptitle(title or f"{len(points)} map points, {len(poses)} frames")
    fig.tight_layout()
    write_figure_atomic(fig, path, dpi=100)
    plt.close(fig)
    return path
