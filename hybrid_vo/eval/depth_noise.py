"""The learned depth's error model, which L-VO's depth augmentation stands in for
(``hybrid-vo eval depth-noise``).

Per frame, the learned depth as the pipeline feeds L-VO (raw, and times the road depth factor)
against the ground truth where both are valid (a synthetic world's exact depth, KITTI velodyne):
- scale: the frame's median log(d_pred / d_gt); reported as its mean over the frames (a bias
  the road factor should remove), its spread (std) and its frame-to-frame spread;
- shape: the std of log(d_pred / d_gt) minus the frame's scale, after a 16 px box filter: the
  smooth part, which ``aug.depth_pixel_noise`` models as a low-resolution field.
Retraining L-VO after the depth network changes takes these figures into its augmentation.
"""
from __future__ import annotations

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.lvo.data import pair_depth_source

MAX_GT_M = 80.0   # ground truth beyond this is not scored


def frame_error(pred: np.ndarray, gt: np.ndarray, box: int = 16) -> tuple[float, float] | None:
    """(scale: median log(pred / gt), shape: std of the box-filtered log ratio minus it) of one
    frame's depth (H, W) m, or None with fewer than 100 pixels valid in both."""
    import cv2

    ok = (pred > 0) & (gt > 0) & np.isfinite(pred) & np.isfinite(gt) & (gt < MAX_GT_M)
    if ok.sum() < 100:
        return None
    r = np.zeros(pred.shape, np.float32)
    r[ok] = np.log(pred[ok] / gt[ok])
    s = float(np.median(r[ok]))
    w = ok.astype(np.float32)
    num = cv2.boxFilter((r - s) * w, -1, (box, box), normalize=False)
    den = cv2.boxFilter(w, -1, (box, box), normalize=False)
    filled = den > box * box / 4
    return s, float(np.std(num[filled] / den[filled]))


def depth_error_model(seq, label: str) -> dict:
    """The error model of the learned depth on every frame of ``seq`` with ground truth:
    {"frames", "raw": {...}, "road": {...}}, each with log_scale_mean, log_scale_std,
    frame_to_frame_log_scale_std and shape_std."""
    from hybrid_vo.road.stream import road_depth_factors

    src = pair_depth_source(seq, "predicted")
    preds, gts = [], []
    for i in range(len(seq)):
        g = seq.depth(i)
        if g is not None:
            preds.append(src(i))
            gts.append(np.asarray(g, np.float32))
    if not preds:
        raise InputError(f"{label}: no frame has ground-truth depth")
    factors = road_depth_factors(preds, seq.intrinsics, seq.source)
    out = {"frames": len(preds)}
    for name, fs in (("raw", np.ones(len(preds))), ("road", factors)):
        st = [e for e in (frame_error(p * np.float32(f), g) for p, g, f in zip(preds, gts, fs)) if e is not None]
        if not st:
            raise InputError(f"{label}: no frame has 100 pixels of valid depth in both")
        sc = np.array([x[0] for x in st])
        out[name] = {"log_scale_mean": float(sc.mean()), "log_scale_std": float(sc.std()),
                     "frame_to_frame_log_scale_std": float(np.std(np.diff(sc))) if len(sc) > 1 else 0.0,
                     "shape_std": float(np.median([x[1] for x in st]))}
    return out


def parse_window(entry: str) -> tuple[str, int, int, int]:
    """"SEQ:SEED:N[:OFFSET]" -> (seq, seed, n, offset): the L-VO training world of ``seed``
    along frames OFFSET..OFFSET+N-1 of the real trajectory of SEQ."""
    try:
        seq, seed, n, *off = entry.strip().split(":")
        if len(off) > 1:
            raise ValueError
        out = f"{int(seq):02d}", int(seed), int(n), int(off[0]) if off else 0
        if out[2] < 2 or out[3] < 0:
            raise ValueError
        return out
    except ValueError:
        raise InputError(f"--synth: {entry!r} must look like SEQ:SEED:N[:OFFSET], e.g. 08:1:120:813") from None
