#!/usr/bin/env python
"""Table-I style report of the hybrid odometry on the synthetic test split.

For each synthetic world (default 03, 04, 05, 06, 07, 10, generated once and cached), runs
``hybrid-vo compare``'s methods (fixed-height baseline, with the road stream's camera unless
``--baseline-camera paper``: the paper's VISO2-M 1.7 m, -0.03 rad; PnP, L-VO, fused) and writes per
sequence t_rel (%), r_rel (deg/100 m), ATE, and each stream's mean NEES, plus the mean row,
to OUT/report.md and OUT/report.json (per-sequence compare outputs under OUT/NN/).

    python tools/report_hybrid.py                       # test split, 300 frames per world
    python tools/report_hybrid.py --seqs 05 --frames 200
    python tools/report_hybrid.py --calibrate --seqs 00,02   # PnP covariance scales (train split)
    python tools/report_hybrid.py --trajectories ../shared/data/kitti/poses --seed 3000 --frames 800
                                                        # worlds along the real test trajectories

--kitti ROOT runs the methods on the short real KITTI clips instead (01 frames 0-50 grey
camera 0; 00, 02, 08, 09 colour camera 2, as many frames as present) and tabulates, per clip
and method, the per-frame translation error (m), scale error (%), rotation error (deg) and the
drift over the clip (these clips are shorter than 100 m: no t_rel / r_rel), and for the
pipeline's streams the pairs they accepted and the scale error of their own measurements there
(the trajectory columns also count the constant-velocity guesses of the pairs a stream
refused: the road stream's leading refusals enter them as standing still).

--calibrate runs the PnP stream with unscaled covariance on the given (training) worlds and
prints the variance multipliers (essential_)cov_scale_rot / _trans that make each block's 3-dof
NEES calibrated (mean = 3 with SGBM depth; median = 2.366 with learned depth, whose few gross
failures rule the mean), as YAML for --config or the PnPConfig defaults.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


TEST_SPLIT = "03,04,05,06,07,10"


def open_world(seq: str, frames: int, size=(320, 96), seed: int = 0, trajectories: Path | None = None):
    """The world a report scores (hybrid_vo.datasets.factory.open_tuning_world)."""
    from hybrid_vo.datasets.factory import open_tuning_world

    return open_tuning_world(seq, frames, size=size, seed=seed, trajectories=trajectories)


def calibrate(seqs: list[str], frames: int, config: str | None, out: Path, seed: int = 0,
              allow_test_split: bool = False) -> dict:
    """hybrid_vo.eval.calibrate.run_calibration (``hybrid-vo calibrate``), printed as before."""
    from hybrid_vo.eval.calibrate import calibration_yaml, run_calibration

    res = run_calibration(seqs, frames, config, out, seed=seed, allow_test_split=allow_test_split,
                          log=lambda m: print(m, file=sys.stderr, flush=True))
    print(json.dumps(res, indent=2))
    print(calibration_yaml(res))
    return res


def report(seqs: list[str], frames: int, methods: list[str], config: str | None, out: Path,
           seed: int = 0, baseline_cam: str = "road", trajectories: Path | None = None,
           preset: str = "default") -> dict:
    from hybrid_vo.eval.compare import run_compare

    rows = {}
    for s in seqs:
        seq = open_world(s, frames, seed=seed, trajectories=trajectories)
        summ = run_compare(s, sequence=seq, methods=methods, out=out / s, config=config,
                           plots=True, progress=False, baseline_cam=baseline_cam, preset=preset)
        rows[s] = summ
        line = ", ".join(f"{m} {r.get('t_rel') if r.get('t_rel') is None else round(r['t_rel'], 2)}"
                         for m, r in summ["methods"].items())
        print(f"{s}: {line}", file=sys.stderr, flush=True)
    return rows


KITTI_CLIPS = (("01", 0, (0, 51)), ("00", 2, None), ("02", 2, None), ("08", 2, None), ("09", 2, None))


def baseline_notes(rows: dict) -> list[str]:
    """The baseline's cameras over the runs ``rows`` (summaries), one line each."""
    from hybrid_vo.eval.compare import camera_note

    cams = [summ["methods"]["baseline"]["camera"] for summ in rows.values()
            if "camera" in summ["methods"].get("baseline", {})]
    return sorted({camera_note(c) for c in cams})


