"""Rendering a synthetic world's frames into its folder, in worker processes: each builds the
world and its renderer once, then renders and writes the frames it is given (both cameras'
images and depth, the flow, the moving-object masks), every file atomically."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.io.depth_flow import MAX_DEPTH_PNG, write_depth_png, write_flow
from hybrid_vo.synth.render import Renderer
from hybrid_vo.synth.rig import T_cam0_cam, kitti_intrinsics
from hybrid_vo.synth.world import build_world


def write_png(path: Path, img: np.ndarray) -> None:
    import cv2

    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.png")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(tmp), img, [cv2.IMWRITE_PNG_COMPRESSION, 1]):
        raise InputError("could not write image", path)
    os.replace(tmp, path)


def worker_count(n_todo: int, size, workers: int | None) -> int:
    """Processes to render with: ``workers``, else $HYBRID_VO_SYNTH_WORKERS, else up to 2
    when the job is big enough to pay for starting them (a few seconds each)."""
    if workers is None:
        env = os.environ.get("HYBRID_VO_SYNTH_WORKERS")
        if env:
            try:
                workers = int(env)
            except ValueError:
                raise InputError(f"HYBRID_VO_SYNTH_WORKERS must be an integer, got {env!r}") from None
        else:
            cost = n_todo * size[0] * size[1]
            workers = min(2, os.cpu_count() or 1) if cost > 300 * 320 * 96 else 1
    return max(1, min(int(workers), n_todo))


class FrameWriter:
    """Paths of one frame's files and whether they are all there."""

    def __init__(self, seq_dir: Path, n: int, with_mask: bool, right_flow: bool = False):
        self.n = n
        names = ["image_2", "image_3", "depth_2", "depth_3", "flow_2"] + (["mask_2", "mask_3"] if with_mask else []) \
            + (["flow_3"] if right_flow else [])
        self.dirs = {d: seq_dir / d for d in names}
        for d in self.dirs.values():
            d.mkdir(exist_ok=True)

    def files(self, k: int) -> dict:
        f = {d: self.dirs[d] / f"{k:06d}.png" for d in ("image_2", "image_3", "depth_2", "depth_3")}
        for d in ("flow_2", "flow_3"):
            if k + 1 < self.n and d in self.dirs:
                f[d] = self.dirs[d] / f"{k:06d}.npy"
        for d in ("mask_2", "mask_3"):
            if d in self.dirs:
                f[d] = self.dirs[d] / f"{k:06d}.png"
        return f

    def done(self, k: int) -> bool:
        return all(p.is_file() for p in self.files(k).values())


_STATE: dict = {}


_LAST_WORLD: dict = {}  # (seq, seed, cars, trajectory sha256, frames) -> World, the last one built


def _storable(depth: np.ndarray) -> np.ndarray:
    """Depth the PNG format can hold: beyond 255.99 m (road straight to the horizon) is marked
    invalid (0) rather than clipped to a wrong value."""
    return np.where(depth < MAX_DEPTH_PNG, depth, 0.0).astype(np.float32)


def worker_init(job: dict) -> None:
    """Build the world and renderer once per process."""
    key = job["world_key"]
    world = _LAST_WORLD.get(key)
    if world is None:
        world = build_world(job["poses0"], seed=job["seed"], moving_cars=job["cars"], seq=job["seq"])
        _LAST_WORLD.clear()  # one world kept per process, for the next clip of it
        _LAST_WORLD[key] = world
    _STATE.clear()
    _STATE.update(job=job, renderer=Renderer(world, kitti_intrinsics(job["size"]), supersample=job["supersample"]),
                  writer=FrameWriter(job["seq_dir"], job["n"], job["cars"] > 0, job["right_flow"]))


def worker_render(frames: list) -> int:
    """Render and write the given frames (both cameras, depth, flow, mask); returns the count."""
    poses0, renderer, writer = _STATE["job"]["poses0"], _STATE["renderer"], _STATE["writer"]
    n = writer.n  # frames of the folder: frame n-1 has no flow even where the world goes on
    T2, T3 = T_cam0_cam(2), T_cam0_cam(3)
    for k in frames:
        f = writer.files(k)
        t = k * 0.1
        nxt2 = poses0[k + 1] @ T2 if k + 1 < n else None
        nxt3 = poses0[k + 1] @ T3 if k + 1 < n and "flow_3" in f else None
        left, right = renderer.render_views([(poses0[k] @ T2, nxt2), (poses0[k] @ T3, nxt3)], t, t + 0.1)
        write_depth_png(f["depth_2"], _storable(left.depth))
        write_depth_png(f["depth_3"], _storable(right.depth))
        if "flow_2" in f:
            write_flow(f["flow_2"], left.flow)
        if "flow_3" in f:
            write_flow(f["flow_3"], right.flow)
        if "mask_2" in f:
            write_png(f["mask_2"], (left.moving * 255).astype(np.uint8))
            write_png(f["mask_3"], (right.moving * 255).astype(np.uint8))
        write_png(f["image_3"], right.rgb)
        write_png(f["image_2"], left.rgb)
    return len(frames)
