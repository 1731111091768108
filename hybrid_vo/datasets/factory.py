"""One entry point for every data source: :func:`open_sequence`.

The root is resolved as docs/conventions.md says: ``root`` (``--root``), else
``$HYBRID_VO_KITTI``, else ``data/kitti`` (in the working directory, then in the repository)
when present, else the built-in synthetic world (rendered on demand and cached; said on
stderr): :func:`open_synthetic_sequence`, the one opener of synthetic worlds.
"""
from __future__ import annotations

import os
import re
import sys
from pathlib import Path

from hybrid_vo.datasets.base import Sequence
from hybrid_vo.datasets.kitti import KittiOdometry
from hybrid_vo.errors import InputError
from hybrid_vo.synth.export import GENERATED, ensure_synthetic_sequence

ENV_ROOT = "HYBRID_VO_KITTI"
RAW_DRIVE = r"\d{4}_\d{2}_\d{2}_drive_\d{4}_sync"  # a KITTI raw drive folder's name
_REPO = Path(__file__).resolve().parents[2]


def resolve_root(root: str | os.PathLike | None = None) -> tuple[Path | None, str]:
    """(root, how it was found) for KITTI odometry data, or (None, "synthetic")."""
    if root is not None:
        p = Path(root).expanduser()
        if not p.is_dir():
            raise InputError("--root folder not found", p)
        return p, "--root"
    env = os.environ.get(ENV_ROOT, "").strip()
    if env:
        p = Path(env).expanduser()
        if not p.is_dir():
            raise InputError(f"${ENV_ROOT} points to a folder that does not exist", p)
        return p, f"${ENV_ROOT}"
    for cand in (Path.cwd() / "data" / "kitti", _REPO / "data" / "kitti"):
        if (cand / "sequences").is_dir():
            return cand, "data/kitti"
    return None, "synthetic"


def open_sequence(seq: str | int, root: str | os.PathLike | None = None, camera: int = 2,
                  frames: tuple[int | None, int | None] | None = None,
                  size: tuple[int, int] | None = (320, 96), root_only: bool = False) -> Sequence:
    """Open sequence ``seq`` of KITTI odometry (source "kitti"), a KITTI raw drive (source
    "kitti_raw", no ground truth: ``root`` is the raw root and ``seq`` the drive folder's name,
    or ``root`` is the date folder and ``seq`` the drive number) or, without any KITTI root, of
    the synthetic world (source "synthetic").

    frames: (a, b) source frames a..b-1, either end None; size: working (width, height) or
    None for full resolution; root_only: only an explicit ``root`` means KITTI, neither
    $HYBRID_VO_KITTI nor data/kitti (for tools that need the synthetic ground truth unless
    told otherwise).
    """
    seq = str(seq).strip()
    path, _ = resolve_root(root) if root is not None or not root_only else (None, "synthetic")
    if path is not None:
        date_dir = raw_date_dir(path, seq)
        if date_dir is not None:
            from hybrid_vo.datasets.kitti_raw import KittiRaw

            return KittiRaw(date_dir, seq, camera=camera, frames=frames, size=size)
        seq = f"{int(seq):02d}" if seq.isdigit() else seq
        if not (path / "sequences").is_dir():
            drives = sorted(p.name for p in path.glob("*/*_drive_*_sync") if p.is_dir())
            if drives:
                raise InputError(f"this is a KITTI raw root: name a drive with --seq (drives here: "
                                 f"{', '.join(drives)})", path)
        # a world `hybrid-vo synth` exported is synthetic (its own camera height and pitch),
        # though it is read through the KITTI layout
        exported = (path / "sequences" / seq / "world.json").is_file()
        return KittiOdometry(path, seq, camera=camera, frames=frames, size=size,
                             source="synthetic" if exported else "kitti")
    if re.fullmatch(RAW_DRIVE, seq):  # never a synthetic world under a real drive's name
        raise InputError(f"{seq} is a KITTI raw drive: give its root with --root RAW_ROOT "
                         f"(or ${ENV_ROOT}), or the date folder with --root RAW_ROOT/{seq[:10]}")
    reason = "no --root" if root_only else f"no KITTI data (--root, ${ENV_ROOT}, data/kitti)"
    return open_synthetic_sequence(seq, camera=camera, frames=frames, size=size, reason=reason)


def raw_date_dir(root: Path, seq: str) -> Path | None:
    """The KITTI raw date folder that holds drive ``seq`` ("2011_09_26_drive_0001_sync", or its
    number when ``root`` is the date folder itself), or None when ``root`` is no raw layout."""
    if (root / "calib_cam_to_cam.txt").is_file():
        return root
    if re.fullmatch(RAW_DRIVE, seq) and (root / seq[:10] / "calib_cam_to_cam.txt").is_file():
        return root / seq[:10]
    return None


