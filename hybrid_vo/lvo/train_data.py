"""The data L-VO trains, validates and calibrates on: synthetic worlds (along the real
trajectories of the training sequences, windows of them, generated drives) and real KITTI
clips, each a cached :class:`~hybrid_vo.lvo.data.PairSet`, and the pairs that calibrate the
covariance."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from hybrid_vo.datasets.entries import open_entry
from hybrid_vo.datasets.factory import open_synthetic_sequence
from hybrid_vo.datasets.kitti import KittiOdometry
from hybrid_vo.errors import InputError
from hybrid_vo.io.paths import cache_dir, shared_data_dir
from hybrid_vo.io.poses import read_kitti_poses
from hybrid_vo.lvo.assoc_cache import associated_inputs, side_array
from hybrid_vo.lvo.augment import AssociatedPairs, AssociatedPart
from hybrid_vo.lvo.data import SPLITS, build_pair_cache, depth_tag, load_pair_cache, split_train_val
from hybrid_vo.lvo.train_config import LVODataConfig, LVOTrainConfig, default_cache_dir
from hybrid_vo.synth.checks import camera_clearance
from hybrid_vo.synth.export import VERSION
from hybrid_vo.synth.trajectory import CAMERA_HEIGHT_M

# -- data ------------------------------------------------------------------------------

def default_world_dir() -> Path:
    return cache_dir("lvo_worlds") / f"v{VERSION}"


def synthetic_world(seq: str, seed: int, size, n_frames: int | None, offset: int = 0,
                    world_dir: str | Path | None = None, progress: bool = True,
                    generated: bool = False, moving_cars: int = 0):
    """A synthetic world for ``seq`` opened as :class:`~hybrid_vo.datasets.kitti.KittiOdometry`
    (hybrid_vo.datasets.factory.open_synthetic_sequence; world_dir: its cache root, default
    the common synthetic cache).

    With the real KITTI pose file of ``seq`` (the development data's kitti/poses) the world follows
    frames ``offset .. offset + n_frames - 1`` of the real trajectory (rebased to start at the
    identity; that window is the world, opened whole); without it, frames 0..n_frames-1 (the
    id's default length when None) of the synth generator's KITTI-like drive of (seq, seed),
    which ``generated`` asks for whatever pose files exist. moving_cars: per 1000 frames.
    """
    size = (int(size[0]), int(size[1]))
    traj = shared_data_dir() / "kitti" / "poses" / f"{seq}.txt"
    if traj.is_file() and not generated:
        poses = read_kitti_poses(traj)
        n = len(poses) - offset if not n_frames else int(n_frames)
        if offset < 0 or offset + n > len(poses):
            raise InputError(f"frames {offset}..{offset + n - 1} are beyond the {len(poses)} poses", traj)
        return open_synthetic_sequence(seq, size=size, seed=seed, trajectory=poses[offset:offset + n],
                                       cache_dir=world_dir, progress=progress, reason=None,
                                       moving_cars=moving_cars)
    return open_synthetic_sequence(seq, frames=(0, int(n_frames)) if n_frames else None, size=size, seed=seed,
                                   cache_dir=world_dir, progress=progress, reason=None,
                                   moving_cars=moving_cars)


def trajectory_grade(poses: np.ndarray, span: int = 10) -> np.ndarray:
    """(N,) the trajectory's grade at each frame: |rise| / horizontal run over the next
    ``span`` frames (camera y is down), 0 where the camera moves less than 1 m."""
    t = np.asarray(poses)[:, :3, 3]
    g = np.zeros(len(t))
    if len(t) > span:
        d = t[span:] - t[:-span]
        run = np.linalg.norm(d[:, [0, 2]], axis=1)
        g[:-span] = np.where(run > 1.0, np.abs(d[:, 1]) / np.maximum(run, 1e-9), 0.0)
    return g


def window_offsets(seq: str, n_windows: int, n_frames: int, max_grade: float = 0.15) -> list[int]:
    """``n_windows`` start frames spread evenly over the real trajectory of ``seq``, over the
    windows whose grade stays within ``max_grade`` (the synthetic world's road follows the
    trajectory, but its terrain grid rises through the road on steeper climbs: the start of
    KITTI 08 climbs 23 %, and a world along it shows a grass wall an arm's length ahead)."""
    traj = shared_data_dir() / "kitti" / "poses" / f"{seq}.txt"
    if not traj.is_file() or not n_frames:
        return [0] * max(1, n_windows)

    steep = trajectory_grade(read_kitti_poses(traj)) > max_grade
    last = max(0, len(steep) - n_frames)
    clean = [a for a in range(last + 1) if not steep[a:a + n_frames].any()]
    if not clean:
        raise InputError(f"no {n_frames}-frame window of the trajectory stays within a {max_grade:.0%} grade", traj)
    if n_windows <= 1:
        return [clean[0]]
    return [clean[int(round(x))] for x in np.linspace(0, len(clean) - 1, n_windows)]


def cache_synthetic(seq: str, seed: int, cfg: LVODataConfig, cache: Path, offset: int = 0,
                    progress=True, generated: bool = False, stride: int = 1):
    """Pairs of one training world (stride-``stride`` pairs); an existing pair cache is used as
    it is (the world is neither opened nor re-rendered). Its name holds the renderer version
    and, for predicted depth, the depth weights' hash, so a new world or depth network makes a
    new cache."""
    def name(n):
        kind = "g" if generated else "o"
        extra = (f"_m{cfg.moving_cars}" if cfg.moving_cars else "") + (f"_k{stride}" if stride != 1 else "")
        return (f"synth_v{VERSION}_{seq}_{kind}{offset}_s{seed}_n{n}{extra}_{cfg.flow}_{depth_tag(cfg.depth)}_"
                f"{cfg.size[0]}x{cfg.size[1]}.npz")

    if cfg.synth_frames and (cache / name(cfg.synth_frames)).is_file():
        return load_pair_cache(cache / name(cfg.synth_frames))
    s = synthetic_world(seq, seed, cfg.size, cfg.synth_frames or None, offset, progress=progress,
                        generated=generated, moving_cars=cfg.moving_cars)
    path = cache / name(len(s))
    build_pair_cache(s, path, flow=cfg.flow, depth=cfg.depth, stride=stride,
                     extra_meta={"seed": seed, "offset": offset, "generated": generated,
                                 "moving_cars": cfg.moving_cars, "stride": stride}, progress=progress)
    ps = load_pair_cache(path)
    world_clearance(ps, s)
    return ps


def world_clearance(ps, seq=None) -> np.ndarray:
    """(N,) the camera's height above the surface under it in each cached frame of a synthetic
    world (:func:`hybrid_vo.synth.checks.camera_clearance` of its ground-truth depth), cached
    beside the pair file; ``seq``: the world (opened again from the cache when None)."""
    def compute():
        world = seq
        if world is None:
            m = ps.meta
            world = synthetic_world(m["sequence"], m["seed"], m["size"], m["n_frames"], m["offset"],
                                    progress=False, generated=m.get("generated", False),
                                    moving_cars=m.get("moving_cars", 0))
        k = int(ps.meta.get("stride", 1))
        return np.array([camera_clearance(world.depth(i), world.intrinsics) for i in range(0, len(world), k)])

    return side_array(ps, "clearance", compute)


def synthetic_worlds(d: LVODataConfig, train_seqs) -> list[dict]:
    """The training worlds of a data config: for each sequence of ``d.synth_seqs`` (default
    ``train_seqs``) ``d.synth_windows`` windows of its real trajectory (seeds synth_seed + w)
    and one world on its generated drive per seed of ``d.generated_seeds``; each with every
    stride of ``d.pair_strides``. Items: {seq, seed, offset, generated, stride}."""
    out = []
    if d.synth_windows <= 0 and not d.generated_seeds:
        return out
    for seq in (list(d.synth_seqs) or list(train_seqs)):
        worlds = [(d.synth_seed + w, off, False) for w, off in
                  enumerate(window_offsets(seq, d.synth_windows, d.synth_frames))] if d.synth_windows > 0 else []
        worlds += [(int(sd), 0, True) for sd in d.generated_seeds]
        for seed, off, gen in worlds:
            for k in d.pair_strides:
                out.append({"seq": seq, "seed": seed, "offset": off, "generated": gen, "stride": int(k)})
    return out


def real_kitti_sets(cfg: LVODataConfig, seqs, cache: Path, log=print):
    """Cached pair sets of the real KITTI clips (colour camera 2 with SGBM depth; the grey
    sequence 01 uses cameras 0/1)."""
    root = Path(cfg.kitti_root) if cfg.kitti_root else shared_data_dir() / "kitti"
    if not (root / "sequences").is_dir():
        log(f"lvo data: no real KITTI clips at {root}; training on synthetic data only")
        return []
    out = []
    for seq in seqs:
        d = root / "sequences" / seq
        if not d.is_dir():
            continue
        cam = 0 if (d / "image_0").is_dir() and len(list((d / "image_0").glob("*.png"))) > \
            len(list((d / "image_2").glob("*.png"))) else 2
        s = KittiOdometry(root, seq, camera=cam, size=tuple(cfg.size))
        if s.poses is None or s.stereo is None or len(s) < 2:
            continue
        path = cache / f"kitti_{seq}_c{cam}_n{len(s)}_dis_sgbm_{cfg.size[0]}x{cfg.size[1]}.npz"
        # real clips have no ground-truth flow: DIS whatever the synthetic flow source
        build_pair_cache(s, path, flow="dis", depth="sgbm", extra_meta={"camera": cam})
        out.append(load_pair_cache(path))
    return out


def real_entry_sets(cfg: LVODataConfig, entries, cache: Path, log=print, progress: bool = True):
    """Cached pair sets of the KITTI entries ("SEQ/CAMERA" or "SEQ/CAMERA/A:B") of
    ``cfg.kitti_root`` with ``cfg.real_flow`` flow and ``cfg.real_depth`` depth (the pipeline's
    own front end with ``predicted``). A sequence without poses (or, for SGBM depth, without
    a right camera) cannot be trained on: it is skipped and said so."""
    if cfg.real_depth not in ("sgbm", "predicted"):
        raise InputError(f"lvo: data.real_depth must be sgbm or predicted, got {cfg.real_depth!r}")
    root = Path(cfg.kitti_root) if cfg.kitti_root else shared_data_dir() / "kitti"
    tag = depth_tag(cfg.real_depth, cfg.depth_weights or None)
    # the meta keeps the tag these caches always had: the bare source name unless other
    # weights than the shipped ones run (the file name carries the digest either way)
    meta_tag = tag if cfg.depth_weights else cfg.real_depth
    out = []
    for e in entries:
        s = open_entry(root, e, cfg.size)
        if s.poses is None:
            log(f"lvo data: {e}: no ground-truth poses ({root / 'poses' / (s.name + '.txt')}): "
                "it cannot be trained on for L-VO; skipped")
            continue
        if cfg.real_depth == "sgbm" and s.stereo is None:
            log(f"lvo data: {e}: no right camera for SGBM depth; skipped")
            continue
        if len(s) < 2:
            log(f"lvo data: {e}: {len(s)} frame(s), no pair; skipped")
            continue
        a, b = int(s.frame_ids[0]), int(s.frame_ids[-1])
        path = cache / (f"kitti_{s.name}_c{s.camera}_f{a}-{b}_{cfg.real_flow}_{tag}_"
                        f"{cfg.size[0]}x{cfg.size[1]}.npz")
        build_pair_cache(s, path, flow=cfg.real_flow, depth=cfg.real_depth,
                         depth_weights=cfg.depth_weights or None, meta_depth=meta_tag,
                         extra_meta={"camera": s.camera, "root": str(root)}, progress=progress)
        out.append(load_pair_cache(path))
    return out


def build_datasets(cfg: LVOTrainConfig, log=print):
    """(train AssociatedPairs, val AssociatedPairs, description) from the config. Each pair set
    is cached, associated (``data.depth_input``) into a memory map beside its cache file and
    let go, so no pair is held in memory."""
    from tqdm import tqdm

    d = cfg.data
    if d.split not in SPLITS:
        raise InputError(f"lvo: split must be one of {sorted(SPLITS)}, got {d.split!r}")
    train_seqs, _ = SPLITS[d.split]
    cache = Path(d.cache_dir) if d.cache_dir else default_cache_dir()
    train_parts, val_parts, desc = [], [], []

    def add(ps, parts_idx, what):
        x = associated_inputs(ps, d.depth_input)
        for parts, idx in parts_idx:
            parts.append(AssociatedPart.of(ps, idx, x))
        desc.append(what)

    worlds = synthetic_worlds(d, train_seqs)
    for w in tqdm(worlds, desc="lvo worlds", disable=len(worlds) < 4):
        ps, keep = _cached_world(w, d, cache, progress=len(worlds) < 4)
        tr, va = split_train_val(ps, d.val_fraction)
        tr_idx, va_idx = tr.idx[keep[tr.idx]], va.idx[keep[va.idx]]
        dropped = len(tr.idx) + len(va.idx) - len(tr_idx) - len(va_idx)
        add(ps, [(train_parts, tr_idx), (val_parts, va_idx)],
            f"{_world_name(w, d)}: {len(tr_idx)} train + {len(va_idx)} val pairs"
            + (f" ({dropped} dropped: the camera is not at its height above the surface under it)" if dropped else ""))
    if d.real_kitti and d.real_seqs:
        for ps in real_entry_sets(d, d.real_seqs, cache, log):
            add(ps, [(train_parts, np.arange(len(ps)))],
                f"real KITTI {ps.name} camera {ps.meta['camera']} frames {ps.meta['frames'][0]}-"
                f"{ps.meta['frames'][1]} ({ps.meta['flow']} flow, {ps.meta['depth']} depth): {len(ps)} train pairs")
    elif d.real_kitti:
        for ps in real_kitti_sets(d, train_seqs, cache, log):
            add(ps, [(train_parts, np.arange(len(ps)))],
                f"real KITTI {ps.name} ({ps.meta['source']}, SGBM depth): {len(ps)} pairs")
    if d.real_val:
        for ps in real_entry_sets(d, d.real_val, cache, log):
            add(ps, [(val_parts, np.arange(len(ps)))],
                f"real KITTI {ps.name} camera {ps.meta['camera']} frames {ps.meta['frames'][0]}-"
                f"{ps.meta['frames'][1]}: {len(ps)} val pairs")
    if d.max_train_pairs > 0:
        train_parts = subset_parts(train_parts, d.max_train_pairs, d.subset_seed)
        desc.append(f"subset: {sum(len(p.idx) for p in train_parts)} training pairs of "
                    f"{len(train_parts)} pair sets (max_train_pairs {d.max_train_pairs}, seed {d.subset_seed})")
    for line in desc:
        log("lvo data: " + line)
    return AssociatedPairs(train_parts), AssociatedPairs(val_parts), desc


def _world_name(w: dict, d: LVODataConfig) -> str:
    """'synthetic 00 frames 117+420 seed 40 stride 2' for an item of :func:`synthetic_worlds`."""
    what = "generated drive" if w["generated"] else f"frames {w['offset']}+{d.synth_frames}"
    return f"synthetic {w['seq']} {what} seed {w['seed']}" + (f" stride {w['stride']}" if w["stride"] != 1 else "")


def _cached_world(w: dict, d: LVODataConfig, cache: Path, progress: bool):
    """(PairSet, (N,) bool pairs to keep) of one item of :func:`synthetic_worlds`."""
    ps = cache_synthetic(w["seq"], w["seed"], d, cache, w["offset"], generated=w["generated"],
                         stride=w["stride"], progress=progress)
    return ps, clear_pairs(world_clearance(ps), d.max_clearance_error)


def calibration_offsets(seq: str, d: LVODataConfig) -> list[int]:
    """Start frames of ``d.calib_windows`` calibration windows of ``seq``'s trajectory: halfway
    between consecutive training windows (:func:`window_offsets`), spread over those gaps."""
    if d.calib_windows <= 0:
        return []
    n = max(d.synth_windows, 1)
    if n == 1:
        return window_offsets(seq, 2, d.synth_frames)[1:] * d.calib_windows
    mids = window_offsets(seq, 2 * n - 1, d.synth_frames)[1::2]
    pick = np.linspace(0, len(mids) - 1, d.calib_windows).round().astype(int)
    return [mids[i] for i in pick]


def calibration_worlds(d: LVODataConfig, train_seqs) -> list[dict]:
    """The calibration worlds of ``d`` (``calib_windows``, ``calib_generated_seeds``; items as
    :func:`synthetic_worlds`); InputError when one of their seeds also makes a training world."""
    win_seeds = [d.calib_seed + w for w in range(max(d.calib_windows, 0))]
    gen_seeds = sorted({int(s) for s in d.calib_generated_seeds})
    used = {int(s) for s in d.generated_seeds} | set(range(d.synth_seed, d.synth_seed + max(d.synth_windows, 0)))
    clash = sorted(used & (set(win_seeds) | set(gen_seeds)))
    if clash:
        raise InputError(f"lvo: calibration world seeds {clash} also make training worlds "
                         f"(generated_seeds {list(d.generated_seeds)}, window seeds from {d.synth_seed})")
    out = []
    for seq in (list(d.synth_seqs) or list(train_seqs)):
        worlds = [(sd, off, False) for sd, off in zip(win_seeds, calibration_offsets(seq, d))]
        worlds += [(sd, 0, True) for sd in gen_seeds]
        out += [{"seq": seq, "seed": sd, "offset": off, "generated": gen, "stride": int(k)}
                for sd, off, gen in worlds for k in d.pair_strides]
    return out


def build_calibration_pairs(cfg: LVOTrainConfig, log=print):
    """AssociatedPairs of the calibration worlds (:func:`calibration_worlds`), or None when the
    config names none; cached like the training worlds."""
    from tqdm import tqdm

    d = cfg.data
    worlds = calibration_worlds(d, SPLITS[d.split][0])
    if not worlds:
        return None
    cache = Path(d.cache_dir) if d.cache_dir else default_cache_dir()
    parts = []
    for w in tqdm(worlds, desc="lvo calibration worlds", disable=len(worlds) < 4):
        ps, keep = _cached_world(w, d, cache, progress=len(worlds) < 4)
        parts.append(AssociatedPart.of(ps, np.flatnonzero(keep), associated_inputs(ps, d.depth_input)))
        log(f"lvo data: calibration world: {_world_name(w, d)}: {int(keep.sum())} pairs")
    return AssociatedPairs(parts)


def calibration_what(d: LVODataConfig) -> str:
    parts = ([f"{d.calib_windows} trajectory windows a sequence, seeds from {d.calib_seed}"] if d.calib_windows > 0 else []) \
        + ([f"generated drives, seeds {list(d.calib_generated_seeds)}"] if d.calib_generated_seeds else [])
    return "calibration worlds (" + "; ".join(parts) + ")"


def calibration_pairs(cfg: LVOTrainConfig, val_ds=None, train_ds=None, log=print):
    """(pairs, what) the covariance is calibrated on: the calibration worlds when the config
    names them, else the validation pairs, else (no validation) the training pairs; the
    datasets are built from ``cfg`` when not given."""
    cal_ds = build_calibration_pairs(cfg, log)
    if cal_ds is not None and len(cal_ds):
        return cal_ds, calibration_what(cfg.data)
    if val_ds is None:
        train_ds, val_ds, _ = build_datasets(cfg, lambda *_: None)
    if len(val_ds):
        return val_ds, "validation pairs"
    return train_ds, "training pairs (no validation pairs)"


def clear_pairs(clearance: np.ndarray, max_error: float) -> np.ndarray:
    """(N-1,) bool: pairs whose two frames both have the camera within ``max_error`` m of its
    height above the surface under it (a world defect, or a car close ahead, otherwise)."""
    ok = np.abs(np.asarray(clearance) - CAMERA_HEIGHT_M) <= max_error
    return ok[:-1] & ok[1:]


def subset_parts(parts: list, n: int, seed: int = 0) -> list:
    """Whole parts in a seeded random order until ``n`` pairs (the last part cut to fit):
    neighbouring frames stay together, so a smaller set is fewer scenes, not sparser ones."""
    order = np.random.default_rng(seed).permutation(len(parts))
    out, left = [], int(n)
    for j in order:
        if left <= 0:
            break
        p = parts[j]
        out.append(p if len(p.idx) <= left else dataclasses.replace(p, idx=p.idx[:left]))
        left -= len(out[-1].idx)
    return out
