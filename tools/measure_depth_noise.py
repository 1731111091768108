#!/usr/bin/env python
"""Measure the learned depth's error model that L-VO's depth augmentation stands in for.

For each frame: the learned depth (as the pipeline feeds L-VO: raw, and times the road depth
factor) against the ground truth where both are valid (synthetic depth_2/, KITTI velodyne):
  * scale: the frame's median log(d_pred / d_gt), reported as its spread over frames (std)
    and its mean (a bias the road factor should remove);
  * shape: the std of log(d_pred / d_gt) - scale over the pixels, after a 16 px box filter
    (the smooth part, what ``aug.depth_pixel_noise`` models as a low-resolution field).

    .venv/bin/python tools/measure_depth_noise.py --synth 00:0:120 08:1:120:813 \
        --kitti ../shared/data/kitti:00/2 --out runs/depth_noise.json

Synthetic entries SEQ:SEED:N[:OFFSET] are worlds along frames OFFSET.. of the real trajectory
of SEQ (as L-VO trains on; not 08 from 0, whose world is broken: hybrid_vo.lvo.train_data.window_offsets);
KITTI entries ROOT:SEQ/CAMERA need ground-truth depth (velodyne).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def frame_stats(pred: np.ndarray, gt: np.ndarray, box: int = 16):
    import cv2

    ok = (pred > 0) & (gt > 0) & np.isfinite(pred) & np.isfinite(gt) & (gt < 80)
    if ok.sum() < 100:
        return None
    r = np.zeros(pred.shape, np.float32)
    r[ok] = np.log(pred[ok] / gt[ok])
    s = float(np.median(r[ok]))
    w = ok.astype(np.float32)
    num = cv2.boxFilter((r - s) * w, -1, (box, box), normalize=False)
    den = cv2.boxFilter(w, -1, (box, box), normalize=False)
    smooth = num[den > box * box / 4] / den[den > box * box / 4]
    return s, float(np.std(smooth))


def measure(seq, label: str) -> dict:
    from hybrid_vo.lvo.data import pair_depth_source
    from hybrid_vo.road.stream import road_depth_factors

    src = pair_depth_source(seq, "predicted")
    preds, gts = [], []
    for i in range(len(seq)):
        g = seq.depth(i)
        if g is None:
            continue
        preds.append(src(i))
        gts.append(np.asarray(g, np.float32))
    if not preds:
        raise SystemExit(f"{label}: no ground-truth depth")
    factors = road_depth_factors(preds, seq.intrinsics, seq.source)
    out = {"frames": len(preds)}
    for name, fs in (("raw", np.ones(len(preds))), ("road", factors)):
        st = [frame_stats(p * np.float32(f), g) for p, g, f in zip(preds, gts, fs)]
        st = [x for x in st if x is not None]
        sc = np.array([x[0] for x in st])
        out[name] = {"log_scale_mean": float(sc.mean()), "log_scale_std": float(sc.std()),
                     "frame_to_frame_log_scale_std": float(np.std(np.diff(sc))) if len(sc) > 1 else 0.0,
                     "shape_std": float(np.median([x[1] for x in st]))}
    print(f"{label}: {json.dumps(out)}", file=sys.stderr)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--synth", nargs="*", default=["00:0:120", "08:1:120:813"])
    ap.add_argument("--kitti", nargs="*", default=[])
    ap.add_argument("--out", default="runs/depth_noise.json")
    a = ap.parse_args(argv)
    from hybrid_vo.datasets.kitti import KittiOdometry
    from hybrid_vo.lvo.train_data import synthetic_world

    res = {}
    for e in a.synth:
        seq, seed, n, *off = e.split(":")
        world = synthetic_world(seq, int(seed), (320, 96), int(n), int(off[0]) if off else 0, progress=False)
        res[f"synthetic {e}"] = measure(world, e)
    for e in a.kitti:
        root, rest = e.rsplit(":", 1)
        seq, cam = rest.split("/")
        res[f"kitti {rest}"] = measure(KittiOdometry(Path(root), seq, camera=int(cam), size=(320, 96)), rest)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
