"""A compare run: every method on one sequence, evaluated, written and summarised.

:func:`run_compare` runs the pipeline's streams (PnP, L-VO, fused) and the baselines, scores
each trajectory (:func:`evaluate`: KITTI t_rel / r_rel, ATE, drift and per-frame errors), the
streams' NEES, and writes OUT/<method>/NN.txt, OUT/gt/NN.txt, OUT/config.yaml (the
configuration that ran), OUT/summary.json (docs/conventions.md; paths relative to OUT) and PNG
plots. :func:`format_table` renders a summary as the Table-I style text ``hybrid-vo compare``
prints. Runs shorter than 100 m have no KITTI segment: then the drift over the run and
per-frame translation, scale and rotation errors are reported instead of t_rel / r_rel.
"""
from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path

import numpy as np

from hybrid_vo.config import save_config
from hybrid_vo.datasets.checks import check_sequence
from hybrid_vo.datasets.factory import open_sequence, resolve_root
from hybrid_vo.errors import InputError
from hybrid_vo.eval import plots
from hybrid_vo.eval.kitti_metric import kitti_odometry_errors
from hybrid_vo.eval.trajectory_metrics import ate, path_length, per_frame_errors, step_scale_errors
from hybrid_vo.fusion.nees import nees
from hybrid_vo.fusion.streams import scale_cov
from hybrid_vo.geometry.se3 import relative_poses
from hybrid_vo.io.poses import write_kitti_poses, write_tum_poses
from hybrid_vo.streams import ALL_STREAMS as STREAM_METHODS

log = logging.getLogger(__name__)
METHODS = ("baseline", *STREAM_METHODS, "fused", "stereo")
DEFAULT_METHODS = ("baseline", *STREAM_METHODS, "fused")
# the fixed-height baseline's camera (height, pitch): the road stream's for the data source
# ("road", the default: one camera for every method of a run) or the paper's VISO2-M values
# ("paper": 1.7 m, -0.03 rad, baselines.mono_fixed_height.PAPER_CAMERA)
BASELINE_CAMERAS = ("road", "paper")
# Frames of the synthetic world when no KITTI data is given and no clip is: long enough for
# KITTI's 100 m segments at the generated speeds, short enough that world generation and all
# methods finish in well under 5 minutes on a 2-core CPU.
DEFAULT_SYNTH_FRAMES = 300


def parse_methods(text: str) -> list[str]:
    """'pnp, fused' -> ['pnp', 'fused'] (known methods, in order, once each)."""
    ms = [m.strip().lower() for m in (text or "").split(",") if m.strip()]
    bad = [m for m in ms if m not in METHODS]
    if bad or not ms:
        raise InputError(f"--methods: unknown method(s) {bad or [text]}; choose from {', '.join(METHODS)}")
    return list(dict.fromkeys(ms))


def check_baseline_camera(which: str) -> str:
    """``which`` if it names a baseline camera (:data:`BASELINE_CAMERAS`), else InputError."""
    if which not in BASELINE_CAMERAS:
        raise InputError(f"--baseline-camera: expected one of {', '.join(BASELINE_CAMERAS)}, got {which!r}")
    return which


def baseline_camera(cfg, source: str, which: str = "road", rig_pitch_rad: float | None = None) -> dict:
    """The fixed-height baseline's camera, {"height_m", "pitch_rad", "from"}: with "road" the
    road stream's (``road.camera_height_m`` / ``road.pitch_rad`` of the PipelineConfig ``cfg``,
    or the sequence's rig pitch ``rig_pitch_rad`` or the data ``source``'s defaults:
    :func:`hybrid_vo.road.config.road_camera`), with "paper" the values the paper ran
    VISO2-M with."""
    if check_baseline_camera(which) == "paper":
        from baselines.mono_fixed_height import PAPER_CAMERA as cam
    else:
        from hybrid_vo.road.config import road_camera

        cam = road_camera(source, cfg.road.camera_height_m, cfg.road.pitch_rad, rig_pitch_rad)
    return {"height_m": float(cam[0]), "pitch_rad": float(cam[1]), "from": which}


def camera_note(camera: dict) -> str:
    """One line naming the baseline's camera and where it comes from."""
    whose = "the paper's VISO2-M camera" if camera["from"] == "paper" else "the road stream's camera"
    return (f"baseline: {whose}, height {camera['height_m']:.2f} m, pitch "
            f"{camera['pitch_rad']:.3f} rad")


