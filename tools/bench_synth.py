"""Benchmark the synthetic world: frames per second of rendering (both cameras, depth,
flow) and of the full export (plus PNG/NPY writes), median of several runs.

    python tools/bench_synth.py                       # 320x96 and 1241x376
    python tools/bench_synth.py --sizes 320x96 --runs 5 --frames 40

A "frame" is everything one exported frame needs: left and right colour + depth and the
left flow. Reports wall-clock and process-CPU frames/s (CPU time counts Embree's threads, so
on a machine shared with other jobs it is the steadier number) and the load average.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def bench_render(size, frames: int, runs: int, seq: str = "05", moving_cars: int = 5) -> dict:
    import numpy as np

    from hybrid_vo.synth.rig import T_cam0_cam, kitti_intrinsics
    from hybrid_vo.synth.render import Renderer
    from hybrid_vo.synth.trajectory import generate_trajectory
    from hybrid_vo.synth.world import build_world

    poses = generate_trajectory(seq, 600, seed=0)
    t0 = time.perf_counter()
    world = build_world(poses, seed=0, moving_cars=moving_cars, seq=seq)
    renderer = Renderer(world, kitti_intrinsics(size))
    setup_s = time.perf_counter() - t0
    T2, T3 = T_cam0_cam(2), T_cam0_cam(3)
    walls, cpus = [], []
    rng = np.random.default_rng(0)
    for _ in range(runs):
        start = int(rng.integers(0, len(poses) - frames - 1))
        w0, c0 = time.perf_counter(), time.process_time()
        for k in range(start, start + frames):
            renderer.render_views([(poses[k] @ T2, poses[k + 1] @ T2), (poses[k] @ T3, None)], k * 0.1)
        walls.append(frames / (time.perf_counter() - w0))
        cpus.append(frames / (time.process_time() - c0))
    return {"size": f"{size[0]}x{size[1]}", "render_fps_wall": statistics.median(walls),
            "render_fps_cpu": statistics.median(cpus), "runs": runs, "frames_per_run": frames,
            "world_setup_s": setup_s, "triangles": int(world.static.n_triangles)}


def bench_export(size, frames: int, workers: int) -> dict:
    from hybrid_vo.synth.export import export_sequence

    tmp = Path(tempfile.mkdtemp(prefix="bench_synth_"))
    try:
        w0, c0 = time.perf_counter(), time.process_time()
        export_sequence("05", tmp, n_frames=frames, size=size, progress=False, workers=workers)
        wall = time.perf_counter() - w0
        cpu = time.process_time() - c0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"size": f"{size[0]}x{size[1]}", "export_frames": frames, "workers": workers,
            "export_fps_wall": frames / wall, "export_s": wall, "main_process_cpu_s": cpu}


def write_preview(path: Path, size=(1241, 376), seq: str = "05", frame: int = 250, seed: int = 0) -> None:
    """Contact sheet of one frame: left, right, left depth (turbo, near = red), left flow
    (HSV wheel), moving-car mask, rendered with 5 moving cars."""
    import cv2
    import numpy as np

    from hybrid_vo.synth.rig import T_cam0_cam, kitti_intrinsics
    from hybrid_vo.synth.render import Renderer
    from hybrid_vo.synth.trajectory import generate_trajectory
    from hybrid_vo.synth.world import build_world

    poses = generate_trajectory(seq, frame + 2, seed=seed)
    world = build_world(poses, seed=seed, moving_cars=5, seq=seq)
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
    sheet = np.vstack([cv2.cvtColor(left.rgb, cv2.COLOR_RGB2BGR), cv2.cvtColor(right.rgb, cv2.COLOR_RGB2BGR),
                       depth_vis, flow_vis, mask_vis])
    cv2.imwrite(str(path), sheet)


def main(argv=None) -> int:
    from hybrid_vo.datasets.selection import parse_size

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="320x96,1241x376")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--frames", type=int, default=0, help="frames per run (default 40 small, 8 full size)")
    ap.add_argument("--export-frames", type=int, default=200, help="frames of the 320x96 export run (0: skip)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    ap.add_argument("--preview", type=Path, default=None, help="write a contact-sheet PNG of one full-size "
                    "frame (left, right, depth, flow, moving mask) and exit")
    args = ap.parse_args(argv)
    if args.preview:
        write_preview(args.preview)
        print(args.preview)
        return 0
    results = {"load_average_before": os.getloadavg(), "cpu_count": os.cpu_count(), "render": [], "export": []}
    for text in args.sizes.split(","):
        size = parse_size(text)
        frames = args.frames or (40 if size[0] * size[1] <= 320 * 96 * 2 else 8)
        r = bench_render(size, frames, args.runs)
        results["render"].append(r)
        print(f"render {r['size']:>9}: {r['render_fps_wall']:6.1f} frames/s wall, {r['render_fps_cpu']:6.1f} "
              f"frames/s of process CPU (median of {r['runs']} x {frames} frames; world "
              f"{r['triangles']} triangles built in {r['world_setup_s']:.1f} s)", flush=True)
    if args.export_frames:
        e = bench_export((320, 96), args.export_frames, args.workers)
        results["export"].append(e)
        print(f"export    320x96: {e['export_fps_wall']:6.1f} frames/s wall ({e['export_frames']} frames, "
              f"{e['workers']} workers, {e['export_s']:.1f} s incl. start-up)", flush=True)
    results["load_average_after"] = os.getloadavg()
    print(f"load average before/after: {results['load_average_before'][0]:.1f} / "
          f"{results['load_average_after'][0]:.1f} on {results['cpu_count']} CPUs")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
