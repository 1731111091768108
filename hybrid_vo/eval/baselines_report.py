"""The two classical baselines of :mod:`baselines` on the real KITTI clips and on synthetic
worlds (``hybrid-vo eval baselines``).

Per data set and working size it runs the fixed-height mono baseline (the paper's VISO2-M
values: height 1.7 m, pitch -0.03 rad; on synthetic worlds also with the synthetic camera's
own 1.65 m, level) and the stereo SGBM + PnP reference, and writes

- ``OUT/runs/<name>.json`` and ``OUT/runs/<name>.txt`` (KITTI poses) per run; an existing run
  is reused unless ``force`` (so an interrupted report resumes),
- ``OUT/report.json`` and ``OUT/report.md`` (tables), ``OUT/scale_per_frame.png``.

Per run: per-frame translation error (m and relative to the step), scale ratio
|t_est| / |t_gt|, rotation error, ATE (SE(3)-aligned), and the KITTI t_rel / r_rel when the run
is 100 m or longer. On sequence 00 the velodyne scans give an independent reference: the step
lengths of point-to-point ICP (Open3D) between consecutive scans.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

import numpy as np

from hybrid_vo.datasets.factory import open_synthetic_sequence
from hybrid_vo.datasets.kitti import KittiOdometry
from hybrid_vo.datasets.selection import parse_size
from hybrid_vo.errors import InputError
from hybrid_vo.eval.kitti_metric import kitti_odometry_errors
from hybrid_vo.eval.trajectory_metrics import ate, scale_errors
from hybrid_vo.geometry.se3 import invert, relative_poses
from hybrid_vo.io.atomic import write_json_atomic, write_text_atomic
from hybrid_vo.io.poses import write_kitti_poses

# (sequence, camera, frames) of the real clips; None = every frame of the clip on disk
KITTI_CLIPS = [("01", 0, (0, 51)), ("00", 2, None), ("02", 2, None), ("08", 2, None),
               ("09", 2, None)]
SYNTH_CAMERA = {"height": 1.65, "pitch": 0.0}  # hybrid_vo.synth.trajectory.CAMERA_HEIGHT_M, level


def run_metrics(gt: np.ndarray, est: np.ndarray) -> dict:
    """Per-frame errors (their summary and the (N-1,) arrays under "per_frame"), KITTI t_rel
    (%) / r_rel (deg/100 m), ATE (SE(3), m) and scale errors of ``est`` against ``gt``, both
    (N, 4, 4) T_world_cam (gt re-anchored at its first pose)."""
    from baselines.common import per_frame_errors, summarize_errors

    gt = invert(gt[0]) @ gt
    err = per_frame_errors(gt, est)
    out = summarize_errors(err)
    k = kitti_odometry_errors(gt, est)
    out.update(t_rel=k.t_rel, r_rel=k.r_rel, segments=int(k.segments),
               ate_se3_m=ate(gt, est, "se3").rmse, scale=scale_errors(gt, est).to_dict())
    out["per_frame"] = {k2: np.round(v, 5).tolist() for k2, v in err.items()}
    return out


def icp_steps(seq, n: int) -> np.ndarray | None:
    """(n-1,) step lengths (m) from point-to-point ICP between consecutive velodyne scans of
    ``seq``; None when a scan is missing."""
    import open3d as o3d

    if not all(seq.has_velodyne(i) for i in range(n)):
        return None

    def cloud(i):
        p = seq.velodyne_points(i)[:, :3].astype(float)
        p = p[np.linalg.norm(p, axis=1) > 3.0]
        return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p)).voxel_down_sample(0.2)

    steps, prev = [], cloud(0)
    for i in range(1, n):
        cur = cloud(i)
        init = np.eye(4)
        init[0, 3] = 0.8
        r = o3d.pipelines.registration.registration_icp(
            cur, prev, 1.0, init, o3d.pipelines.registration.TransformationEstimationPointToPoint())
        steps.append(float(np.linalg.norm(r.transformation[:3, 3])))
        prev = cur
    return np.array(steps)


def run_one(name: str, seq, method: str, runs_dir: Path, force: bool, **kwargs) -> dict:
    """The result of baseline ``method`` ("mono" or "stereo", with ``kwargs``) on ``seq``:
    read from runs_dir/NAME.json unless ``force``, else run, scored when ``seq`` has ground
    truth, and written there (with its poses, NAME.txt)."""
    from baselines.mono_fixed_height import run_mono_fixed_height
    from baselines.stereo_pnp import run_stereo_pnp

    js = runs_dir / f"{name}.json"
    if js.is_file() and not force:
        return json.loads(js.read_text())
    fn = run_mono_fixed_height if method == "mono" else run_stereo_pnp
    t0 = time.perf_counter()
    poses, info = fn(seq, progress=True, **kwargs)
    fps = (len(seq) - 1) / (time.perf_counter() - t0)
    # status counts in the order the statuses first occur (a set's order changes from run to run)
    res = {"name": name, "method": method, "sequence": seq.name, "source": seq.source,
           "camera": seq.camera, "size": list(seq.size), "frames": [int(seq.frame_ids[0]),
           int(seq.frame_ids[-1])], "fps": fps, "n_failed": info["n_failed"],
           "status_counts": {s: info["status"].count(s) for s in dict.fromkeys(info["status"])},
           "options": kwargs}
    if seq.poses is not None:
        res.update(run_metrics(np.asarray(seq.poses), poses))
    write_kitti_poses(runs_dir / f"{name}.txt", poses)
    write_json_atomic(js, res, indent=1, default=float)
    return res


def fmt(v, spec=".3f"):
    """``v`` formatted with ``spec``; "-" for None and non-finite floats."""
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)


def format_table(rows: list[dict]) -> str:
    """Markdown table: one row per run."""
    head = ("| run | size | frames | path gt (m) | trans err median (m) | trans err / step | "
            "scale ratio median | abs(scale-1) median | rot err mean (deg) | ATE se3 (m) | "
            "t_rel % | r_rel deg/100m | failed | fps |")
    lines = [head, "|" + "|".join(["---"] * (head.count("|") - 1)) + "|"]
    for r in rows:
        lines.append("| " + " | ".join([
            r["name"], "x".join(map(str, r["size"])), f"{r['frames'][0]}-{r['frames'][1]}",
            fmt(r.get("path_length_gt_m"), ".1f"), fmt(r.get("trans_err_median_m")),
            fmt(r.get("trans_err_rel_median")), fmt(r.get("scale_ratio_median")),
            fmt(r.get("scale_err_abs_median")), fmt(r.get("rot_err_mean_deg")),
            fmt(r.get("ate_se3_m")), fmt(r.get("t_rel"), ".2f"), fmt(r.get("r_rel"), ".2f"),
            str(r["n_failed"]), fmt(r["fps"], ".1f")]) + " |")
    return "\n".join(lines)


def plot_scales(rows: list[dict], icp_ratios: dict[str, list[float]], path: Path) -> None:
    """Per-frame scale ratio of every KITTI run, one panel per sequence, with the velodyne
    ICP / ground-truth step ratio (``icp_ratios``: {sequence: (N-1,)}) where there is one;
    written atomically to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kitti = [r for r in rows if r["source"] == "kitti" and "per_frame" in r]
    seqs = sorted({r["sequence"] for r in kitti})
    fig, axes = plt.subplots(len(seqs), 1, figsize=(9, 2.2 * len(seqs)), squeeze=False)
    for ax, s in zip(axes[:, 0], seqs):
        for r in kitti:
            if r["sequence"] == s:
                ax.plot(np.arange(1, len(r["per_frame"]["scale_ratio"]) + 1) + r["frames"][0],
                        r["per_frame"]["scale_ratio"], marker=".", label=f"{r['method']} "
                        f"{'x'.join(map(str, r['size']))}")
        if s in icp_ratios:
            ax.plot(np.arange(1, len(icp_ratios[s]) + 1), icp_ratios[s], "k--",
                    label="velodyne ICP / gt")
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.set_ylabel(f"{s}: |t|/|t_gt|")
        ax.legend(fontsize=7, ncol=3)
    axes[-1, 0].set_xlabel("frame")
    fig.suptitle("Per-frame scale ratio of the baselines on the real KITTI clips")
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)


