"""``hybrid-vo eval``: score an estimated trajectory against ground truth."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from hybrid_vo.cli.app import app


def _read_trajectory(path: Path):
    """KITTI (12/16 values per line) or TUM (8 values, '#' comments) pose file -> (N, 4, 4)."""
    from hybrid_vo.datasets.poses import read_kitti_poses, read_tum_poses
    from hybrid_vo.errors import InputError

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


@app.command("eval")
def eval_command(
    gt: Path = typer.Option(..., "--gt", help="Ground-truth poses (KITTI format, or TUM), or a folder "
                            "of NN.txt files (with --est a folder: every sequence in both is scored)."),
    est: Path = typer.Option(..., "--est", help="Estimated poses, one per ground-truth frame (or a folder)."),
    align: str = typer.Option("se3", "--align", help="Alignment for ATE: none, scale, se3 or sim3. "
                              "t_rel/r_rel are the devkit's, always on the unaligned estimate."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of a table."),
    frames: Optional[str] = typer.Option(None, "--frames", help="A:B: score ground-truth frames A..B-1 "
                                         "only (when --est covers a clip of the sequence)."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Write a bird's-eye trajectory PNG here "
                                        "(and the errors vs length/speed next to it, *_errors.png)."),
):
    """KITTI odometry metric (t_rel %, r_rel deg/100 m, exactly as the devkit), ATE, RPE,
    per-step scale error and end-point drift.

    Frame k of --est is frame k of --gt. Runs shorter than 100 m have no KITTI segments (t_rel and r_rel are null): read the end-point drift for those.
    """
    import json
    import math

    from hybrid_vo.errors import InputError
    from hybrid_vo.eval.kitti_metric import kitti_odometry_errors
    from hybrid_vo.eval.trajectory_metrics import ALIGNMENTS, ate, drift, path_length, rpe, scale_errors

    if align not in ALIGNMENTS:
        raise InputError(f"--align must be one of {', '.join(ALIGNMENTS)}, got {align!r}")
    if gt.is_dir() or est.is_dir():
        _eval_folders(gt, est, align, as_json)
        return
    P_gt = _read_trajectory(gt)
    P_est = _read_trajectory(est)
    if frames is not None:
        from hybrid_vo.cli.common import parse_frames

        a, b = parse_frames(frames)
        a = 0 if a is None else a
        b = len(P_gt) if b is None else b
        if b > len(P_gt):
            raise InputError(f"--frames {frames}: the ground truth has only {len(P_gt)} poses", gt)
        P_gt = P_gt[a:b]
    if len(P_gt) != len(P_est):
        raise InputError(f"{len(P_est)} poses but the ground truth {gt} has {len(P_gt)} "
                         f"(one estimated pose per ground-truth frame)", est)
    k = kitti_odometry_errors(P_gt, P_est)
    a = ate(P_gt, P_est, align=align)
    result = {
        "t_rel": k.t_rel, "r_rel": k.r_rel, "segments": int(k.segments),
        "ate": a.rmse, "align": align, "ate_detail": a.to_dict(),
        "rpe": rpe(P_gt, P_est).to_dict(), "drift": drift(P_gt, P_est).to_dict(),
        "scale_error": scale_errors(P_gt, P_est).to_dict(),
        "frames": int(len(P_gt)), "path_length_m": path_length(P_gt),
        "by_length": [{"length_m": b[0], "t_rel": b[1], "r_rel": b[2], "segments": b[3]} for b in k.by_length()],
        "by_speed": [{"speed_kmh": 3.6 * b[0], "t_rel": b[1], "r_rel": b[2], "segments": b[3]} for b in k.by_speed()],
        "gt": str(gt), "est": str(est),
    }
    if plot is not None:
        from hybrid_vo.eval import plots

        result["plots"] = [str(plots.plot_trajectories({est.stem: P_est}, P_gt, plot, title=est.name))]
        if k.segments:
            ep = plot.with_name(plot.stem + "_errors.png")
            result["plots"].append(str(plots.plot_errors_vs_length_speed({est.stem: k}, ep, title=est.name)))

    def clean(v):
        if isinstance(v, dict):
            return {key: clean(x) for key, x in v.items()}
        if isinstance(v, list):
            return [clean(x) for x in v]
        if isinstance(v, float) and not math.isfinite(v):
            return None
        return v

    result = clean(result)
    if as_json:
        typer.echo(json.dumps(result))
        return
    f = lambda v, p=3: "-" if v is None else f"{v:.{p}f}"
    d, r, s = result["drift"], result["rpe"], result["scale_error"]
    rows = [
        ("frames", f"{result['frames']}  ({f(result['path_length_m'], 1)} m of ground truth)"),
        ("KITTI segments", str(result["segments"]) + ("" if result["segments"] else "  (run shorter than 100 m)")),
        ("t_rel [%]", f(result["t_rel"], 4)),
        ("r_rel [deg/100 m]", f(result["r_rel"], 4)),
        (f"ATE ({align}) [m]", f"rmse {f(a.rmse)}  mean {f(a.mean)}  max {f(a.max)}"
                               + (f"  scale {a.scale:.4f}" if align in ("scale", "sim3") else "")),
        ("RPE per frame", f"{f(r['trans_rmse_m'], 4)} m, {f(r['rot_rmse_deg'], 4)} deg (rmse)"),
        ("scale error [%]", f"mean |.| {f(s['mean_abs_pct'], 2)}  median {f(s['median_pct'], 2)}"),
        ("end-point drift", f"{f(d['trans_m'])} m ({f(d['trans_pct'], 2)} % of path), {f(d['rot_deg'])} deg"),
    ]
    width = max(len(n) for n, _ in rows)
    for name, value in rows:
        typer.echo(f"{name:<{width}}  {value}")
    for p in result.get("plots", []):
        typer.echo(f"{'plot':<{width}}  {p}")


def _eval_folders(gt_dir: Path, est_dir: Path, align: str, as_json: bool) -> None:
    """Score every sequence NN.txt found in both folders: per sequence, pooled over all
    segments (the devkit's statistics) and the mean of the per-sequence values (papers' tables)."""
    import json

    from hybrid_vo.errors import InputError
    from hybrid_vo.eval.kitti_metric import evaluate_sequences
    from hybrid_vo.eval.trajectory_metrics import ate

    for p in (gt_dir, est_dir):
        if not p.is_dir():
            raise InputError("--gt and --est must both be files or both be folders", p)
    names = sorted(p.stem for p in est_dir.glob("*.txt") if (gt_dir / p.name).is_file())
    if not names:
        raise InputError(f"no NN.txt in this folder has a ground-truth file of the same name in {gt_dir}", est_dir)
    runs = {}
    for n in names:
        P_gt, P_est = _read_trajectory(gt_dir / f"{n}.txt"), _read_trajectory(est_dir / f"{n}.txt")
        if len(P_gt) != len(P_est):
            raise InputError(f"{len(P_est)} poses but the ground truth has {len(P_gt)}", est_dir / f"{n}.txt")
        runs[n] = (P_gt, P_est)
    res = evaluate_sequences(runs)
    per = {n: {**e.to_dict(), "ate": ate(*runs[n], align=align).rmse, "frames": len(runs[n][0])}
           for n, e in res.per_sequence.items()}
    out = {"t_rel": res.pooled.t_rel, "r_rel": res.pooled.r_rel, "segments": res.pooled.segments,
           "t_rel_mean_of_sequences": res.t_rel_mean, "r_rel_mean_of_sequences": res.r_rel_mean,
           "align": align, "sequences": per}
    if as_json:
        typer.echo(json.dumps(out))
        return
    f = lambda v, p=4: "-" if v is None else f"{v:.{p}f}"
    typer.echo(f"{'sequence':<10}{'frames':>8}{'segments':>10}{'t_rel %':>10}{'r_rel':>10}{'ATE m':>10}")
    for n, r in per.items():
        typer.echo(f"{n:<10}{r['frames']:>8}{r['segments']:>10}{f(r['t_rel']):>10}{f(r['r_rel']):>10}{f(r['ate'], 3):>10}")
    typer.echo(f"{'pooled':<10}{'':>8}{out['segments']:>10}{f(out['t_rel']):>10}{f(out['r_rel']):>10}")
    typer.echo(f"{'mean':<10}{'':>8}{'':>10}{f(out['t_rel_mean_of_sequences']):>10}{f(out['r_rel_mean_of_sequences']):>10}")