def kitti_clips(root: Path, methods: list[str], config: str | None, out: Path,
                baseline_cam: str = "road", preset: str = "default") -> tuple[str, dict]:
    from hybrid_vo.eval.compare import run_compare
    from hybrid_vo.datasets.kitti import KittiOdometry

    f = lambda v, p=3: "-" if v is None else f"{v:.{p}f}"
    lines = ["| clip | m | method | t_err m/frame | scale err % (mean / median) | r_err deg/frame | drift % | fps "
             "| accepted pairs: n / scale err % |",
             "|---|---|---|---|---|---|---|---|---|"]
    rows = {}
    for seq_id, cam, frames in KITTI_CLIPS:
        seq = KittiOdometry(root, seq_id, camera=cam, frames=frames, source="kitti")
        summ = run_compare(seq_id, sequence=seq, methods=methods + (["stereo"] if "stereo" not in methods else []),
                           out=out / f"kitti_{seq_id}", config=config, plots=True, progress=False,
                           baseline_cam=baseline_cam, preset=preset)
        rows[seq_id] = summ
        for m, r in summ["methods"].items():
            if "skipped" in r:
                lines.append(f"| {seq_id} cam{cam} | | {m} | skipped | | | | | |")
                continue
            pf, dr = r["per_frame"], r["drift"]
            own = (f"{r['ok_pairs']} / {f(r.get('ok_scale_err_pct'), 1)}" if "ok_pairs" in r else "-")
            lines.append(f"| {seq_id} cam{cam} {summ['frames'][0]}-{summ['frames'][1]} | "
                         f"{f(summ['path_length_m'], 1)} | {m} | {f(pf['trans_err_m'])} | "
                         f"{f(pf['scale_err_pct'], 1)} / {f(pf['scale_err_median_pct'], 1)} | "
                         f"{f(pf['rot_err_deg'])} | {f(dr['drift_t_pct'], 1)} | {f(r.get('fps'), 1)} | {own} |")
    return "\n".join(lines + [""] + baseline_notes(rows)), rows


