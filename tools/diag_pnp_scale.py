#!/usr/bin/env python
"""Where the PnP stream's scale error comes from: depth or flow.

Runs the PnP stream (``PnPConfig`` defaults, LK refinement included) on synthetic worlds with
the combinations of {learned, road-rescaled learned (as the pipeline feeds PnP), ground-truth}
depth and {DIS, exact} flow and prints the
median per-pair ratio |t_PnP| / |t_true| (moving pairs, |t_true| > 0.2 m) of each, plus the
ratio of path lengths. Writes OUT/diag_pnp_scale.json.

    python tools/diag_pnp_scale.py                        # training worlds, 300 frames each
    python tools/diag_pnp_scale.py --seqs 00,13 --frames 100

A ratio that follows the depth column and not the flow column says the learned depth's scale
sets the stream's scale (closing note of issue 6).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path


VARIANTS = ("learned+dis", "road+dis", "gt+dis", "learned+gtflow", "road+gtflow", "gt+gtflow")


def ratios(q: str, frames: int, seed: int = 0) -> dict:
    """{variant: (per-pair median ratio, path-length ratio)} on synthetic world ``q``."""
    import numpy as np

    from hybrid_vo.frontend.flow import make_flow_estimator, to_grey
    from hybrid_vo.geometry.pnp import estimate_relative_pose
    from hybrid_vo.geometry.se3 import relative_poses
    from hybrid_vo.frontend.depth_source import DepthSource
    from hybrid_vo.odometry.config import PipelineConfig
    from hybrid_vo.datasets.factory import open_synthetic_sequence
    from hybrid_vo.road.stream import make_road_stream

    cfg = PipelineConfig()
    pcfg = dataclasses.replace(cfg.pnp, depth_scale_sigma=cfg.depth.scale_sigma_learned)
    seq = open_synthetic_sequence(q, frames=(0, frames), seed=seed, reason=None)
    learned = DepthSource.from_config(seq, cfg.depth)
    road = make_road_stream(seq.intrinsics, "synthetic", cfg.road)  # the road depth factor, tracked
    dis = make_flow_estimator("dis", preset=cfg.flow.preset)
    t_true = np.linalg.norm(relative_poses(seq.poses)[:, :3, 3], axis=1)
    t_est = {v: np.full(len(seq) - 1, np.nan) for v in VARIANTS}
    img = seq.image(0)
    d_learned = learned(0, img)
    road.depth_cue(d_learned)
    for k in range(len(seq) - 1):
        img1 = seq.image(k + 1)
        d_gt = np.asarray(seq.depth(k), np.float32)
        inputs = {"learned+dis": (d_learned, dis(img, img1), dis(img1, img)),
                  "learned+gtflow": (d_learned, seq.flow(k), None)}
        d_road = d_learned * road.depth_factor()
        inputs["road+dis"] = (d_road,) + inputs["learned+dis"][1:]
        inputs["road+gtflow"] = (d_road,) + inputs["learned+gtflow"][1:]
        inputs["gt+dis"] = (d_gt,) + inputs["learned+dis"][1:]
        inputs["gt+gtflow"] = (d_gt,) + inputs["learned+gtflow"][1:]
        for v, (depth, fw, bw) in inputs.items():
            p = estimate_relative_pose(fw, depth, seq.intrinsics, flow_bw=bw, moving_mask=seq.moving_mask(k),
                                       cfg=pcfg, grey_k=to_grey(img), grey_k1=to_grey(img1))
            if p.ok:
                t_est[v][k] = np.linalg.norm(p.T_rel[:3, 3])
        img, d_learned = img1, learned(k + 1, img1)
        road.depth_cue(d_learned)
    moving = t_true > 0.2
    return {v: (float(np.nanmedian(t[moving] / t_true[moving])),
                float(np.nansum(t[moving]) / np.sum(t_true[moving]))) for v, t in t_est.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seqs", default="00,01,02,08,09,11,12,13", help="synthetic worlds")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0, help="world seed (the test split's worlds: 0)")
    ap.add_argument("--out", type=Path, default=Path("runs/diag_pnp_scale"))
    a = ap.parse_args(argv)
    import cv2
    import torch

    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    from hybrid_vo.errors import InputError

    res = {}
    print("| world | " + " | ".join(VARIANTS) + " |  (median per-pair |t| ratio; path-length ratio)")
    try:
        for q in [f"{int(s):02d}" for s in a.seqs.split(",") if s.strip()]:
            res[q] = ratios(q, a.frames, a.seed)
            print(f"| {q} | " + " | ".join(f"{m:.3f} ({p:.3f})" for m, p in res[q].values()) + " |",
                  flush=True)
    except InputError as exc:
        print(f"diag_pnp_scale: error: {exc}", file=sys.stderr)
        return 2
    a.out.mkdir(parents=True, exist_ok=True)
    tmp = a.out / ".diag_pnp_scale.json.tmp"
    tmp.write_text(json.dumps({"frames": a.frames, "seed": a.seed, "variants": VARIANTS, "worlds": res}, indent=1))
    tmp.replace(a.out / "diag_pnp_scale.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