def run_compare(seq_id: str, root=None, camera: int = 2, frames=None, size=(320, 96),
                methods=DEFAULT_METHODS, out: Path | str = "runs/compare", config=None,
                tum: bool = False, plots: bool = True, progress: bool = True, sequence=None,
                overrides: dict | None = None, baseline_cam: str = "road", preset: str = "default") -> dict:
    """Run ``methods`` on a sequence and write the outputs; returns the summary dict.

    preset: the shipped pipeline preset (:mod:`hybrid_vo.presets`); config: a YAML file on top
    of it (``overrides``: dotted keys on top of both);
    ``sequence`` (a Sequence) skips opening one from ``seq_id``/``root``; ``baseline_cam``: the
    fixed-height baseline's camera (:data:`BASELINE_CAMERAS`, :func:`baseline_camera`).
    """
    from hybrid_vo.odometry.config import load_pipeline_config

    out = Path(out)
    cfg = load_pipeline_config(preset, config, overrides)  # refused here, before any work
    check_baseline_camera(baseline_cam)
    cfg.run.progress = progress
    if "fused" not in methods:  # the streams alone: no graph to build (nor to note)
        cfg.fusion.streams, cfg.fusion.mode = (), "batch"
    seq = sequence if sequence is not None else _open(seq_id, root, camera, frames, size)

    check_sequence(seq)
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / "config.yaml")
    notes: list[str] = []
    results: dict[str, dict] = {}
    traj: dict[str, np.ndarray] = {}
    pipe = _run_streams(seq, cfg, methods, out, traj, results, notes)
    for m in ("baseline", "stereo"):
        if m in methods:
            cam = baseline_camera(cfg, seq.source, baseline_cam, seq.rig_pitch_rad) if m == "baseline" else None
            _run_baseline(m, seq, progress, traj, results, notes, cam)
    gt = seq.poses
    path_len = None if gt is None else _path_length(gt)
    short = _score(gt, traj, pipe, results)
    if short:
        msg = (f"the run is {path_len:.1f} m long, shorter than KITTI's shortest 100 m segment: "
               "no t_rel / r_rel; drift over the run and per-frame errors are reported instead")
        log.info(f"hybrid-vo: {msg}")
        notes.append(msg)
    if gt is None:
        notes.append("no ground truth: errors not computed")
    _write_poses(seq, traj, out, tum)
    summary = {"sequence": seq.name, "frames": [int(seq.frame_ids[0]), int(seq.frame_ids[-1])],
               "source": seq.source, "camera": int(seq.camera), "size": list(seq.size), "n_frames": len(seq),
               "path_length_m": path_len, "short_run": short, "preset": preset, "config": "config.yaml",
               "methods": {m: clean_json(r) for m, r in results.items()}, "notes": notes}
    if pipe is not None:
        summary.update(_pipeline_summary(pipe, out))
    if plots and traj:
        summary["plots"] = make_plots(traj, gt, out, seq.name, notes)
    tmp = out / ".summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2))
    tmp.replace(out / "summary.json")
    return summary


def _score(gt, traj: dict, pipe, results: dict) -> bool:
    """Every method's errors against the ground truth ``gt`` into ``results`` (and the streams'
    NEES); True when the run is shorter than KITTI's shortest segment."""
    short = False
    for m, P in traj.items():
        results[m].update(evaluate(gt, P))
        short |= gt is not None and results[m].get("segments") == 0
    if pipe is not None and gt is not None:
        _stream_nees(pipe, gt, results)
    return short


def _pipeline_summary(pipe, out: Path) -> dict:
    """The pipeline run's part of summary.json: stage times, depth source, the fusion's checks
    and the depth adaptation (its weights' path relative to the output folder)."""
    part = {"stage_ms": pipe.stage_ms, "depth_source": pipe.depth_source}
    if pipe.fusion_check:
        part["fusion_check"] = pipe.fusion_check
    if pipe.depth_adapt:
        rel = os.path.relpath(pipe.depth_adapt["weights"], out)
        part["depth_adapt"] = clean_json({**pipe.depth_adapt, "weights": rel})
    return part


def _open(seq_id, root, camera, frames, size):
    path, _ = resolve_root(root)
    if path is None and frames is None:
        frames = (0, DEFAULT_SYNTH_FRAMES)
        log.info(f"hybrid-vo: synthetic world: running frames 0..{DEFAULT_SYNTH_FRAMES - 1} "
                 "(choose others with --frames A:B)")
    return open_sequence(seq_id, root=root, camera=camera, frames=frames, size=size)


