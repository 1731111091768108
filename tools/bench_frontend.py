#!/usr/bin/env python
"""Inference time per frame (median over repeats, wall and CPU time) of the front end at 320x96 on this machine:
the depth network and the L-VO network (torch and ONNX Runtime) and every flow backend (DIS presets, learned
flow), single-threaded by default (the pipeline's setting). Images: real KITTI 00 frames when
present, else noise. With several ``--depth-weights`` each network runs on each backend in
alternating rounds (``--rounds``), so a changing machine load falls on all of them alike.

    .venv/bin/python tools/bench_frontend.py [--threads 1] [--repeats 30] [--json OUT.json]
        [--depth-weights OLD.pt,NEW.pt] [--rounds 5]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _time(fn, repeats: int, warmup: int = 3) -> dict:
    for _ in range(warmup):
        fn()
    ts, cs = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        ts.append(time.perf_counter() - t)
        cs.append(time.process_time() - c)
    ts, cs = np.asarray(ts) * 1e3, np.asarray(cs) * 1e3
    return {"median_ms": float(np.median(ts)), "p90_ms": float(np.percentile(ts, 90)),
            "cpu_median_ms": float(np.median(cs)), "fps_at_median": float(1e3 / np.median(ts))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--size", default="320x96")
    ap.add_argument("--json", default=None)
    ap.add_argument("--depth-weights", default="", help="comma-separated depth checkpoints ('' = the shipped one)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds of the depth timings")
    a = ap.parse_args(argv)

    import cv2
    import torch

    torch.set_num_threads(a.threads)
    cv2.setNumThreads(a.threads)
    w, h = (int(x) for x in a.size.lower().split("x"))
    from hybrid_vo.io.paths import shared_data_dir

    root = shared_data_dir() / "kitti"
    try:
        from hybrid_vo.datasets.kitti import KittiOdometry

        s = KittiOdometry(root, "00", camera=2, frames=(0, 2), size=(w, h))
        img1, img2, intr = s.image(0), s.image(1), s.intrinsics
        src = "KITTI 00"
    except Exception:
        rng = np.random.default_rng(0)
        img1 = (rng.random((h, w, 3)) * 255).astype(np.uint8)
        img2 = np.roll(img1, 2, axis=1)
        from hybrid_vo.geometry.camera import Intrinsics

        intr = Intrinsics(0.58 * w, 0.58 * w, w / 2, h / 2, w, h)
        src = "noise"
    res = {"size": [w, h], "threads": a.threads, "images": src, "load_average": os.getloadavg()[0],
           "backends": {}}
    from hybrid_vo.frontend.depth import load_depth_predictor
    from hybrid_vo.frontend.flow import DISFlow, LearnedFlow
    from hybrid_vo.frontend.onnx_runtime import have_onnxruntime

    backends = ["torch"] + (["onnxruntime"] if have_onnxruntime() else [])
    nets = {}
    for wpath in a.depth_weights.split(",") if a.depth_weights else [None]:
        for b in backends:
            try:
                nets[(wpath, b)] = load_depth_predictor(wpath, backend=b)
            except Exception as exc:
                print(f"depth {wpath or 'shipped'} on {b} not timed: {exc}", file=sys.stderr)
    times = {k: [] for k in nets}
    for _ in range(max(1, a.rounds)):        # alternating: every network and backend once a round
        for k, dp in nets.items():
            times[k].append(_time(lambda: dp.predict(img1, intr), max(1, a.repeats // a.rounds)))
    for (wpath, b), dp in nets.items():
        rounds = times[(wpath, b)]
        med = float(np.median([r["median_ms"] for r in rounds]))
        res["backends"][f"depth_{Path(wpath).stem if wpath else 'shipped'}_{b}"] = {
            "median_ms": med, "p90_ms": float(np.median([r["p90_ms"] for r in rounds])),
            "cpu_median_ms": float(np.median([r["cpu_median_ms"] for r in rounds])), "fps_at_median": 1e3 / med,
            "round_medians_ms": [r["median_ms"] for r in rounds],
            "params_M": sum(p.numel() for p in dp.net.parameters()) / 1e6}
    # L-VO on each backend, alternating rounds, on this pair's DIS flow and learned inverse depths
    from hybrid_vo.lvo.predictor import load_lvo_predictor

    dp = next(iter(nets.values()), None)
    if dp is not None:
        flow = DISFlow("fast")(img1, img2)
        inv = [1.0 / np.clip(dp.predict(im, intr), 0.5, None) for im in (img1, img2)]
        lvos = {b: load_lvo_predictor(backend=b) for b in backends}
        lvo_times = {b: [] for b in lvos}
        for _ in range(max(1, a.rounds)):
            for b, lp in lvos.items():
                lvo_times[b].append(_time(lambda: lp.predict(flow, inv[0], inv[1]), max(1, a.repeats // a.rounds)))
        for b, rounds in lvo_times.items():
            med = float(np.median([r["median_ms"] for r in rounds]))
            res["backends"][f"lvo_3d_{b}"] = {
                "median_ms": med, "p90_ms": float(np.median([r["p90_ms"] for r in rounds])),
                "cpu_median_ms": float(np.median([r["cpu_median_ms"] for r in rounds])), "fps_at_median": 1e3 / med,
                "round_medians_ms": [r["median_ms"] for r in rounds]}
    for preset in ("ultrafast", "fast", "medium"):
        est = DISFlow(preset)
        res["backends"][f"flow_dis_{preset}"] = _time(lambda: est(img1, img2), a.repeats)
    try:
        lf = LearnedFlow()
        res["backends"]["flow_learned"] = _time(lambda: lf(img1, img2), a.repeats)
        res["backends"]["flow_learned"]["params_M"] = sum(p.numel() for p in lf.net.parameters()) / 1e6
    except Exception as exc:
        print(f"learned flow not timed: {exc}", file=sys.stderr)
    print(f"front end at {w}x{h}, {a.threads} thread(s), {src}:")
    for k, v in res["backends"].items():
        print(f"  {k:20s} median {v['median_ms']:7.2f} ms  p90 {v['p90_ms']:7.2f} ms  "
              f"CPU time {v['cpu_median_ms']:7.2f} ms  ({v['fps_at_median']:.0f} fps wall)")
    print(f"  (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: on a busy machine the "
          "wall times include waiting; the CPU time is the cost of one frame)")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
