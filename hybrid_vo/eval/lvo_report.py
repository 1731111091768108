"""Table-I style report of L-VO(3D) and L-VO(2D) on the synthetic test sequences (``hybrid-vo
eval lvo``).

Each test sequence is a synthetic world following the first ``frames`` frames of the real KITTI
trajectory of that sequence ($DATA/kitti/poses, $DATA = HYBRID_VO_SHARED_DATA; a generated
KITTI-like one without it), world seed 100 (training worlds use seeds 0-2 and other
trajectories). Flow is DIS or the learned flow network on the rendered images, or the world's
exact flow (plus ``flow_noise`` px); depth is the world's ground truth perturbed by the training
noise model (``depth_noise`` pixel, scale log-std; 0, 0 for exact depth) or the learned depth
network. Poses are chained from the predicted relative motions and scored with the KITTI
devkit metric (t_rel %, r_rel deg/100 m over 100..800 m segments). The depth-scale elasticity
says how far each model's step length follows the scale of its depth input: both depths times
0.8 and 1.25, d log(summed length) / d log(depth scale) (1: the length is read from the depth,
0: from the flow and a learned speed prior). The markdown: :mod:`hybrid_vo.eval.lvo_report_format`.
"""
from __future__ import annotations

import io
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybrid_vo.datasets.selection import parse_seqs
from hybrid_vo.errors import InputError
from hybrid_vo.eval.kitti_metric import SequenceSetErrors, evaluate_sequences, length_heading_split
from hybrid_vo.eval.lvo_report_format import PAPER, format_lvo_report
from hybrid_vo.eval.plots import plot_trajectories
from hybrid_vo.frontend.flow import DISFlow
from hybrid_vo.geometry.se3 import accumulate, pose_from_xyz_euler, relative_poses
from hybrid_vo.io.atomic import write_json_atomic, write_text_atomic
from hybrid_vo.io.paths import shared_data_dir
from hybrid_vo.lvo.assoc_cache import pair_depth_factors
from hybrid_vo.lvo.augment import augment_batch
from hybrid_vo.lvo.data import build_pair_cache, depth_tag, load_pair_cache
from hybrid_vo.lvo.train_config import LVOAugConfig, default_cache_dir
from hybrid_vo.lvo.train_data import synthetic_world
from hybrid_vo.synth.export import VERSION

TEST_SEED = 100
TEST_SIZE = (320, 96)  # W, H of the test worlds (the training size)
DEPTHS = ("gt", "predicted")
FLOWS = ("dis", "learned", "gt")
MEANS = ("closed", "sample")
ELASTICITY_SCALES = (0.8, 1.25)


@dataclass(frozen=True)
class LVOReportOptions:
    """What is reported: sequence ids ('05'), frames per sequence (from frame 0), the depth and
    flow sources, flow noise (px), depth noise (pixel, scale log-std; applied to gt depth only),
    the translation mean and the models {variant: checkpoint path}."""

    seqs: tuple[str, ...]
    frames: int
    depth: str
    flow: str
    flow_noise: float
    depth_noise: tuple[float, float]
    mean: str
    models: dict[str, Path]


@dataclass
class VariantReport:
    """One model on every test sequence: its KITTI errors (SequenceSetErrors), estimated poses
    {seq: (N, 4, 4)}, NEES statistics, step-length split per sequence, depth-scale elasticity
    per sequence (None for a 2D model), seconds per pair and the model's description."""

    errors: SequenceSetErrors
    estimates: dict[str, np.ndarray]
    nees: dict
    lengths: dict[str, dict]
    elasticity: dict[str, float] | None
    timing: dict[str, float]
    meta: dict