def parse_sizes(text: str, option: str, full: bool = False) -> list[tuple[str, tuple[int, int] | None]]:
    """[(as written, (width, height) or None for "full")] of comma-separated sizes; InputError
    naming ``option``."""
    out = []
    for item in [s.strip() for s in text.split(",") if s.strip()]:
        if full and item == "full":
            out.append((item, None))
            continue
        try:
            out.append((item, parse_size(item)))
        except InputError:
            raise InputError(f"{option} takes comma-separated sizes WxH{' or full' if full else ''}, "
                             f"got {item!r}") from None
    return out


def parse_synth_jobs(synth: str, sizes: str) -> list[tuple[str, str]]:
    """[(world id, render size WxH)] of --synth "03,05,05@640x192": an id without @ at every
    one of ``sizes`` (--synth-sizes)."""
    jobs = []
    for item in [s.strip() for s in synth.split(",") if s.strip()]:
        sid, _, at = item.partition("@")
        if not sid.isdigit():
            raise InputError(f"--synth takes world ids like 05 (optionally @WxH), got {item!r}")
        jobs += [(sid, z) for z, _ in (parse_sizes(at, "--synth") if at else parse_sizes(sizes, "--synth-sizes"))]
    return jobs


def kitti_rows(kroot: Path, sizes, runs_dir: Path, force: bool, log: Callable[[str], None]):
    """(rows, icp, icp_ratios): both baselines on every clip of KITTI_CLIPS at each of
    ``sizes`` [(name, (w, h) or None)], and on 00 the velodyne ICP steps against the ground
    truth's ({"icp_step_m", "gt_step_m"} rounded, and their unrounded ratio)."""
    rows, icp, icp_ratios = [], {}, {}
    for size_txt, size in sizes:
        for sid, cam, frames in KITTI_CLIPS:
            seq = KittiOdometry(kroot, sid, camera=cam, frames=frames, size=size)
            for method in ("mono", "stereo"):
                name = f"kitti{sid}_cam{cam}_{size_txt}_{method}"
                rows.append(run_one(name, seq, method, runs_dir, force))
                log(f"{name}: scale {fmt(rows[-1].get('scale_ratio_median'))} "
                    f"err/step {fmt(rows[-1].get('trans_err_rel_median'))}")
            if sid == "00" and sid not in icp:
                steps = icp_steps(seq, len(seq))
                if steps is not None:
                    gt = invert(seq.poses[0]) @ seq.poses
                    gt_steps = np.linalg.norm(relative_poses(gt)[:, :3, 3], axis=1)
                    icp[sid] = {"icp_step_m": steps.round(4).tolist(), "gt_step_m": gt_steps.round(4).tolist()}
                    icp_ratios[sid] = (steps / gt_steps).tolist()
    return rows, icp, icp_ratios


