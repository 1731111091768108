"""Time and memory per frame of the two map fusions (OctoMap occupancy, Open3D TSDF).

Runs each fusion alone over the same frames (depth and images loaded up front, so only the
fusion is timed) and reports per-frame seconds (median, 90th percentile), the map's own memory
(OctoMap's estimate; allocated TSDF blocks) and the process RSS after the last frame, plus the
cost of extracting the map at the end. Default: the synthetic world at 320x96 with its
ground-truth depth.

    .venv/bin/python tools/bench_map.py --seq 07 --frames 0:100 --out runs/bench_map
    .venv/bin/python tools/bench_map.py --seq 00 --root ../shared/data/kitti --depth sgbm --out runs/bench_map_kitti

Writes OUT/bench_map.json and OUT/bench_map.png (seconds and memory against the frame).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hybrid_vo.errors import InputError  # noqa: E402


def run_fusion(kind: str, frames: list, intr, cfg) -> dict:
    from hybrid_vo.mapping.map_builder import MapBuilder, rss_bytes

    from dataclasses import replace

    c = replace(cfg, use_occupancy=kind == "octomap", use_tsdf=kind == "tsdf", keep_raw=False)
    rss0 = rss_bytes()
    b = MapBuilder(c)
    secs, mem, rss = [], [], []
    for depth, rgb, T in frames:
        st = b.add_frame(depth, intr, T, rgb)
        secs.append(st.t_backproject + (st.t_occupancy if kind == "octomap" else st.t_tsdf))
        mem.append(st.occupancy_bytes if kind == "octomap" else st.tsdf_bytes)
        rss.append(st.rss)
    t0 = time.perf_counter()
    pts, _ = b.occupancy_points() if kind == "octomap" else b.tsdf_points()
    t_extract = time.perf_counter() - t0
    s = np.asarray(secs)
    return {"frames": len(s), "s_per_frame_median": float(np.median(s)), "s_per_frame_p90": float(np.percentile(s, 90)),
            "s_per_frame_mean": float(s.mean()), "map_mib_last": mem[-1] / 2**20, "rss_mib_start": rss0 / 2**20,
            "rss_mib_last": rss[-1] / 2**20, "extract_s": t_extract, "map_points": int(len(pts)),
            "per_frame_s": s.tolist(), "per_frame_map_mib": (np.asarray(mem) / 2**20).tolist(),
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
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)

    from hybrid_vo.cli.common import parse_frames, parse_size
    from hybrid_vo.frontend.depth_source import DepthSource
    from hybrid_vo.mapping.poses import resolve_poses
    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.mapping.map_builder import MapConfig
    from hybrid_vo.mapping.occupancy import OccupancyConfig
    from hybrid_vo.mapping.points import DepthFilter
    from hybrid_vo.mapping.tsdf import TSDFConfig

    fr = parse_frames(args.frames)
    size = parse_size(args.size)
    seq = open_sequence(args.seq, root=args.root, frames=fr, size=size, root_only=True)
    source = seq.source
    poses = resolve_poses("gt", seq)
    depth_of = DepthSource(seq, args.depth, fallback="none")
    frames = [(depth_of(i), seq.image(i), poses[i]) for i in range(len(seq))]
    cfg = MapConfig(filter=DepthFilter(max_depth=args.max_depth), occupancy=OccupancyConfig(resolution=args.resolution),
                    tsdf=TSDFConfig(voxel_size=args.voxel, depth_max=args.max_depth))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res = {}
    for kind in ("octomap", "tsdf"):
        res[kind] = run_fusion(kind, frames, seq.intrinsics, cfg)
        r = res[kind]
        print(f"{kind:8s} {r['frames']} frames at {size[0]}x{size[1]}: {1000 * r['s_per_frame_median']:.1f} ms/frame "
              f"median ({1000 * r['s_per_frame_p90']:.1f} p90), map {r['map_mib_last']:.1f} MiB, "
              f"RSS {r['rss_mib_start']:.0f} -> {r['rss_mib_last']:.0f} MiB, extraction {r['extract_s']:.2f} s, "
              f"{r['map_points']} points")
    summary = {"sequence": args.seq, "source": source, "size": list(size), "depth": args.depth,
               "config": vars(args), "results": res}
    tmp = out / ".bench_map.json.tmp"
    tmp.write_text(json.dumps(summary, indent=1))
    tmp.replace(out / "bench_map.json")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for kind, r in res.items():
        axes[0].plot(1000 * np.asarray(r["per_frame_s"]), label=kind)
        axes[1].plot(r["per_frame_map_mib"], label=f"{kind} map")
        axes[1].plot(r["per_frame_rss_mib"], "--", label=f"{kind} process RSS")
    axes[0].set_ylabel("ms per frame")
    axes[1].set_ylabel("MiB")
    for ax in axes:
        ax.set_xlabel("frame")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"map fusion cost, sequence {args.seq} ({source}) at {size[0]}x{size[1]}, depth {args.depth}")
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
