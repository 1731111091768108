"""Map accuracy and completeness on the synthetic world, with and without multi-view fusion.

For each depth condition (ground truth; a learned-depth-like corruption of it; the shipped
depth network when its weights are present) and each map (unfused back-projection of every
frame, OctoMap occupied voxels, Open3D TSDF surface), it measures against the true geometry:

- accuracy: distance from each map point to the reference surface; share within --thresh
  (precision) and the median;
- completeness: distance from each reference point to the map; share within --thresh (recall).

The reference surface is the ground-truth depth of every frame, back-projected densely with
the ground-truth poses (what the cameras saw, unfiltered up to --max-depth).

    .venv/bin/python tools/eval_map.py --seq 07 --frames 0:60 --out runs/eval_map
    .venv/bin/python tools/eval_map.py --seq 07 --frames 0:60 --poses fused07.txt --out runs/eval_map

Writes OUT/eval_map.json, OUT/eval_map.png (bars per condition and map) and one preview per
condition (OUT/preview_<condition>.png).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hybrid_vo.errors import InputError  # noqa: E402
from hybrid_vo.mapping.consistency import ConsistencyConfig  # noqa: E402
from hybrid_vo.mapping.map_builder import MapBuilder, MapConfig  # noqa: E402
from hybrid_vo.mapping.metrics import map_quality  # noqa: E402
from hybrid_vo.mapping.occupancy import OccupancyConfig  # noqa: E402
from hybrid_vo.mapping.points import DepthFilter, frame_points  # noqa: E402
from hybrid_vo.mapping.tsdf import TSDFConfig  # noqa: E402


def learned_like_depth(depth: np.ndarray, rng: np.random.Generator, rel_noise: float = 0.03,
                       blur_px: int = 2, blob_share: float = 0.03) -> np.ndarray:
    """Corrupt exact depth the way monocular networks err:

    - smooth relative error (low-frequency field, std ``rel_noise``): depth off by a few percent
      over whole regions;
    - border blur: inverse depth box-filtered over (2 blur_px + 1) pixels, so pixels at object
      borders take depths between foreground and background ("flying pixels");
    - wrong regions: rectangles covering ``blob_share`` of the image predicted 15-50 % too near
      or too far, different in every frame.
    Invalid pixels (0) stay invalid.
    """
    import cv2

    H, W = depth.shape
    valid = depth > 0
    inv = np.where(valid, 1.0 / np.maximum(depth, 1e-6), 0.0).astype(np.float32)
    if blur_px > 0:
        k = 2 * blur_px + 1
        num = cv2.blur(inv, (k, k))
        den = cv2.blur(valid.astype(np.float32), (k, k))
        inv = np.where(valid, num / np.maximum(den, 1e-6), 0.0)
    field = cv2.resize(rng.standard_normal((max(2, H // 16), max(2, W // 16))).astype(np.float32), (W, H),
                       interpolation=cv2.INTER_CUBIC)
    d = np.where(valid, 1.0 / np.maximum(inv, 1e-6), 0.0) * (1.0 + rel_noise * field)
    area = 0
    while area < blob_share * H * W:
        h, w = rng.integers(4, max(5, H // 4)), rng.integers(4, max(5, W // 8))
        v, u = rng.integers(0, H - h), rng.integers(0, W - w)
        d[v:v + h, u:u + w] *= rng.choice([rng.uniform(0.5, 0.85), rng.uniform(1.15, 1.5)])
        area += h * w
    return np.where(valid, d, 0.0).astype(np.float32)


def reference_surface(seq, poses: np.ndarray, max_depth: float, stride: int = 1) -> np.ndarray:
    """Dense ground-truth points of every frame in the world (no edge filter)."""
    filt = DepthFilter(min_depth=0.1, max_depth=max_depth, max_rel_gradient=0, erode_px=0, stride=stride)
    pts = [frame_points(seq.depth(i), seq.intrinsics, poses[i], filt=filt).points for i in range(len(seq))]
    return np.concatenate(pts)


def world_surface_samples(root: Path, seq, spacing: float, radius: float,
                          rng: np.random.Generator, seed: int = 0) -> np.ndarray | None:
    """Points sampled uniformly (about one per ``spacing``^2) on the synthetic world's static
    mesh, in the map's world frame (camera ``seq.camera`` at the clip's first frame), kept
    within ``radius`` m of a camera centre. None when the world cannot be rebuilt."""
    try:
        from hybrid_vo.io.poses import read_kitti_poses
        from hybrid_vo.synth.world import build_world
    except ImportError:
        return None
    pose_file = Path(root) / "poses" / f"{seq.name}.txt"
    if not pose_file.is_file():
        return None
    poses0 = read_kitti_poses(pose_file)
    mesh = build_world(poses0, seed=seed, moving_cars=0, seq=seq.name).static
    T_0c = seq.calib.T_cam0_cam(seq.camera)
    map_T_w0 = np.linalg.inv(poses0[int(seq.frame_ids[0])] @ T_0c)
    V = mesh.vertices @ map_T_w0[:3, :3].T + map_T_w0[:3, 3]
    A, B, C = (V[mesh.triangles[:, j]] for j in range(3))
    from scipy.spatial import cKDTree

    centres = np.asarray(seq.poses)[:, :3, 3]
    # only triangles that can hold a point within ``radius`` of a camera (the whole world of
    # a long sequence holds ~10^9 samples): bounding sphere of each triangle
    mid = (A + B + C) / 3.0
    rad = np.max([np.linalg.norm(X - mid, axis=1) for X in (A, B, C)], axis=0)
    dmid, _ = cKDTree(centres).query(mid, k=1)
    near = dmid <= radius + rad
    A, B, C = A[near], B[near], C[near]
    area = 0.5 * np.linalg.norm(np.cross(B - A, C - A), axis=1)
    counts = rng.poisson(area / spacing ** 2)
    idx = np.repeat(np.arange(len(area)), counts)
    r1, r2 = rng.random(len(idx)), rng.random(len(idx))
    s1 = np.sqrt(r1)
    pts = (1 - s1)[:, None] * A[idx] + (s1 * (1 - r2))[:, None] * B[idx] + (s1 * r2)[:, None] * C[idx]
    d, _ = cKDTree(centres).query(pts, k=1)
    return pts[d <= radius]


def build(seq, poses: np.ndarray, depth_of, cfg: MapConfig, desc: str,
          confidence_of=None) -> tuple[MapBuilder, float]:
    from hybrid_vo.mapping.build import fuse_sequence

    t0 = time.perf_counter()
    b = fuse_sequence(seq, poses, depth_of, cfg, desc=desc, confidence_of=confidence_of)
    return b, time.perf_counter() - t0


def evaluate(b: MapBuilder, surface_tree, seen: np.ndarray, thresh: float,
             first_frame_pts: np.ndarray) -> dict:
    """Accuracy against the true geometry (``surface_tree``, a cKDTree of its samples),
    completeness against ``seen`` (the true surface points the cameras observed)."""
    maps = {"single frame 0": first_frame_pts, "all frames, unfused": b.raw_points()[0],
            "octomap": b.occupancy_points()[0], "tsdf": b.tsdf_points()[0]}
    return {name: map_quality(p, surface_tree.data, thresh, completeness_ref=seen,
                              ref_tree=surface_tree).as_dict() for name, p in maps.items()}


def plot(results: dict, path: Path, thresh: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conds = list(results)
    maps = list(next(iter(results.values()))["quality"])
    fig, axes = plt.subplots(1, 3, figsize=(min(24, max(16, 3.0 * len(conds))), 5.2))
    keys = [("accuracy_share", f"accuracy: share of map within {thresh} m"),
            ("completeness_share", f"completeness: share of surface within {thresh} m"),
            ("accuracy_median", "median map-to-surface distance (m)")]
    w = 0.8 / len(maps)
    for ax, (key, title) in zip(axes, keys):
        for j, m in enumerate(maps):
            vals = [results[c]["quality"][m][key] for c in conds]
            ax.bar(np.arange(len(conds)) + (j - (len(maps) - 1) / 2) * w, vals, w, label=m)
        ax.set_xticks(np.arange(len(conds)))
        ax.set_xticklabels([c.replace(" [", "\n[") for c in conds], rotation=0, fontsize=7)
        ax.set_title(title, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seq", default="07")
    ap.add_argument("--frames", default="0:60", help="A:B (frames A..B-1 of the synthetic world)")
    ap.add_argument("--size", default="320x96")
    ap.add_argument("--root", default=None, help="a KITTI-layout root with depth_2/ (default: the synthetic world)")
    ap.add_argument("--poses", default=None, help="KITTI pose file (e.g. the fused trajectory) used for the noisy/learned maps")
    ap.add_argument("--depth-weights", default=None, help="depth checkpoint for the 'learned' condition")
    ap.add_argument("--resolution", type=float, default=0.2)
    ap.add_argument("--voxel", type=float, default=0.15)
    ap.add_argument("--max-depth", type=float, default=30.0)
    ap.add_argument("--thresh", type=float, default=0.2)
    ap.add_argument("--seed", type=int, default=0, help="seed of the noisy condition's corruption")
    ap.add_argument("--world-seed", type=int, default=0, help="seed of the synthetic world (tune on one no network trained on)")
    ap.add_argument("--consistency", type=int, default=0, help="multi-view depth check: frames on each side (0 = off)")
    ap.add_argument("--consistency-tol", type=float, default=0.05, help="relative agreement of the multi-view check")
    ap.add_argument("--min-confidence", type=float, default=DepthFilter.min_confidence,
                    help="learned depth with a confidence channel: least confidence mapped")
    ap.add_argument("--occ-threshold", type=float, default=OccupancyConfig.occupancy_threshold)
    ap.add_argument("--prob-hit", type=float, default=OccupancyConfig.prob_hit)
    ap.add_argument("--prob-miss", type=float, default=OccupancyConfig.prob_miss)
    ap.add_argument("--min-views", type=float, default=TSDFConfig.min_weight)
    ap.add_argument("--trunc-voxels", type=float, default=TSDFConfig.trunc_voxels)
    ap.add_argument("--noise", type=float, default=0.03, help="smooth relative depth error (std) of the noisy condition")
    ap.add_argument("--blob-share", type=float, default=0.03, help="image share of wrong regions per noisy frame")
    ap.add_argument("--variants", default=None,
                    help="more fusion settings measured in the same run, e.g. "
                         "'two-views:occ=0.75,views=2;mv2:mv=2,mvtol=0.05' (keys: occ, hit, miss, views, "
                         "trunc, mv (consistency frames), mvtol, minconf)")
    ap.add_argument("--no-window", action="store_true",
                    help="one octree and one TSDF grid for the whole clip (no sliding window) to compare")
    ap.add_argument("--only", default=None, help="comma-separated substrings: run only matching conditions")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)

    from hybrid_vo.datasets.selection import parse_frames, parse_size
    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.mapping.preview import save_preview

    fr = parse_frames(args.frames)
    size = parse_size(args.size)
    if args.root is None:
        from hybrid_vo.datasets.factory import open_synthetic_sequence

        seq = open_synthetic_sequence(args.seq, frames=fr, size=size, seed=args.world_seed, reason=None)
    else:
        seq = open_sequence(args.seq, root=args.root, frames=fr, size=size, root_only=True)
    root = seq.root
    source = seq.source
    if seq.depth(0) is None or seq.poses is None:
        raise InputError("the evaluation needs ground-truth depth and poses (a synthetic world)", root)
    gt_poses = np.asarray(seq.poses)
    est_poses = gt_poses
    pose_error = None
    if args.poses:
        from hybrid_vo.mapping.poses import resolve_poses

        est_poses = resolve_poses(args.poses, seq)
        # anchor the estimate at the first ground-truth pose (no fitting): the map of the
        # estimated trajectory is then compared in the true world frame
        est_poses = gt_poses[0] @ np.linalg.inv(est_poses[0]) @ est_poses
        drift = np.linalg.norm(est_poses[:, :3, 3] - gt_poses[:, :3, 3], axis=1)
        pose_error = {"median_m": float(np.median(drift)), "last_m": float(drift[-1]), "file": args.poses}
        print(f"given poses: position error after anchoring: median {np.median(drift):.3f} m, "
              f"last {drift[-1]:.3f} m", file=sys.stderr)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = MapConfig(filter=DepthFilter(max_depth=args.max_depth, min_confidence=args.min_confidence), keep_raw=True,
                    consistency=ConsistencyConfig(neighbours=args.consistency, rel_tol=args.consistency_tol),
                    occupancy=OccupancyConfig(resolution=args.resolution, prob_hit=args.prob_hit,
                                              prob_miss=args.prob_miss, occupancy_threshold=args.occ_threshold,
                                              window=not args.no_window),
                    tsdf=TSDFConfig(voxel_size=args.voxel, depth_max=args.max_depth, min_weight=args.min_views,
                                    trunc_voxels=args.trunc_voxels, window=not args.no_window))
    seen = reference_surface(seq, gt_poses, args.max_depth)
    print(f"completeness reference: {len(seen)} ground-truth depth points from {len(seq)} frames", file=sys.stderr)
    surface = None
    if args.root is None:  # the synthetic world: its mesh is the true geometry
        surface = world_surface_samples(Path(root), seq, 0.05, args.max_depth + 5.0, np.random.default_rng(1),
                                        seed=args.world_seed)
    if surface is None:
        surface = seen
        print("accuracy reference: the same ground-truth depth points (no world mesh)", file=sys.stderr)
    else:
        print(f"accuracy reference: {len(surface)} points sampled on the world mesh", file=sys.stderr)
    from scipy.spatial import cKDTree

    surface_tree = cKDTree(surface)

    rng = np.random.default_rng(args.seed)
    noisy = {}

    def noisy_depth(i):
        if i not in noisy:
            noisy[i] = learned_like_depth(seq.depth(i), rng, rel_noise=args.noise, blob_share=args.blob_share)
        return noisy[i]

    conditions = {"gt depth, gt poses": (seq.depth, gt_poses),
                  "noisy depth, gt poses": (noisy_depth, gt_poses)}
    if args.poses:
        conditions["noisy depth, given poses"] = (noisy_depth, est_poses)
    confidence_of = {}
    try:
        from hybrid_vo.frontend.depth import confidence_from_error, load_depth_predictor

        pred = load_depth_predictor(args.depth_weights)
        learned = {}

        def learned_depth(i):
            if i not in learned:
                learned[i] = pred.predict_with_error(seq.image(i), seq.intrinsics)
            return learned[i][0]

        def learned_confidence(i):
            learned_depth(i)
            err = learned[i][1]
            return None if err is None else confidence_from_error(err)

        conditions["learned depth, gt poses"] = (learned_depth, gt_poses)
        confidence_of["learned depth, gt poses"] = learned_confidence
        if args.poses:
            conditions["learned depth, given poses"] = (learned_depth, est_poses)
            confidence_of["learned depth, given poses"] = learned_confidence
    except (ImportError, InputError) as exc:
        print(f"no learned depth condition: {exc}", file=sys.stderr)

    if args.only:
        keep = [t.strip() for t in args.only.split(",")]
        conditions = {k: v for k, v in conditions.items() if any(t in k for t in keep)}
    variants = {"": cfg}
    for item in filter(None, (args.variants or "").split(";")):
        vname, _, spec = item.partition(":")
        occ, tsdf, filt, mv = cfg.occupancy, cfg.tsdf, cfg.filter, cfg.consistency
        for kv in filter(None, spec.split(",")):
            k, _, v = kv.partition("=")
            k, v = k.strip(), float(v)
            if k == "occ":
                occ = replace(occ, occupancy_threshold=v)
            elif k == "hit":
                occ = replace(occ, prob_hit=v)
            elif k == "miss":
                occ = replace(occ, prob_miss=v)
            elif k == "views":
                tsdf = replace(tsdf, min_weight=v)
            elif k == "trunc":
                tsdf = replace(tsdf, trunc_voxels=v)
            elif k == "mv":
                mv = replace(mv, neighbours=int(v))
            elif k == "mvtol":
                mv = replace(mv, rel_tol=v)
            elif k == "minconf":
                filt = replace(filt, min_confidence=v)
            else:
                raise InputError(f"--variants: unknown key {k!r} (occ, hit, miss, views, trunc, mv, mvtol, minconf)")
        variants[vname.strip()] = replace(cfg, occupancy=occ, tsdf=tsdf, filter=filt, consistency=mv)
    runs = [(c, v) for c in conditions for v in variants]
    results = {}
    for cond, vname in runs:
        depth_of, poses = conditions[cond]
        name = cond if not vname else f"{cond} [{vname}]"
        b, secs = build(seq, poses, depth_of, variants[vname], name, confidence_of.get(cond))
        first = frame_points(depth_of(0), seq.intrinsics, poses[0], filt=cfg.filter).points
        q = evaluate(b, surface_tree, seen, args.thresh, first)
        results[name] = {"quality": q, "seconds": secs, "frames": len(seq), "variant": vname or "default",
                         "occupancy": asdict(variants[vname].occupancy), "tsdf": asdict(variants[vname].tsdf),
                         "consistency": asdict(variants[vname].consistency),
                         "min_confidence": variants[vname].filter.min_confidence,
                         "rss_mib_last": b.stats[-1].rss / 2**20}
        tag = name.replace(", ", "_").replace(" ", "-").replace("[", "").replace("]", "")
        pts, cols = b.tsdf_points()
        save_preview(out / f"preview_{tag}.png", pts, cols, poses, title=f"{name}: TSDF surface")
        for m, v in q.items():
            print(f"{name:40s} {m:22s} n={v['n_map']:7d}  acc<{args.thresh}={v['accuracy_share']:.3f} "
                  f"acc_med={v['accuracy_median']:.3f}  comp<{args.thresh}={v['completeness_share']:.3f} "
                  f"comp_med={v['completeness_median']:.3f}  F={v['f_score']:.3f}")
    summary = {"sequence": args.seq, "source": source, "frames": [int(seq.frame_ids[0]), int(seq.frame_ids[-1])],
               "size": list(size), "threshold_m": args.thresh, "completeness_reference_points": int(len(seen)),
               "accuracy_reference_points": int(len(surface)),
               "config": vars(args), "given_pose_error": pose_error,
               "results": results}
    tmp = out / ".eval_map.json.tmp"
    tmp.write_text(json.dumps(summary, indent=1))
    tmp.replace(out / "eval_map.json")
    plot(results, out / "eval_map.png", args.thresh)
    print(f"wrote {out / 'eval_map.json'} and {out / 'eval_map.png'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except InputError as exc:
        print(f"eval_map: error: {exc}", file=sys.stderr)
        sys.exit(2)
