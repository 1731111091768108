"""One entry point for every data source: :func:`open_sequence`.

The root is resolved as ../shared/DESIGN.md says: ``root`` (``--root``), else
``$HYBRID_VO_KITTI``, else ``data/kitti`` (in the working directory, then in the repository)
when present, else the built-in synthetic world (generated once and cached; said on stderr).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

from hybrid_vo.datasets.base import Sequence
from hybrid_vo.errors import InputError

ENV_ROOT = "HYBRID_VO_KITTI"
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
    """Open sequence ``seq`` of KITTI odometry (source "kitti") or, without any KITTI root,
    of the synthetic world (source "synthetic").

    frames: (a, b) source frames a..b-1, either end None; size: working (width, height) or
    None for full resolution; root_only: only an explicit ``root`` means KITTI, neither
    $HYBRID_VO_KITTI nor data/kitti (for tools that need the synthetic ground truth unless
    told otherwise).
    """
    from hybrid_vo.datasets.kitti import KittiOdometry

    seq = f"{int(seq):02d}" if str(seq).strip().isdigit() else str(seq)
    path, _ = resolve_root(root) if root is not None or not root_only else (None, "synthetic")
    if path is not None:
        return KittiOdometry(path, seq, camera=camera, frames=frames, size=size, source="kitti")
    reason = "no --root" if root_only else f"no KITTI data (--root, ${ENV_ROOT}, data/kitti)"
    return open_synthetic_sequence(seq, camera=camera, frames=frames, size=size, reason=reason)


def open_synthetic_sequence(seq: str | int, camera: int = 2,
                            frames: tuple[int | None, int | None] | None = None,
                            size: tuple[int, int] | None = (320, 96),
                            reason: str = "synthetic world requested") -> Sequence:
    """Sequence ``seq`` of the cached synthetic world (source "synthetic"), rendered on first
    use with enough frames to cover ``frames`` (the sequence's default length otherwise); said
    on stderr. For tools that need ground truth whatever $HYBRID_VO_KITTI says."""
    from hybrid_vo.datasets.kitti import KittiOdometry
    from hybrid_vo.synth.export import ensure_synthetic_sequence

    seq = f"{int(seq):02d}" if str(seq).strip().isdigit() else str(seq)
    n_frames = None if frames is None or frames[1] is None else int(frames[1])
    synth_size = size if size is not None else (320, 96)
    synth_root = Path(ensure_synthetic_sequence(seq, size=synth_size, n_frames=n_frames))
    print(f"{reason}: using the synthetic world for sequence {seq} at {synth_root}",
          file=sys.stderr, flush=True)
    return KittiOdometry(synth_root, seq, camera=camera, frames=frames, size=size, source="synthetic")