def open_synthetic_sequence(seq: str | int, camera: int = 2,
                            frames: tuple[int | None, int | None] | None = None,
                            size: tuple[int, int] | None = (320, 96), seed: int = 0,
                            reason: str | None = "synthetic world requested", *,
                            trajectory=None, moving_cars: int = 0, cache_dir=None,
                            progress: bool = True) -> Sequence:
    """Frames ``frames`` = (a, b) of the cached synthetic world of ``seq`` (source
    "synthetic"), the one way every tool opens a synthetic world.

    The world and its trajectory depend on (seq, seed, size, trajectory, moving_cars) only,
    never on the clip: (a, b) selects frames a..b-1 of it (a default 0, b the id's default
    length, or the whole ``trajectory``), rendered on first use into the world's one cache
    folder and reused by every other clip (hybrid_vo.synth.export.ensure_synthetic_sequence).
    size: render and working (width, height), None = 320x96 at full resolution.
    trajectory: None (the generated drive of (seq, seed)), a KITTI pose file or an (M,4,4)
    camera-0 array the world follows. moving_cars: per 1000 frames. cache_dir: the cache
    root (default $HYBRID_VO_CACHE/synth). reason: said on stderr with the folder (None: silent).
    For tools that need ground truth whatever $HYBRID_VO_KITTI says.
    """
    seq = f"{int(seq):02d}" if str(seq).strip().isdigit() else str(seq).strip()
    synth_size = tuple(size) if size is not None else (320, 96)
    synth_root, clip = ensure_synthetic_sequence(
        seq, size=synth_size, frames=frames, seed=seed, cache_dir=cache_dir, moving_cars=moving_cars,
        trajectory=GENERATED if trajectory is None else trajectory, progress=progress)
    if reason:
        print(f"{reason}: using the synthetic world for sequence {seq} at {synth_root}",
              file=sys.stderr, flush=True)
    return KittiOdometry(synth_root, seq, camera=camera, frames=clip, size=size, source="synthetic")


def parse_trajectory_world(entry: str) -> tuple[str, int, int, int]:
    """"SEQ:SEED:A:B" -> (seq, seed, a, b): frames a..b-1 of the synthetic world of ``seed``
    laid along the real KITTI trajectory poses/SEQ.txt."""
    try:
        sq, seed, a, b = str(entry).strip().split(":")
        out = f"{int(sq):02d}", int(seed), int(a), int(b)
        if out[1] < 0 or out[2] < 0 or out[3] <= out[2]:
            raise ValueError
        return out
    except ValueError:
        raise InputError(f"trajectory worlds look like '00:100:0:150' (SEQ:SEED:A:B, frames A..B-1 "
                         f"of the world along poses/SEQ.txt), got {entry!r}") from None


def open_trajectory_world(entry: str, pose_dir, size: tuple[int, int] = (320, 96), moving_cars: int = 0,
                          cache_dir=None, progress: bool = False) -> Sequence:
    """The synthetic world a "SEQ:SEED:A:B" entry names, along ``pose_dir``/SEQ.txt."""
    sq, seed, a, b = parse_trajectory_world(entry)
    poses = Path(pose_dir) / f"{sq}.txt"
    if not poses.is_file():
        raise InputError(f"trajectory world {entry!r} needs the KITTI pose file", poses)
    return open_synthetic_sequence(sq, frames=(a, b), size=tuple(size), seed=seed, reason=None,
                                   trajectory=poses, moving_cars=int(moving_cars),
                                   cache_dir=Path(cache_dir) if cache_dir else None, progress=progress)


def open_tuning_world(seq: str, frames: int, size=(320, 96), seed: int = 0, trajectories=None):
    """Frames 0..frames-1 of the cached synthetic world (seq, seed) that the reports and the
    sweeps score: its generated drive, or with ``trajectories`` (a folder of KITTI pose files)
    the world laid along the real trajectory ``trajectories``/SEQ.txt (all of it when it is
    shorter than ``frames``)."""
    if trajectories is None:
        return open_synthetic_sequence(seq, frames=(0, int(frames)), size=size, seed=seed, reason=None)
    poses = Path(trajectories) / f"{seq}.txt"
    if not poses.is_file():
        raise InputError(f"no trajectory for world {seq}", poses)
    with open(poses) as f:
        n = sum(1 for line in f if line.strip())
    return open_synthetic_sequence(seq, frames=(0, min(int(frames), n)), size=size, seed=seed, reason=None,
                                   trajectory=poses)
