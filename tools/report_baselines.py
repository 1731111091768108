"""Measure the two classical baselines on the real KITTI clips and on synthetic worlds.

    python tools/report_baselines.py --out out/baselines_report \
        [--kitti ../shared/data/kitti] [--sizes full,320x96] [--synth 05] \
        [--synth-frames 300] [--synth-sizes 320x96] [--force]
    # the report of the helper's run:
    python tools/report_baselines.py --out out/baselines_report --force \
        --synth 03,04,05,06,07,10,05@640x192

Runs, per data set and working size, the fixed-height mono baseline (the paper's VISO2-M
values: height 1.7 m, pitch -0.03 rad) and the stereo SGBM + PnP reference, and writes

- ``OUT/runs/<name>.json`` and ``OUT/runs/<name>.txt`` (KITTI poses) per run; an existing run
  is reused unless ``--force`` (so an interrupted report resumes),
- ``OUT/report.json`` and ``OUT/report.md`` (tables), ``OUT/scale_per_frame.png``.

Per run: per-frame translation error (m and relative to the step), scale ratio
|t_est| / |t_gt|, rotation error, ATE (SE(3)-aligned), and the KITTI t_rel / r_rel when the run
is 100 m or longer. On sequence 00 the velodyne scans give an independent reference: the step
lengths of point-to-point ICP (Open3D) between consecutive scans.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

KITTI_CLIPS = [("01", 0, (0, 51)), ("00", 2, None), ("02", 2, None), ("08", 2, None),
               ("09", 2, None)]


def metrics(gt: np.ndarray, est: np.ndarray) -> dict:
    from baselines.common import per_frame_errors, summarize_errors
    from hybrid_vo.eval.kitti_metric import kitti_odometry_errors
    from hybrid_vo.eval.trajectory_metrics import ate, scale_errors
    from hybrid_vo.geometry.se3 import invert

    gt = invert(gt[0]) @ gt
    err = per_frame_errors(gt, est)
    out = summarize_errors(err)
    k = kitti_odometry_errors(gt, est)
    out.update(t_rel=k.t_rel, r_rel=k.r_rel, segments=int(k.segments),
               ate_se3_m=ate(gt, est, "se3").rmse, scale=scale_errors(gt, est).to_dict())
    out["per_frame"] = {k2: np.round(v, 5).tolist() for k2, v in err.items()}
    return out


def icp_steps(seq, n: int) -> np.ndarray | None:
    """(n-1,) step lengths from point-to-point ICP between consecutive velodyne scans."""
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
    from baselines.mono_fixed_height import run_mono_fixed_height
    from baselines.stereo_pnp import run_stereo_pnp
    from hybrid_vo.io.poses import write_kitti_poses

    js = runs_dir / f"{name}.json"
    if js.is_file() and not force:
        return json.loads(js.read_text())
    fn = run_mono_fixed_height if method == "mono" else run_stereo_pnp
    t0 = time.perf_counter()
    poses, info = fn(seq, progress=True, **kwargs)
    fps = (len(seq) - 1) / (time.perf_counter() - t0)
    res = {"name": name, "method": method, "sequence": seq.name, "source": seq.source,
           "camera": seq.camera, "size": list(seq.size), "frames": [int(seq.frame_ids[0]),
           int(seq.frame_ids[-1])], "fps": fps, "n_failed": info["n_failed"],
           "status_counts": {s: info["status"].count(s) for s in set(info["status"])},
           "options": kwargs}
    if seq.poses is not None:
        res.update(metrics(np.asarray(seq.poses), poses))
    write_kitti_poses(runs_dir / f"{name}.txt", poses)
    tmp = js.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(res, indent=1, default=float))
    tmp.replace(js)
    return res


def fmt(v, spec=".3f"):
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)


def table(rows: list[dict]) -> str:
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


def plot_scales(rows: list[dict], path: Path) -> None:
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
        if s in ICP_RATIOS:
            ax.plot(np.arange(1, len(ICP_RATIOS[s]) + 1), ICP_RATIOS[s], "k--",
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


ICP_RATIOS: dict[str, list[float]] = {}
SYNTH_CAMERA = {"height": 1.65, "pitch": 0.0}  # hybrid_vo.synth.trajectory.CAMERA_HEIGHT_M, level


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--kitti", default=str(REPO.parent / "shared" / "data" / "kitti"))
    ap.add_argument("--sizes", default="full,320x96")
    ap.add_argument("--synth", default="05",
                    help="synthetic sequence ids, comma separated, each optionally @WxH "
                         "(e.g. 03,05,05@640x192; '' = none)")
    ap.add_argument("--synth-frames", type=int, default=300)
    ap.add_argument("--synth-sizes", default="320x96",
                    help="render sizes of the synthetic worlds, comma separated")
    ap.add_argument("--synth-cache", default=None,
                    help="cache of the synthetic worlds (default: OUT/synth_cache)")
    ap.add_argument("--force", action="store_true", help="rerun runs that already have results")
    args = ap.parse_args()

    from hybrid_vo.datasets.selection import parse_size
    from hybrid_vo.datasets.kitti import KittiOdometry
    from hybrid_vo.geometry.se3 import invert, relative_poses

    out = Path(args.out)
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    icp: dict[str, dict] = {}
    kroot = Path(args.kitti)
    if (kroot / "poses").is_dir():
        for size_txt in [s for s in args.sizes.split(",") if s]:
            size = None if size_txt == "full" else parse_size(size_txt)
            for sid, cam, frames in KITTI_CLIPS:
                seq = KittiOdometry(kroot, sid, camera=cam, frames=frames, size=size)
                for method in ("mono", "stereo"):
                    name = f"kitti{sid}_cam{cam}_{size_txt}_{method}"
                    rows.append(run_one(name, seq, method, runs_dir, args.force))
                    print(f"{name}: scale {fmt(rows[-1].get('scale_ratio_median'))} "
                          f"err/step {fmt(rows[-1].get('trans_err_rel_median'))}", flush=True)
                if sid == "00" and sid not in icp:
                    steps = icp_steps(seq, len(seq))
                    if steps is not None:
                        gt = invert(seq.poses[0]) @ seq.poses
                        gt_steps = np.linalg.norm(relative_poses(gt)[:, :3, 3], axis=1)
                        icp[sid] = {"icp_step_m": steps.round(4).tolist(),
                                    "gt_step_m": gt_steps.round(4).tolist()}
                        ICP_RATIOS[sid] = (steps / gt_steps).tolist()
    else:
        print(f"no KITTI clips at {kroot}: skipping the real-data part", file=sys.stderr)

    synth_cache = Path(args.synth_cache) if args.synth_cache else out / "synth_cache"
    jobs = []
    for item in [s.strip() for s in args.synth.split(",") if s.strip()]:
        sid, _, at = item.partition("@")  # "05" (every --synth-sizes) or "05@640x192"
        jobs += [(sid, at)] if at else [(sid, z) for z in args.synth_sizes.split(",") if z]
    for sid, ssize_txt in jobs:
        from hybrid_vo.datasets.factory import open_synthetic_sequence

        # at the render size (its full resolution)
        seq = open_synthetic_sequence(sid, frames=(0, args.synth_frames), size=parse_size(ssize_txt),
                                      cache_dir=synth_cache, reason=None)
        root = seq.root
        # the paper's VISO2-M values, then the synthetic camera's own (1.65 m, level)
        for method, kw in (("mono", {}), ("mono", SYNTH_CAMERA), ("stereo", {})):
            tag = "_h{height}_p{pitch}".format(**kw) if kw else ""
            name = f"synth{sid}_{ssize_txt}_n{args.synth_frames}_{method}{tag}"
            rows.append(run_one(name, seq, method, runs_dir, args.force, **kw))
            rows[-1]["world"] = str(root)
            print(f"{name}: t_rel {fmt(rows[-1].get('t_rel'), '.2f')} r_rel "
                  f"{fmt(rows[-1].get('r_rel'), '.2f')}", flush=True)

    # velodyne ICP as an independent metric reference on 00: method steps / ICP steps
    for r in rows:
        if r["sequence"] in icp and "per_frame" in r:
            est = np.array(r["per_frame"]["est_step_m"])
            ref = np.array(icp[r["sequence"]]["icp_step_m"])
            r["scale_ratio_vs_icp_median"] = float(np.median(est / ref))

    summary = {"runs": [{k: v for k, v in r.items() if k != "per_frame"} for r in rows],
               "velodyne_icp": icp}
    (out / "report.json").write_text(json.dumps(summary, indent=1, default=float))
    md = ["# Baselines on real KITTI clips and synthetic worlds", "",
          "Fixed-height mono (VISO2-M style, height 1.7 m, pitch -0.03 rad) and stereo "
          "SGBM + PnP (runs tagged _h1.65_p0.0: mono with the synthetic camera's true "
          "height and pitch). Per-frame errors are of frame-to-frame motions against the ground "
          "truth; t_rel/r_rel only for runs of 100 m or more.", "", table(rows), ""]
    if icp:
        for sid, d in icp.items():
            ratio = np.array(d["icp_step_m"]) / np.array(d["gt_step_m"])
            md.append(f"Sequence {sid}: velodyne ICP step / ground-truth step, median "
                      f"{np.median(ratio):.3f} (range {ratio.min():.3f}-{ratio.max():.3f}).")
            for r in rows:
                if "scale_ratio_vs_icp_median" in r:
                    md.append(f"- {r['name']}: step / ICP step median "
                              f"{r['scale_ratio_vs_icp_median']:.3f}")
        md.append("")
    (out / "report.md").write_text("\n".join(md))
    if any(r["source"] == "kitti" for r in rows):
        plot_scales(rows, out / "scale_per_frame.png")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
