"""The camera poses a map is built along: the ground truth, this toolkit's fused odometry, or
a KITTI pose file (one line per frame run, or per source frame of the sequence)."""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.io.poses import read_kitti_poses

log = logging.getLogger(__name__)


def resolve_poses(spec: str, sequence, pipeline_dir: Path | None = None) -> np.ndarray:
    """(N, 4, 4) T_world_cam for the frames of ``sequence`` from 'gt', 'fused' (runs the
    pipeline, resumable in ``pipeline_dir``) or a KITTI pose file."""
    n = len(sequence)
    if spec == "gt":
        P = sequence.poses
        if P is None:
            raise InputError(f"sequence {sequence.name} has no ground-truth poses; pass --poses fused "
                             "(this toolkit's odometry) or --poses FILE")
        return np.asarray(P, float)
    if spec == "fused":
        from hybrid_vo.pipeline import run_pipeline

        log.info(f"map: estimating the fused trajectory of {n} frames (L-VO + PnP in GTSAM)")
        result = run_pipeline(sequence, None, out_dir=pipeline_dir)
        P = np.asarray(result.trajectories["fused"], float)
        if P.shape != (n, 4, 4):
            raise InputError(f"the pipeline returned {P.shape[0]} fused poses for {n} frames")
        return P

    path = Path(spec)
    P = read_kitti_poses(path)
    ids = np.asarray(sequence.frame_ids)
    if len(P) == n:
        return P
    if len(P) > ids[-1]:
        log.info(f"map: {path} has {len(P)} poses: taking those of source frames {ids[0]}..{ids[-1]}")
        return P[ids]
    raise InputError(f"pose file has {len(P)} poses, but {n} frames (source frames {ids[0]}..{ids[-1]}) "
                     "are mapped", path)
