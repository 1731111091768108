"""Inference time per frame of the front end (``hybrid-vo bench frontend``): the depth network
and the L-VO network on each backend (torch, ONNX Runtime when installed) and every flow backend
(the DIS presets, the learned flow), on one frame pair. The networks run in alternating rounds,
every network and backend once a round, so a changing machine load falls on all of them alike.
Wall and CPU time are both reported: on a busy machine the wall time includes waiting, the CPU
time is the cost of one frame."""
from __future__ import annotations

import logging
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np

from hybrid_vo.frontend.flow import DISFlow, LearnedFlow
from hybrid_vo.frontend.onnx_runtime import have_onnxruntime

log = logging.getLogger(__name__)

DIS_PRESETS = ("ultrafast", "fast", "medium")


def time_call(fn: Callable[[], object], repeats: int, warmup: int = 3) -> dict:
    """Wall and CPU milliseconds of ``fn()`` over ``repeats`` calls after ``warmup``: median and
    90th percentile of the wall time, median CPU time, frames/s at the median."""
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


def time_alternating(fns: dict[str, Callable[[], object]], repeats: int, rounds: int) -> dict[str, dict]:
    """:func:`time_call` of every function once a round, ``rounds`` rounds of repeats // rounds
    calls -> per name the medians over the rounds and the rounds' own medians."""
    per = {k: [] for k in fns}
    for _ in range(max(1, rounds)):
        for k, fn in fns.items():
            per[k].append(time_call(fn, max(1, repeats // max(1, rounds))))
    out = {}
    for k, rs in per.items():
        med = float(np.median([r["median_ms"] for r in rs]))
        out[k] = {"median_ms": med, "p90_ms": float(np.median([r["p90_ms"] for r in rs])),
                  "cpu_median_ms": float(np.median([r["cpu_median_ms"] for r in rs])), "fps_at_median": 1e3 / med,
                  "round_medians_ms": [r["median_ms"] for r in rs]}
    return out


def _params_m(net) -> float:
    return sum(p.numel() for p in net.parameters()) / 1e6


def bench_frontend(img1: np.ndarray, img2: np.ndarray, intr, depth_weights=(None,), repeats: int = 30,
                   rounds: int = 3) -> dict:
    """Timings of every front-end network and backend on the pair (img1, img2) (H, W, 3) uint8
    with intrinsics ``intr`` -> {name: time_call-like dict (+ params_M for networks)}.
    depth_weights: depth checkpoints to time (None = the shipped weights)."""
    from hybrid_vo.frontend.depth import load_depth_predictor
    from hybrid_vo.lvo.predictor import load_lvo_predictor

    backends = ["torch"] + (["onnxruntime"] if have_onnxruntime() else [])
    nets = {}
    for w in depth_weights:
        for b in backends:
            try:
                nets[f"depth_{Path(w).stem if w else 'shipped'}_{b}"] = load_depth_predictor(w, backend=b)
            except Exception as exc:   # a backend that cannot run a checkpoint is reported, not fatal
                log.warning("depth %s on %s not timed: %s", w or "shipped", b, exc)
    res = time_alternating({k: (lambda dp=dp: dp.predict(img1, intr)) for k, dp in nets.items()}, repeats, rounds)
    for k, dp in nets.items():
        res[k]["params_M"] = _params_m(dp.net)
    if nets:   # L-VO on this pair's DIS flow and learned inverse depths, as the pipeline feeds it
        dp = next(iter(nets.values()))
        flow = DISFlow("fast")(img1, img2)
        inv = [1.0 / np.clip(dp.predict(im, intr), 0.5, None) for im in (img1, img2)]
        lvos = {f"lvo_3d_{b}": load_lvo_predictor(backend=b) for b in backends}
        res |= time_alternating({k: (lambda lp=lp: lp.predict(flow, inv[0], inv[1])) for k, lp in lvos.items()},
                                repeats, rounds)
    for preset in DIS_PRESETS:
        est = DISFlow(preset)
        res[f"flow_dis_{preset}"] = time_call(lambda: est(img1, img2), repeats)
    try:
        lf = LearnedFlow()
        res["flow_learned"] = time_call(lambda: lf(img1, img2), repeats) | {"params_M": _params_m(lf.net)}
    except Exception as exc:   # missing or refused learned-flow weights
        log.warning("learned flow not timed: %s", exc)
    return res


def format_frontend_bench(res: dict, header: str) -> str:
    """The timings of :func:`bench_frontend` as lines of text under ``header``."""
    lines = [header]
    for k, v in res.items():
        lines.append(f"  {k:20s} median {v['median_ms']:7.2f} ms  p90 {v['p90_ms']:7.2f} ms  "
                     f"CPU time {v['cpu_median_ms']:7.2f} ms  ({v['fps_at_median']:.0f} fps wall)")
    lines.append(f"  (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: on a busy machine the "
                 "wall times include waiting; the CPU time is the cost of one frame)")
    return "\n".join(lines)