def _choice(value: str, option: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise InputError(f"{option} must be one of {', '.join(choices)}, got {value!r}")
    return value


def select_models(model_args: list[str], variants: str) -> dict[str, Path]:
    """{variant: checkpoint path} of the shipped weights overridden by ``VARIANT=PATH`` entries,
    kept to the comma-separated ``variants``."""
    from hybrid_vo.lvo.predictor import SHIPPED

    models = dict(SHIPPED)
    for m in model_args:
        k, sep, v = m.partition("=")
        if not sep or not k or not v:
            raise InputError(f"--model must be VARIANT=PATH, got {m!r}")
        if not Path(v).is_file():
            raise InputError("no such checkpoint (--model)", v)
        models[k] = Path(v)
    wanted = {v.strip() for v in variants.split(",") if v.strip()}
    missing = sorted(w for w in wanted if w not in models or not Path(models[w]).is_file())
    if missing:
        raise InputError(f"--variants: no checkpoint for {', '.join(missing)} (give --model VARIANT=PATH)")
    return {k: v for k, v in models.items() if Path(v).is_file() and k in wanted}


def parse_report_options(seqs: str, frames: int, depth: str, flow: str, flow_noise: float, depth_noise: str,
                         mean: str, model_args: list[str], variants: str) -> LVOReportOptions:
    """The command line's options checked and parsed (InputError naming the option)."""
    try:
        ids = tuple(parse_seqs(seqs))
    except InputError as exc:
        raise InputError(f"--seqs: {exc}") from None
    if not ids:
        raise InputError("--seqs: no sequence given")
    if frames < 2:
        raise InputError(f"--frames must be at least 2, got {frames}")
    if flow_noise < 0:
        raise InputError(f"--flow-noise must be >= 0 px, got {flow_noise}")
    parts = depth_noise.split(",")
    try:
        pix, sc = (float(x) for x in parts)
    except ValueError:
        raise InputError(f"--depth-noise must be PIXEL,SCALE (two numbers), got {depth_noise!r}") from None
    return LVOReportOptions(ids, frames, _choice(depth, "--depth", DEPTHS), _choice(flow, "--flow", FLOWS),
                            flow_noise, (pix, sc), _choice(mean, "--mean", MEANS), select_models(model_args, variants))


def load_test_pairs(seq: str, frames: int, depth: str, cache: Path, flow: str = "dis"):
    """The test world of ``seq`` (its first ``frames`` frames, at TEST_SIZE) as a PairSet,
    rendered and cached on first use, and its ground-truth poses (N, 4, 4)."""
    size = TEST_SIZE
    traj = shared_data_dir() / "kitti" / "poses" / f"{seq}.txt"
    n_all = sum(1 for l in traj.read_text().splitlines() if l.strip()) if traj.is_file() else frames
    n = min(frames, n_all)
    path = cache / f"test_v{VERSION}_{seq}_s{TEST_SEED}_n{n}_{flow}_{depth_tag(depth)}_{size[0]}x{size[1]}.npz"
    if not path.is_file():  # the name carries the renderer version and the depth weights
        s = synthetic_world(seq, TEST_SEED, size, n, 0)
        build_pair_cache(s, path, flow=flow, depth=depth, extra_meta={"seed": TEST_SEED, "offset": 0})
    ps = load_pair_cache(path)
    return ps, poses_from_pairs(ps)


def prepare_test_data(opts: LVOReportOptions, cache: Path) -> dict:
    """{seq: (PairSet, ground-truth poses (N, 4, 4))} of every test sequence of ``opts``."""
    return {s: load_test_pairs(s, opts.frames, opts.depth, cache, opts.flow) for s in opts.seqs}


def poses_from_pairs(ps) -> np.ndarray:
    """Ground-truth camera poses (N, 4, 4) chained from the cached relative motions."""
    return accumulate(pose_from_xyz_euler(ps.t, ps.euler))


def perturb_depth(invd: np.ndarray, pixel: float, scale: float, seed: int) -> np.ndarray:
    """The training noise model, fixed by ``seed``: smooth per-frame field + per-pair scale
    (here per frame pair k, k+1 sharing the scale of frame k's pair)."""
    import torch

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


def time_inference(pred, ps, n: int = 30) -> dict:
    """Seconds per frame pair: DIS flow, association + network (batch 1), sampling mean."""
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
    return {"dis_flow_s": t_dis, "lvo_closed_s": t_net, "lvo_sample10000_s": t_samp}


def depth_scale_elasticity(pred, flow, invd_k, invd_k1) -> float:
    """d log(summed predicted step length) / d log(depth scale), from both inverse depths
    divided by each of ELASTICITY_SCALES (a central difference in log scale)."""
    lengths = [float(np.linalg.norm(pred.predict_batch(flow, invd_k / k, invd_k1 / k).T_rel[:, :3, 3],
                                    axis=1).sum()) for k in ELASTICITY_SCALES]
    lo, hi = ELASTICITY_SCALES
    return float(np.log(lengths[1] / lengths[0]) / np.log(hi / lo))


def _model_inputs(pred, ps, si: int, opts: LVOReportOptions):
    """Flow (P, H, W, 2) and both inverse depths (P, H, W) of sequence number ``si`` as the
    pipeline feeds this model, with the report's noise."""
    # the noise model stands in for a learned depth's errors on exact depth only (the learned
    # depth is reported as the pipeline gives it)
    invd = perturb_depth(ps.inv_depth, *opts.depth_noise, seed=1000 + si) if opts.depth == "gt" else ps.inv_depth
    fl = ps.flow.astype(np.float32)
    if opts.flow_noise > 0:
        fl = fl + np.random.default_rng(2000 + si).normal(0, opts.flow_noise, fl.shape).astype(np.float32)
    # a checkpoint trained on road-rescaled depth gets both depths of pair k times frame k's
    # road factor
    f = (pair_depth_factors(ps) if pred.depth_input == "road" else np.ones(len(invd)))[:-1, None, None]
    return fl, invd[:-1] / f, invd[1:] / f


def evaluate_variant(variant: str, path: Path, data: dict, opts: LVOReportOptions, out: Path) -> VariantReport:
    """One model on every test sequence of ``data`` ({seq: (PairSet, gt poses)}); writes its
    estimated poses to OUT/<variant>_<seq>.txt (KITTI format, %.6e)."""
    from hybrid_vo.lvo.bivariate import nees
    from hybrid_vo.lvo.predictor import load_lvo_predictor

    pred = load_lvo_predictor(path, mean=opts.mean)
    meta = {"path": str(path), "arch": pred.arch.to_dict(), "calibration": pred.calib.to_dict()}
    runs, lengths, nees_all, fills = {}, {}, [], []
    elasticity = {} if pred.arch.variant == "3d" else None
    for si, (s, (ps, gt)) in enumerate(data.items()):
        fl, dk, dk1 = _model_inputs(pred, ps, si, opts)
        p = pred.predict_batch(fl, dk, dk1)
        if elasticity is not None:
            elasticity[s] = depth_scale_elasticity(pred, fl, dk, dk1)
        est = accumulate(p.T_rel)
        runs[s] = (gt, est)
        lengths[s] = length_heading_split(gt, est)
        nees_all.append(nees(p.T_rel, p.cov, relative_poses(gt)))
        fills.append(float(p.fill_fraction.mean()))
        buf = io.StringIO()
        np.savetxt(buf, est[:, :3, :].reshape(len(est), 12), fmt="%.6e")
        write_text_atomic(out / f"{variant}_{s}.txt", buf.getvalue())
    ev = evaluate_sequences(runs)
    n6 = np.concatenate(nees_all)
    nees_stats = {"nees6_mean": float(np.mean(n6)), "nees6_median": float(np.median(n6)),
                  "dof": 6, "fill_fraction_mean": float(np.mean(fills)),
                  "per_sequence": {s: {"mean": float(np.mean(n)), "median": float(np.median(n))}
                                   for s, n in zip(data, nees_all)}}
    timing = time_inference(pred, next(iter(data.values()))[0])
    return VariantReport(ev, {s: est for s, (_, est) in runs.items()}, nees_stats, lengths, elasticity, timing, meta)


def mean_motion_reference(cache: Path, data: dict) -> tuple[SequenceSetErrors, dict] | None:
    """The reference without any input: every step the mean relative motion of the training
    worlds cached in ``cache`` (synth_*.npz). Returns (SequenceSetErrors, description), or None
    when no training world is cached."""
    train_files = sorted(cache.glob("synth_*.npz"))
    if not train_files:
        return None
    labels = []
    for f in train_files:  # the labels only: a pair cache's arrays load one by one
        with np.load(f, allow_pickle=False) as z:
            labels.append((z["t"], z["euler"]))
    t_mean = np.concatenate([t for t, _ in labels]).mean(0)
    e_mean = np.concatenate([e for _, e in labels]).mean(0)
    step = pose_from_xyz_euler(t_mean, e_mean)
    runs = {s: (gt, accumulate(np.repeat(step[None], len(gt) - 1, 0))) for s, (_, gt) in data.items()}
    return evaluate_sequences(runs), {"t": t_mean.tolist(), "euler": e_mean.tolist(),
                                      "note": "constant training-mean motion, no input (a floor to beat)"}


def report_dict(opts: LVOReportOptions, results: dict, reports: dict, reference_meta: dict | None) -> dict:
    """What OUT/report.json holds: the options, every row's errors ({name: SequenceSetErrors}),
    and each model's NEES, elasticity, step lengths, timing and description."""
    meta = {v: r.meta for v, r in reports.items()}
    if reference_meta is not None:
        meta["mean-motion"] = reference_meta
    return {"sequences": list(opts.seqs), "frames": opts.frames, "depth": opts.depth,
            "depth_noise": list(opts.depth_noise) if opts.depth == "gt" else None,
            "flow": opts.flow, "flow_noise_px": opts.flow_noise,
            "mean": opts.mean, "results": {v: e.to_dict() for v, e in results.items()},
            "nees": {v: r.nees for v, r in reports.items()},
            "depth_scale_elasticity": {v: r.elasticity for v, r in reports.items() if r.elasticity is not None},
            "step_length": {v: r.lengths for v, r in reports.items()},
            "timing_s_per_pair": {v: r.timing for v, r in reports.items()}, "models": meta, "paper": PAPER}


def run_lvo_report(opts: LVOReportOptions, out: Path, cache: Path | None = None) -> tuple[dict, str]:
    """Every model of ``opts`` (3D first) and the mean-motion reference on the test sequences.
    Writes OUT/report.md, OUT/report.json, OUT/traj_<seq>.png and OUT/<variant>_<seq>.txt;
    returns the report (as in report.json) and its markdown. ``cache``: the pair caches
    (default hybrid_vo.lvo.train_config.default_cache_dir())."""
    out.mkdir(parents=True, exist_ok=True)
    cache = default_cache_dir() if cache is None else cache
    data = prepare_test_data(opts, cache)
    reports = {v: evaluate_variant(v, p, data, opts, out)
               for v, p in sorted(opts.models.items(), key=lambda kv: kv[0] != "3d")}
    results = {v: r.errors for v, r in reports.items()}
    reference = mean_motion_reference(cache, data)
    if reference is not None:
        results["mean-motion"] = reference[0]
    for s, (_, gt) in data.items():
        plot_trajectories({f"L-VO({v.upper()})": r.estimates[s] for v, r in reports.items()}, gt,
                          out / f"traj_{s}.png", title=f"synthetic {s}")
    md = format_lvo_report(opts, {s: gt for s, (_, gt) in data.items()}, results, reports, TEST_SEED)
    write_text_atomic(out / "report.md", md)
    rep = report_dict(opts, results, reports, None if reference is None else reference[1])
    # numpy scalars written as plain numbers (json.dumps' default=float), then atomically
    write_json_atomic(out / "report.json", json.loads(json.dumps(rep, default=float)))
    return rep, md
