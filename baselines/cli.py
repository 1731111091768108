"""The command line both baselines share (``python -m baselines.<name> --seq NN ...``).

Opens the sequence with :func:`hybrid_vo.datasets.factory.open_sequence` (full resolution by
default, as the paper ran VISO2-M at 1242 x 376), runs the method, writes ``OUT/NN.txt``
(KITTI poses, one line per frame run) and ``OUT/NN_info.json`` (per-frame status), and prints
the errors against the ground truth when it exists. Bad input: one line on stderr, exit 2.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np


def build_parser(prog: str, description: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog, description=description)
    ap.add_argument("--seq", required=True, help="sequence number, e.g. 05")
    ap.add_argument("--root", default=None,
                    help="KITTI odometry root (default: $HYBRID_VO_KITTI, data/kitti, else the "
                         "synthetic world)")
    ap.add_argument("--camera", type=int, default=2, help="KITTI camera (0/1 grey, 2/3 colour)")
    ap.add_argument("--frames", default=None, help="A:B = frames A..B-1 (default: all)")
    ap.add_argument("--size", default="full",
                    help="working size WxH, or 'full' for the native resolution (default; "
                         "the paper ran VISO2-M at 1242x376)")
    ap.add_argument("--out", required=True, help="output folder for NN.txt and NN_info.json")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def trajectory_report(gt: np.ndarray, est: np.ndarray) -> dict:
    """Errors of est against gt (both (N, 4, 4)); KITTI segment errors when the foundation's
    metric module is installed and the run is long enough."""
    from baselines.common import per_frame_errors, summarize_errors
    from hybrid_vo.geometry.se3 import invert

    gt = invert(gt[0]) @ gt
    report = summarize_errors(per_frame_errors(gt, est))
    try:
        from hybrid_vo.eval.kitti_metric import kitti_odometry_errors
    except ImportError:
        return report
    k = kitti_odometry_errors(gt, est)
    report.update(t_rel=k.t_rel, r_rel=k.r_rel, segments=int(k.segments))
    try:
        from hybrid_vo.eval.trajectory_metrics import ate

        a = ate(gt, est, align="se3")
        report["ate_se3_m"] = float(getattr(a, "rmse", a) if not isinstance(a, dict) else a["rmse"])
    except Exception:  # noqa: BLE001 - the metric module is optional here
        pass
    return report


def run_baseline_cli(argv: list[str] | None, prog: str, description: str,
                     method: Callable, needs_stereo: bool,
                     extra_args: Callable[[argparse.ArgumentParser], object] | None = None) -> int:
    """Parse arguments, open the sequence, run ``method(seq, args) -> (poses, info)``, write
    and report. Returns the exit status (0, or 2 for bad input)."""
    from hybrid_vo.datasets.selection import parse_frames, parse_seq, parse_size
    from hybrid_vo.errors import InputError

    ap = build_parser(prog, description)
    if extra_args is not None:
        extra_args(ap)
    args = ap.parse_args(argv)
    try:
        seq_id = parse_seq(args.seq)
        frames = parse_frames(args.frames)
        size = None if args.size.strip().lower() == "full" else parse_size(args.size)
        from hybrid_vo.datasets.factory import open_sequence
        from hybrid_vo.io.poses import write_kitti_poses

        seq = open_sequence(seq_id, root=args.root, camera=args.camera, frames=frames, size=size)
        t0 = time.perf_counter()
        poses, info = method(seq, args)
        elapsed = time.perf_counter() - t0
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_kitti_poses(out / f"{seq_id}.txt", poses)
        report = {"sequence": seq_id, "source": seq.source, "frames": [int(seq.frame_ids[0]),
                  int(seq.frame_ids[-1])], "size": list(seq.size),
                  "fps": (len(seq) - 1) / max(elapsed, 1e-9),
                  "failed_frames": info.get("n_failed", 0)}
        gt = seq.poses
        if gt is not None:
            report.update(trajectory_report(np.asarray(gt), poses))
        _write_json(out / f"{seq_id}_info.json", {"report": report, "info": info})
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for k, v in report.items():
        print(f"{k:>22}: {v:.4g}" if isinstance(v, float) else f"{k:>22}: {v}")
    print(f"{'poses':>22}: {out / (seq_id + '.txt')}")
    return 0


def _write_json(path: Path, obj: dict) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=_json_default))
    tmp.replace(path)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