def _run_streams(seq, cfg, methods, out: Path, traj: dict, results: dict, notes: list):
    """The pipeline's streams that ``methods`` need (PnP and L-VO for "fused")."""
    from hybrid_vo.pipeline import run_pipeline

    want = tuple(s for s in STREAM_METHODS if s in methods or "fused" in methods)
    if not want:
        return None
    pipe = run_pipeline(seq, cfg, out_dir=out / "_state", streams=want)
    notes += pipe.notes
    for m in (*STREAM_METHODS, "fused"):
        if m in methods:
            if m in pipe.trajectories:
                traj[m] = pipe.trajectories[m]
                results[m] = {"fps": pipe.fps.get(m)}
            elif m == "lvo" and not cfg.lvo.enabled:
                results[m] = {"skipped": "disabled (lvo.enabled: false, as in the fast preset)"}
            elif m == "road" and not cfg.road.enabled:
                results[m] = {"skipped": "disabled (road.enabled: false)"}
            else:
                results[m] = {"skipped": "stream not available (see notes)"}
    return pipe


def _run_baseline(m: str, seq, progress: bool, traj: dict, results: dict, notes: list,
                  camera: dict | None = None) -> None:
    """The fixed-height monocular baseline ("baseline", with ``camera``: :func:`baseline_camera`,
    named in the notes and its results) or stereo PnP ("stereo"); a sequence without a right
    camera skips the stereo one with a note."""
    kw = {}
    if m == "baseline":
        from baselines.mono_fixed_height import run_mono_fixed_height as run

        kw = {"height": camera["height_m"], "pitch": camera["pitch_rad"]}
        notes.append(camera_note(camera))
    else:
        from baselines.stereo_pnp import run_stereo_pnp as run
    t0 = time.perf_counter()
    try:
        ret = run(seq, progress=progress, **kw)
    except InputError as exc:
        if m != "stereo":
            raise
        msg = f"stereo: {exc}; skipped"
        log.warning(f"hybrid-vo: {msg}")
        notes.append(msg)
        results[m] = {"skipped": msg}
        return
    wall = time.perf_counter() - t0
    P = np.asarray(ret[0] if isinstance(ret, tuple) else ret, dtype=float)
    if seq.poses is not None:
        P = seq.poses[0] @ np.linalg.inv(P[0]) @ P  # start where the ground truth starts
    traj[m] = P
    results[m] = {"fps": (len(seq) - 1) / wall if wall > 0 else None}
    if camera is not None:
        results[m]["camera"] = camera


def _stream_nees(pipe, gt: np.ndarray, results: dict) -> None:
    """NEES of each stream's accepted pairs with its fusion-time covariance, their number and
    mean per-pair scale error (%, steps of 5 cm or more), and statuses (the road stream's NEES
    of its length alone: 1 dof, calibrated mean 1, median 0.455)."""
    from hybrid_vo.road.measurement import length_nees

    rel_gt = relative_poses(gt)
    for s in STREAM_METHODS:
        if s in results and s in pipe.trajectories:
            ok = pipe.streams.ok[s]
            C = scale_cov(pipe.streams.cov[s][ok], pipe.cov_scales.get(s, (1.0, 1.0)))  # as fused
            f = length_nees if s == "road" else nees
            v = f(pipe.streams.T[s][ok], C, rel_gt[ok]) if ok.any() else np.zeros(0)
            results[s]["nees"] = float(np.mean(v)) if v.size else None
            # the mean is ruled by a few gross failures (which the robust kernel handles);
            # the median of a calibrated 6-dof NEES is 5.35 (chi2(6)), 1-dof 0.455
            results[s]["nees_median"] = float(np.median(v)) if v.size else None
            results[s]["ok_pairs"] = int(ok.sum())
            # the stream's own measurements on those pairs (its trajectory also holds the
            # constant-velocity guesses of the failed ones, identity before the first)
            own = step_scale_errors(rel_gt[ok], pipe.streams.T[s][ok]).mean_abs
            results[s]["ok_scale_err_pct"] = None if own is None else 100 * own
            st, cnt = np.unique(pipe.streams.status[s].astype(str), return_counts=True)
            results[s]["status_counts"] = {str(a): int(b) for a, b in zip(st, cnt)}


def _write_poses(seq, traj: dict, out: Path, tum: bool) -> None:
    """OUT/<method>/NN.txt (and .tum) per method, and the ground truth of the frames run as
    OUT/gt/NN.txt, for `hybrid-vo eval --gt` or evo beside the methods' files."""
    times = seq.times if seq.times is not None else 0.1 * np.asarray(seq.frame_ids, dtype=float)
    files = dict(traj)
    if seq.poses is not None:
        files["gt"] = seq.poses
    for m, P in files.items():
        write_kitti_poses(out / m / f"{seq.name}.txt", P)
        if tum:
            write_tum_poses(out / m / f"{seq.name}.tum", times, P)


