"""Synthetic training sets: several worlds (seeds) per KITTI sequence id, paper split.

Layout: ``ROOT/seed_S/`` is a KITTI odometry root (``sequences/NN``, ``poses/NN.txt``) per
seed, so every loader reads each seed unchanged, plus ``ROOT/dataset.json`` describing the
set. Each sequence follows the real KITTI trajectory when a pose folder is given (speeds,
turns, stops and lengths are KITTI's; the seed changes the world around it), otherwise a
generated KITTI-like trajectory (the seed changes both).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from hybrid_vo.errors import InputError
from hybrid_vo.synth.export import GENERATED, export_sequence

PAPER_TRAIN = ("00", "02", "08", "09")
PAPER_TEST = ("03", "04", "05", "06", "07", "10")
SPLITS = {"train": PAPER_TRAIN, "test": PAPER_TEST, "all": PAPER_TRAIN + PAPER_TEST}


def default_pose_dir() -> Path | None:
    """$HYBRID_VO_KITTI/poses when it exists, else None (generated trajectories)."""
    env = os.environ.get("HYBRID_VO_KITTI")
    if env and (Path(env) / "poses").is_dir():
        return Path(env) / "poses"
    return None


def parse_split(text: str) -> tuple[str, ...]:
    """'train' / 'test' / 'all' (the paper's split) or '5,07' -> two-digit sequence ids."""
    t = (text or "").strip()
    if t in SPLITS:
        return SPLITS[t]
    ids = [s.strip() for s in t.split(",") if s.strip()]
    if not ids or not all(s.isdigit() and len(s) <= 2 for s in ids):
        raise InputError(f"--split must be train, test, all or a comma list of sequence ids like 05,07, got {text!r}")
    return tuple(dict.fromkeys(f"{int(s):02d}" for s in ids))


def parse_seeds(text: str) -> list[int]:
    """'0,1,2' -> [0, 1, 2] (non-negative world seeds, once each)."""
    try:
        seeds = list(dict.fromkeys(int(s) for s in (text or "").split(",") if s.strip()))
    except ValueError:
        raise InputError(f"--seeds must be a comma list of integers like 0,1,2, got {text!r}") from None
    if not seeds or min(seeds) < 0:
        raise InputError(f"--seeds must list one or more seeds >= 0, got {text!r}")
    return seeds


def resolve_pose_dir(poses=None) -> Path | None:
    """The folder of KITTI pose files a set follows: ``poses`` (which must exist), else
    :func:`default_pose_dir` ($HYBRID_VO_KITTI/poses), else None (generated trajectories)."""
    if poses is not None:
        if not Path(poses).is_dir():
            raise InputError("--poses folder not found", poses)
        return Path(poses)
    return default_pose_dir()


def seed_root(root, seed: int) -> Path:
    """KITTI-layout root of one seed of a dataset."""
    return Path(root) / f"seed_{int(seed)}"


def generate_dataset(root, sequences=PAPER_TRAIN, seeds=(0, 1, 2), size=(320, 96), n_frames: int | None = None,
                     pose_dir=None, moving_cars: int = 0, progress: bool = True,
                     supersample: int = 1) -> list[Path]:
    """Render ``sequences`` x ``seeds`` under ``root`` (resumable); returns the seed roots.

    n_frames caps each sequence (its first n frames; default: the whole KITTI trajectory, or the
    generated default length); the world is laid along the whole trajectory either way. pose_dir: folder of KITTI pose files NN.txt to follow (None:
    generated trajectories for every id); a sequence missing there is generated.
    supersample: s x s colour rays per pixel (see export_sequence).
    """
    root = Path(root)
    pose_dir = None if pose_dir is None else Path(pose_dir)
    if pose_dir is not None and not pose_dir.is_dir():
        raise InputError("pose folder not found", pose_dir)
    seqs = [f"{int(s):02d}" for s in sequences]
    seeds = [int(s) for s in seeds]
    if not seqs or not seeds:
        raise InputError("a dataset needs at least one sequence and one seed")
    manifest = {"format": "hybrid-vo-synth-dataset", "sequences": seqs, "seeds": seeds, "size": list(size),
                "frames_cap": n_frames, "moving_cars": moving_cars, "supersample": supersample,
                "trajectories": {}}
    roots = []
    for seed in seeds:
        sroot = seed_root(root, seed)
        for seq in seqs:
            traj = GENERATED
            if pose_dir is not None and (pose_dir / f"{seq}.txt").is_file():
                traj = pose_dir / f"{seq}.txt"
            n = n_frames
            if traj != GENERATED and n is not None:
                from hybrid_vo.io.poses import read_kitti_poses

                n = min(n, len(read_kitti_poses(traj)))
            manifest["trajectories"][seq] = "generated" if traj == GENERATED else str(traj)
            export_sequence(seq, sroot, n_frames=n, size=size, seed=seed, trajectory=traj,
                            moving_cars=moving_cars, progress=progress, supersample=supersample)
        roots.append(sroot)
    root.mkdir(parents=True, exist_ok=True)
    tmp = root / f".dataset.json.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(manifest, indent=2) + "\n")
    os.replace(tmp, root / "dataset.json")
    return roots
