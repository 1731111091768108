#!/usr/bin/env python
"""Evaluate metric depth: learned network (and SGBM as a reference) on real and synthetic data.

Real: KITTI odometry sequence 00 (frames with velodyne scans, 0-9 in ../shared/data), left
colour camera 2, ground truth = the velodyne scan projected with P2 @ Tr at full resolution
(1241x376); predictions are upsampled to it. Scored inside the Garg crop (as on the Eigen
split) and depth in (1e-3, 80) m. Synthetic: dense exact depth of test worlds not used in
training, at 320x96. Every metric is the mean over images; both WITHOUT median scaling (metric)
and with per-image median scaling.

    .venv/bin/python tools/eval_depth.py [--weights W.pt] [--out DIR] [--no-sgbm]

Also per ground-truth depth band (0-10, 10-20, 20-40, 40-80 m): metric AbsRel and the median
ratio prediction / ground truth, which shows where the errors and the scale sit.

Writes DIR/eval_depth.json and DIR/eval_depth.png (inputs, predictions, ground truth).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
BANDS = ((0, 10), (10, 20), (20, 40), (40, 80))  # m, ground-truth depth bands of the by-band rows


def garg_crop(h: int, w: int) -> np.ndarray:
    m = np.zeros((h, w), bool)
    m[int(0.40810811 * h):int(0.99189189 * h), int(0.03594771 * w):int(0.96405229 * w)] = True
    return m


def mean_metrics(rows: list[dict]) -> dict:
    rows = [r for r in rows if r["n"] > 0]
    out = {k: float(np.mean([r[k] for r in rows])) for k in KEYS} if rows else {k: None for k in KEYS}
    out["images"] = len(rows)
    out["pixels"] = int(sum(r["n"] for r in rows))
    if rows:
        out["median_scale"] = float(np.median([r["scale"] for r in rows]))
    return out


def evaluate(predict, samples, crop: bool) -> dict:
    """predict(sample) -> depth (H, W); samples yield dicts with 'gt' and inputs."""
    from hybrid_vo.eval.depth_metrics import depth_errors

    metric, median = [], []
    bands = {b: {"abs_rel": [], "median_ratio": []} for b in BANDS}
    for s in samples:
        pred = predict(s)
        gt = s["gt"]
        mask = garg_crop(*gt.shape) if crop else None
        if "pred_valid" in s:
            mask = s["pred_valid"] if mask is None else mask & s["pred_valid"]
        metric.append(depth_errors(pred, gt, max_depth=80.0, mask=mask))
        median.append(depth_errors(pred, gt, max_depth=80.0, median_scaling=True, mask=mask))
        scored = np.isfinite(pred) & (gt > 1e-3) & (mask if mask is not None else True)
        for lo, hi in BANDS:  # by ground-truth depth band: where the error and the scale sit
            m = scored & (gt >= lo) & (gt < hi)
            e = depth_errors(pred, gt, max_depth=80.0, mask=m)
            if e["n"]:
                bands[(lo, hi)]["abs_rel"].append(e["abs_rel"])
                bands[(lo, hi)]["median_ratio"].append(float(np.median(pred[m] / gt[m])))
    by_band = {f"{lo}-{hi} m": {"abs_rel": float(np.mean(v["abs_rel"])) if v["abs_rel"] else None,
                                "median_ratio": float(np.median(v["median_ratio"])) if v["median_ratio"] else None}
               for (lo, hi), v in bands.items()}
    return {"metric": mean_metrics(metric), "median_scaled": mean_metrics(median), "by_band": by_band}


def kitti_samples(root: Path, seq: str, frames: tuple[int, int] | None):
    from hybrid_vo.datasets.kitti import KittiOdometry

    s = KittiOdometry(root, seq, camera=2, frames=frames, size=None)
    out = []
    for i in range(len(s)):
        if not s.has_velodyne(i):
            continue
        out.append({"image": s.image(i), "right": s.right_image(i), "intr": s.intrinsics,
                    "baseline": s.stereo.baseline if s.stereo else None,
                    "gt": s.velodyne_depth(i, full_resolution=True), "id": int(s.frame_ids[i])})
    return out


def synth_samples(worlds: list[str], cache: str | None):
    from hybrid_vo.frontend.depth_train import open_synthetic

    out = []
    for w in worlds:
        seq, seed, n = (w.split(":") + ["20"])[:3]
        s = open_synthetic(seq, (320, 96), int(n), int(seed), cache)
        for i in range(len(s)):
            out.append({"image": s.image(i), "right": s.right_image(i), "intr": s.intrinsics,
                        "baseline": s.stereo.baseline if s.stereo else None, "gt": s.depth(i),
                        "id": f"{seq}:{seed}:{i}"})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default=None, help="depth checkpoint (default: shipped weights)")
    ap.add_argument("--root", default=None, help="KITTI odometry root (default ../shared/data/kitti)")
    ap.add_argument("--seq", default="00")
    ap.add_argument("--frames", default="0:10")
    ap.add_argument("--synth", default="05:2000:60,07:2001:60",
                    help="test worlds SEQ:SEED:FRAMES (disjoint from the training seeds)")
    ap.add_argument("--synth-cache", default=str(REPO / "runs" / "synth_cache"))
    ap.add_argument("--no-sgbm", action="store_true", help="skip the SGBM reference rows")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=str(REPO / "runs" / "eval_depth"))
    a = ap.parse_args(argv)

    import torch

    torch.set_num_threads(a.threads)
    from hybrid_vo.frontend.depth import load_depth_predictor
    from hybrid_vo.frontend.depth_train import _shared_data
    from hybrid_vo.frontend.stereo import sgbm_depth

    pred = load_depth_predictor(a.weights)
    root = Path(a.root) if a.root else _shared_data() / "kitti"
    fa, fb = (int(x) for x in a.frames.split(":"))
    results, timing = {}, {}
    sets = {}
    if (root / "sequences" / a.seq).is_dir():
        sets[f"kitti_{a.seq}_velodyne"] = (kitti_samples(root, a.seq, (fa, fb)), True)
    else:
        print(f"no KITTI sequence {a.seq} under {root}: skipping the real-data rows", file=sys.stderr)
    if a.synth:
        sets["synthetic_test"] = (synth_samples(a.synth.split(","), a.synth_cache), False)
    for name, (samples, crop) in sets.items():
        t = time.perf_counter()
        results[f"{name}/learned"] = evaluate(lambda s: pred.predict(s["image"], s["intr"]), samples, crop)
        timing[name] = (time.perf_counter() - t) / max(1, len(samples))
        if not a.no_sgbm and samples and samples[0]["right"] is not None:
            for s in samples:
                s["sgbm"] = sgbm_depth(s["image"], s["right"], s["intr"], s["baseline"])
            # SGBM has holes: it is scored on its own valid pixels (its coverage is reported)
            r = evaluate(lambda s: np.where(s["sgbm"] > 0, s["sgbm"], np.nan), samples, crop)
            r["coverage_of_gt"] = float(np.mean([np.mean(s["sgbm"][s["gt"] > 0] > 0) for s in samples]))
            results[f"{name}/sgbm"] = r
    report = {"weights": str(a.weights or "shipped"), "results": results,
              "seconds_per_image_incl_resize": timing,
              "protocol": "mean over images; depth capped at 80 m; KITTI: velodyne gt at full "
                          "resolution, Garg crop; synthetic: dense gt at 320x96"}
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "eval_depth.json").write_text(json.dumps(report, indent=2))
    hdr = f"{'set/method':36s} {'scaling':8s} " + " ".join(f"{k:>8s}" for k in KEYS)
    print(hdr)
    for name, r in results.items():
        for mode in ("metric", "median_scaled"):
            m = r[mode]
            vals = " ".join(f"{m[k]:8.3f}" if m[k] is not None else f"{'-':>8s}" for k in KEYS)
            print(f"{name:36s} {mode[:8]:8s} {vals}")
    print("by ground-truth depth band (metric): AbsRel mean over images / median of prediction/gt")
    for name, r in results.items():
        cells = [f"{b}: {v['abs_rel']:.3f} / {v['median_ratio']:.3f}" for b, v in r["by_band"].items()
                 if v["abs_rel"] is not None]
        print(f"{name:36s} " + "   ".join(cells))
    _figure(pred, sets, out / "eval_depth.png")
    print(f"wrote {out / 'eval_depth.json'} and {out / 'eval_depth.png'}")
    return 0


def _figure(pred, sets, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    for name, (samples, _) in sets.items():
        rows += [(name, s) for s in samples[:2]]
    if not rows:
        return
    fig, ax = plt.subplots(len(rows), 3, figsize=(15, 2.0 * len(rows)), squeeze=False)
    for r, (name, s) in enumerate(rows):
        d = pred.predict(s["image"], s["intr"])
        ax[r, 0].imshow(s["image"])
        ax[r, 0].set_title(f"{name} {s['id']}", fontsize=8)
        ax[r, 1].imshow(1.0 / np.clip(d, 0.5, 80), cmap="magma", vmin=0, vmax=0.25)
        ax[r, 1].set_title("learned inverse depth", fontsize=8)
        g = s["gt"].copy()
        if name.startswith("kitti"):
            import cv2

            g = cv2.dilate(g, np.ones((5, 5), np.uint8))
        ax[r, 2].imshow(np.where(g > 0, 1.0 / np.maximum(g, 0.5), np.nan), cmap="magma", vmin=0, vmax=0.25)
        ax[r, 2].set_title("ground truth inverse depth", fontsize=8)
        for a_ in ax[r]:
            a_.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
