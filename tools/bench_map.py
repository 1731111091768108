"""Time and memory of the dense map: the whole map (both fusions and the unfused cloud, as
``hybrid-vo map`` builds it) or each fusion alone (OctoMap occupancy, Open3D TSDF).

Depth, images and poses are loaded up front, so only the mapping is timed. Reports frames/s
over the fusion loop (wall clock), the per-frame seconds (median, 90th percentile), the
process RSS before the loop, after it, and its peak (``ru_maxrss``, which includes the frames
held in memory), the map's own memory, and the cost of extracting the map at the end.
Default: the synthetic world at 320x96 with its ground-truth depth.

    .venv/bin/python tools/bench_map.py --seq 07 --frames 0:500 --out runs/bench_map
    .venv/bin/python tools/bench_map.py --seq 07 --frames 0:60 --fusions octomap,tsdf --out runs/bench_map
    .venv/bin/python tools/bench_map.py --seq 00 --root ../shared/data/kitti --depth sgbm --out runs/bench_map_kitti

The script imports ``hybrid_vo`` from PYTHONPATH when that finds one (so an older checkout
can be measured: ``PYTHONPATH=/tmp/map_before``), else from this repository.

Writes OUT/bench_map.json and OUT/bench_map.png (seconds and memory against the frame).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import resource
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

if importlib.util.find_spec("hybrid_vo") is None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hybrid_vo.errors import InputError  # noqa: E402


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far (MiB; Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run_fusion(kind: str, frames: list, intr, cfg) -> dict:
    """kind: 'map' (everything the map command builds), 'octomap' or 'tsdf' alone."""
    from hybrid_vo.mapping.map_builder import MapBuilder, rss_bytes

    if kind != "map":
        cfg = replace(cfg, use_occupancy=kind == "octomap", use_tsdf=kind == "tsdf", keep_raw=False)
    rss0 = rss_bytes()
    b = MapBuilder(cfg)
    secs, mem, rss = [], [], []
    t_loop = time.perf_counter()
    cpu_loop = time.process_time()
    for depth, rgb, T in frames:
        t0 = time.perf_counter()
        st = b.add_frame(depth, intr, T, rgb)
        secs.append(time.perf_counter() - t0)
        m = {"map": (st.occupancy_bytes or 0) + (st.tsdf_bytes or 0), "octomap": st.occupancy_bytes,
             "tsdf": st.tsdf_bytes}[kind]
        mem.append(np.nan if m is None else m)
        rss.append(st.rss)
    wall = time.perf_counter() - t_loop
    cpu = time.process_time() - cpu_loop
    t0 = time.perf_counter()
    n_occ = len(b.occupancy_points()[0]) if kind in ("map", "octomap") else 0
    n_tsdf = len(b.tsdf_points()[0]) if kind in ("map", "tsdf") else 0
    t_extract = time.perf_counter() - t0
    s = np.asarray(secs)
    occ = b.occupancy
    window = {"tiles_finalised": getattr(occ, "n_finalised", 0), "tiles_reloaded": getattr(occ, "n_reloaded", 0),
              "live_tree_nodes": int(occ.tree.size())} if occ is not None else {}
    return {**window, "frames": len(s), "frames_per_s": len(s) / wall, "cpu_s_per_frame": cpu / len(s),
            "s_per_frame_median": float(np.median(s)), "s_per_frame_p90": float(np.percentile(s, 90)),
            "s_per_frame_mean": float(s.mean()), "map_mib_last": float(mem[-1]) / 2**20,
            "rss_mib_start": rss0 / 2**20, "rss_mib_last": rss[-1] / 2**20, "rss_mib_peak": peak_rss_mib(),
            "extract_s": t_extract, "occupied_voxels": int(n_occ), "tsdf_points": int(n_tsdf),
            "per_frame_s": s.tolist(), "per_frame_map_mib": (np.asarray(mem, float) / 2**20).tolist(),
            "per_frame_rss_mib": (np.asarray(rss) / 2**20).tolist()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seq", default="07")
    ap.add_argument("--root", default=None, help="KITTI root (default: the synthetic world)")
    ap.add_argument("--frames", default="0:100")
    ap.add_argument("--size", default="320x96")
    ap.add_argument("--depth", default="gt", choices=["gt", "sgbm", "learned"])
    ap.add_argument("--resolution", type=float, default=0.2)
    ap.add_argument("--voxel", type=float, default=0.15)
    ap.add_argument("--max-depth", type=float, default=40.0)
    ap.add_argument("--fusions", default="map",
                    help="comma-separated: map (the whole map, as `hybrid-vo map`), octomap, tsdf (each alone)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)

    import hybrid_vo
    from hybrid_vo.datasets.selection import parse_frames, parse_size
    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.mapping.map_builder import MapConfig
    from hybrid_vo.mapping.occupancy import OccupancyConfig
    from hybrid_vo.mapping.points import DepthFilter
    from hybrid_vo.mapping.tsdf import TSDFConfig

    kinds = [k.strip() for k in args.fusions.split(",") if k.strip()]
    bad = [k for k in kinds if k not in ("map", "octomap", "tsdf")]
    if bad or not kinds:
        raise InputError(f"--fusions takes map, octomap, tsdf; got {args.fusions!r}")
    print(f"hybrid_vo from {Path(hybrid_vo.__file__).parent}", file=sys.stderr)
    fr = parse_frames(args.frames)
    size = parse_size(args.size)
    seq = open_sequence(args.seq, root=args.root, frames=fr, size=size, root_only=True)
    source = seq.source
    from hybrid_vo.frontend.depth_source import DepthSource
    from hybrid_vo.mapping.poses import resolve_poses

    poses = resolve_poses("gt", seq)
    depth_of = DepthSource(seq, args.depth, fallback="none")
    frames = [(depth_of(i), seq.image(i), poses[i]) for i in range(len(seq))]
    cfg = MapConfig(filter=DepthFilter(max_depth=args.max_depth), occupancy=OccupancyConfig(resolution=args.resolution),
                    tsdf=TSDFConfig(voxel_size=args.voxel, depth_max=args.max_depth))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res = {}
    for kind in kinds:
        res[kind] = run_fusion(kind, frames, seq.intrinsics, cfg)
        r = res[kind]
        print(f"{kind:8s} {r['frames']} frames at {size[0]}x{size[1]}: {r['frames_per_s']:.2f} frames/s "
              f"({1000 * r['s_per_frame_median']:.1f} ms/frame median, {1000 * r['s_per_frame_p90']:.1f} p90, "
              f"CPU {1000 * r['cpu_s_per_frame']:.1f} ms/frame), map {r['map_mib_last']:.1f} MiB, "
              f"RSS {r['rss_mib_start']:.0f} -> {r['rss_mib_last']:.0f} MiB (peak {r['rss_mib_peak']:.0f}), "
              f"extraction {r['extract_s']:.2f} s, {r['occupied_voxels']} occupied voxels, "
              f"{r['tsdf_points']} TSDF points; octree tiles finalised {r.get('tiles_finalised', '-')}, "
              f"reloaded {r.get('tiles_reloaded', '-')}, live tree {r.get('live_tree_nodes', '-')} nodes", flush=True)
    summary = {"sequence": args.seq, "source": source, "size": list(size), "depth": args.depth,
               "hybrid_vo": str(Path(hybrid_vo.__file__).parent), "config": vars(args), "results": res}
    tmp = out / ".bench_map.json.tmp"
    tmp.write_text(json.dumps(summary, indent=1))
    tmp.replace(out / "bench_map.json")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for kind, r in res.items():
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
    fig.suptitle(f"map cost, sequence {args.seq} ({source}) at {size[0]}x{size[1]}, depth {args.depth}")
    fig.tight_layout()
    fig.savefig(out / "bench_map.png", dpi=100)
    plt.close(fig)
    print(f"wrote {out / 'bench_map.json'} and {out / 'bench_map.png'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except InputError as exc:
        print(f"bench_map: error: {exc}", file=sys.stderr)
        sys.exit(2)
