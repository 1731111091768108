#!/usr/bin/env python
"""Frames per second of the whole hybrid pipeline and of each stage at 320x96.

Runs :func:`hybrid_vo.pipeline.run_pipeline` on a synthetic world (or KITTI with --root) and
prints the median milliseconds per frame pair of each stage (read, flow, depth, PnP, L-VO,
fusion) and the end-to-end frames/s of each method, as a table and as JSON (--json).

    python tools/bench_pipeline.py                          # synthetic 05, 100 frames
    python tools/bench_pipeline.py --fusion isam2           # online fusion cost per frame
    python tools/bench_pipeline.py --root ../shared/data/kitti --seq 01 --camera 0 --frames 0:51

Fusion is batch LM at the end by default: its cost is reported per frame (total / pairs);
with --fusion isam2 it is the median incremental update. Threads: torch and OpenCV use
--threads (default 1: on a shared 2-core CPU more threads oversubscribe). By default
(run.parallel) each pair's PnP and skip factors run on a worker thread beside the networks,
so the end-to-end figure is the measured wall time per pair ("wall"), below the stages' sum
("sum"); --serial runs them one after another.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seq", default="05")
    ap.add_argument("--root", default=None, help="KITTI root (default: the synthetic world)")
    ap.add_argument("--camera", type=int, default=2)
    ap.add_argument("--frames", default=None, help="A:B (synthetic default 0:100)")
    ap.add_argument("--size", default="320x96")
    ap.add_argument("--preset", default="default", help="pipeline preset (fast, default, accurate)")
    ap.add_argument("--config", default=None, help="pipeline YAML (on top of the preset)")
    ap.add_argument("--depth", default=None, help="override depth.source (learned|sgbm|gt)")
    ap.add_argument("--fusion", default=None, help="override fusion.mode (batch|isam2)")
    ap.add_argument("--threads", type=int, default=1, help="torch/OpenCV threads (1 is fastest on a loaded 2-core CPU)")
    ap.add_argument("--serial", action="store_true",
                    help="run PnP after the networks instead of beside them (run.parallel: false)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)

    import cv2
    import numpy as np

    cv2.setNumThreads(a.threads)
    try:
        import torch

        torch.set_num_threads(a.threads)
    except ImportError:
        pass
    from hybrid_vo.datasets.selection import parse_frames, parse_size
    from hybrid_vo.datasets.factory import open_sequence, resolve_root
    from hybrid_vo.errors import InputError
    from hybrid_vo.odometry.config import load_pipeline_config
    from hybrid_vo.odometry.results import STAGES
    from hybrid_vo.pipeline import run_pipeline

    try:
        over = {}
        if a.depth:
            over["depth.source"] = a.depth
        if a.fusion:
            over["fusion.mode"] = a.fusion
        cfg = load_pipeline_config(a.preset, a.config, overrides=over)
        cfg.run.progress = False
        cfg.run.torch_threads = a.threads
        if a.serial:
            cfg.run.parallel = False
        frames = parse_frames(a.frames)
        if frames is None and resolve_root(a.root)[0] is None:
            frames = (0, 100)
        seq = open_sequence(a.seq, root=a.root, camera=a.camera, frames=frames, size=parse_size(a.size))
        r = run_pipeline(seq, cfg)
    except InputError as exc:
        print(f"bench_pipeline: error: {exc}", file=sys.stderr)
        return 2
    t = r.streams.times
    wall = r.streams.wall  # measured per pair: less than the stages' sum when PnP runs beside the networks
    out = {"sequence": seq.name, "source": seq.source, "size": list(seq.size), "pairs": int(len(t)),
           "depth_source": r.depth_source, "fusion_mode": cfg.fusion.mode, "parallel": cfg.run.parallel,
           "stage_ms_median": r.stage_ms, "stage_sum_ms_median": float(np.median(np.nansum(t, axis=1)) * 1e3),
           "end_to_end_ms_median": float(np.median(wall) * 1e3),
           "end_to_end_fps": float(1.0 / np.median(wall)), "fps_per_method": r.fps,
           "notes": r.notes}
    if a.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"{seq.source} {seq.name}, {len(t)} pairs at {seq.size[0]}x{seq.size[1]}, depth "
          f"{r.depth_source}, fusion {cfg.fusion.mode}, PnP {'beside' if cfg.run.parallel else 'after'} the networks")
    for s in STAGES:
        print(f"  {s:<8}{r.stage_ms[s]:8.2f} ms")
    print(f"  {'sum':<8}{out['stage_sum_ms_median']:8.2f} ms  (the stages one after another)")
    print(f"  {'wall':<8}{out['end_to_end_ms_median']:8.2f} ms  -> {out['end_to_end_fps']:.1f} frames/s end to end")
    for m, v in r.fps.items():
        print(f"  {m:<8}{v:8.1f} frames/s")
    for n in r.notes:
        print(f"  note: {n}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
