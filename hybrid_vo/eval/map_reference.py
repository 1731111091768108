"""What ``hybrid-vo eval map`` measures maps against and feeds them: the true geometry of a
synthetic world (points sampled on its static mesh; the ground-truth depth of every frame,
back-projected) and a learned-depth-like corruption of exact depth."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hybrid_vo.mapping.points import DepthFilter, frame_points


def learned_like_depth(depth: np.ndarray, rng: np.random.Generator, rel_noise: float = 0.03,
                       blur_px: int = 2, blob_share: float = 0.03) -> np.ndarray:
    """(H, W) metres: exact ``depth`` (H, W) metres corrupted the way monocular networks err:

    - smooth relative error (low-frequency field, std ``rel_noise``): depth off by a few percent
      over whole regions;
    - border blur: inverse depth box-filtered over (2 blur_px + 1) pixels, so pixels at object
      borders take depths between foreground and background ("flying pixels");
    - wrong regions: rectangles covering ``blob_share`` of the image predicted 15-50 % too near
      or too far, different in every frame.
    Invalid pixels (0) stay invalid.
    """
    import cv2

    H, W = depth.shape
    valid = depth > 0
    inv = np.where(valid, 1.0 / np.maximum(depth, 1e-6), 0.0).astype(np.float32)
    if blur_px > 0:
        k = 2 * blur_px + 1
        num = cv2.blur(inv, (k, k))
        den = cv2.blur(valid.astype(np.float32), (k, k))
        inv = np.where(valid, num / np.maximum(den, 1e-6), 0.0)
    field = cv2.resize(rng.standard_normal((max(2, H // 16), max(2, W // 16))).astype(np.float32), (W, H),
                       interpolation=cv2.INTER_CUBIC)
    d = np.where(valid, 1.0 / np.maximum(inv, 1e-6), 0.0) * (1.0 + rel_noise * field)
    area = 0
    while area < blob_share * H * W:
        h, w = rng.integers(4, max(5, H // 4)), rng.integers(4, max(5, W // 8))
        v, u = rng.integers(0, H - h), rng.integers(0, W - w)
        d[v:v + h, u:u + w] *= rng.choice([rng.uniform(0.5, 0.85), rng.uniform(1.15, 1.5)])
        area += h * w
    return np.where(valid, d, 0.0).astype(np.float32)


def reference_surface(seq, poses: np.ndarray, max_depth: float, stride: int = 1) -> np.ndarray:
    """(M, 3) world points: the ground-truth depth of every frame of ``seq`` back-projected
    densely along ``poses`` (N, 4, 4) T_world_cam, up to ``max_depth`` m (no edge filter)."""
    filt = DepthFilter(min_depth=0.1, max_depth=max_depth, max_rel_gradient=0, erode_px=0, stride=stride)
    pts = [frame_points(seq.depth(i), seq.intrinsics, poses[i], filt=filt).points for i in range(len(seq))]
    return np.concatenate(pts)


def _near_triangles(A: np.ndarray, B: np.ndarray, C: np.ndarray, centres: np.ndarray, radius: float):
    """The triangles (corners A, B, C, each (T, 3)) that can hold a point within ``radius`` m of
    a camera centre (K, 3): each triangle's bounding sphere against the nearest centre (the
    whole world of a long sequence holds ~10^9 samples)."""
    from scipy.spatial import cKDTree

    mid = (A + B + C) / 3.0
    rad = np.max([np.linalg.norm(X - mid, axis=1) for X in (A, B, C)], axis=0)
    dmid, _ = cKDTree(centres).query(mid, k=1)
    near = dmid <= radius + rad
    return A[near], B[near], C[near]


def world_surface_samples(root: Path, seq, spacing: float, radius: float,
                          rng: np.random.Generator, seed: int = 0) -> np.ndarray | None:
    """(M, 3) points sampled uniformly (about one per ``spacing``^2, m) on the synthetic world's
    static mesh, in the map's world frame (camera ``seq.camera`` at the clip's first frame),
    kept within ``radius`` m of a camera centre. None when the world cannot be rebuilt."""
    try:
        from hybrid_vo.io.poses import read_kitti_poses
        from hybrid_vo.synth.world import build_world
    except ImportError:
        return None
    pose_file = Path(root) / "poses" / f"{seq.name}.txt"
    if not pose_file.is_file():
        return None
    poses0 = read_kitti_poses(pose_file)
    mesh = build_world(poses0, seed=seed, moving_cars=0, seq=seq.name).static
    T_0c = seq.calib.T_cam0_cam(seq.camera)
    map_T_w0 = np.linalg.inv(poses0[int(seq.frame_ids[0])] @ T_0c)
    V = mesh.vertices @ map_T_w0[:3, :3].T + map_T_w0[:3, 3]
    from scipy.spatial import cKDTree

    centres = np.asarray(seq.poses)[:, :3, 3]
    A, B, C = _near_triangles(*(V[mesh.triangles[:, j]] for j in range(3)), centres, radius)
    area = 0.5 * np.linalg.norm(np.cross(B - A, C - A), axis=1)
    counts = rng.poisson(area / spacing ** 2)
    idx = np.repeat(np.arange(len(area)), counts)
    r1, r2 = rng.random(len(idx)), rng.random(len(idx))
    s1 = np.sqrt(r1)
    pts = (1 - s1)[:, None] * A[idx] + (s1 * (1 - r2))[:, None] * B[idx] + (s1 * r2)[:, None] * C[idx]
    d, _ = cKDTree(centres).query(pts, k=1)
    return pts[d <= radius]