def synth_rows(jobs, n_frames: int, cache: Path, runs_dir: Path, force: bool, log: Callable[[str], None]):
    """Rows of the mono baseline (the paper's camera, then the synthetic camera's own) and the
    stereo one on the first ``n_frames`` of each synthetic world of ``jobs`` [(id, WxH)],
    rendered at that size (its full resolution) into ``cache``."""
    rows = []
    for sid, size_txt in jobs:
        seq = open_synthetic_sequence(sid, frames=(0, n_frames), size=parse_size(size_txt), cache_dir=cache,
                                      reason=None)
        for method, kw in (("mono", {}), ("mono", SYNTH_CAMERA), ("stereo", {})):
            tag = "_h{height}_p{pitch}".format(**kw) if kw else ""
            name = f"synth{sid}_{size_txt}_n{n_frames}_{method}{tag}"
            rows.append(run_one(name, seq, method, runs_dir, force, **kw))
            rows[-1]["world"] = str(seq.root)
            log(f"{name}: t_rel {fmt(rows[-1].get('t_rel'), '.2f')} r_rel {fmt(rows[-1].get('r_rel'), '.2f')}")
    return rows


def report_markdown(rows: list[dict], icp: dict) -> str:
    """OUT/report.md: the table of runs, and on sequences with velodyne ICP each run's step
    against the ICP step."""
    md = ["# Baselines on real KITTI clips and synthetic worlds", "",
          "Fixed-height mono (VISO2-M style, height 1.7 m, pitch -0.03 rad) and stereo "
          "SGBM + PnP (runs tagged _h1.65_p0.0: mono with the synthetic camera's true "
          "height and pitch). Per-frame errors are of frame-to-frame motions against the ground "
          "truth; t_rel/r_rel only for runs of 100 m or more.", "", format_table(rows), ""]
    for sid, d in icp.items():
        ratio = np.array(d["icp_step_m"]) / np.array(d["gt_step_m"])
        md.append(f"Sequence {sid}: velodyne ICP step / ground-truth step, median "
                  f"{np.median(ratio):.3f} (range {ratio.min():.3f}-{ratio.max():.3f}).")
        md += [f"- {r['name']}: step / ICP step median {r['scale_ratio_vs_icp_median']:.3f}"
               for r in rows if "scale_ratio_vs_icp_median" in r]
    if icp:
        md.append("")
    return "\n".join(md)


