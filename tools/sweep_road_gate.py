"""Choose road.max_log_disagreement offline, over the saved streams of report runs.

The gate acts after the road trackers, so re-fusing saved streams with a tighter gate is exact:
a pair the run kept is dropped when |log(|t_road| / |t_pnp|)| exceeds the gate. Run the
reports with the loosest gate to sweep (e.g. `road: {max_log_disagreement: 0.3}`) first:

    python tools/report_hybrid.py --seqs 00,02,08 --config loose.yaml --out runs/train_loose
    python tools/report_hybrid.py --kitti ../shared/data/kitti --config loose.yaml --out runs/kitti_loose
    python tools/sweep_road_gate.py --synthetic runs/train_loose --seqs 00,02,08 \\
        --kitti-run runs/kitti_loose --gates 0.15,0.2,0.25,0.3

Prints, per gate, the fused t_rel of each synthetic world (and their mean) and the per-pair
scale error of each real clip (and the pooled one). Never give it the test split's worlds.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

CLIPS = {"01": (0, (0, 51)), "02": (2, (0, 10)), "08": (2, (0, 10)), "09": (2, (0, 10))}


def _load(path: Path):
    from hybrid_vo.odometry.results import StreamResults

    return StreamResults.load(path, json.loads(str(np.load(path)["meta"])))


def _gated_fused(res, gate: float, T0):
    from hybrid_vo.fusion.streams import fuse, stream_cov_scales
    from hybrid_vo.odometry.config import FusionConfig

    with np.errstate(divide="ignore", invalid="ignore"):
        lr = np.abs(np.log(np.linalg.norm(res.T["road"][:, :3, 3], axis=1)
                           / np.linalg.norm(res.T["pnp"][:, :3, 3], axis=1)))
    kept = res.ok["road"] & (lr <= gate)
    cfg = FusionConfig()
    return fuse(dataclasses.replace(res, ok={**res.ok, "road": kept}), cfg, T0,
                scales=stream_cov_scales(cfg, "learned"))[0].optimize()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--synthetic", type=Path, help="report_hybrid output folder of synthetic worlds")
    ap.add_argument("--seqs", default="00,02,08")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--kitti-run", type=Path, help="report_hybrid --kitti output folder")
    ap.add_argument("--kitti-root", type=Path, default=None, help="KITTI root (default: the shared data)")
    ap.add_argument("--gates", default="0.15,0.2,0.25,0.3")
    ap.add_argument("--score-frames", default="",
                    help="SEQ:N,...: score only frames 0..N-1 of these worlds (the generated drive of 02 "
                         "sinks the camera into the road from frame 190 on: hybrid_vo.synth.checks)")
    a = ap.parse_args(argv)
    from hybrid_vo.datasets.factory import open_sequence, open_synthetic_sequence
    from hybrid_vo.datasets.shared import shared_data_dir
    from hybrid_vo.datasets.splits import refuse_test_split
    from hybrid_vo.errors import InputError
    from hybrid_vo.eval.kitti_metric import kitti_odometry_errors
    from hybrid_vo.eval.trajectory_metrics import per_frame_errors

    seqs = [s.strip() for s in a.seqs.split(",") if s.strip()]
    try:
        refuse_test_split(seqs if a.synthetic else [], "choosing the road gate")
    except InputError as exc:
        print(f"sweep_road_gate: error: {exc}", file=sys.stderr)
        return 2
    gates = [float(g) for g in a.gates.split(",")]
    limit = {k: int(v) for k, v in (x.split(":") for x in a.score_frames.split(",") if x.strip())}
    rows = {g: {"synthetic": [], "real": []} for g in gates}
    if a.synthetic:
        for s in seqs:
            res = _load(a.synthetic / s / "_state" / "streams.npz")
            gt = open_synthetic_sequence(s, frames=(0, a.frames), reason=None).poses
            n = limit.get(s, len(gt))
            for g in gates:
                rows[g]["synthetic"].append(kitti_odometry_errors(gt[:n], _gated_fused(res, g, gt[0])[:n]).t_rel)
    if a.kitti_run:
        root = a.kitti_root or shared_data_dir() / "kitti"
        for s, (cam, fr) in CLIPS.items():
            res = _load(a.kitti_run / f"kitti_{s}" / "_state" / "streams.npz")
            gt = open_sequence(s, root=root, camera=cam, frames=fr, size=(320, 96)).poses
            for g in gates:
                rows[g]["real"].append((per_frame_errors(gt, _gated_fused(res, g, gt[0]))["scale_err_pct"], len(gt) - 1))
    for g in gates:
        syn, real = rows[g]["synthetic"], np.array(rows[g]["real"]).reshape(-1, 2)
        line = f"gate {g:.2f}:"
        if syn:
            line += " synthetic t_rel " + " ".join(f"{x:.2f}" for x in syn) + f" (mean {np.mean(syn):.2f})"
        if len(real):
            pooled = float(np.sum(real[:, 0] * real[:, 1]) / np.sum(real[:, 1]))
            line += " | real scale % " + " ".join(f"{x:.1f}" for x in real[:, 0]) + f" (pooled {pooled:.2f})"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
