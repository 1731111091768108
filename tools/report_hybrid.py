#!/usr/bin/env python
"""Table-I style report of the hybrid odometry on the synthetic test split.

For each synthetic world (default 03, 04, 05, 06, 07, 10, generated once and cached), runs
``hybrid-vo compare``'s methods (fixed-height baseline, PnP, L-VO, fused) and writes per
sequence t_rel (%), r_rel (deg/100 m), ATE, and each stream's mean NEES, plus the mean row,
to OUT/report.md and OUT/report.json (per-sequence compare outputs under OUT/NN/).

    python tools/report_hybrid.py                       # test split, 300 frames per world
    python tools/report_hybrid.py --seqs 05 --frames 200
    python tools/report_hybrid.py --calibrate --seqs 00,02   # PnP covariance scales (train split)

--calibrate runs the PnP stream with unscaled covariance on the given (training) worlds and
prints the variance multipliers cov_scale_rot / cov_scale_trans that make each block's mean
3-dof NEES equal 3, as YAML for --config or the PnPConfig defaults.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TEST_SPLIT = "03,04,05,06,07,10"


def open_world(seq: str, frames: int, size=(320, 96), seed: int = 0):
    from hybrid_vo.datasets.kitti import KittiOdometry
    from hybrid_vo.synth.export import ensure_synthetic_sequence

    root = ensure_synthetic_sequence(seq, size=size, n_frames=frames, seed=seed)
    return KittiOdometry(root, seq, camera=2, size=size, source="synthetic")


def calibrate(seqs: list[str], frames: int, config: str | None, out: Path) -> dict:
    from hybrid_vo.config import load_config
    from hybrid_vo.fusion.nees import nees
    from hybrid_vo.geometry.se3 import relative_poses
    from hybrid_vo.pipeline import PipelineConfig, run_pipeline

    cfg = load_config(PipelineConfig, config, overrides={"pnp.cov_scale_rot": 1.0,
                                                         "pnp.cov_scale_trans": 1.0,
                                                         "lvo.enabled": False})
    rot, tra = [], []
    for s in seqs:
        seq = open_world(s, frames)
        r = run_pipeline(seq, cfg, out_dir=out / f"calib_{s}", streams=("pnp",))
        st = r.streams
        sel = st.status["pnp"].astype(str) == "ok"
        rel = relative_poses(seq.poses)
        T, C = st.T["pnp"][sel], st.cov["pnp"][sel]
        rot.append(nees(T, C, rel[sel], dims=slice(0, 3)))
        tra.append(nees(T, C, rel[sel], dims=slice(3, 6)))
        print(f"{s}: {sel.sum()} pairs, mean NEES rot {rot[-1].mean():.2f}, trans {tra[-1].mean():.2f} "
              f"(depth: {r.depth_source})", file=sys.stderr)
    rot, tra = np.concatenate(rot), np.concatenate(tra)
    # the covariance is inflated by the depth-scale term before the translation NEES is taken,
    # so the multiplier is approximate there; one refinement pass would make it exact
    res = {"cov_scale_rot": float(rot.mean() / 3.0), "cov_scale_trans": float(tra.mean() / 3.0),
           "pairs": int(len(rot)), "sequences": seqs, "frames": frames,
           "depth_source": r.depth_source}
    print(json.dumps(res, indent=2))
    print(f"pnp:\n  cov_scale_rot: {res['cov_scale_rot']:.3g}\n  cov_scale_trans: {res['cov_scale_trans']:.3g}")
    return res


def report(seqs: list[str], frames: int, methods: list[str], config: str | None, out: Path) -> dict:
    from hybrid_vo.cli.compare import run_compare

    rows = {}
    for s in seqs:
        seq = open_world(s, frames)
        summ = run_compare(s, sequence=seq, methods=methods, out=out / s, config=config,
                           plots=True, progress=False)
        rows[s] = summ
        line = ", ".join(f"{m} {r.get('t_rel') if r.get('t_rel') is None else round(r['t_rel'], 2)}"
                         for m, r in summ["methods"].items())
        print(f"{s}: {line}", file=sys.stderr, flush=True)
    return rows


def format_report(rows: dict, methods: list[str]) -> tuple[str, dict]:
    f = lambda v, p=2: "-" if v is None else f"{v:.{p}f}"
    head = ["seq", "m"] + [f"{m} t_rel" for m in methods] + [f"{m} r_rel" for m in methods] + \
           [f"{m} NEES" for m in methods if m in ("pnp", "lvo")]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    acc = {m: {"t_rel": [], "r_rel": []} for m in methods}
    nees_acc = {m: [] for m in ("pnp", "lvo")}
    checks = {}
    for s, summ in rows.items():
        M = summ["methods"]
        cell = lambda m, k: (M.get(m) or {}).get(k)
        for m in methods:
            for k in ("t_rel", "r_rel"):
                if cell(m, k) is not None:
                    acc[m][k].append(cell(m, k))
        for m in ("pnp", "lvo"):
            if cell(m, "nees") is not None:
                nees_acc[m].append(cell(m, "nees"))
        singles = [cell(m, "t_rel") for m in ("pnp", "lvo") if cell(m, "t_rel") is not None]
        if cell("fused", "t_rel") is not None and singles:
            checks[s] = bool(cell("fused", "t_rel") <= min(singles) + 1e-9)
        lines.append("| " + " | ".join([s, f(summ.get("path_length_m"), 0)]
                                       + [f(cell(m, "t_rel")) for m in methods]
                                       + [f(cell(m, "r_rel")) for m in methods]
                                       + [f(cell(m, "nees"), 1) for m in methods if m in ("pnp", "lvo")]) + " |")
    mean = {m: {k: (float(np.mean(v)) if v else None) for k, v in d.items()} for m, d in acc.items()}
    mnees = {m: (float(np.mean(v)) if v else None) for m, v in nees_acc.items()}
    lines.append("| " + " | ".join(["mean", ""] + [f(mean[m]["t_rel"]) for m in methods]
                                   + [f(mean[m]["r_rel"]) for m in methods]
                                   + [f(mnees[m], 1) for m in methods if m in ("pnp", "lvo")]) + " |")
    fused = mean.get("fused", {})
    goals = {"fused_at_or_below_best_single_per_sequence": checks,
             "fused_mean_t_rel_below_2": None if fused.get("t_rel") is None else fused["t_rel"] < 2.0,
             "fused_mean_r_rel_below_1": None if fused.get("r_rel") is None else fused["r_rel"] < 1.0}
    text = "\n".join(lines) + "\n\nt_rel in %, r_rel in deg/100 m (KITTI devkit metric); " \
        "NEES: mean over the stream's accepted pairs, 6 = calibrated\n\ngoals: " + json.dumps(goals)
    return text, {"mean": mean, "mean_nees": mnees, "goals": goals}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seqs", default=TEST_SPLIT)
    ap.add_argument("--frames", type=int, default=300, help="frames per synthetic world")
    ap.add_argument("--methods", default="baseline,pnp,lvo,fused")
    ap.add_argument("--config", default=None, help="pipeline YAML")
    ap.add_argument("--out", type=Path, default=Path("runs/report_hybrid"))
    ap.add_argument("--calibrate", action="store_true", help="PnP covariance scales instead")
    a = ap.parse_args(argv)
    from hybrid_vo.errors import InputError

    seqs = [f"{int(s):02d}" for s in a.seqs.split(",") if s.strip()]
    try:
        if a.calibrate:
            calibrate(seqs, a.frames, a.config, a.out)
            return 0
        methods = [m.strip() for m in a.methods.split(",") if m.strip()]
        rows = report(seqs, a.frames, methods, a.config, a.out)
    except InputError as exc:
        print(f"report_hybrid: error: {exc}", file=sys.stderr)
        return 2
    text, agg = format_report(rows, methods)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "report.md").write_text(text + "\n")
    (a.out / "report.json").write_text(json.dumps({"sequences": rows, **agg}, indent=2))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
