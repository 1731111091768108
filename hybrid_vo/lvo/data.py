"""Cached L-VO training pairs: flow and inverse depth computed once per sequence.

For each sequence a cache file ``<cache_dir>/<name>.npz`` holds, at the working size:

    flow       (N-1, H, W, 2) float16   flow k -> k+1 in pixels (DIS by default)
    inv_depth  (N, H, W) float32        inverse depth 1/m, 0 = invalid
    t          (N-1, 3) float64         ground-truth translation (x, y, z) of T_rel, metres
    euler      (N-1, 3) float64         ground-truth (e_z, e_y, e_x) of T_rel, radians
    meta       JSON string              sequence, source, flow/depth method, intrinsics, size

Files are written atomically (temporary file + rename) and an existing file with the same
meta is reused, so an interrupted caching run resumes where it stopped (per sequence).

Depth sources (the package's one policy, :class:`hybrid_vo.frontend.depth_source.DepthSource`):
"gt" (the sequence's ground-truth depth, e.g. the synthetic depth_2/), "sgbm" (OpenCV SGBM on
the stereo pair), "predicted" (its "learned": the monocular depth network, no fallback).
Flow sources: "dis" (OpenCV DIS, :class:`hybrid_vo.frontend.flow.DISFlow`), "learned" (the
shipped flow network) or "gt".
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybrid_vo.datasets.splits import FULL_TRAIN, PAPER_TEST, PAPER_TRAIN  # noqa: E402
from hybrid_vo.errors import InputError
from hybrid_vo.geometry.se3 import matrix_to_euler_zyx, relative_poses
from hybrid_vo.training.checkpoint import file_digest

SPLITS = {"paper": (PAPER_TRAIN, PAPER_TEST), "full": (FULL_TRAIN, ())}
CACHE_VERSION = 1


@dataclass
class PairSet:
    """All pairs of one cached sequence (arrays as in the module docstring); ``path``: the
    cache file it was read from (None: built in memory)."""

    name: str
    flow: np.ndarray
    inv_depth: np.ndarray
    t: np.ndarray
    euler: np.ndarray
    meta: dict
    path: Path | None = None

    def __len__(self) -> int:
        return len(self.flow)


def inverse_depth(depth: np.ndarray) -> np.ndarray:
    """Metric depth (H, W) (0/NaN invalid) -> inverse depth 1/m (0 invalid), float32."""
    d = np.asarray(depth, dtype=np.float32)
    out = np.zeros_like(d)
    ok = np.isfinite(d) & (d > 0)
    out[ok] = 1.0 / d[ok]
    return out


def motion_labels(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4, 4) poses -> translations (N-1, 3) and Euler (e_z, e_y, e_x) (N-1, 3) of
    T_rel = inv(T_k) T_{k+1}."""
    rel = relative_poses(poses)
    return rel[:, :3, 3].copy(), matrix_to_euler_zyx(rel[:, :3, :3])


# L-VO depth kind -> the source of :class:`hybrid_vo.frontend.depth_source.DepthSource`
DEPTH_KINDS = {"gt": "gt", "sgbm": "sgbm", "predicted": "learned"}


def pair_depth_source(seq, depth: str, weights: str | Path | None = None):
    """The package's :class:`~hybrid_vo.frontend.depth_source.DepthSource` of ``seq`` for an
    L-VO depth kind ("gt", "sgbm" or "predicted": the learned network with ``weights``, "" or
    None = the shipped ones, no range cut and no fallback): ``src(i)`` -> (H, W) metric depth."""
    if depth not in DEPTH_KINDS:
        raise InputError(f"depth source must be gt, sgbm or predicted, got {depth!r}")
    from hybrid_vo.frontend.depth_source import DepthSource

    return DepthSource(seq, DEPTH_KINDS[depth], weights or None, fallback="none",
                       learned_max_depth=float("inf"))


def depth_tag(depth: str, weights: str | Path | None = None) -> str:
    """Name of a depth source for cache file names: ``predicted`` carries the digest of the
    depth weights (``weights``, default the shipped ones), so new weights never reuse old
    caches."""
    if depth != "predicted":
        return depth
    from hybrid_vo.frontend.depth import DEFAULT_WEIGHTS

    path = Path(weights) if weights else DEFAULT_WEIGHTS
    digest = file_digest(path)
    if not digest:
        raise InputError("depth weights not found (train them with hybrid-vo train depth --recipe depth_kitti_320x96 --ship)", path)
    return "predicted-" + digest


