"""Time and memory of the dense map (``hybrid-vo bench map``): the whole map (both fusions and
the unfused cloud, as ``hybrid-vo map`` builds it) or each fusion alone (OctoMap occupancy,
Open3D TSDF). Depth, images and poses are loaded up front, so only the mapping is timed: frames/s
over the fusion loop (wall clock), the seconds per frame (median, 90th percentile), the process
RSS before the loop, after it and its peak (``ru_maxrss``, which includes the frames held in
memory), the map's own memory and the cost of extracting the map at the end."""
from __future__ import annotations

import resource
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.io.atomic import write_figure_atomic
from hybrid_vo.mapping.map_builder import MapBuilder, rss_bytes

FUSIONS = ("map", "octomap", "tsdf")


def parse_fusions(text: str) -> list[str]:
    """"map,octomap,tsdf" (any of them) -> the list; anything else is an InputError."""
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    if not kinds or any(k not in FUSIONS for k in kinds):
        raise InputError(f"--fusions takes map, octomap, tsdf; got {text!r}")
    return kinds


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far (MiB; Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def load_map_frames(seq, depth: str) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Every frame's (depth (H, W) m, image (H, W, 3), T_world_cam (4, 4)) with the ground-truth
    poses; depth: gt, sgbm or learned (no fallback)."""
    from hybrid_vo.frontend.depth_source import DepthSource
    from hybrid_vo.mapping.poses import resolve_poses

    poses = resolve_poses("gt", seq)
    depth_of = DepthSource(seq, depth, fallback="none")
    return [(depth_of(i), seq.image(i), poses[i]) for i in range(len(seq))]


def time_map_fusion(kind: str, frames: list, intr, cfg) -> dict:
    """Fuse ``frames`` into a map of ``kind`` ('map': everything the map command builds,
    'octomap' or 'tsdf' alone) with the MapConfig ``cfg``; its times, memory and sizes."""
    if kind != "map":
        cfg = replace(cfg, use_occupancy=kind == "octomap", use_tsdf=kind == "tsdf", keep_raw=False)
    rss0 = rss_bytes()
    b = MapBuilder(cfg)
    secs, mem, rss = [], [], []
    t_loop, cpu_loop = time.perf_counter(), time.process_time()
    for depth, rgb, T in frames:
        t0 = time.perf_counter()
        st = b.add_frame(depth, intr, T, rgb)
        secs.append(time.perf_counter() - t0)
        m = {"map": (st.occupancy_bytes or 0) + (st.tsdf_bytes or 0), "octomap": st.occupancy_bytes,
             "tsdf": st.tsdf_bytes}[kind]
        mem.append(np.nan if m is None else m)
        rss.append(st.rss)
    wall, cpu = time.perf_counter() - t_loop, time.process_time() - cpu_loop
    t0 = time.perf_counter()
    n_occ = len(b.occupancy_points()[0]) if kind in ("map", "octomap") else 0
    n_tsdf = len(b.tsdf_points()[0]) if kind in ("map", "tsdf") else 0
    t_extract = time.perf_counter() - t0
    s, occ = np.asarray(secs), b.occupancy
    window = {"tiles_finalised": getattr(occ, "n_finalised", 0), "tiles_reloaded": getattr(occ, "n_reloaded", 0),
              "live_tree_nodes": int(occ.tree.size())} if occ is not None else {}
    return {**window, "frames": len(s), "frames_per_s": len(s) / wall, "cpu_s_per_frame": cpu / len(s),
            "s_per_frame_median": float(np.median(s)), "s_per_frame_p90": float(np.percentile(s, 90)),
            "s_per_frame_mean": float(s.mean()), "map_mib_last": float(mem[-1]) / 2**20,
            "rss_mib_start": rss0 / 2**20, "rss_mib_last": rss[-1] / 2**20, "rss_mib_peak": peak_rss_mib(),
            "extract_s": t_extract, "occupied_voxels": int(n_occ), "tsdf_points": int(n_tsdf),
            "per_frame_s": s.tolist(), "per_frame_map_mib": (np.asarray(mem, float) / 2**20).tolist(),
            "per_frame_rss_mib": (np.asarray(rss) / 2**20).tolist()}


def format_map_fusion(kind: str, r: dict, size) -> str:
    """One line of :func:`time_map_fusion`'s result."""
    return (f"{kind:8s} {r['frames']} frames at {size[0]}x{size[1]}: {r['frames_per_s']:.2f} frames/s "
            f"({1000 * r['s_per_frame_median']:.1f} ms/frame median, {1000 * r['s_per_frame_p90']:.1f} p90, "
            f"CPU {1000 * r['cpu_s_per_frame']:.1f} ms/frame), map {r['map_mib_last']:.1f} MiB, "
            f"RSS {r['rss_mib_start']:.0f} -> {r['rss_mib_last']:.0f} MiB (peak {r['rss_mib_peak']:.0f}), "
            f"extraction {r['extract_s']:.2f} s, {r['occupied_voxels']} occupied voxels, "
            f"{r['tsdf_points']} TSDF points; octree tiles finalised {r.get('tiles_finalised', '-')}, "
            f"reloaded {r.get('tiles_reloaded', '-')}, live tree {r.get('live_tree_nodes', '-')} nodes")


def plot_map_bench(results: dict, path: Path, title: str) -> Path:
    """Milliseconds and MiB against the frame, per fusion, as a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for kind, r in results.items():
        axes[0].plot(1000 * np.asarray(r["per_frame_s"]), label=kind)
        m = np.asarray(r["per_frame_map_mib"])
        ok = np.isfinite(m)
        axes[1].plot(np.nonzero(ok)[0], m[ok], label=f"{kind} map")
        axes[1].plot(r["per_frame_rss_mib"], "--", label=f"{kind} process RSS")
    axes[0].set_ylabel("ms per frame")
    axes[1].set_ylabel("MiB")
    for ax in axes:
        ax.set_xlabel("frame")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    try:
        return write_figure_atomic(fig, path, dpi=100)
    finally:
        plt.close(fig)
