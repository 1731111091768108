"""The associated inputs of L-VO training, cached on disk.

The association layer runs once per cached pair set and its output, (N-1, 4, H, W) float16 =
(u, v, F_Z, D_k) (px, px, 1/m, 1/m), is written beside the pair cache as a .npy that training
memory-maps: a training run holds no pair in memory, and runs side by side share the page
cache. ``depth_input`` "road" first multiplies both depths of pair k by frame k's road depth
factor, as the pipeline feeds L-VO (hybrid_vo.road.stream.road_depth_factors).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.geometry.camera import Intrinsics
from hybrid_vo.lvo.data import PairSet, inverse_depth

DEPTH_INPUTS = ("raw", "road")
ASSOC_VERSION = 1


def road_config_tag() -> str:
    """8 hex digits of the pipeline's default road settings: a road-rescaled cache made with
    other settings is never reused."""
    import dataclasses
    import hashlib

    from hybrid_vo.road.config import RoadStreamConfig

    blob = json.dumps(dataclasses.asdict(RoadStreamConfig()), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:8]


def side_array(ps: PairSet, suffix: str, compute) -> np.ndarray:
    """(N,) a per-frame array of ``ps``, cached beside its pair file as ``<stem>.<suffix>.npy``
    (written atomically; ``compute()`` again when it is missing or of another length; in memory
    only when ``ps`` has no file)."""
    side = None if ps.path is None else ps.path.with_name(f"{ps.path.stem}.{suffix}.npy")
    if side is not None and side.is_file():
        a = np.load(side)
        if a.shape == (len(ps.inv_depth),):
            return a
    a = np.asarray(compute())
    if side is not None:
        tmp = side.with_name(f".{side.name}.{os.getpid()}.tmp.npy")
        np.save(tmp, a)
        os.replace(tmp, side)
    return a


def pair_depth_factors(ps: PairSet) -> np.ndarray:
    """(N,) the road depth factor of each frame of ``ps`` (cached beside its file)."""
    from hybrid_vo.road.stream import road_depth_factors

    def compute():
        fx, fy, cx, cy = ps.meta["intrinsics"]
        H, W = ps.inv_depth.shape[1:]
        intr = Intrinsics(fx, fy, cx, cy, int(W), int(H))
        # inverse_depth is its own inverse: 1/x of the valid values, 0 elsewhere
        return road_depth_factors((inverse_depth(d) for d in ps.inv_depth), intr,
                                  ps.meta.get("source", "synthetic"))

    return side_array(ps, f"road-{road_config_tag()}", compute)


def associated_path(ps: PairSet, depth_input: str = "raw") -> Path:
    if ps.path is None:
        raise InputError(f"pair set {ps.name} has no cache file to write its association beside")
    tag = "raw" if depth_input == "raw" else f"road-{road_config_tag()}"
    return ps.path.with_name(f"{ps.path.stem}.assoc{ASSOC_VERSION}-{tag}.npy")


def associated_inputs(ps: PairSet, depth_input: str = "raw", chunk: int = 64, to_disk: bool = True,
                      progress: bool = False) -> np.ndarray:
    """(N-1, 4, H, W) float16 (u, v, F_Z, D_k) of every pair of ``ps``: memory-mapped from
    beside its cache file (computed and written atomically on first use) when ``to_disk``,
    else in memory."""
    if depth_input not in DEPTH_INPUTS:
        raise InputError(f"lvo: depth input must be one of {', '.join(DEPTH_INPUTS)}, got {depth_input!r}")
    n = len(ps)
    H, W = ps.flow.shape[1:3]
    path = associated_path(ps, depth_input) if to_disk else None
    if path is not None and path.is_file():
        try:
            x = np.load(path, mmap_mode="r")
            if x.shape == (n, 4, H, W) and x.dtype == np.float16:
                return x
        except (OSError, ValueError):
            pass  # torn: rebuild
    import torch
    from tqdm import tqdm

    from hybrid_vo.lvo.association import associate_3d_flow

    factors = pair_depth_factors(ps) if depth_input == "road" else np.ones(n + 1)
    tmp = None
    if path is not None:
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npy")
        out = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float16, shape=(n, 4, H, W))
    else:
        out = np.empty((n, 4, H, W), np.float16)
    with torch.no_grad():
        for a in tqdm(range(0, n, chunk), desc=f"associate {ps.name}", disable=not progress, leave=False):
            b = min(n, a + chunk)
            f = torch.from_numpy(factors[a:b].astype(np.float32))[:, None, None, None]
            flow = torch.from_numpy(ps.flow[a:b].astype(np.float32)).permute(0, 3, 1, 2)
            dk = torch.from_numpy(np.array(ps.inv_depth[a:b][:, None])) / f  # a copy: the cache is a read-only map
            dk1 = torch.from_numpy(np.array(ps.inv_depth[a + 1:b + 1][:, None])) / f
            r = associate_3d_flow(flow, dk, dk1)
            out[a:b] = torch.cat([r.flow3d, dk], 1).half().numpy()
    if tmp is not None:
        out.flush()
        del out
        os.replace(tmp, path)
        return np.load(path, mmap_mode="r")
    return out