def format_report(rows: dict, methods: list[str]) -> tuple[str, dict]:
    f = lambda v, p=2: "-" if v is None else f"{v:.{p}f}"
    head = ["seq", "m"] + [f"{m} t_rel" for m in methods] + [f"{m} r_rel" for m in methods] + \
           [f"{m} NEES mean / med" for m in methods if m in ("pnp", "lvo")]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    acc = {m: {"t_rel": [], "r_rel": []} for m in methods}
    nees_acc = {m: [] for m in ("pnp", "lvo")}
    nees_med_acc = {m: [] for m in ("pnp", "lvo")}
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
            if cell(m, "nees_median") is not None:
                nees_med_acc[m].append(cell(m, "nees_median"))
        singles = [cell(m, "t_rel") for m in ("pnp", "lvo") if cell(m, "t_rel") is not None]
        if cell("fused", "t_rel") is not None and singles:
            checks[s] = bool(cell("fused", "t_rel") <= min(singles) + 1e-9)
        lines.append("| " + " | ".join([s, f(summ.get("path_length_m"), 0)]
                                       + [f(cell(m, "t_rel")) for m in methods]
                                       + [f(cell(m, "r_rel")) for m in methods]
                                       + [f"{f(cell(m, 'nees'), 1)} / {f(cell(m, 'nees_median'), 1)}"
                                          for m in methods if m in ("pnp", "lvo")]) + " |")
    mean = {m: {k: (float(np.mean(v)) if v else None) for k, v in d.items()} for m, d in acc.items()}
    mnees = {m: (float(np.mean(v)) if v else None) for m, v in nees_acc.items()}
    mnees_med = {m: (float(np.median(v)) if v else None) for m, v in nees_med_acc.items()}
    lines.append("| " + " | ".join(["mean", ""] + [f(mean[m]["t_rel"]) for m in methods]
                                   + [f(mean[m]["r_rel"]) for m in methods]
                                   + [f"{f(mnees[m], 1)} / {f(mnees_med[m], 1)}"
                                      for m in methods if m in ("pnp", "lvo")]) + " |")
    fused = mean.get("fused", {})
    goals = {"fused_at_or_below_best_single_per_sequence": checks,
             "fused_mean_t_rel_below_2": None if fused.get("t_rel") is None else fused["t_rel"] < 2.0,
             "fused_mean_r_rel_below_1": None if fused.get("r_rel") is None else fused["r_rel"] < 1.0}
    text = "\n".join(lines) + "\n\nt_rel in %, r_rel in deg/100 m (KITTI devkit metric); " \
        "NEES: mean / median over the stream's accepted pairs, with the fusion-time multipliers " \
        "(calibrated: 6 / 5.35; mean row: mean of the means / median of the medians)\n" + \
        "".join(f"{n}\n" for n in baseline_notes(rows)) + "\ngoals: " + json.dumps(goals)
    return text, {"mean": mean, "mean_nees": mnees, "median_nees": mnees_med, "goals": goals}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seqs", default=TEST_SPLIT)
    ap.add_argument("--frames", type=int, default=300, help="frames per synthetic world")
    ap.add_argument("--seed", type=int, default=None,
                    help="world seed (default: 0 for the report, the test split's; with --calibrate "
                         "hybrid_vo.datasets.splits.TUNING_SEED, 50: worlds no shipped network saw)")
    ap.add_argument("--methods", default="baseline,pnp,lvo,fused")
    ap.add_argument("--preset", default="default", help="pipeline preset (fast, default, accurate; hybrid_vo.presets)")
    ap.add_argument("--config", default=None, help="pipeline YAML (on top of the preset)")
    ap.add_argument("--out", type=Path, default=Path("runs/report_hybrid"))
    ap.add_argument("--calibrate", action="store_true",
                    help="PnP covariance scales instead (give training worlds: the test split is refused)")
    ap.add_argument("--allow-test-split", action="store_true",
                    help="with --calibrate: let test-split worlds be calibrated on (for diagnosis only)")
    ap.add_argument("--kitti", type=Path, default=None, help="real KITTI root: per-frame errors on its clips")
    ap.add_argument("--trajectories", type=Path, default=None,
                    help="folder of KITTI pose files: worlds laid along these real trajectories (SEQ.txt) "
                         "instead of their generated drives")
    ap.add_argument("--baseline-camera", default="road",
                    help="the fixed-height baseline's camera: road (the road stream's, default) or paper "
                         "(the paper's VISO2-M 1.7 m, -0.03 rad)")
    a = ap.parse_args(argv)
    from hybrid_vo.errors import InputError

    seqs = [f"{int(s):02d}" for s in a.seqs.split(",") if s.strip()]
    try:
        if a.calibrate:
            from hybrid_vo.datasets.splits import TUNING_SEED

            calibrate(seqs, a.frames, a.config, a.out, seed=TUNING_SEED if a.seed is None else a.seed,
                      allow_test_split=a.allow_test_split)
            return 0
        methods = [m.strip() for m in a.methods.split(",") if m.strip()]
        if a.kitti is not None:
            text, rows = kitti_clips(a.kitti, methods, a.config, a.out, baseline_cam=a.baseline_camera,
                                     preset=a.preset)
            a.out.mkdir(parents=True, exist_ok=True)
            (a.out / "kitti_clips.md").write_text(text + "\n")
            (a.out / "kitti_clips.json").write_text(json.dumps(rows, indent=2))
            print(text)
            return 0
        rows = report(seqs, a.frames, methods, a.config, a.out, seed=a.seed or 0,
                      baseline_cam=a.baseline_camera, trajectories=a.trajectories, preset=a.preset)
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
