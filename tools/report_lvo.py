#!/usr/bin/env python
"""Table-I style report of L-VO(3D) and L-VO(2D) on the synthetic test sequences.

    .venv/bin/python tools/report_lvo.py [--seqs 03,04,05,06,07,10] [--frames 400]
        [--depth gt|predicted] [--depth-noise 0.05,0.03] [--mean closed|sample]
        [--model 3d=PATH --model 2d=PATH] [--out out/report_lvo] [--prepare-only]

Each test sequence is a synthetic world following the first ``--frames`` frames of the real
KITTI trajectory of that sequence (../shared/data/kitti/poses; a generated KITTI-like one
without it), world seed 100 (training worlds use seeds 0-2 and other trajectories). Flow is
DIS on the rendered images (``--flow dis``) or the world's exact flow (``--flow gt``, plus
``--flow-noise`` px); depth is the world's ground truth perturbed by the training
noise model (``--depth-noise`` pixel,scale log-std; 0,0 for exact depth) or the learned
depth network (``--depth predicted``). Poses are chained from the predicted relative motions
and scored with the KITTI devkit metric (t_rel %, r_rel deg/100 m over 100..800 m segments).
The depth-scale elasticity says how far each model's step length follows the scale of its
depth input: both depths times 0.8 and 1.25, d log(summed length) / d log(depth scale) (1: the
length is read from the depth, 0: from the flow and a learned speed prior).

Writes OUT/report.md, OUT/report.json, OUT/traj_<seq>.png and prints the markdown table.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from hybrid_vo.datasets.shared import shared_data_dir
from hybrid_vo.datasets.splits import PAPER_TEST

REPO = Path(__file__).resolve().parents[1]
SHARED = shared_data_dir()

PAPER = {  # Table I of the paper (real KITTI, 320x92): (t_rel %, r_rel deg/100 m)
    "2d": {"03": (3.35, 1.62), "04": (4.15, 2.53), "05": (2.49, 1.19), "06": (3.19, 1.54),
           "07": (17.2, 10.4), "10": (7.24, 3.06), "mean": (6.27, 3.39)},
    "3d": {"03": (3.18, 1.31), "04": (2.04, 0.81), "05": (2.59, 0.99), "06": (1.39, 0.95),
           "07": (2.81, 2.54), "10": (4.38, 3.12), "mean": (2.73, 1.62)},
}
TEST_SEED = 100


def test_pairs(seq: str, frames: int, depth: str, size, cache: Path, flow: str = "dis"):
    from hybrid_vo.lvo.data import build_pair_cache, depth_tag, load_pair_cache
    from hybrid_vo.lvo.train_data import synthetic_world
    from hybrid_vo.synth.export import VERSION

    traj = SHARED / "kitti" / "poses" / f"{seq}.txt"
    n_all = sum(1 for l in traj.read_text().splitlines() if l.strip()) if traj.is_file() else frames
    n = min(frames, n_all)
    path = cache / f"test_v{VERSION}_{seq}_s{TEST_SEED}_n{n}_{flow}_{depth_tag(depth)}_{size[0]}x{size[1]}.npz"
    if not path.is_file():  # the name carries the renderer version and the depth weights
        s = synthetic_world(seq, TEST_SEED, size, n, 0)
        build_pair_cache(s, path, flow=flow, depth=depth, extra_meta={"seed": TEST_SEED, "offset": 0})
    ps = load_pair_cache(path)
    return ps, poses_from_pairs(ps)


def poses_from_pairs(ps) -> np.ndarray:
    """Ground-truth camera poses (N, 4, 4) chained from the cached relative motions."""
    from hybrid_vo.geometry.se3 import accumulate, pose_from_xyz_euler

    return accumulate(pose_from_xyz_euler(ps.t, ps.euler))


def perturb_depth(invd: np.ndarray, pixel: float, scale: float, seed: int) -> np.ndarray:
    """The training noise model, fixed by ``seed``: smooth per-frame field + per-pair scale
    (here per frame pair k, k+1 sharing the scale of frame k's pair)."""
    import torch

    from hybrid_vo.lvo.train_config import LVOAugConfig
    from hybrid_vo.lvo.augment import augment_batch

    if pixel <= 0 and scale <= 0:
        return invd
    g = torch.Generator().manual_seed(seed)
    t = torch.from_numpy(invd[:, None].astype(np.float32))
    z = torch.zeros(len(invd), 3)
    b = {"flow": torch.zeros(len(invd), 2, *invd.shape[1:]), "invd_k": t, "invd_k1": t.clone(),
         "t": z, "euler": z, "cx": torch.zeros(len(invd))}
    out = augment_batch(b, LVOAugConfig(flip_prob=0, flow_noise_px=0, depth_pixel_noise=pixel,
                                        depth_scale_noise=scale), g)
    return out["invd_k"][:, 0].numpy()


def plot_top(paths: dict, gt: np.ndarray, out: Path, title: str) -> None:
    try:
        from hybrid_vo.eval.plots import plot_trajectories

        plot_trajectories(paths, gt, out, title=title)
        return
    except ImportError:
        pass
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(gt[:, 0, 3], gt[:, 2, 3], "k-", lw=2, label="ground truth")
    for name, P in paths.items():
        ax.plot(P[:, 0, 3], P[:, 2, 3], lw=1.2, label=name)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def time_inference(pred, ps, n: int = 30) -> dict:
    """Seconds per frame pair: DIS flow, association + network (batch 1), sampling mean."""
    import cv2

    from hybrid_vo.frontend.flow import DISFlow
    from hybrid_vo.lvo.predictor import LVOPredictor

    rng = np.random.default_rng(0)
    img = (rng.random((ps.flow.shape[1], ps.flow.shape[2], 3)) * 255).astype(np.uint8)
    img2 = np.roll(img, 2, axis=1)
    dis = DISFlow()
    dis(img, img2)
    t0 = time.perf_counter()
    for _ in range(n):
        dis(img, img2)
    t_dis = (time.perf_counter() - t0) / n
    k = min(n, len(ps))
    fl = ps.flow[:k].astype(np.float32)
    pred.predict(fl[0], ps.inv_depth[0], ps.inv_depth[1])
    t0 = time.perf_counter()
    for i in range(k):
        pred.predict(fl[i], ps.inv_depth[i], ps.inv_depth[i + 1])
    t_net = (time.perf_counter() - t0) / k
    sp = LVOPredictor(pred.model, pred.calib, mean="sample", n_samples=10000)
    t0 = time.perf_counter()
    for i in range(k):
        sp.predict(fl[i], ps.inv_depth[i], ps.inv_depth[i + 1])
    t_samp = (time.perf_counter() - t0) / k
    del cv2
    return {"dis_flow_s": t_dis, "lvo_closed_s": t_net, "lvo_sample10000_s": t_samp}


ELASTICITY_SCALES = (0.8, 1.25)


def depth_scale_elasticity(pred, flow, invd_k, invd_k1) -> float:
    """d log(summed predicted step length) / d log(depth scale), from both inverse depths
    divided by each of ELASTICITY_SCALES (a central difference in log scale)."""
    lengths = [float(np.linalg.norm(pred.predict_batch(flow, invd_k / k, invd_k1 / k).T_rel[:, :3, 3],
                                    axis=1).sum()) for k in ELASTICITY_SCALES]
    lo, hi = ELASTICITY_SCALES
    return float(np.log(lengths[1] / lengths[0]) / np.log(hi / lo))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seqs", default=",".join(PAPER_TEST))
    ap.add_argument("--frames", type=int, default=400, help="frames per test sequence (from the start)")
    ap.add_argument("--depth", default="gt", choices=["gt", "predicted"])
    ap.add_argument("--flow", default="dis", choices=["dis", "learned", "gt"],
                    help="DIS or the learned flow network on the images, or the exact flow")
    ap.add_argument("--flow-noise", type=float, default=0.0, help="Gaussian noise (px) added to the flow")
    ap.add_argument("--depth-noise", default="0.05,0.03", help="pixel,scale log-std added to gt depth")
    ap.add_argument("--mean", default="closed", choices=["closed", "sample"])
    ap.add_argument("--model", action="append", default=[], help="VARIANT=PATH (default: shipped)")
    ap.add_argument("--variants", default="3d,2d", help="the variants to report")
    ap.add_argument("--out", default="out/report_lvo")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--prepare-only", action="store_true")
    a = ap.parse_args(argv)

    import torch

    from hybrid_vo.eval.kitti_metric import evaluate_sequences, length_heading_split
    from hybrid_vo.geometry.se3 import accumulate, relative_poses
    from hybrid_vo.lvo.bivariate import nees
    from hybrid_vo.lvo.assoc_cache import pair_depth_factors
    from hybrid_vo.lvo.predictor import SHIPPED, load_lvo_predictor
    from hybrid_vo.lvo.train_config import default_cache_dir

    torch.set_num_threads(a.threads)
    seqs = [f"{int(s):02d}" for s in a.seqs.split(",") if s.strip()]
    size = (320, 96)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cache = default_cache_dir()
    data = {s: test_pairs(s, a.frames, a.depth, size, cache, a.flow) for s in seqs}
    if a.prepare_only:
        print(f"prepared {sum(len(p) for p, _ in data.values())} test pairs in {cache}")
        return 0
    models = dict(SHIPPED)
    for m in a.model:
        k, _, v = m.partition("=")
        models[k] = Path(v)
    wanted = {v.strip() for v in a.variants.split(",") if v.strip()}
    models = {k: v for k, v in models.items() if Path(v).is_file() and k in wanted}
    pix, sc = (float(x) for x in a.depth_noise.split(","))
    results, timing, nees_stats, meta, lengths, elasticity = {}, {}, {}, {}, {}, {}
    runs_by_model = {}
    for vi, (variant, path) in enumerate(sorted(models.items(), key=lambda kv: kv[0] != "3d")):
        pred = load_lvo_predictor(path, mean=a.mean)
        meta[variant] = {"path": str(path), "arch": pred.arch.to_dict(), "calibration": pred.calib.to_dict()}
        runs, nees_all, fills = {}, [], []
        for si, (s, (ps, gt)) in enumerate(data.items()):
            # the noise model stands in for a learned depth's errors on exact depth only (the
            # learned depth is reported as the pipeline gives it)
            invd = perturb_depth(ps.inv_depth, pix, sc, seed=1000 + si) if a.depth == "gt" else ps.inv_depth
            fl = ps.flow.astype(np.float32)
            if a.flow_noise > 0:
                fl = fl + np.random.default_rng(2000 + si).normal(0, a.flow_noise, fl.shape).astype(np.float32)
            # the depth as the pipeline feeds this model: a checkpoint trained on road-rescaled
            # depth gets both depths of pair k times frame k's road factor
            f = (pair_depth_factors(ps) if pred.depth_input == "road" else np.ones(len(invd)))[:-1, None, None]
            p = pred.predict_batch(fl, invd[:-1] / f, invd[1:] / f)
            if pred.arch.variant == "3d":
                elasticity.setdefault(variant, {})[s] = depth_scale_elasticity(pred, fl, invd[:-1] / f, invd[1:] / f)
            est = accumulate(p.T_rel)
            runs[s] = (gt, est)
            lengths.setdefault(variant, {})[s] = length_heading_split(gt, est)
            nees_all.append(nees(p.T_rel, p.cov, relative_poses(gt)))
            fills.append(float(p.fill_fraction.mean()))
            np.savetxt(out / f"{variant}_{s}.txt", est[:, :3, :].reshape(len(est), 12), fmt="%.6e")
        ev = evaluate_sequences(runs)
        runs_by_model[variant] = runs
        results[variant] = ev
        n6 = np.concatenate(nees_all)
        nees_stats[variant] = {"nees6_mean": float(np.mean(n6)), "nees6_median": float(np.median(n6)),
                               "dof": 6, "fill_fraction_mean": float(np.mean(fills)),
                               "per_sequence": {s: {"mean": float(np.mean(n)), "median": float(np.median(n))}
                                                for s, n in zip(data, nees_all)}}
        timing[variant] = time_inference(pred, next(iter(data.values()))[0])
    # reference without any input: constant motion = mean T_rel of the training worlds
    train_files = sorted(cache.glob("synth_*.npz"))
    if train_files:
        from hybrid_vo.geometry.se3 import pose_from_xyz_euler

        labels = []
        for f in train_files:  # the labels only: a pair cache's arrays load one by one
            with np.load(f, allow_pickle=False) as z:
                labels.append((z["t"], z["euler"]))
        t_mean = np.concatenate([t for t, _ in labels]).mean(0)
        e_mean = np.concatenate([e for _, e in labels]).mean(0)
        step = pose_from_xyz_euler(t_mean, e_mean)
        runs = {s: (gt, accumulate(np.repeat(step[None], len(gt) - 1, 0))) for s, (_, gt) in data.items()}
        results["mean-motion"] = evaluate_sequences(runs)
        meta["mean-motion"] = {"t": t_mean.tolist(), "euler": e_mean.tolist(),
                               "note": "constant training-mean motion, no input (a floor to beat)"}
    for s, (ps, gt) in data.items():
        plot_top({f"L-VO({v.upper()})": runs_by_model[v][s][1] for v in runs_by_model}, gt,
                 out / f"traj_{s}.png", f"synthetic {s}")

    fmt = lambda x: "-" if x is None else f"{x:.2f}"
    name = lambda v: f"L-VO({v.upper()})" if v in ("3d", "2d") else v
    head = "| Seq. | frames | length (m) | " + " | ".join(
        f"{name(v)} t_rel (%) | {name(v)} r_rel (deg/100 m)" for v in results) + " |"
    variants = list(results)
    lines = [head, "|" + "---|" * (3 + 2 * len(variants))]
    for s, (ps, gt) in data.items():
        length = float(np.sum(np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)))
        cells = []
        for v in variants:
            e = results[v].per_sequence[s]
            cells += [fmt(e.t_rel), fmt(e.r_rel)]
        lines.append(f"| {s} | {len(gt)} | {length:.0f} | " + " | ".join(cells) + " |")
    cells = []
    for v in variants:
        cells += [fmt(results[v].t_rel_mean), fmt(results[v].r_rel_mean)]
    lines.append("| Mean | | | " + " | ".join(cells) + " |")
    nets = [v for v in variants if v in nees_stats]
    paper = [f"| paper L-VO({v.upper()}) (real KITTI) mean | {PAPER[v]['mean'][0]:.2f} % | "
             f"{PAPER[v]['mean'][1]:.2f} deg/100 m |" for v in variants if v in PAPER]
    el = [v for v in nets if v in elasticity]
    elastic_md = ["Depth-scale elasticity of the step length (1: follows the depth's scale, 0: ignores it):", "",
                  "| Seq. | " + " | ".join(f"L-VO({v.upper()})" for v in el) + " |", "|---|" + "---|" * len(el),
                  *[f"| {sq} | " + " | ".join(f"{elasticity[v][sq]:.2f}" for v in el) + " |"
                    for sq in data], ""] if el else []
    lv = [v for v in variants if v in lengths]
    length_md = ["Step length: path-length ratio (estimated / true) and t_rel (%) with every step at its "
                 "true length (direction and rotation kept; hybrid-vo eval lengths):", "",
                 "| Seq. | " + " | ".join(f"{name(v)} length ratio | {name(v)} t_rel, true lengths" for v in lv) + " |",
                 "|---|" + "---|---|" * len(lv),
                 *[f"| {sq} | " + " | ".join(f"{lengths[v][sq]['length_ratio']:.3f} | {fmt(lengths[v][sq]['t_rel_true_lengths'])}"
                                             for v in lv) + " |" for sq in data], ""] if lv else []
    md = ["# L-VO on the synthetic test sequences (Table-I style)", "",
          f"Depth: {a.depth}" + (f" + noise (log-std pixel {pix}, scale {sc})" if a.depth == "gt" else "")
          + f"; flow: { {'dis': 'DIS', 'learned': 'learned flow network'}.get(a.flow, 'exact (synthetic ground truth)') }"
          + (f" + {a.flow_noise} px noise" if a.flow_noise > 0 else "") + f"; translation mean: {a.mean}; {a.frames} frames max per sequence "
          f"(from frame 0 of the KITTI trajectory), world seed {TEST_SEED}.", "", *lines, "",
          "| reference | t_rel | r_rel |", "|---|---|---|", *paper, "",
          "| model | mean NEES (6 dof, ideal 6) | median NEES | mean filled fraction |", "|---|---|---|---|",
          *[f"| L-VO({v.upper()}) | {nees_stats[v]['nees6_mean']:.2f} | {nees_stats[v]['nees6_median']:.2f} | "
            f"{nees_stats[v]['fill_fraction_mean']:.3f} |" for v in nets], "",
          "NEES per sequence, mean / median (6 dof, calibrated: 6 / 5.35):", "",
          "| Seq. | " + " | ".join(f"L-VO({v.upper()})" for v in nets) + " |", "|---|" + "---|" * len(nets),
          *[f"| {sq} | " + " | ".join(f"{nees_stats[v]['per_sequence'][sq]['mean']:.2f} / "
                                      f"{nees_stats[v]['per_sequence'][sq]['median']:.2f}" for v in nets) + " |"
            for sq in data], "",
          *elastic_md,
          *length_md,
          "| model | DIS flow (ms/pair) | association + network, closed mean (ms/pair) | "
          "with 10000-sample mean (ms/pair) |", "|---|---|---|---|",
          *[f"| L-VO({v.upper()}) | {timing[v]['dis_flow_s'] * 1e3:.1f} | {timing[v]['lvo_closed_s'] * 1e3:.1f} | "
            f"{timing[v]['lvo_sample10000_s'] * 1e3:.1f} |" for v in nets], ""]
    (out / "report.md").write_text("\n".join(md))
    rep = {"sequences": seqs, "frames": a.frames, "depth": a.depth,
           "depth_noise": [pix, sc] if a.depth == "gt" else None,
           "flow": a.flow, "flow_noise_px": a.flow_noise,
           "mean": a.mean, "results": {v: results[v].to_dict() for v in variants},
           "nees": nees_stats, "depth_scale_elasticity": elasticity, "step_length": lengths, "timing_s_per_pair": timing, "models": meta, "paper": PAPER}
    (out / "report.json").write_text(json.dumps(rep, indent=2, default=float))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
