"""Evaluation of metric depth: the learned network (and SGBM as a reference) on real KITTI
frames with velodyne scans and on synthetic worlds with exact depth (``hybrid-vo eval depth``).

Real: a KITTI odometry sequence's frames that have velodyne scans, left colour camera 2,
ground truth = the scan projected with P2 @ Tr at full resolution; predictions are at full
resolution too. Scored inside the Garg crop (as on the Eigen split), depth in (1e-3, 80) m.
Synthetic: the dense exact depth of test worlds (SEQ:SEED:FRAMES, not used in training) at
320x96. Every metric is the mean over images, both without (metric) and with per-image
median scaling, plus per ground-truth depth band (0-10, 10-20, 20-40, 40-80 m) the metric
AbsRel and the median ratio prediction / ground truth (where the errors and the scale sit).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from hybrid_vo.datasets.factory import open_synthetic_sequence, open_trajectory_world
from hybrid_vo.datasets.kitti import KittiOdometry
from hybrid_vo.errors import InputError
from hybrid_vo.eval.depth_metrics import confidence_report, depth_errors
from hybrid_vo.frontend.stereo import sgbm_depth
from hybrid_vo.io.atomic import write_figure_atomic

KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
BANDS = ((0, 10), (10, 20), (20, 40), (40, 80))  # m, ground-truth depth bands of the by-band rows
MAX_DEPTH = 80.0


def garg_crop(h: int, w: int) -> np.ndarray:
    """(h, w) bool mask of the Garg et al. crop used on KITTI's Eigen split."""
    m = np.zeros((h, w), bool)
    m[int(0.40810811 * h):int(0.99189189 * h), int(0.03594771 * w):int(0.96405229 * w)] = True
    return m


def mean_metrics(rows: list[dict]) -> dict:
    """Mean of per-image depth_errors rows (images without valid pixels left out), with the
    number of images and pixels scored and the median of the per-image median scales."""
    rows = [r for r in rows if r["n"] > 0]
    out = {k: float(np.mean([r[k] for r in rows])) for k in KEYS} if rows else {k: None for k in KEYS}
    out["images"] = len(rows)
    out["pixels"] = int(sum(r["n"] for r in rows))
    if rows:
        out["median_scale"] = float(np.median([r["scale"] for r in rows]))
    return out


def evaluate(predict, samples, crop: bool, with_error: bool = False) -> dict:
    """Score ``predict(sample) -> depth (H, W) [m]`` (NaN = no prediction) on ``samples``
    (dicts with 'gt' (H, W) metric depth, 0 = invalid, optionally 'pred_valid').
    Returns {"metric", "median_scaled": mean_metrics, "by_band": {band: abs_rel, median_ratio}}.
    With ``with_error`` ``predict`` returns (depth, expected relative error (H, W) or None), and
    where the error is given the result holds "confidence" too
    (:func:`~hybrid_vo.eval.depth_metrics.confidence_report`, pooled over the scored pixels)."""
    from hybrid_vo.frontend.depth import confidence_from_error

    true_rel, pred_rel = [], []

    metric, median = [], []
    bands = {b: {"abs_rel": [], "median_ratio": []} for b in BANDS}
    for s in samples:
        pred, err = predict(s) if with_error else (predict(s), None)
        gt = s["gt"]
        mask = garg_crop(*gt.shape) if crop else None
        if "pred_valid" in s:
            mask = s["pred_valid"] if mask is None else mask & s["pred_valid"]
        metric.append(depth_errors(pred, gt, max_depth=MAX_DEPTH, mask=mask))
        median.append(depth_errors(pred, gt, max_depth=MAX_DEPTH, median_scaling=True, mask=mask))
        scored = np.isfinite(pred) & (gt > 1e-3) & (mask if mask is not None else True)
        if err is not None:
            m = scored & (gt < MAX_DEPTH)
            p = np.clip(pred[m], 1e-3, MAX_DEPTH)
            true_rel.append(np.abs(p - gt[m]) / gt[m])
            pred_rel.append(np.asarray(err)[m])
        for lo, hi in BANDS:
            m = scored & (gt >= lo) & (gt < hi)
            e = depth_errors(pred, gt, max_depth=MAX_DEPTH, mask=m)
            if e["n"]:
                bands[(lo, hi)]["abs_rel"].append(e["abs_rel"])
                bands[(lo, hi)]["median_ratio"].append(float(np.median(pred[m] / gt[m])))
    by_band = {f"{lo}-{hi} m": {"abs_rel": float(np.mean(v["abs_rel"])) if v["abs_rel"] else None,
                                "median_ratio": float(np.median(v["median_ratio"])) if v["median_ratio"] else None}
               for (lo, hi), v in bands.items()}
    out = {"metric": mean_metrics(metric), "median_scaled": mean_metrics(median), "by_band": by_band}
    if pred_rel:
        t, e = np.concatenate(true_rel), np.concatenate(pred_rel)
        out["confidence"] = confidence_report(t, e, confidence_from_error(e))
    return out