def _path_length(gt: np.ndarray) -> float:
    return path_length(gt)


def evaluate(gt, est) -> dict:
    """KITTI t_rel / r_rel / segments, ATE (SE(3)-aligned, m), drift and per-frame errors."""
    if gt is None:
        return {"t_rel": None, "r_rel": None, "segments": 0, "ate": None}

    k = kitti_odometry_errors(gt, est)
    pf = per_frame_errors(gt, est)
    drift = {key: pf.pop(key) for key in ("drift_t_m", "drift_t_pct", "drift_r_deg")}
    drift["r_deg_per_100m"] = (100.0 * drift["drift_r_deg"] / pf["path_length_m"]
                               if pf["path_length_m"] > 0 else None)
    return {"t_rel": k.t_rel, "r_rel": k.r_rel, "segments": int(k.segments),
            "ate": float(ate(gt, est, align="se3").rmse), "drift": drift, "per_frame": pf,
            "n_frames": int(len(est))}


def make_plots(traj: dict, gt, out: Path, name: str, notes: list) -> list[str]:
    """Bird's-eye trajectories and (with ground truth ``gt``) errors vs length/speed
    (hybrid_vo.eval.plots); returns the PNG paths relative to ``out``."""
    paths = []
    p = out / f"trajectories_{name}.png"
    try:
        plots.plot_trajectories(traj, gt, p)
        paths.append(p.name)
    except Exception as exc:  # noqa: BLE001 - a plot must not lose the results
        notes.append(f"trajectory plot failed: {type(exc).__name__}: {exc}")
    if gt is None:  # no errors to plot; the trajectories above still are
        return paths
    p = out / f"errors_{name}.png"
    try:
        errs = {m: kitti_odometry_errors(gt, P) for m, P in traj.items()}
        if any(e.segments for e in errs.values()):
            plots.plot_errors_vs_length_speed(errs, p)
            paths.append(p.name)
    except Exception as exc:  # noqa: BLE001
        notes.append(f"error plot failed: {type(exc).__name__}: {exc}")
    return paths


def clean_json(d):
    """JSON-safe: NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(d, dict):
        return {k: clean_json(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [clean_json(v) for v in d]
    if isinstance(d, (np.floating, float)):
        return None if not math.isfinite(float(d)) else float(d)
    if isinstance(d, np.integer):
        return int(d)
    return d


def format_table(summary: dict) -> str:
    """Table-I style: t_rel %, r_rel deg/100 m, ATE m, frames/s per method (drift and
    per-frame errors for runs shorter than 100 m), with a footnote for the columns shown."""
    f = lambda v, p=2: "-" if v is None else f"{v:.{p}f}"  # noqa: E731
    short = bool(summary.get("short_run"))
    lines = [f"sequence {summary['sequence']} ({summary['source']}, camera {summary['camera']}, "
             f"frames {summary['frames'][0]}-{summary['frames'][1]}, "
             f"{f(summary.get('path_length_m'), 1)} m)"]
    if short:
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
        if short:
            lines.append(f"{m:<10}{f(dr.get('drift_t_pct')):>9}{f(dr.get('drift_r_deg')):>10}"
                         f"{f(r.get('ate')):>8}{f(pf.get('trans_err_m'), 3):>11}"
                         f"{f(pf.get('scale_err_pct'), 1):>9}{f(pf.get('rot_err_deg'), 3):>10}"
                         f"{f(r.get('fps'), 1):>7}{f(r.get('nees'), 1):>7}")
        else:
            lines.append(f"{m:<10}{f(r.get('t_rel')):>9}{f(r.get('r_rel')):>8}{f(r.get('ate')):>8}"
                         f"{r.get('segments', 0):>5}{f(pf.get('scale_err_pct'), 1):>9}"
                         f"{f(r.get('fps'), 1):>7}{f(r.get('nees'), 1):>7}")
    nees = "NEES: mean over the stream's accepted pairs (6 = calibrated; road: its length, 1)"
    if short:
        lines.append("drift: end-point error over the run (% of its length, deg); t_err: mean "
                     "translation error per frame pair (m); scale: mean | |t_est| / |t_gt| - 1 | "
                     f"per pair (%); {nees}")
    else:
        lines.append(f"t_rel in %, r_rel in deg/100 m (KITTI devkit); scale: mean | |t_est| / "
                     f"|t_gt| - 1 | per pair (%); {nees}")
    for n_ in summary.get("notes", []):
        lines.append(f"note: {n_}")
    return "\n".join(lines)