def run_baselines_report(out: Path, kitti: Path | None, sizes: str = "full,320x96", synth: str = "05",
                         synth_frames: int = 300, synth_sizes: str = "320x96", synth_cache: Path | None = None,
                         force: bool = False, log: Callable[[str], None] = lambda msg: None) -> dict:
    """Both baselines on the KITTI clips under ``kitti`` (None: skipped) at ``sizes`` ("full"
    or WxH, comma separated) and on the synthetic worlds ``synth`` (see
    :func:`parse_synth_jobs`), ``synth_frames`` frames each, cached in ``synth_cache``
    (default OUT/synth_cache); writes OUT/runs/, OUT/report.json (returned, with "report_md"
    added), OUT/report.md and, with KITTI runs, OUT/scale_per_frame.png."""
    kitti_sizes, jobs = parse_sizes(sizes, "--sizes", full=True), parse_synth_jobs(synth, synth_sizes)
    if synth_frames < 2:
        raise InputError(f"--synth-frames must be at least 2, got {synth_frames}")
    if kitti is None:
        log("eval baselines: no KITTI clips (--kitti, $HYBRID_VO_KITTI, data/kitti): skipping the real-data part")
    out = Path(out)
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    rows, icp, icp_ratios = kitti_rows(kitti, kitti_sizes, runs_dir, force, log) if kitti else ([], {}, {})
    rows += synth_rows(jobs, synth_frames, Path(synth_cache) if synth_cache else out / "synth_cache", runs_dir,
                       force, log)
    # velodyne ICP as an independent metric reference on 00: method steps / ICP steps
    for r in rows:
        if r["sequence"] in icp and "per_frame" in r:
            est = np.array(r["per_frame"]["est_step_m"])
            ref = np.array(icp[r["sequence"]]["icp_step_m"])
            r["scale_ratio_vs_icp_median"] = float(np.median(est / ref))
    summary = {"runs": [{k: v for k, v in r.items() if k != "per_frame"} for r in rows], "velodyne_icp": icp}
    write_json_atomic(out / "report.json", summary, indent=1, default=float)
    md = report_markdown(rows, icp)
    write_text_atomic(out / "report.md", md)
    if any(r["source"] == "kitti" for r in rows):
        plot_scales(rows, icp_ratios, out / "scale_per_frame.png")
    return summary | {"report_md": md}