def kitti_samples(root: Path, seq: str, frames: tuple | None) -> list[dict]:
    """The frames of KITTI odometry ``seq`` (camera 2, full resolution) that have a velodyne
    scan, with its projected depth as 'gt'."""
    s = KittiOdometry(root, seq, camera=2, frames=frames, size=None)
    out = []
    for i in range(len(s)):
        if not s.has_velodyne(i):
            continue
        out.append({"image": s.image(i), "right": s.right_image(i), "intr": s.intrinsics,
                    "baseline": s.stereo.baseline if s.stereo else None,
                    "gt": s.velodyne_depth(i, full_resolution=True), "id": int(s.frame_ids[i])})
    return out


def parse_worlds(text: str | None) -> list[tuple[str, int, int]]:
    """'05:2000:60,07:2001' -> [('05', 2000, 60), ('07', 2001, 20)] (SEQ:SEED[:FRAMES])."""
    out = []
    for w in [w.strip() for w in (text or "").split(",") if w.strip()]:
        parts = w.split(":")
        try:
            seq, seed, n = (parts + ["20"])[:3] if len(parts) <= 3 else (None, None, None)
            out.append((f"{int(seq):02d}", int(seed), int(n)))
        except (TypeError, ValueError):
            raise InputError(f"--synth: {w!r} must look like SEQ:SEED[:FRAMES], e.g. 05:2000:60") from None
        if out[-1][2] < 2:
            raise InputError(f"--synth: {w!r} needs at least 2 frames")
    return out


def open_world(seq: str, seed: int, n: int, cache=None, size=(320, 96), moving_cars: int = 0):
    """Frames 0..n-1 of the cached synthetic world (seq, seed), with depth and flow; moving_cars:
    per 1000 frames (a world of its own)."""
    return open_synthetic_sequence(seq, frames=(0, int(n)), size=tuple(size), seed=int(seed), reason=None,
                                   cache_dir=Path(cache) if cache else None, progress=False,
                                   moving_cars=int(moving_cars))


def synth_samples(worlds, cache=None) -> list[dict]:
    """Every frame of the synthetic ``worlds`` [(seq, seed, frames)] with its exact depth."""
    return [s for seq, seed, n in worlds for s in _world_samples(open_world(seq, seed, n, cache), f"{seq}:{seed}")]


def trajectory_samples(entries, pose_dir, cache=None) -> list[dict]:
    """Every frame of the worlds along real trajectories, entries "SEQ:SEED:A:B"."""
    return [s for e in entries for s in _world_samples(open_trajectory_world(e, pose_dir, cache_dir=cache), e)]


def _world_samples(s, name: str) -> list[dict]:
    return [{"image": s.image(i), "right": s.right_image(i), "intr": s.intrinsics,
             "baseline": s.stereo.baseline if s.stereo else None, "gt": s.depth(i), "id": f"{name}:{i}"}
            for i in range(len(s))]


