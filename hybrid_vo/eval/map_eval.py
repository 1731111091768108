"""Map accuracy and completeness on the synthetic world, with and without multi-view fusion
(``hybrid-vo eval map``).

For each depth condition (ground truth; a learned-depth-like corruption of it; the shipped
depth network when its weights are present; each also along given poses) and each map (one
frame, unfused back-projection of every frame, OctoMap occupied voxels, Open3D TSDF surface),
:func:`run_map_eval` measures against the true geometry
(:mod:`hybrid_vo.eval.map_reference`, :func:`hybrid_vo.mapping.metrics.map_quality`):

- accuracy: distance from each map point to the world's mesh; share within ``thresh``
  (precision) and the median;
- completeness: distance from each point the cameras saw (ground-truth depth of every frame,
  back-projected along the ground-truth poses) to the map; share within ``thresh`` (recall).

Writes OUT/eval_map.json, OUT/eval_map.png (bars per condition and map) and one TSDF preview
per condition (OUT/preview_<condition>.png).
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from hybrid_vo.datasets.factory import open_sequence, open_synthetic_sequence
from hybrid_vo.datasets.selection import parse_frames, parse_size
from hybrid_vo.errors import InputError
from hybrid_vo.eval.map_reference import reference_surface, world_surface_samples
from hybrid_vo.io.atomic import write_figure_atomic, write_json_atomic
from hybrid_vo.mapping.build import fuse_sequence
from hybrid_vo.mapping.consistency import ConsistencyConfig
from hybrid_vo.mapping.map_builder import MapBuilder, MapConfig
from hybrid_vo.mapping.metrics import map_quality
from hybrid_vo.mapping.occupancy import OccupancyConfig
from hybrid_vo.mapping.points import DepthFilter, frame_points
from hybrid_vo.mapping.preview import save_preview
from hybrid_vo.mapping.tsdf import TSDFConfig


@dataclass(frozen=True)
class MapEvalOptions:
    """The command's options (recorded as the report's "config"): distances in metres,
    probabilities in [0, 1]; root, poses, depth_weights and out are paths (None = default)."""

    seq: str = "07"
    frames: str = "0:60"                 # A:B, frames A..B-1 of the world
    size: str = "320x96"
    root: str | None = None              # a KITTI-layout root with depth_2/ (None: the synthetic world)
    poses: str | None = None             # KITTI pose file for the "given poses" conditions
    depth_weights: str | None = None     # depth checkpoint of the "learned" conditions
    resolution: float = 0.2              # OctoMap voxel edge
    voxel: float = 0.15                  # TSDF voxel edge
    max_depth: float = 30.0
    thresh: float = 0.2                  # accuracy / completeness threshold
    seed: int = 0                        # seed of the noisy condition's corruption
    world_seed: int = 0
    consistency: int = 0                 # multi-view check: frames on each side (0 = off)
    consistency_tol: float = 0.05
    min_confidence: float = DepthFilter.min_confidence
    occ_threshold: float = OccupancyConfig.occupancy_threshold
    prob_hit: float = OccupancyConfig.prob_hit
    prob_miss: float = OccupancyConfig.prob_miss
    min_views: float = TSDFConfig.min_weight
    trunc_voxels: float = TSDFConfig.trunc_voxels
    noise: float = 0.03                  # smooth relative depth error (std) of the noisy condition
    blob_share: float = 0.03             # image share of wrong regions per noisy frame
    variants: str | None = None          # "name:key=value,...;..." (see parse_variants)
    no_window: bool = False              # one octree and one TSDF grid for the whole clip
    only: str | None = None              # comma-separated substrings of the conditions to run
    out: str = "runs/eval_map"

    def __post_init__(self):
        for option, value, ok, rule in (("--thresh", self.thresh, self.thresh > 0, "> 0"),
                                        ("--noise", self.noise, self.noise >= 0, ">= 0"),
                                        ("--blob-share", self.blob_share, 0 <= self.blob_share < 1, "in [0, 1)")):
            if not ok:
                raise InputError(f"{option} must be {rule}, got {value}")


def eval_map_config(o: MapEvalOptions) -> MapConfig:
    """The MapConfig of the options (the unfused cloud kept: it is one of the maps scored)."""
    return MapConfig(filter=DepthFilter(max_depth=o.max_depth, min_confidence=o.min_confidence), keep_raw=True,
                     consistency=ConsistencyConfig(neighbours=o.consistency, rel_tol=o.consistency_tol),
                     occupancy=OccupancyConfig(resolution=o.resolution, prob_hit=o.prob_hit,
                                               prob_miss=o.prob_miss, occupancy_threshold=o.occ_threshold,
                                               window=not o.no_window),
                     tsdf=TSDFConfig(voxel_size=o.voxel, depth_max=o.max_depth, min_weight=o.min_views,
                                     trunc_voxels=o.trunc_voxels, window=not o.no_window))


# --variants keys: (part of the MapConfig, its field)
VARIANT_FIELDS = {"occ": ("occupancy", "occupancy_threshold"), "hit": ("occupancy", "prob_hit"),
                  "miss": ("occupancy", "prob_miss"), "views": ("tsdf", "min_weight"),
                  "trunc": ("tsdf", "trunc_voxels"), "mv": ("consistency", "neighbours"),
                  "mvtol": ("consistency", "rel_tol"), "minconf": ("filter", "min_confidence")}


def _variant(cfg: MapConfig, spec: str) -> MapConfig:
    """``cfg`` with the settings ``spec`` ("occ=0.75,views=2") changed."""
    parts = {"occupancy": cfg.occupancy, "tsdf": cfg.tsdf, "filter": cfg.filter, "consistency": cfg.consistency}
    for kv in filter(None, spec.split(",")):
        k, _, v = kv.partition("=")
        k = k.strip()
        if k not in VARIANT_FIELDS:
            raise InputError(f"--variants: unknown key {k!r} ({', '.join(VARIANT_FIELDS)})")
        try:
            value = float(v)
        except ValueError:
            raise InputError(f"--variants: {k}={v!r} is not a number") from None
        part, name = VARIANT_FIELDS[k]
        parts[part] = replace(parts[part], **{name: int(value) if k == "mv" else value})
    return replace(cfg, **parts)


def parse_variants(text: str | None, cfg: MapConfig) -> dict[str, MapConfig]:
    """{"": cfg, name: cfg with its settings, ...} of --variants
    'two-views:occ=0.75,views=2;mv2:mv=2,mvtol=0.05' (keys: occ, hit, miss, views, trunc,
    mv (consistency frames), mvtol, minconf)."""
    variants = {"": cfg}
    for item in filter(None, (text or "").split(";")):
        name, _, spec = item.partition(":")
        variants[name.strip()] = _variant(cfg, spec)
    return variants


def open_eval_sequence(o: MapEvalOptions):
    """The clip the options name: the synthetic world, or a KITTI-layout root; InputError
    without ground-truth depth and poses."""
    fr, size = parse_frames(o.frames), parse_size(o.size)
    if o.root is None:
        seq = open_synthetic_sequence(o.seq, frames=fr, size=size, seed=o.world_seed, reason=None)
    else:
        seq = open_sequence(o.seq, root=o.root, frames=fr, size=size, root_only=True)
    if seq.depth(0) is None or seq.poses is None:
        raise InputError("the evaluation needs ground-truth depth and poses (a synthetic world)", seq.root)
    return seq


def anchored_poses(path: str, seq, gt_poses: np.ndarray) -> tuple[np.ndarray, dict]:
    """(N, 4, 4) poses of the file ``path`` anchored at the first ground-truth pose (no
    fitting: the map of the estimate is compared in the true world frame) and their position
    error against ``gt_poses`` (N, 4, 4) in m."""
    from hybrid_vo.mapping.poses import resolve_poses

    est = resolve_poses(path, seq)
    est = gt_poses[0] @ np.linalg.inv(est[0]) @ est
    drift = np.linalg.norm(est[:, :3, 3] - gt_poses[:, :3, 3], axis=1)
    return est, {"median_m": float(np.median(drift)), "last_m": float(drift[-1]), "file": path}


def _learned_conditions(seq, weights, poses: dict, log: Callable[[str], None]) -> tuple[dict, dict]:
    """({condition: (depth_of, poses)}, {condition: confidence_of}) of the depth network along
    each of ``poses`` ({"gt poses": (N, 4, 4), ...}); none when the shipped weights cannot be
    loaded (a given checkpoint that cannot is an InputError)."""
    try:
        from hybrid_vo.frontend.depth import confidence_from_error, load_depth_predictor

        pred = load_depth_predictor(weights)
    except (ImportError, InputError) as exc:
        if weights is not None:   # a checkpoint named on the command line must load
            raise
        log(f"no learned depth condition: {exc}")
        return {}, {}
    learned = {}

    def learned_depth(i):
        if i not in learned:
            learned[i] = pred.predict_with_error(seq.image(i), seq.intrinsics)
        return learned[i][0]

    def learned_confidence(i):
        learned_depth(i)
        err = learned[i][1]
        return None if err is None else confidence_from_error(err)

    conds = {f"learned depth, {p}": (learned_depth, P) for p, P in poses.items()}
    return conds, {c: learned_confidence for c in conds}


def depth_conditions(seq, o: MapEvalOptions, gt_poses: np.ndarray, est_poses: np.ndarray | None,
                     log: Callable[[str], None]) -> tuple[dict, dict]:
    """({condition: (depth_of(i) -> (H, W) m, poses (N, 4, 4))}, {condition: confidence_of})
    of the options, filtered by --only. The noisy depth of a frame is drawn once (seed
    ``o.seed``) and shared by the conditions that use it."""
    rng = np.random.default_rng(o.seed)
    noisy = {}

    def noisy_depth(i):
        if i not in noisy:
            from hybrid_vo.eval.map_reference import learned_like_depth

            noisy[i] = learned_like_depth(seq.depth(i), rng, rel_noise=o.noise, blob_share=o.blob_share)
        return noisy[i]

    keep = [t.strip() for t in o.only.split(",")] if o.only else [""]
    poses = {"gt poses": gt_poses} | ({"given poses": est_poses} if est_poses is not None else {})
    conditions = {"gt depth, gt poses": (seq.depth, gt_poses)}
    conditions |= {f"noisy depth, {p}": (noisy_depth, P) for p, P in poses.items()}
    confidence_of = {}
    if any(t in f"learned depth, {p}" for t in keep for p in poses):   # the network is loaded only when wanted
        learned, confidence_of = _learned_conditions(seq, o.depth_weights, poses, log)
        conditions |= learned
    if o.only:
        conditions = {k: v for k, v in conditions.items() if any(t in k for t in keep)}
        if not conditions:
            raise InputError(f"--only {o.only!r} matches none of the conditions (gt depth, noisy depth, "
                             "learned depth; gt poses, given poses)")
    return conditions, confidence_of


def evaluate(b: MapBuilder, surface_tree, seen: np.ndarray, thresh: float,
             first_frame_pts: np.ndarray) -> dict:
    """{map: MapQuality dict}: accuracy against the true geometry (``surface_tree``, a cKDTree
    of its samples), completeness against ``seen`` (M, 3) (the true surface points the cameras
    observed), of the first frame's points (K, 3) and of ``b``'s maps."""
    maps = {"single frame 0": first_frame_pts, "all frames, unfused": b.raw_points()[0],
            "octomap": b.occupancy_points()[0], "tsdf": b.tsdf_points()[0]}
    return {name: map_quality(p, surface_tree.data, thresh, completeness_ref=seen,
                              ref_tree=surface_tree).as_dict() for name, p in maps.items()}


def _measure(seq, name: str, variant: str, depth_of, poses: np.ndarray, cfg: MapConfig, confidence_of,
             surface_tree, seen: np.ndarray, o: MapEvalOptions, out: Path) -> dict:
    """The maps of one condition (``depth_of``, ``poses`` (N, 4, 4)) and variant (``cfg``)
    built, scored (:func:`evaluate`) and their TSDF preview written."""
    t0 = time.perf_counter()
    b = fuse_sequence(seq, poses, depth_of, cfg, desc=name, confidence_of=confidence_of)
    secs = time.perf_counter() - t0
    # the single-frame map always uses the default filter, whatever the variant's
    first = frame_points(depth_of(0), seq.intrinsics, poses[0], filt=eval_map_config(o).filter).points
    q = evaluate(b, surface_tree, seen, o.thresh, first)
    tag = name.replace(", ", "_").replace(" ", "-").replace("[", "").replace("]", "")
    pts, cols = b.tsdf_points()
    save_preview(out / f"preview_{tag}.png", pts, cols, poses, title=f"{name}: TSDF surface")
    return {"quality": q, "seconds": secs, "frames": len(seq), "variant": variant,
            "occupancy": asdict(cfg.occupancy), "tsdf": asdict(cfg.tsdf), "consistency": asdict(cfg.consistency),
            "min_confidence": cfg.filter.min_confidence, "rss_mib_last": b.stats[-1].rss / 2**20}


def _references(seq, o: MapEvalOptions, gt_poses: np.ndarray, log: Callable[[str], None]):
    """(seen (M, 3), surface (S, 3)): the points the cameras saw (completeness) and the true
    geometry (accuracy: the world's mesh, else the same points)."""
    seen = reference_surface(seq, gt_poses, o.max_depth)
    log(f"completeness reference: {len(seen)} ground-truth depth points from {len(seq)} frames")
    surface = None
    if o.root is None:  # the synthetic world: its mesh is the true geometry
        surface = world_surface_samples(Path(seq.root), seq, 0.05, o.max_depth + 5.0, np.random.default_rng(1),
                                        seed=o.world_seed)
    if surface is None:
        log("accuracy reference: the same ground-truth depth points (no world mesh)")
        return seen, seen
    log(f"accuracy reference: {len(surface)} points sampled on the world mesh")
    return seen, surface


def run_map_eval(o: MapEvalOptions, log: Callable[[str], None] = lambda msg: None) -> dict:
    """Every condition x variant of the options built and scored; writes OUT/eval_map.json
    (returned), OUT/eval_map.png and the previews. ``log``: one-line progress messages."""
    from scipy.spatial import cKDTree

    variants = parse_variants(o.variants, eval_map_config(o))
    seq = open_eval_sequence(o)
    gt_poses, est_poses, pose_error = np.asarray(seq.poses), None, None
    if o.poses:
        est_poses, pose_error = anchored_poses(o.poses, seq, gt_poses)
        log(f"given poses: position error after anchoring: median {pose_error['median_m']:.3f} m, "
            f"last {pose_error['last_m']:.3f} m")
    conditions, confidence_of = depth_conditions(seq, o, gt_poses, est_poses, log)
    seen, surface = _references(seq, o, gt_poses, log)
    surface_tree = cKDTree(surface)
    out = Path(o.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for cond, (depth_of, poses) in conditions.items():
        for vname, cfg in variants.items():
            name = cond if not vname else f"{cond} [{vname}]"
            results[name] = _measure(seq, name, vname or "default", depth_of, poses, cfg, confidence_of.get(cond),
                                     surface_tree, seen, o, out)
    summary = {"sequence": o.seq, "source": seq.source, "frames": [int(seq.frame_ids[0]), int(seq.frame_ids[-1])],
               "size": list(seq.size), "threshold_m": o.thresh, "completeness_reference_points": int(len(seen)),
               "accuracy_reference_points": int(len(surface)), "config": asdict(o), "given_pose_error": pose_error,
               "results": results}
    write_json_atomic(out / "eval_map.json", summary, indent=1)
    plot_map_eval(results, out / "eval_map.png", o.thresh)
    return summary


def format_map_eval(summary: dict) -> str:
    """One line per condition and map: point count, accuracy and completeness (share within
    the threshold, median in m) and F-score."""
    t = summary["threshold_m"]
    return "\n".join(f"{name:40s} {m:22s} n={v['n_map']:7d}  acc<{t}={v['accuracy_share']:.3f} "
                     f"acc_med={v['accuracy_median']:.3f}  comp<{t}={v['completeness_share']:.3f} "
                     f"comp_med={v['completeness_median']:.3f}  F={v['f_score']:.3f}"
                     for name, r in summary["results"].items() for m, v in r["quality"].items())


def plot_map_eval(results: dict, path: Path, thresh: float) -> None:
    """Bars of accuracy share, completeness share and median accuracy per condition and map,
    written atomically to ``path`` (PNG)."""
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
    write_figure_atomic(fig, path, dpi=100)
    plt.close(fig)