def _meta(seq, flow: str, depth: str, extra: dict | None) -> dict:
    intr = seq.intrinsics
    return {"version": CACHE_VERSION, "sequence": seq.name, "source": seq.source,
            "frames": [int(seq.frame_ids[0]), int(seq.frame_ids[-1])], "n_frames": len(seq),
            "size": list(seq.size), "flow": flow, "depth": depth,
            "intrinsics": [intr.fx, intr.fy, intr.cx, intr.cy], **(extra or {})}


def build_pair_cache(seq, path: str | Path, flow: str = "dis", depth: str = "gt",
                     depth_weights: str | Path | None = None, extra_meta: dict | None = None,
                     progress: bool = True, meta_depth: str | None = None, stride: int = 1) -> Path:
    """Compute flow, inverse depth and labels for every pair of ``seq`` into ``path``; with
    ``stride`` s > 1 the pairs are frames (0, s), (s, 2s), ... (a faster car, a lower frame
    rate), and the file holds those frames only.

    depth: "gt", "sgbm" or "predicted" (:func:`pair_depth_source`, with ``depth_weights``);
    meta_depth: the depth tag the meta records (default :func:`depth_tag` of depth and
    weights). An existing file with the same meta is kept (resume). Raises InputError when
    the sequence has no poses or fewer than two frames.
    """
    from tqdm import tqdm

    path = Path(path)
    tag = depth_tag(depth, depth_weights) if meta_depth is None else meta_depth
    meta = _meta(seq, flow, tag, {**(extra_meta or {}), **({"stride": int(stride)} if int(stride) != 1 else {})})
    if _cached(path, meta):
        return path
    stride = int(stride)
    _check_pairs(seq, stride, flow)
    if flow in ("dis", "learned"):
        from hybrid_vo.frontend.flow import make_flow_estimator

        est = make_flow_estimator(flow)
    elif flow != "gt":
        raise InputError(f"flow source must be dis, learned or gt, got {flow!r}")
    dsrc = pair_depth_source(seq, depth, depth_weights)
    W, H = seq.size
    frames = np.arange(0, len(seq), stride)
    n = len(frames)
    flows = np.zeros((n - 1, H, W, 2), np.float16)
    invd = np.zeros((n, H, W), np.float32)
    prev = seq.image(0)
    for i in tqdm(range(n), desc=f"cache {seq.name}", disable=not progress, leave=False):
        invd[i] = inverse_depth(dsrc(int(frames[i]), prev if flow != "gt" else None))
        if i + 1 < n:
            if flow != "gt":
                nxt = seq.image(int(frames[i + 1]))
                flows[i] = est(prev, nxt)
                prev = nxt
            else:
                f = seq.flow(i)
                if f is None:
                    raise InputError(f"sequence {seq.name} has no ground-truth flow for frame {i}")
                # exact flow of points that nearly touch the camera can exceed float16;
                # clip to 4 image widths (nothing an estimator would report) and drop NaN
                lim = 4.0 * max(W, H)
                flows[i] = np.clip(np.nan_to_num(f, nan=0.0, posinf=lim, neginf=-lim), -lim, lim)
    t, e = motion_labels(np.asarray(seq.poses)[frames])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
    np.savez(tmp, flow=flows, inv_depth=invd, t=t, euler=e, meta=np.array(json.dumps(meta)))
    os.replace(tmp, path)
    return path


def _cached(path: Path, meta: dict) -> bool:
    """True when ``path`` holds a pair cache of this ``meta`` (a torn or stale file is rebuilt)."""
    if not path.is_file():
        return False
    try:
        with np.load(path, allow_pickle=False) as z:
            return json.loads(str(z["meta"])) == meta
    except (OSError, ValueError, KeyError):
        return False


def _check_pairs(seq, stride: int, flow: str) -> None:
    """InputError unless ``seq`` has poses, two frames or more and room for the ``stride``, and
    ground-truth flow is asked for consecutive frames only."""
    if seq.poses is None:
        raise InputError(f"sequence {seq.name} has no ground-truth poses; L-VO training needs them")
    if len(seq) < 2:
        raise InputError(f"sequence {seq.name} has {len(seq)} frame(s); pairs need at least 2")
    if stride < 1 or stride >= len(seq):
        raise InputError(f"sequence {seq.name}: pair stride {stride} needs 1 <= stride < {len(seq)} frames")
    if stride != 1 and flow == "gt":
        raise InputError("ground-truth flow exists for consecutive frames only; use flow dis with a stride")


