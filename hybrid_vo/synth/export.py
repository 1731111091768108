"""Export a synthetic world in the KITTI odometry layout (docs/conventions.md), plus exact
ground truth, and a cache of such worlds for commands that run without KITTI.

Layout written under ROOT::

    poses/NN.txt                         camera-0 poses T_world_cam0 (KITTI), first = identity
    sequences/NN/calib.txt               P0..P3 (KITTI's camera offsets, scaled K), Tr
    sequences/NN/times.txt               0.1 s per frame
    sequences/NN/image_2/%06d.png        left colour camera (KITTI cam2)
    sequences/NN/image_3/%06d.png        right colour camera (cam3; cam2-cam3 baseline 0.532 m)
    sequences/NN/depth_2/, depth_3/      metric z-depth PNG (depth * 256; 0 = sky or beyond 255.99 m)
    sequences/NN/flow_2/%06d.npy         flow of frame k -> k+1 in image_2 (float32 H x W x 2);
                                         the last frame has none (there is no k+1)
    sequences/NN/mask_2/, mask_3/        moving-object masks (255 = moving car), only when the
                                         world has moving cars
    sequences/NN/flow_3/%06d.npy         flow of the right camera, only on request (right_flow)
    sequences/NN/world.json              what world this is (seed, size, frames, trajectory)
                                         and its rig (camera_height_m, rig_pitch_rad)
    sequences/NN/world_poses.txt         the camera-0 trajectory the world is built along, when
                                         it is longer than poses/NN.txt (a clip of the world)

A world is the streets laid along one whole trajectory: the generated drive of (id, seed)
(WORLD_FRAMES frames, hybrid_vo.synth.trajectory) or the whole trajectory given. A folder holds
the clip 0..N-1 of it (export_sequence, ``n_frames`` = N) or, in the cache, the whole world
with its frames rendered on demand (ensure_synthetic_sequence), so a frame is the same
whatever clip asked for it.

Cameras 2 and 3 sit where KITTI's do relative to camera 0 (x offsets from KITTI's P2, P3 of
sequence 00; no y/z offsets), so poses/NN.txt are camera-0 poses exactly as in KITTI and a
reader must conjugate them to camera 2. Every file is written atomically; frames whose files
all exist are kept, so an interrupted export resumes. A folder holding another world
(other version, seed, size, frame count, trajectory or moving cars) is refused with InputError.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.geometry.se3 import invert
from hybrid_vo.io.atomic import write_text_atomic
from hybrid_vo.io.paths import cache_dir
from hybrid_vo.io.poses import write_kitti_poses
from hybrid_vo.synth.render_frames import FrameWriter, worker_count, worker_init, worker_render
from hybrid_vo.synth.rig import calib_text
from hybrid_vo.synth.trajectory import default_length, drive, level_revisits, rig_pitch

FORMAT = "hybrid-vo-synth"
VERSION = 9  # bump whenever the rendered world changes (cache folders are per version)
# 9: a given trajectory's heights are levelled where it passes a place again
#    (hybrid_vo.synth.trajectory.level_revisits)
# 8: the world is laid along the whole trajectory (the 5000-frame generated drive), a clip is a
#    slice of it; moving_cars is a density (per 1000 frames)
ENV_KITTI = "HYBRID_VO_KITTI"

GENERATED = "generated"


def _read_poses(path: Path) -> np.ndarray:
    try:
        from hybrid_vo.io.poses import read_kitti_poses
    except ImportError:  # pragma: no cover - foundation module missing
        rows = np.loadtxt(path, ndmin=2)
        if rows.shape[1] != 12:
            raise InputError("pose lines must hold 12 numbers", path) from None
        P = np.tile(np.eye(4), (len(rows), 1, 1))
        P[:, :3, :4] = rows.reshape(-1, 3, 4)
        return P
    return read_kitti_poses(path)


def world_trajectory(seq: str, seed: int, trajectory=None):
    """Camera-0 poses (M,4,4) the world of ``seq`` is built along, rebased so the first is
    the identity, and a description {"source", "path", "sha256"}.

    trajectory: a KITTI pose file, an (M,4,4) array, "generated" (always generate), or None:
    $HYBRID_VO_KITTI/poses/NN.txt when present, else generated. A given trajectory is used
    whole, its heights levelled where it passes a place again (real ground truth drifts in
    height between visits, and one road must lie under both passes:
    :func:`hybrid_vo.synth.trajectory.level_revisits`), so the world's ground-truth poses are
    the levelled ones; the generated one is the drive of (seq, seed), WORLD_FRAMES long.
    """
    poses, source, path = None, None, None
    if isinstance(trajectory, np.ndarray):
        poses, source = np.asarray(trajectory, float), "array"
    elif trajectory is not None and str(trajectory) != GENERATED:
        path = Path(trajectory)
        poses, source = _read_poses(path), "file"
    elif trajectory is None and os.environ.get(ENV_KITTI):
        p = Path(os.environ[ENV_KITTI]) / "poses" / f"{seq}.txt"
        if p.is_file():
            path = p
            poses, source = _read_poses(p), "kitti"
    if poses is not None:
        if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) < 2:
            raise InputError(f"a trajectory needs at least 2 poses of shape (4, 4), got {poses.shape}", path)
        if not np.all(np.isfinite(poses)):
            raise InputError("the trajectory holds NaN or infinite values", path)
        R = poses[:, :3, :3]
        err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
        if err.max() > 1e-2 or np.any(np.linalg.det(R) <= 0):
            k = int(np.argmax((err > 1e-2) | (np.linalg.det(R) <= 0)))
            raise InputError(f"pose {k} of the trajectory is not a rigid transform", path)
        poses = level_revisits(invert(poses[0]) @ poses)
    else:
        poses, source = drive(seq, seed), GENERATED
    desc = {"source": source, "path": None if path is None else str(path), "sha256": _digest(poses)}
    return poses, desc


def _digest(poses: np.ndarray) -> str:
    return hashlib.sha256(np.round(poses[:, :3, :], 6).tobytes()).hexdigest()[:16]


def clip_length(seq: str, n_frames: int | None, world_poses: np.ndarray, desc: dict, path=None) -> int:
    """Frames N of the clip 0..N-1 of a world: ``n_frames``, else the whole given trajectory,
    else the default length of a generated id (00-21); InputError when out of range."""
    n_world = len(world_poses)
    if n_frames is None:
        n_frames = n_world if desc["source"] != GENERATED else default_length(seq)
        if n_frames is None:
            raise InputError(f"sequence {seq} has no ground truth to follow (not 00-21, no --trajectory, "
                             f"no ${ENV_KITTI}/poses/{seq}.txt): give --frames N for a generated trajectory")
    n_frames = int(n_frames)
    if n_frames < 2:
        raise InputError(f"--frames must be at least 2, got {n_frames}")
    if n_frames > n_world:
        what = "trajectory" if desc["source"] != GENERATED else "generated drive"
        raise InputError(f"the {what} has {n_world} poses but {n_frames} frames were asked for",
                         desc.get("path") or path)
    return n_frames


def resolve_trajectory(seq: str, n_frames: int | None, seed: int, trajectory=None):
    """Camera-0 poses (N,4,4) of the clip 0..N-1 of the world of ``seq`` (first = identity)
    and the description of the world's trajectory (see :func:`world_trajectory`).

    n_frames: N (default: the whole given trajectory, else the id's default length for a
    generated one; other ids need n_frames).
    """
    poses, desc = world_trajectory(seq, seed, trajectory)
    return poses[:clip_length(seq, n_frames, poses, desc)].copy(), desc


def _identity(seq, size, seed, n_frames, moving_cars, traj_desc, supersample, n_world) -> dict:
    return {"format": FORMAT, "version": VERSION, "sequence": seq, "seed": int(seed),
            "size": [int(size[0]), int(size[1])], "frames": int(n_frames), "world_frames": int(n_world),
            "moving_cars": int(moving_cars), "trajectory_sha256": traj_desc["sha256"],
            "supersample": int(supersample)}


def _check_world(seq_dir: Path, ident: dict, desc: dict, world_poses: np.ndarray) -> None:
    """Refuse a folder that holds another world (or one of another renderer version); write
    world.json for a new one, with the camera's height and pitch over the road (the rig a road
    cue assumes: a generated drive's camera follows the road's slope, a given trajectory's
    looks at the road as that rig did, :func:`hybrid_vo.synth.trajectory.rig_pitch`)."""
    wj = seq_dir / "world.json"
    if wj.is_file():
        try:
            old = json.loads(wj.read_text())
        except (OSError, ValueError):
            raise InputError("unreadable world.json: not a folder this exporter wrote", wj) from None
        old_ident = {k: old.get(k) for k in ident}
        if old_ident != ident:
            diff = ", ".join(f"{k} {old_ident[k]} (asked {ident[k]})" for k in ident if old_ident[k] != ident[k])
            raise InputError(f"holds another synthetic world: {diff}; use another --out or the same options"
                             + (" (an older renderer: delete the folder to render it afresh)"
                                if old_ident["version"] != ident["version"] else ""), wj)
        return
    if seq_dir.is_dir() and any((seq_dir / d).is_dir() and any((seq_dir / d).iterdir())
                                for d in ("image_2", "image_3")):
        raise InputError("holds images but no world.json: refusing to mix them with a synthetic world",
                         seq_dir)

    pitch = 0.0 if desc["source"] == GENERATED else round(rig_pitch(world_poses), 6)
    write_text_atomic(wj, json.dumps({**ident, "trajectory": desc, "camera_height_m": 1.65, "rig_pitch_rad": pitch,
                                 "frame_rate_hz": 10.0}, indent=2) + "\n")


def world_car_count(moving_cars: int, n_world: int) -> int:
    """Cars of a world of ``n_world`` frames for a density of ``moving_cars`` per 1000 frames
    (at least one when asked for any)."""
    return int(np.ceil(int(moving_cars) * int(n_world) / 1000.0)) if moving_cars > 0 else 0


def export_sequence(seq: str, out_root, n_frames: int | None = None, size=(320, 96), seed: int = 0,
                    trajectory=None, moving_cars: int = 0, progress: bool = True,
                    frames: range | None = None, workers: int | None = None, supersample: int = 1,
                    right_flow: bool = False) -> Path:
    """Render and write the clip 0..N-1 of the synthetic world of ``seq`` under ``out_root``.

    seq: two-digit id (seeds the generated trajectory and the world together with ``seed``).
    n_frames: N (default: the whole trajectory file, or the per-id default length); the
    world itself is laid along the whole trajectory (:func:`world_trajectory`), so frame k
    is the same for every N. size: (W, H) of the images. trajectory: see
    :func:`world_trajectory`. moving_cars: cars driving on the other lanes, per 1000 frames
    of the world's trajectory. frames: optionally render only this range of frame indices
    (the rest may be rendered later). workers: processes (default:
    $HYBRID_VO_SYNTH_WORKERS, else up to 2 for big jobs). supersample: s x s colour rays per
    pixel (anti-aliased edges, s^2 times the shading cost; depth/flow stay exact at pixel
    centres). right_flow: also write flow_3 (the right camera's flow, k -> k+1).
    Returns out_root (Path).
    """
    world_poses, desc = world_trajectory(_seq_id(seq), seed, trajectory)
    n = clip_length(_seq_id(seq), n_frames, world_poses, desc)
    todo = frames if frames is not None else range(n)
    return _export(seq, out_root, world_poses, desc, n, todo, size=size, seed=seed, moving_cars=moving_cars,
                   progress=progress, workers=workers, supersample=supersample, right_flow=right_flow)


def _seq_id(seq) -> str:
    return f"{int(seq):02d}" if str(seq).strip().isdigit() else str(seq).strip()


def _export(seq, out_root, world_poses, desc, n, todo, size, seed, moving_cars, progress, workers,
            supersample, right_flow) -> Path:
    """Write the layout of frames 0..n-1 of the world along ``world_poses`` and render the
    frames of ``todo`` that are not all on disk yet."""
    seq = _seq_id(seq)
    size = (int(size[0]), int(size[1]))
    _check_export(size, supersample, moving_cars, Path(out_root))
    out_root = Path(out_root)
    seq_dir = out_root / "sequences" / seq
    ident = _identity(seq, size, seed, n, moving_cars, desc, supersample, len(world_poses))
    seq_dir.mkdir(parents=True, exist_ok=True)
    _check_world(seq_dir, ident, desc, world_poses)
    _write_layout(out_root, seq, seq_dir, size, n, world_poses)
    writer = FrameWriter(seq_dir, n, moving_cars > 0, right_flow)
    todo = [k for k in todo if 0 <= k < n and not writer.done(k)]
    if not todo:
        return out_root
    cars = world_car_count(moving_cars, len(world_poses))
    job = dict(seq=seq, poses0=world_poses, n=n, size=size, seed=seed, cars=cars, seq_dir=seq_dir,
               world_key=(seq, int(seed), cars, desc["sha256"], len(world_poses)),
               supersample=int(supersample), right_flow=bool(right_flow))
    n_workers = worker_count(len(todo), (size[0] * supersample, size[1] * supersample), workers)
    if n_workers <= 1:
        worker_init(job)  # the world is built before the progress bar starts
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc=f"synth {seq} {size[0]}x{size[1]}", unit="frame", leave=False)
    try:
        if n_workers <= 1:
            for k in todo:
                worker_render([k])
                if bar is not None:
                    bar.update(1)
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            chunk = max(1, min(16, len(todo) // (4 * n_workers)))
            parts = [todo[i:i + chunk] for i in range(0, len(todo), chunk)]
            with ProcessPoolExecutor(n_workers, mp_context=mp.get_context("spawn"),
                                     initializer=worker_init, initargs=(job,)) as pool:
                for fut in as_completed([pool.submit(worker_render, part) for part in parts]):
                    done = fut.result()
                    if bar is not None:
                        bar.update(done)
    finally:
        if bar is not None:
            bar.close()
    return out_root


def _check_export(size: tuple[int, int], supersample, moving_cars, out_root: Path) -> None:
    if size[0] < 16 or size[1] < 16:
        raise InputError(f"image size {size[0]}x{size[1]} is too small (16x16 at least)")
    if int(supersample) < 1 or int(supersample) > 4:
        raise InputError(f"supersample must be 1..4, got {supersample}")
    if moving_cars < 0:
        raise InputError(f"moving_cars must be >= 0, got {moving_cars}")
    if out_root.exists() and not out_root.is_dir():
        raise InputError("output path exists and is not a folder", out_root)


def _write_layout(out_root: Path, seq: str, seq_dir: Path, size: tuple[int, int], n: int,
                  world_poses: np.ndarray) -> None:
    """calib.txt, times.txt, the world's trajectory (when longer than the clip) and the clip's
    poses: written once (same world, same content) and atomically."""
    if not (seq_dir / "calib.txt").is_file():
        write_text_atomic(seq_dir / "calib.txt", calib_text(size))
    if not (seq_dir / "times.txt").is_file():
        write_text_atomic(seq_dir / "times.txt", "".join(f"{k * 0.1:.6e}\n" for k in range(n)))
    if n < len(world_poses) and not (seq_dir / "world_poses.txt").is_file():
        write_kitti_poses(seq_dir / "world_poses.txt", world_poses)
    pose_file = out_root / "poses" / f"{seq}.txt"
    if not pose_file.is_file():
        pose_file.parent.mkdir(parents=True, exist_ok=True)
        write_kitti_poses(pose_file, world_poses[:n])


def default_cache_dir() -> Path:
    """$HYBRID_VO_CACHE/synth, else ~/.cache/hybrid-vo/synth."""
    return cache_dir("synth")


def ensure_synthetic_sequence(seq: str, size=(320, 96), frames: tuple[int | None, int | None] | None = None,
                              seed: int = 0, cache_dir=None, moving_cars: int = 0, trajectory=GENERATED,
                              supersample: int = 1, progress: bool = True) -> tuple[Path, tuple[int, int]]:
    """(root, (a, b)): the cached synthetic world of ``seq`` with frames a..b-1 on disk.

    One cache folder per world: ``<cache>/v<VERSION>/<seq>_<W>x<H>_s<seed>[_m<cars>][_x<ss>]
    [_t<sha>]`` (``_t``: the sha256 of a given trajectory, none for the generated drive). It
    holds the whole world's layout (poses/NN.txt and times.txt of every frame of the
    trajectory) and only the frames some clip asked for, rendered on demand; frames already
    there are reused, whichever clip rendered them. frames: (a, b), either end None
    (a = 0; b = the id's default length for the generated drive, the whole trajectory for a
    given one); a..b-1 must lie in the world. trajectory: see :func:`world_trajectory`
    (default: the generated drive, whatever $HYBRID_VO_KITTI says). A new renderer version
    renders into a new folder, never mixing with an old one.
    """
    seq = _seq_id(seq)
    world_poses, desc = world_trajectory(seq, seed, trajectory)
    a, b = clip_bounds(seq, frames, world_poses, desc)
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    name = (f"{seq}_{int(size[0])}x{int(size[1])}_s{int(seed)}" + (f"_m{int(moving_cars)}" if moving_cars else "")
            + (f"_x{int(supersample)}" if int(supersample) != 1 else "")
            + (f"_t{desc['sha256']}" if desc["source"] != GENERATED else ""))
    root = cache / f"v{VERSION}" / name
    _export(seq, root, world_poses, desc, len(world_poses), range(a, b), size=size, seed=seed,
            moving_cars=moving_cars, progress=progress, workers=None, supersample=supersample,
            right_flow=False)
    return root, (a, b)


def clip_bounds(seq: str, frames, world_poses: np.ndarray, desc: dict) -> tuple[int, int]:
    """(a, b) of the clip ``frames`` = (a, b) (either None) of a world (see
    :func:`ensure_synthetic_sequence`); InputError when empty or outside the world."""
    n_world = len(world_poses)
    a, b = (None, None) if frames is None else frames
    default_end = b is None
    a = 0 if a is None else int(a)
    b = clip_length(seq, None, world_poses, desc) if default_end else int(b)
    if a < 0 or b > n_world:
        what = "trajectory" if desc["source"] != GENERATED else "generated drive"
        raise InputError(f"--frames {a}:{b} lies outside the synthetic world of sequence {seq} "
                         f"(its {what} has frames 0:{n_world})", desc.get("path"))
    if b - a < 2:
        raise InputError(f"--frames {a}:{b} of the synthetic world of sequence {seq} holds fewer than "
                         f"2 frames" + (f" ({b} is the sequence's default length: give an end, A:B)"
                                        if default_end else ""))
    return a, b