def run_depth_eval(out: Path, weights=None, root: Path | None = None, seq: str = "00",
                   frames: tuple | None = (0, 10), worlds=(), cache=None, sgbm: bool = True,
                   figure: bool = True, log=None, trajectory_worlds=(), pose_dir=None) -> dict:
    """Score the depth network ``weights`` (None: shipped) on KITTI ``root``/``seq`` (when
    given and present) and on the synthetic ``worlds``; SGBM on its own valid pixels too
    (``sgbm``); ``trajectory_worlds`` ("SEQ:SEED:A:B" along ``pose_dir``/SEQ.txt) as a set of
    their own. Writes OUT/eval_depth.json (and OUT/eval_depth.png) and returns the report."""
    from hybrid_vo.frontend.depth import load_depth_predictor

    if weights is not None and not Path(weights).is_file():
        raise InputError("depth weights not found", weights)
    pred = load_depth_predictor(weights)
    sets = {}
    if root is not None and (Path(root) / "sequences" / seq).is_dir():
        sets[f"kitti_{seq}_velodyne"] = (kitti_samples(Path(root), seq, frames), True)
    elif log is not None:
        log(f"no KITTI sequence {seq} under {root}: no real-data rows" if root else
            "no KITTI root: no real-data rows")
    if worlds:
        sets["synthetic_test"] = (synth_samples(worlds, cache), False)
    if trajectory_worlds:
        sets["synthetic_trajectories"] = (trajectory_samples(trajectory_worlds, pose_dir, cache), False)
    if not sets:
        raise InputError("nothing to evaluate: no KITTI sequence with velodyne scans and no --synth world")
    results, timing = {}, {}
    for name, (samples, crop) in sets.items():
        t = time.perf_counter()
        results[f"{name}/learned"] = evaluate(lambda s: pred.predict_with_error(s["image"], s["intr"]), samples,
                                              crop, with_error=True)
        timing[name] = (time.perf_counter() - t) / max(1, len(samples))
        if sgbm and samples and samples[0]["right"] is not None:
            for s in samples:
                s["sgbm"] = sgbm_depth(s["image"], s["right"], s["intr"], s["baseline"])
            # SGBM has holes: it is scored on its own valid pixels (its coverage is reported)
            r = evaluate(lambda s: np.where(s["sgbm"] > 0, s["sgbm"], np.nan), samples, crop)
            r["coverage_of_gt"] = float(np.mean([np.mean(s["sgbm"][s["gt"] > 0] > 0) for s in samples]))
            results[f"{name}/sgbm"] = r
    report = {"weights": str(weights or "shipped"), "results": results,
              "seconds_per_image_incl_resize": timing,
              "protocol": "mean over images; depth capped at 80 m; KITTI: velodyne gt at full "
                          "resolution, Garg crop; synthetic: dense gt at 320x96"}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "eval_depth.json").write_text(json.dumps(report, indent=2))
    if figure:
        _figure(pred, sets, out / "eval_depth.png")
    return report


def format_depth_report(report: dict) -> str:
    """The text table of a :func:`run_depth_eval` report (metric, median-scaled, by band)."""
    lines = [f"{'set/method':36s} {'scaling':8s} " + " ".join(f"{k:>8s}" for k in KEYS)]
    for name, r in report["results"].items():
        for mode in ("metric", "median_scaled"):
            m = r[mode]
            vals = " ".join(f"{m[k]:8.3f}" if m[k] is not None else f"{'-':>8s}" for k in KEYS)
            lines.append(f"{name:36s} {mode[:8]:8s} {vals}")
    lines.append("by ground-truth depth band (metric): AbsRel mean over images / median of prediction/gt")
    for name, r in report["results"].items():
        cells = [f"{b}: {v['abs_rel']:.3f} / {v['median_ratio']:.3f}" for b, v in r["by_band"].items()
                 if v["abs_rel"] is not None]
        lines.append(f"{name:36s} " + "   ".join(cells))
    conf = {name: r["confidence"] for name, r in report["results"].items() if r.get("confidence", {}).get("spearman") is not None}
    if conf:
        lines.append("confidence channel: mean predicted / true relative error, Spearman rank correlation; "
                     "share kept and AbsRel kept / dropped at confidence >= t")
        for name, c in conf.items():
            cells = [f">={t}: {k['share']:.2f} {k['abs_rel_kept'] or float('nan'):.3f} / {k['abs_rel_dropped'] or float('nan'):.3f}"
                     for t, k in c["kept"].items()]
            lines.append(f"{name:36s} {c['mean_pred_rel']:.3f} / {c['mean_true_rel']:.3f}, rho {c['spearman']:.2f}   " + "   ".join(cells))
    return "\n".join(lines)


def _figure(pred, sets, path: Path) -> None:
    """Input, learned inverse depth and ground-truth inverse depth of two images per set."""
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
    write_figure_atomic(fig, path, dpi=80)
    plt.close(fig)
