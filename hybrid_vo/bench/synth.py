"""Speed of the synthetic world (``hybrid-vo bench synth``): frames/s of rendering (both
cameras, depth, flow: everything one exported frame needs) and of the whole export (with the
PNG/NPY writes). Wall-clock and process-CPU frames/s are both reported: CPU time counts
Embree's threads, so on a machine shared with other jobs it is the steadier number."""
from __future__ import annotations

import shutil
import statistics
import tempfile
import time
from pathlib import Path

from hybrid_vo.synth.export import export_sequence
from hybrid_vo.synth.render import Renderer
from hybrid_vo.synth.rig import T_cam0_cam, kitti_intrinsics
from hybrid_vo.synth.trajectory import generate_trajectory
from hybrid_vo.synth.world import build_world


def bench_render(size: tuple[int, int], frames: int, runs: int, seq: str = "05", moving_cars: int = 5) -> dict:
    """Median frames/s of ``runs`` runs of ``frames`` consecutive frames each (random starts on
    a 600-frame generated drive), and the world's build time and triangle count."""
    import numpy as np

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


def bench_export(size: tuple[int, int], frames: int, workers: int) -> dict:
    """Frames/s of exporting ``frames`` frames of world 05 into a temporary folder (start-up included)."""
    tmp = Path(tempfile.mkdtemp(prefix="bench_synth_"))
    try:
        w0, c0 = time.perf_counter(), time.process_time()
        export_sequence("05", tmp, n_frames=frames, size=size, progress=False, workers=workers)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"size": f"{size[0]}x{size[1]}", "export_frames": frames, "workers": workers,
            "export_fps_wall": frames / wall, "export_s": wall, "main_process_cpu_s": cpu}


def format_render(r: dict) -> str:
    """One line of :func:`bench_render`'s result."""
    return (f"render {r['size']:>9}: {r['render_fps_wall']:6.1f} frames/s wall, {r['render_fps_cpu']:6.1f} "
            f"frames/s of process CPU (median of {r['runs']} x {r['frames_per_run']} frames; world "
            f"{r['triangles']} triangles built in {r['world_setup_s']:.1f} s)")


def format_export(e: dict) -> str:
    """One line of :func:`bench_export`'s result."""
    return (f"export {e['size']:>9}: {e['export_fps_wall']:6.1f} frames/s wall ({e['export_frames']} frames, "
            f"{e['workers']} workers, {e['export_s']:.1f} s incl. start-up)")
