"""``hybrid-vo compare``: run baseline, PnP, L-VO and fused odometry on one sequence.

Writes DIR/<method>/NN.txt (KITTI poses of the camera used, one line per frame run; TUM
alongside with --tum), DIR/summary.json (../shared/DESIGN.md), a Table-I style table on stdout
and PNG plots. Runs shorter than 100 m have no KITTI segment: then the drift over the run and
per-frame translation, scale and rotation errors are reported instead of t_rel / r_rel.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from hybrid_vo.cli.app import app

METHODS = ("baseline", "pnp", "lvo", "fused", "stereo")
DEFAULT_METHODS = "baseline,pnp,lvo,fused"
# Frames of the synthetic world when no KITTI data is given and --frames is not: long enough
# for KITTI's 100 m segments at the generated speeds, short enough that world generation +
# all methods finish in well under 5 minutes on a 2-core CPU.
DEFAULT_SYNTH_FRAMES = 300


def parse_methods(text: str) -> list[str]:
    from hybrid_vo.errors import InputError

    ms = [m.strip().lower() for m in (text or "").split(",") if m.strip()]
    bad = [m for m in ms if m not in METHODS]
    if bad or not ms:
        raise InputError(f"--methods: unknown method(s) {bad or [text]}; choose from {', '.join(METHODS)}")
    return list(dict.fromkeys(ms))


@app.command()
def compare(
    seq: str = typer.Option(..., "--seq", help="sequence id, e.g. 05"),
    root: Optional[Path] = typer.Option(None, "--root", help="KITTI odometry root (else $HYBRID_VO_KITTI, data/kitti, synthetic)"),
    camera: int = typer.Option(2, "--camera", help="KITTI camera (0, 1 grey; 2, 3 colour)"),
    frames: Optional[str] = typer.Option(None, "--frames", help="A:B = frames A..B-1"),
    size: str = typer.Option("320x96", "--size", help="working size WxH"),
    methods: str = typer.Option(DEFAULT_METHODS, "--methods", help=f"comma list of {', '.join(METHODS)}"),
    out: Path = typer.Option(Path("runs/compare"), "--out", help="output folder"),
    config: Optional[Path] = typer.Option(None, "--config", help="YAML overriding the pipeline config"),
    tum: bool = typer.Option(False, "--tum", help="also write TUM pose files"),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="write PNG plots"),
) -> None:
    """Run each method, print a Table-I style table, write poses, summary.json and plots."""
    from hybrid_vo.cli.common import parse_frames, parse_seq, parse_size

    summary = run_compare(parse_seq(seq, raw_drives=True), root=root, camera=camera, frames=parse_frames(frames),
                          size=parse_size(size), methods=parse_methods(methods), out=out,
                          config=config, tum=tum, plots=plots)
    print(format_table(summary))


# -- the work (importable: tools/report_hybrid.py and the tests call it) --------------------
def run_compare(seq_id: str, root=None, camera: int = 2, frames=None, size=(320, 96),
                methods=("baseline", "pnp", "lvo", "fused"), out: Path | str = "runs/compare",
                config=None, tum: bool = False, plots: bool = True, progress: bool = True,
                sequence=None) -> dict:
    """Run ``methods`` on a sequence and write the outputs; returns the summary dict.
    ``sequence`` (a Sequence) skips opening one from ``seq_id``/``root``."""
    import json
    import time

    import numpy as np

    from hybrid_vo.cli.common import note
    from hybrid_vo.config import load_config
    from hybrid_vo.pipeline import PipelineConfig, check_sequence, run_pipeline

    out = Path(out)
    cfg = load_config(PipelineConfig, config)
    cfg.run.progress = progress
    if "fused" not in methods:  # the streams alone: no graph to build (nor to note)
        cfg.fusion.streams, cfg.fusion.mode = (), "batch"
    if sequence is None:
        from hybrid_vo.datasets.factory import open_sequence, resolve_root

        path, _ = resolve_root(root)
        if path is None and frames is None:
            frames = (0, DEFAULT_SYNTH_FRAMES)
            note(f"hybrid-vo: synthetic world: running frames 0..{DEFAULT_SYNTH_FRAMES - 1} "
                 "(choose others with --frames A:B)")
        sequence = open_sequence(seq_id, root=root, camera=camera, frames=frames, size=size)
    seq = sequence
    check_sequence(seq)
    gt = seq.poses
    n = len(seq)
    first, last = int(seq.frame_ids[0]), int(seq.frame_ids[-1])
    notes: list[str] = []
    results: dict[str, dict] = {}
    traj: dict[str, np.ndarray] = {}

    want_streams = tuple(s for s in ("pnp", "lvo") if s in methods or "fused" in methods)
    pipe = None
    if want_streams:
        pipe = run_pipeline(seq, cfg, out_dir=out / "_state", streams=want_streams)
        notes += pipe.notes
        for m in ("pnp", "lvo", "fused"):
            if m in methods:
                if m in pipe.trajectories:
                    traj[m] = pipe.trajectories[m]
                    results[m] = {"fps": pipe.fps.get(m)}
                else:
                    results[m] = {"skipped": "stream not available (see notes)"}

    for m, modname, fn in (("baseline", "baselines.mono_fixed_height", "run_mono_fixed_height"),
                           ("stereo", "baselines.stereo_pnp", "run_stereo_pnp")):
        if m not in methods:
            continue
        try:
            import importlib

            run = getattr(importlib.import_module(modname), fn)
        except (ImportError, AttributeError) as exc:
            msg = f"{m}: {modname}.{fn} not available ({exc}); skipped"
            note(f"hybrid-vo: {msg}")
            notes.append(msg)
            results[m] = {"skipped": msg}
            continue
        t0 = time.perf_counter()
        try:
            ret = run(seq, progress=progress)
        except Exception as exc:  # a baseline's failure must not lose the other methods
            from hybrid_vo.errors import InputError

            if isinstance(exc, InputError) and m == "stereo":
                msg = f"stereo: {exc}; skipped"
                note(f"hybrid-vo: {msg}")
                notes.append(msg)
                results[m] = {"skipped": msg}
                continue
            raise
        wall = time.perf_counter() - t0
        P = ret[0] if isinstance(ret, tuple) else ret
        P = np.asarray(P, dtype=float)
        if gt is not None:
            P = gt[0] @ np.linalg.inv(P[0]) @ P  # start where the ground truth starts
        traj[m] = P
        results[m] = {"fps": (n - 1) / wall if wall > 0 else None}

    # -- evaluation ---------------------------------------------------------------------
    short = False
    path_len = None
    if gt is not None:
        from hybrid_vo.geometry.se3 import relative_poses

        path_len = float(np.sum(np.linalg.norm(relative_poses(gt)[:, :3, 3], axis=1)))
    for m, P in traj.items():
        results[m].update(evaluate(gt, P))
        if gt is not None and results[m].get("segments") == 0:
            short = True
    if pipe is not None and gt is not None:
        from hybrid_vo.fusion.nees import nees
        from hybrid_vo.geometry.se3 import relative_poses

        rel_gt = relative_poses(gt)
        for s in ("pnp", "lvo"):
            if s in results and s in pipe.trajectories:
                ok = pipe.streams.ok[s]
                from hybrid_vo.pipeline import scale_cov

                C = scale_cov(pipe.streams.cov[s][ok], pipe.cov_scales.get(s, (1.0, 1.0)))  # as fused
                v = nees(pipe.streams.T[s][ok], C, rel_gt[ok]) if ok.any() else np.zeros(0)
                results[s]["nees"] = float(np.mean(v)) if v.size else None
                # the mean is ruled by a few gross failures (which the robust kernel handles);
                # the median of a calibrated 6-dof NEES is 5.35 (chi2(6))
                results[s]["nees_median"] = float(np.median(v)) if v.size else None
                results[s]["ok_pairs"] = int(ok.sum())
                st, cnt = np.unique(pipe.streams.status[s].astype(str), return_counts=True)
                results[s]["status_counts"] = {str(a): int(b) for a, b in zip(st, cnt)}
    if short:
        msg = (f"the run is {path_len:.1f} m long, shorter than KITTI's shortest 100 m segment: "
               "no t_rel / r_rel; drift over the run and per-frame errors are reported instead")
        note(f"hybrid-vo: {msg}")
        notes.append(msg)
    if gt is None:
        notes.append("no ground truth: errors not computed")

    # -- outputs --------------------------------------------------------------------------
    from hybrid_vo.datasets.poses import write_kitti_poses, write_tum_poses

    out.mkdir(parents=True, exist_ok=True)
    times = seq.times if seq.times is not None else 0.1 * np.asarray(seq.frame_ids, dtype=float)
    for m, P in traj.items():
        write_kitti_poses(out / m / f"{seq.name}.txt", P)
        if tum:
            write_tum_poses(out / m / f"{seq.name}.tum", times, P)
    if gt is not None:  # the frames run, for `hybrid-vo eval --gt` or evo beside the methods' files
        write_kitti_poses(out / "gt" / f"{seq.name}.txt", gt)
        if tum:
            write_tum_poses(out / "gt" / f"{seq.name}.tum", times, gt)
    summary = {"sequence": seq.name, "frames": [first, last], "source": seq.source,
               "camera": int(seq.camera), "size": list(seq.size), "n_frames": n,
               "path_length_m": path_len, "short_run": short,
               "methods": {m: _clean(r) for m, r in results.items()}, "notes": notes}
    if pipe is not None:
        summary["stage_ms"] = pipe.stage_ms
        summary["depth_source"] = pipe.depth_source
    if plots and traj:
        summary["plots"] = make_plots(traj, gt, out, seq.name, notes)
    tmp = out / ".summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2))
    tmp.replace(out / "summary.json")
    return summary


def evaluate(gt, est) -> dict:
    """KITTI t_rel / r_rel / segments, ATE (SE(3)-aligned, m), drift and per-frame errors."""
    from hybrid_vo.pipeline import per_frame_errors

    if gt is None:
        return {"t_rel": None, "r_rel": None, "segments": 0, "ate": None}
    from hybrid_vo.eval.kitti_metric import kitti_odometry_errors

    k = kitti_odometry_errors(gt, est)
    pf = per_frame_errors(gt, est)
    drift = {key: pf.pop(key) for key in ("drift_t_m", "drift_t_pct", "drift_r_deg")}
    drift["r_deg_per_100m"] = (100.0 * drift["drift_r_deg"] / pf["path_length_m"]
                               if pf["path_length_m"] > 0 else None)
    return {"t_rel": k.t_rel, "r_rel": k.r_rel, "segments": int(k.segments), "ate": ate_se3(gt, est),
            "drift": drift, "per_frame": pf, "n_frames": int(len(est))}


def ate_se3(gt, est) -> float:
    """Absolute trajectory error (RMSE, m) after SE(3) alignment; the evaluation module's
    :func:`ate` when available."""
    import numpy as np

    try:
        from hybrid_vo.eval.trajectory_metrics import ate

        r = ate(gt, est, align="se3")
        for attr in ("rmse", "ate"):
            if hasattr(r, attr):
                return float(getattr(r, attr))
        if isinstance(r, dict):
            return float(r.get("rmse", r.get("ate")))
        return float(r)
    except ImportError:
        pass
    A, B = est[:, :3, 3], gt[:, :3, 3]
    ma, mb = A.mean(0), B.mean(0)
    U, _, Vt = np.linalg.svd((B - mb).T @ (A - ma))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    res = (A - ma) @ R.T + mb - B
    return float(np.sqrt(np.mean(np.sum(res**2, axis=1))))


def make_plots(traj: dict, gt, out: Path, name: str, notes: list) -> list[str]:
    """Bird's-eye trajectories and (with ground truth ``gt``) errors vs length/speed
    (hybrid_vo.eval.plots)."""
    paths = []
    try:
        from hybrid_vo.eval import plots
    except ImportError as exc:
        notes.append(f"plots skipped: hybrid_vo.eval.plots not available ({exc})")
        return paths
    p = out / f"trajectories_{name}.png"
    try:
        plots.plot_trajectories(traj, gt, p)
        paths.append(str(p))
    except Exception as exc:  # noqa: BLE001 - a plot must not lose the results
        notes.append(f"trajectory plot failed: {type(exc).__name__}: {exc}")
    if gt is None:  # no errors to plot; the trajectories above still are
        return paths
    p = out / f"errors_{name}.png"
    try:
        from hybrid_vo.eval.kitti_metric import kitti_odometry_errors

        errs = {m: kitti_odometry_errors(gt, P) for m, P in traj.items()}
        if any(e.segments for e in errs.values()):
            plots.plot_errors_vs_length_speed(errs, p)
            paths.append(str(p))
    except Exception as exc:  # noqa: BLE001
        notes.append(f"error plot failed: {type(exc).__name__}: {exc}")
    return paths


def _clean(d):
    """JSON-safe: NaN/inf -> None, numpy scalars -> Python."""
    import math

    import numpy as np

    if isinstance(d, dict):
        return {k: _clean(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_clean(v) for v in d]
    if isinstance(d, (np.floating, float)):
        return None if not math.isfinite(float(d)) else float(d)
    if isinstance(d, np.integer):
        return int(d)
    return d


def format_table(summary: dict) -> str:
    """Table-I style: t_rel %, r_rel deg/100 m, ATE m, frames/s per method (drift and
    per-frame errors for runs shorter than 100 m)."""
    f = lambda v, p=2: "-" if v is None else f"{v:.{p}f}"
    head = (f"sequence {summary['sequence']} ({summary['source']}, camera {summary['camera']}, "
            f"frames {summary['frames'][0]}-{summary['frames'][1]}, "
            f"{f(summary.get('path_length_m'), 1)} m)")
    lines = [head]
    if summary.get("short_run"):
        lines.append(f"{'method':<10}{'drift %':>9}{'drift deg':>10}{'ATE m':>8}{'t_err m/fr':>11}"
                     f"{'scale %':>9}{'r_err deg':>10}{'fps':>7}{'NEES':>7}")
    else:
        lines.append(f"{'method':<10}{'t_rel %':>9}{'r_rel':>8}{'ATE m':>8}{'seg':>5}{'scale %':>9}"
                     f"{'fps':>7}{'NEES':>7}")
    for m, r in summary["methods"].items():
        if "skipped" in r:
            lines.append(f"{m:<10}  skipped: {r['skipped']}")
            continue
        pf = r.get("per_frame") or {}
        dr = r.get("drift") or {}
        if summary.get("short_run"):
            lines.append(f"{m:<10}{f(dr.get('drift_t_pct')):>9}{f(dr.get('drift_r_deg')):>10}"
                         f"{f(r.get('ate')):>8}{f(pf.get('trans_err_m'), 3):>11}"
                         f"{f(pf.get('scale_err_pct'), 1):>9}{f(pf.get('rot_err_deg'), 3):>10}"
                         f"{f(r.get('fps'), 1):>7}{f(r.get('nees'), 1):>7}")
        else:
            lines.append(f"{m:<10}{f(r.get('t_rel')):>9}{f(r.get('r_rel')):>8}{f(r.get('ate')):>8}"
                         f"{r.get('segments', 0):>5}{f(pf.get('scale_err_pct'), 1):>9}"
                         f"{f(r.get('fps'), 1):>7}{f(r.get('nees'), 1):>7}")
    lines.append("t_rel in %, r_rel in deg/100 m (KITTI devkit); NEES: mean over the stream's "
                 "accepted pairs (6 = calibrated)")
    for n_ in summary.get("notes", []):
        lines.append(f"note: {n_}")
    return "\n".join(lines)
