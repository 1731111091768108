"""Scoring pose files against ground truth: what ``hybrid-vo eval --gt --est`` reports.

:func:`evaluate_files` scores one estimate (KITTI devkit t_rel %, r_rel deg/100 m, ATE, RPE,
per-step scale error, end-point drift, errors by length and speed; optional plots);
:func:`evaluate_folders` every sequence NN.txt found in two folders (per sequence, pooled over
all segments as the devkit does, and the mean of the per-sequence values as papers' tables).
:func:`format_result` / :func:`format_folders` render them as the command's text table.
"""
from __future__ import annotations

import math
from pathlib import Path

from hybrid_vo.errors import InputError
from hybrid_vo.eval.kitti_metric import evaluate_sequences, kitti_odometry_errors
from hybrid_vo.eval.trajectory_metrics import ALIGNMENTS, ate, drift, path_length, rpe, scale_errors
from hybrid_vo.io.poses import read_kitti_poses, read_tum_poses


def read_trajectory(path: Path):
    """KITTI (12/16 values per line) or TUM (8 values, '#' comments) pose file -> (N, 4, 4)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("pose file not found", path)
    try:
        head = path.read_bytes()[:65536].decode("utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"cannot read pose file ({exc.strerror})", path) from None
    first = next((ln.split() for ln in head.splitlines() if ln.strip() and not ln.lstrip().startswith("#")), [])
    if len(first) == 8:
        return read_tum_poses(path)[1]
    return read_kitti_poses(path)


def _clean(v):
    """JSON-safe: NaN/inf -> None, recursively."""
    if isinstance(v, dict):
        return {key: _clean(x) for key, x in v.items()}
    if isinstance(v, list):
        return [_clean(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def evaluate_files(gt: Path, est: Path, align: str = "se3", frames: tuple | None = None,
                   plot: Path | None = None) -> dict:
    """Score the poses of ``est`` against ``gt`` (frame k of est is frame k of gt; ``frames``
    = (a, b) scores ground-truth frames a..b-1 only). ``plot``: a bird's-eye PNG (and
    *_errors.png beside it when there are KITTI segments). Returns the JSON-safe result."""
    if align not in ALIGNMENTS:
        raise InputError(f"--align must be one of {', '.join(ALIGNMENTS)}, got {align!r}")
    gt, est = Path(gt), Path(est)
    P_gt, P_est = read_trajectory(gt), read_trajectory(est)
    if frames is not None:
        a, b = frames
        a = 0 if a is None else a
        b = len(P_gt) if b is None else b
        if b > len(P_gt):
            raise InputError(f"--frames {a}:{b}: the ground truth has only {len(P_gt)} poses", gt)
        P_gt = P_gt[a:b]
    if len(P_gt) != len(P_est):
        raise InputError(f"{len(P_est)} poses but the ground truth {gt} has {len(P_gt)} "
                         f"(one estimated pose per ground-truth frame)", est)
    k = kitti_odometry_errors(P_gt, P_est)
    at = ate(P_gt, P_est, align=align)
    result = {
        "t_rel": k.t_rel, "r_rel": k.r_rel, "segments": int(k.segments),
        "ate": at.rmse, "align": align, "ate_detail": at.to_dict(),
        "rpe": rpe(P_gt, P_est).to_dict(), "drift": drift(P_gt, P_est).to_dict(),
        "scale_error": scale_errors(P_gt, P_est).to_dict(),
        "frames": int(len(P_gt)), "path_length_m": path_length(P_gt),
        "by_length": [{"length_m": b[0], "t_rel": b[1], "r_rel": b[2], "segments": b[3]} for b in k.by_length()],
        "by_speed": [{"speed_kmh": 3.6 * b[0], "t_rel": b[1], "r_rel": b[2], "segments": b[3]} for b in k.by_speed()],
        "gt": str(gt), "est": str(est),
    }
    if plot is not None:
        from hybrid_vo.eval import plots

        plot = Path(plot)
        result["plots"] = [str(plots.plot_trajectories({est.stem: P_est}, P_gt, plot, title=est.name))]
        if k.segments:
            ep = plot.with_name(plot.stem + "_errors.png")
            result["plots"].append(str(plots.plot_errors_vs_length_speed({est.stem: k}, ep, title=est.name)))
    return _clean(result)


def format_result(result: dict) -> str:
    """The text table of one :func:`evaluate_files` result."""
    f = lambda v, p=3: "-" if v is None else f"{v:.{p}f}"  # noqa: E731
    d, r, s, a = result["drift"], result["rpe"], result["scale_error"], result["ate_detail"]
    align = result["align"]
    scale = a.get("scale")
    rows = [
        ("frames", f"{result['frames']}  ({f(result['path_length_m'], 1)} m of ground truth)"),
        ("KITTI segments", str(result["segments"]) + ("" if result["segments"] else "  (run shorter than 100 m)")),
        ("t_rel [%]", f(result["t_rel"], 4)),
        ("r_rel [deg/100 m]", f(result["r_rel"], 4)),
        (f"ATE ({align}) [m]", f"rmse {f(a.get('rmse'))}  mean {f(a.get('mean'))}  max {f(a.get('max'))}"
                               + (f"  scale {scale:.4f}" if align in ("scale", "sim3") and scale is not None else "")),
        ("RPE per frame", f"{f(r['trans_rmse_m'], 4)} m, {f(r['rot_rmse_deg'], 4)} deg (rmse)"),
        ("scale error [%]", f"mean |.| {f(s['mean_abs_pct'], 2)}  median {f(s['median_pct'], 2)}"),
        ("end-point drift", f"{f(d['trans_m'])} m ({f(d['trans_pct'], 2)} % of path), {f(d['rot_deg'])} deg"),
    ]
    rows += [("plot", p) for p in result.get("plots", [])]
    width = max(len(n) for n, _ in rows)
    return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)


def evaluate_folders(gt_dir: Path, est_dir: Path, align: str = "se3") -> dict:
    """Score every sequence NN.txt found in both folders: per sequence, pooled over all
    segments (the devkit's statistics) and the mean of the per-sequence values."""
    if align not in ALIGNMENTS:
        raise InputError(f"--align must be one of {', '.join(ALIGNMENTS)}, got {align!r}")
    gt_dir, est_dir = Path(gt_dir), Path(est_dir)
    for p in (gt_dir, est_dir):
        if not p.is_dir():
            raise InputError("--gt and --est must both be files or both be folders", p)
    names = sorted(p.stem for p in est_dir.glob("*.txt") if (gt_dir / p.name).is_file())
    if not names:
        raise InputError(f"no NN.txt in this folder has a ground-truth file of the same name in {gt_dir}", est_dir)
    runs = {}
    for n in names:
        P_gt, P_est = read_trajectory(gt_dir / f"{n}.txt"), read_trajectory(est_dir / f"{n}.txt")
        if len(P_gt) != len(P_est):
            raise InputError(f"{len(P_est)} poses but the ground truth has {len(P_gt)}", est_dir / f"{n}.txt")
        runs[n] = (P_gt, P_est)
    res = evaluate_sequences(runs)
    per = {n: {**e.to_dict(), "ate": ate(*runs[n], align=align).rmse, "frames": len(runs[n][0])}
           for n, e in res.per_sequence.items()}
    return {"t_rel": res.pooled.t_rel, "r_rel": res.pooled.r_rel, "segments": res.pooled.segments,
            "t_rel_mean_of_sequences": res.t_rel_mean, "r_rel_mean_of_sequences": res.r_rel_mean,
            "align": align, "sequences": per}


def format_folders(out: dict) -> str:
    """The text table of one :func:`evaluate_folders` result."""
    f = lambda v, p=4: "-" if v is None else f"{v:.{p}f}"  # noqa: E731
    lines = [f"{'sequence':<10}{'frames':>8}{'segments':>10}{'t_rel %':>10}{'r_rel':>10}{'ATE m':>10}"]
    for n, r in out["sequences"].items():
        lines.append(f"{n:<10}{r['frames']:>8}{r['segments']:>10}{f(r['t_rel']):>10}{f(r['r_rel']):>10}{f(r['ate'], 3):>10}")
    lines.append(f"{'pooled':<10}{'':>8}{out['segments']:>10}{f(out['t_rel']):>10}{f(out['r_rel']):>10}")
    lines.append(f"{'mean':<10}{'':>8}{'':>10}{f(out['t_rel_mean_of_sequences']):>10}{f(out['r_rel_mean_of_sequences']):>10}")
    return "\n".join(lines)