def npz_member_memmap(path: Path, name: str) -> np.ndarray | None:
    """Read-only memory map of the array ``name`` of an uncompressed ``.npz`` (as
    :func:`numpy.savez` writes it), or None where the member is compressed or not a plain
    array (the caller then reads it whole)."""
    import struct
    import zipfile

    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(f"{name}.npy")
        if info.compress_type != zipfile.ZIP_STORED:
            return None
    with open(path, "rb") as f:
        f.seek(info.header_offset)
        local = f.read(30)
        if local[:4] != b"PK\x03\x04":
            return None
        n_name, n_extra = struct.unpack("<HH", local[26:30])
        f.seek(info.header_offset + 30 + n_name + n_extra)
        version = np.lib.format.read_magic(f)
        read_header = {(1, 0): np.lib.format.read_array_header_1_0,
                       (2, 0): np.lib.format.read_array_header_2_0}.get(version)
        if read_header is None:
            return None
        shape, fortran, dtype = read_header(f)
        if dtype.hasobject:
            return None
        offset = f.tell()
    return np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape, order="F" if fortran else "C")


def load_pair_cache(path: str | Path) -> PairSet:
    """The :class:`PairSet` of a cache file; flow and inverse depth are read-only memory maps
    (nothing is read until a pair is used: the associated inputs and side files usually make
    them unneeded)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("pair cache not found", path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            big = {k: npz_member_memmap(path, k) for k in ("flow", "inv_depth")}
            big = {k: z[k] if v is None else v for k, v in big.items()}
            ps = PairSet(meta["sequence"], big["flow"], big["inv_depth"], z["t"], z["euler"], meta, path)
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"unreadable pair cache ({exc})", path) from None
    if not (len(ps.flow) == len(ps.t) == len(ps.euler) == len(ps.inv_depth) - 1):
        raise InputError("pair cache arrays disagree in length", path)
    return ps


def subset(ps: PairSet, idx: np.ndarray) -> "PairView":
    return PairView(ps, np.asarray(idx, dtype=np.int64))


@dataclass
class PairView:
    """Pairs ``idx`` of a :class:`PairSet` (no copy)."""

    ps: PairSet
    idx: np.ndarray

    def __len__(self) -> int:
        return len(self.idx)


class PairDataset:
    """torch-style dataset over several :class:`PairSet` / :class:`PairView`.

    Item: dict flow (2, H, W) float32 px, invd_k / invd_k1 (1, H, W) 1/m, t (3,), euler (3,),
    cx () principal point column (px).
    """

    def __init__(self, parts):
        self.parts = [p if isinstance(p, PairView) else PairView(p, np.arange(len(p))) for p in parts]
        self.parts = [p for p in self.parts if len(p)]
        self._offsets = np.cumsum([0] + [len(p) for p in self.parts])

    def __len__(self) -> int:
        return int(self._offsets[-1])

    def locate(self, i: int) -> tuple[PairSet, int]:
        j = int(np.searchsorted(self._offsets, i, side="right") - 1)
        v = self.parts[j]
        return v.ps, int(v.idx[i - self._offsets[j]])

    def __getitem__(self, i: int) -> dict:
        import torch

        ps, k = self.locate(int(i))
        return {"flow": torch.from_numpy(ps.flow[k].astype(np.float32)).permute(2, 0, 1),
                "invd_k": torch.from_numpy(ps.inv_depth[k][None].copy()),
                "invd_k1": torch.from_numpy(ps.inv_depth[k + 1][None].copy()),
                "t": torch.from_numpy(ps.t[k].astype(np.float32)),
                "euler": torch.from_numpy(ps.euler[k].astype(np.float32)),
                "cx": torch.tensor(float(ps.meta["intrinsics"][2]), dtype=torch.float32)}


def split_train_val(ps: PairSet, val_fraction: float) -> tuple[PairView, PairView]:
    """Contiguous split: the last ``val_fraction`` of the pairs validate (less leakage
    between neighbouring frames than a random split)."""
    n = len(ps)
    n_val = int(round(n * val_fraction)) if n >= 10 else 0
    return PairView(ps, np.arange(0, n - n_val)), PairView(ps, np.arange(n - n_val, n))
