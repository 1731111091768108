"""A contact sheet of one rendered frame, to see what the synthetic world gives the pipeline."""
from __future__ import annotations

import numpy as np

from hybrid_vo.synth.render import Renderer
from hybrid_vo.synth.rig import T_cam0_cam, kitti_intrinsics
from hybrid_vo.synth.trajectory import generate_trajectory
from hybrid_vo.synth.world import build_world


def render_contact_sheet(size=(1241, 376), seq: str = "05", frame: int = 250, seed: int = 0,
                         moving_cars: int = 5) -> np.ndarray:
    """One frame of the generated drive ``seq`` stacked top to bottom: left and right colour,
    left inverse depth (turbo, near = red, nothing rendered = black), left flow (HSV wheel:
    hue = direction, value = magnitude up to its 99th percentile) and the moving-car mask (red)
    -> (5 H, W, 3) uint8 BGR, ready for cv2.imwrite."""
    import cv2

    poses = generate_trajectory(seq, frame + 2, seed=seed)
    world = build_world(poses, seed=seed, moving_cars=moving_cars, seq=seq)
    r = Renderer(world, kitti_intrinsics(size))
    T2, T3 = T_cam0_cam(2), T_cam0_cam(3)
    left, right = r.render_views([(poses[frame] @ T2, poses[frame + 1] @ T2), (poses[frame] @ T3, None)],
                                 frame * 0.1)
    inv = np.where(left.depth > 0, 1.0 / np.maximum(left.depth, 1e-3), 0)
    depth_vis = cv2.applyColorMap(np.clip(inv / 0.5 * 255, 0, 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    depth_vis[left.depth == 0] = 0
    mag, ang = cv2.cartToPolar(left.flow[..., 0], left.flow[..., 1])
    hsv = np.zeros(left.rgb.shape, np.uint8)
    hsv[..., 0] = (ang * 90 / np.pi).astype(np.uint8)
    hsv[..., 1] = 255
    hsv[..., 2] = np.clip(mag / max(np.percentile(mag, 99), 2.0) * 255, 0, 255).astype(np.uint8)
    flow_vis = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    mask_vis = cv2.cvtColor(left.rgb, cv2.COLOR_RGB2BGR) // 2
    mask_vis[left.moving] = (0, 0, 255)
    return np.vstack([cv2.cvtColor(left.rgb, cv2.COLOR_RGB2BGR), cv2.cvtColor(right.rgb, cv2.COLOR_RGB2BGR),
                      depth_vis, flow_vis, mask_vis])
